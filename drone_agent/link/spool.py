"""The sighting spool: every detection event is on disk before it is sent, until the GCS acks its id.

One JSON file per sighting (``<seq>-<id>.json``; the sequence keeps the oldest first across restarts)
and an optional ``.jpg`` snapshot beside it. Each file is written to a temporary name, flushed and
renamed, so a crash leaves a whole sighting or none. The JPEG goes first and the JSON last: a
sighting exists once its JSON does.

When the spool's disk budget (or the disk) is full, thumbnails go first — the oldest sightings'
snapshots, then the new one's — and the sighting itself is kept; each drop is logged and counted.
"""

from __future__ import annotations

import errno
import logging
import os
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

from drone_agent.protocol import Sighting

log = logging.getLogger(__name__)


@dataclass
class SpoolCounters:
    recorded: int = 0
    acked: int = 0
    thumbnails_dropped: int = 0
    lost: int = 0  # not even the JSON could be written


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class Spool:
    """Thread-safe: the detector's thread adds, the uplink's thread reads and removes."""

    def __init__(self, directory: Path, max_bytes: int = 64 << 20) -> None:
        self.directory = directory
        self.max_bytes = max_bytes
        self.counters = SpoolCounters()
        self._lock = threading.Lock()
        directory.mkdir(parents=True, exist_ok=True)
        for stale in directory.glob(".tmp-*"):  # a write interrupted by a crash
            stale.unlink(missing_ok=True)
        self._index: dict[str, Path] = {}  # id -> json path, insertion order = oldest first
        for path in sorted(directory.glob("*.json")):
            self._index[path.stem.split("-", 1)[1]] = path
        self._seq = max((int(p.stem.split("-", 1)[0]) for p in self._index.values()), default=0)
        if self._index:
            log.info("spool: %d sightings from before the restart still to send", len(self._index))

    def _used_bytes(self) -> int:
        return sum(p.stat().st_size for p in self.directory.iterdir() if p.is_file())

    def _make_room(self, need: int) -> bool:
        """Drop the oldest thumbnails until ``need`` bytes fit the budget; False if they cannot."""
        used = self._used_bytes()
        for path in self._index.values():
            if used + need <= self.max_bytes:
                break
            jpg = path.with_suffix(".jpg")
            if jpg.exists():
                used -= jpg.stat().st_size
                jpg.unlink()
                self.counters.thumbnails_dropped += 1
                log.warning(
                    "spool full: dropped the snapshot of sighting %s (the sighting is kept)", path.stem
                )
        return used + need <= self.max_bytes

    def add(self, sighting: Sighting, snapshot: bytes | None) -> Sighting:
        """Write ``sighting`` (and its snapshot, space permitting); returns what was stored."""
        with self._lock:
            self._seq += 1
            stem = f"{self._seq:010d}-{sighting.sighting_id}"
            json_path = self.directory / f"{stem}.json"
            if snapshot is not None:
                try:
                    if not self._make_room(len(snapshot) + 4096):
                        raise OSError(errno.ENOSPC, "spool budget reached")
                    _write_atomic(json_path.with_suffix(".jpg"), snapshot)
                except OSError as e:
                    self.counters.thumbnails_dropped += 1
                    log.warning(
                        "disk full (%s): sighting %s kept without its snapshot", e.strerror or e, stem
                    )
                    snapshot = None
            stored = sighting.model_copy(update={"has_snapshot": snapshot is not None})
            try:
                _write_atomic(json_path, stored.model_dump_json().encode())
            except OSError as e:
                self.counters.lost += 1
                log.error(
                    "cannot record sighting %s (%s): it will not survive a restart", stem, e.strerror or e
                )
                raise
            self._index[sighting.sighting_id] = json_path
            self.counters.recorded += 1
            return stored

    def pending(self) -> list[str]:
        with self._lock:
            return list(self._index)

    def __len__(self) -> int:
        return len(self._index)

    def load(self, sighting_id: str) -> tuple[Sighting, bytes | None] | None:
        with self._lock:
            path = self._index.get(sighting_id)
        if path is None:
            return None
        try:
            sighting = Sighting.model_validate_json(path.read_bytes())
        except (OSError, ValueError) as e:
            log.error("spool: unreadable sighting %s (%s); dropped", path.name, e)
            self.remove([sighting_id])
            return None
        jpg = path.with_suffix(".jpg")
        snapshot = jpg.read_bytes() if sighting.has_snapshot and jpg.exists() else None
        if sighting.has_snapshot and snapshot is None:  # its thumbnail was dropped for space
            sighting = sighting.model_copy(update={"has_snapshot": False})
        return sighting, snapshot

    def remove(self, sighting_ids: list[str]) -> int:
        """Forget acknowledged sightings; unknown ids (a repeated ack) are ignored. Returns how many."""
        removed = 0
        with self._lock:
            for sid in sighting_ids:
                path = self._index.pop(sid, None)
                if path is None:
                    continue
                path.unlink(missing_ok=True)  # the JSON first: a half-removed sighting is gone
                path.with_suffix(".jpg").unlink(missing_ok=True)
                removed += 1
            self.counters.acked += removed
        return removed
