"""The frame and detection stream to the ground station: a WebSocket client in its own thread.

    detector thread --offer()--> [latest frames, bounded] ----\
                        \\--> spool (disk, before sending) --+--> uplink thread --> /ws/agent (GCS)
                                                              <-- Ack {sighting_ids} -- removes from spool

- ``offer`` never blocks: frames wait in a small buffer; the sender takes the newest and drops
  (and counts) the older ones, so a slow link costs frames, never capture time or memory.
- Sightings are durable: written to the :class:`~drone_agent.link.spool.Spool` first, sent oldest
  first, resent after a reconnect (or when unacknowledged for a while), removed only on an Ack.
  Each send round carries a few backlog sightings and then a live frame, so neither starves.
- Sighting updates (a raised sighting seen again) carry the whole current state: only the newest
  per sighting is kept, sent once the sighting itself is acknowledged, and forgotten on its ack.
- Coverage footprints queue (bounded) and go in batches, so a short outage costs none of them.
- JPEG size and quality follow the measured link: frames that pile up in the socket step the
  quality ladder down, an idle link steps it back up.
- Reconnects with capped exponential backoff; pings detect a link that is silently dead.

Wire format: :mod:`drone_agent.protocol`.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import os
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from websockets.exceptions import ConnectionClosed
from websockets.frames import CloseCode

from drone_agent.link.spool import Spool
from drone_agent.protocol import (
    Ack,
    Coverage,
    Detection,
    Footprint,
    FrameMeta,
    Hello,
    Home,
    Pose,
    Sighting,
    SightingSnapshot,
    SightingUpdate,
    pack_binary,
)

log = logging.getLogger(__name__)

AGENT_VERSION = "0.1.0"
BACKOFF_S = (0.25, 5.0)  # first retry, cap
SIGHTINGS_PER_ROUND = 4
RESEND_AFTER_S = 10.0
PING_S = (2.0, 4.0)  # interval, timeout
QUALITY_LADDER = ((1.0, 0), (1.0, -20), (0.75, -25), (0.5, -30), (0.5, -45), (0.25, -45))  # (scale, Δq)
CONGESTED_BYTES = 128 * 1024  # queued in the socket: the link is behind
IDLE_BYTES = 8 * 1024
SIGHTING_COOLDOWN_S = 2.0
FOOTPRINTS_HELD = 4096  # about 15 minutes of frames at 4-5 Hz through an outage
FOOTPRINTS_PER_MESSAGE = 200

Image = npt.NDArray[np.uint8]


@dataclass
class UplinkCounters:
    frames_offered: int = 0
    frames_sent: int = 0
    frames_dropped: int = 0
    bytes_sent: int = 0
    sightings_sent: int = 0
    updates_sent: int = 0
    footprints_sent: int = 0
    footprints_dropped: int = 0
    connects: int = 0
    quality_level: int = 0


@dataclass(frozen=True, slots=True)
class Captured:
    frame_id: int
    capture_time: float
    image: Image | None
    detections: tuple[Detection, ...]
    pose: Pose | None
    jpeg: bytes | None = None  # already encoded (the vision process's frame), with its size
    size: tuple[int, int] = (0, 0)


def _iou(a: Detection, b: Detection) -> float:
    ix = max(0.0, min(a.x2, b.x2) - max(a.x1, b.x1))
    iy = max(0.0, min(a.y2, b.y2) - max(a.y1, b.y1))
    inter = ix * iy
    union = (a.x2 - a.x1) * (a.y2 - a.y1) + (b.x2 - b.x1) * (b.y2 - b.y1) - inter
    return inter / union if union > 0 else 0.0


class SightingFilter:
    """A detection is a new sighting unless it overlaps one reported in the last few seconds."""

    def __init__(self, cooldown_s: float = SIGHTING_COOLDOWN_S) -> None:
        self.cooldown_s = cooldown_s
        self.recent: list[tuple[float, Detection]] = []

    def new(self, now_s: float, detections: tuple[Detection, ...]) -> list[Detection]:
        self.recent = [(t, d) for t, d in self.recent if now_s - t < self.cooldown_s]
        fresh = []
        for det in detections:
            if all(_iou(det, d) < 0.3 for _, d in self.recent):
                fresh.append(det)
            self.recent.append((now_s, det))
        return fresh


def encode_jpeg(image: Image, quality: int, scale: float = 1.0) -> tuple[bytes, int, int]:
    import cv2

    out: Any = image
    if scale != 1.0:
        h, w = image.shape[:2]
        size = (max(1, int(w * scale)), max(1, int(h * scale)))
        out = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes(), int(out.shape[1]), int(out.shape[0])


def decode_jpeg(jpeg: bytes) -> Image:
    import cv2

    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError("JPEG decoding failed")
    return np.asarray(image, np.uint8)


def ws_url(gcs: str) -> str:
    base = gcs.rstrip("/")
    for http, ws in (("https://", "wss://"), ("http://", "ws://")):
        if base.startswith(http):
            base = ws + base.removeprefix(http)
    return base + "/ws/agent"


class Uplink:
    def __init__(
        self,
        gcs: str,
        drone_id: int,
        spool: Spool,
        *,
        frame_hz: float = 5.0,
        frame_buffer: int = 4,
        jpeg_quality: int = 80,
        max_width: int = 640,
        token: str | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.url = ws_url(gcs)
        self._headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.drone_id = drone_id
        self.spool = spool
        self.frame_interval_s = 1.0 / frame_hz
        self.jpeg_quality = jpeg_quality
        self.max_width = max_width
        self.clock = clock
        self.counters = UplinkCounters()
        self.filter = SightingFilter()
        self._frames: deque[Captured] = deque(maxlen=frame_buffer)
        self._lock = threading.Lock()
        self._frame_ids = itertools.count(1)
        self._updates: dict[str, SightingUpdate] = {}
        self._updates_sent: dict[str, tuple[SightingUpdate, float]] = {}
        self._footprints: deque[Footprint] = deque(maxlen=FOOTPRINTS_HELD)
        self.home: Home | None = None
        self._boot = secrets.token_hex(3)
        self._sighting_seq = itertools.count(1)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake: asyncio.Event | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.connected = threading.Event()
        self._level_since = 0

    # --- producer side (any thread, never blocks on the network) --------------------------------
    def offer(
        self, image: Image, detections: tuple[Detection, ...], pose: Pose | None, capture_time: float
    ) -> int:
        """Hand over a captured frame; detection events are spooled before this returns."""
        frame_id = next(self._frame_ids)
        self.counters.frames_offered += 1
        for det in self.filter.new(capture_time, detections):
            self._record_sighting(frame_id, capture_time, det, pose, image)
        with self._lock:
            if len(self._frames) == self._frames.maxlen:
                self.counters.frames_dropped += 1
            self._frames.append(Captured(frame_id, capture_time, image, detections, pose))
        self._poke()
        return frame_id

    def offer_jpeg(
        self,
        jpeg: bytes,
        size: tuple[int, int],
        detections: tuple[Detection, ...],
        pose: Pose | None,
        capture_time: float,
    ) -> int:
        """Hand over a frame the camera process already encoded (``size`` = width, height in px).
        Sightings are not derived from it: the caller reports them (:meth:`record_sighting`)."""
        frame_id = next(self._frame_ids)
        self.counters.frames_offered += 1
        with self._lock:
            if len(self._frames) == self._frames.maxlen:
                self.counters.frames_dropped += 1
            self._frames.append(Captured(frame_id, capture_time, None, detections, pose, jpeg, size))
        self._poke()
        return frame_id

    def record_sighting(self, sighting: Sighting, snapshot: bytes | None) -> None:
        """Spool a sighting (durable before this returns) and wake the sender."""
        with contextlib.suppress(OSError):  # counted as lost by the spool, logged there
            self.spool.add(sighting, snapshot)
        self._poke()

    def update_sighting(self, update: SightingUpdate) -> None:
        """The newest state of a raised sighting; replaces any unsent older one."""
        with self._lock:
            self._updates[update.sighting_id] = update
        self._poke()

    def add_footprint(self, footprint: Footprint) -> None:
        with self._lock:
            if len(self._footprints) == self._footprints.maxlen:
                self.counters.footprints_dropped += 1
            self._footprints.append(footprint)

    def _record_sighting(
        self, frame_id: int, t: float, det: Detection, pose: Pose | None, image: Image
    ) -> None:
        sid = f"{self.drone_id}-{self._boot}-{int(t * 1000)}-{next(self._sighting_seq)}"
        h, w = image.shape[:2]
        x1, y1 = max(0, int(det.x1)), max(0, int(det.y1))
        x2, y2 = min(w, max(x1 + 1, int(det.x2))), min(h, max(y1 + 1, int(det.y2)))
        crop = encode_jpeg(np.ascontiguousarray(image[y1:y2, x1:x2]), 85)[0] if x2 > x1 and y2 > y1 else None
        sighting = Sighting(
            sighting_id=sid,
            drone_id=self.drone_id,
            frame_id=frame_id,
            capture_time=t,
            detection=det,
            pose=pose,
        )
        with contextlib.suppress(OSError):  # counted as lost by the spool, logged there
            self.spool.add(sighting, crop)

    def _poke(self) -> None:
        loop, wake = self._loop, self._wake
        if loop is not None and wake is not None:
            with contextlib.suppress(RuntimeError):  # loop closing
                loop.call_soon_threadsafe(wake.set)

    # --- the sender ---------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="uplink", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._poke()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def stats(self) -> dict[str, Any]:
        return {**asdict(self.counters), **asdict(self.spool.counters), "sightings_pending": len(self.spool)}

    def _run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        backoff = BACKOFF_S[0]
        while not self._stop.is_set():
            started = time.monotonic()
            try:
                await self._session()
            except ConnectionClosed as e:
                refused = e.rcvd is not None and e.rcvd.code == CloseCode.POLICY_VIOLATION
                # A refusal (wrong token, wrong origin) is the operator's to fix: always said.
                level = logging.WARNING if refused else logging.INFO
                log.log(level, "uplink: %s", e.rcvd.reason if refused and e.rcvd else e)
            except Exception as e:  # any failure of one connection: log, back off, reconnect
                log.log(
                    logging.INFO if self.counters.connects else logging.DEBUG,
                    "uplink: %s (%s)",
                    type(e).__name__,
                    e,
                )
            self.connected.clear()
            if time.monotonic() - started > 10.0:
                backoff = BACKOFF_S[0]
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stopped(), backoff)
            backoff = min(BACKOFF_S[1], backoff * 2)

    async def _stopped(self) -> None:
        while not self._stop.is_set():
            await asyncio.sleep(0.05)

    async def _session(self) -> None:
        from websockets.asyncio.client import connect

        async with connect(
            self.url, open_timeout=5, ping_interval=PING_S[0], ping_timeout=PING_S[1], close_timeout=1,
            max_size=1 << 20, additional_headers=self._headers,
        ) as ws:  # fmt: skip
            await ws.send(Hello(drone_id=self.drone_id, agent_version=AGENT_VERSION).model_dump_json())
            self.counters.connects += 1
            self.connected.set()
            log.info("uplink: connected to %s (%d sightings to send)", self.url, len(self.spool))
            in_flight: dict[str, float] = {}
            reader = asyncio.create_task(self._read_acks(ws, in_flight))
            try:
                await self._send_loop(ws, in_flight, reader)
            finally:
                reader.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await reader

    async def _read_acks(self, ws: Any, in_flight: dict[str, float]) -> None:
        async for raw in ws:
            if isinstance(raw, bytes):
                continue
            try:
                ack = Ack.model_validate_json(raw)
            except ValueError:
                log.warning("uplink: unexpected message from the GCS: %.80s", raw)
                continue
            self.spool.remove(ack.sighting_ids)
            with self._lock:
                for sid in ack.sighting_ids:
                    in_flight.pop(sid, None)
                    sent = self._updates_sent.get(sid)
                    # Only the update that was sent is done; a newer one still has to go.
                    if sent is not None and self._updates.get(sid) is sent[0]:
                        del self._updates[sid]
                        del self._updates_sent[sid]

    async def _send_loop(self, ws: Any, in_flight: dict[str, float], reader: asyncio.Task[None]) -> None:
        assert self._wake is not None
        next_frame = 0.0
        while not self._stop.is_set():
            if reader.done():
                reader.result()  # raises the connection's error
                return
            now = time.monotonic()
            sent = 0
            for sid in self.spool.pending():
                if sent >= SIGHTINGS_PER_ROUND:
                    break
                if sid in in_flight and now - in_flight[sid] < RESEND_AFTER_S:
                    continue
                loaded = self.spool.load(sid)
                if loaded is None:
                    continue
                sighting, snapshot = loaded
                await ws.send(sighting.model_dump_json())
                if snapshot is not None:
                    await ws.send(pack_binary(SightingSnapshot(sighting_id=sid), snapshot))
                in_flight[sid] = now
                self.counters.sightings_sent += 1
                sent += 1
            await self._send_updates(ws, now)
            await self._send_coverage(ws)
            buffered = _buffered(ws)
            if now >= next_frame and buffered < CONGESTED_BYTES:
                frame = self._take_frame()
                if frame is not None:
                    await self._send_frame(ws, frame)
                    next_frame = now + self.frame_interval_s
            self._adapt(_buffered(ws))
            self._wake.clear()
            timeout = (
                0.02 if sent == SIGHTINGS_PER_ROUND else max(0.005, min(0.1, next_frame - time.monotonic()))
            )
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), timeout)

    async def _send_updates(self, ws: Any, now: float) -> None:
        pending = set(self.spool.pending())
        with self._lock:
            due = [
                u
                for sid, u in self._updates.items()
                if sid not in pending  # the sighting itself first: the GCS must know it
                and not (
                    sid in self._updates_sent
                    and self._updates_sent[sid][0] is u
                    and now - self._updates_sent[sid][1] < RESEND_AFTER_S
                )
            ]
            for u in due:
                self._updates_sent[u.sighting_id] = (u, now)
        for u in due:
            await ws.send(u.model_dump_json())
            self.counters.updates_sent += 1

    async def _send_coverage(self, ws: Any) -> None:
        with self._lock:
            batch = [
                self._footprints.popleft() for _ in range(min(FOOTPRINTS_PER_MESSAGE, len(self._footprints)))
            ]
        if not batch:
            return
        try:
            await ws.send(
                Coverage(drone_id=self.drone_id, home=self.home, footprints=batch).model_dump_json()
            )
        except BaseException:
            with self._lock:  # not sent: back to the front, in order
                self._footprints.extendleft(reversed(batch))
            raise
        self.counters.footprints_sent += len(batch)

    def _take_frame(self) -> Captured | None:
        with self._lock:
            if not self._frames:
                return None
            frame = self._frames.pop()
            self.counters.frames_dropped += len(self._frames)  # older than the newest: stale
            self._frames.clear()
        return frame

    async def _send_frame(self, ws: Any, frame: Captured) -> None:
        scale, dq = QUALITY_LADDER[self.counters.quality_level]
        image = frame.image
        if image is None and frame.jpeg is not None:
            w = frame.size[0]
            scale = min(scale, self.max_width / w)
            if scale >= 1.0 and dq == 0:  # the camera's own JPEG is good enough for this link
                jpeg, width, height = frame.jpeg, frame.size[0], frame.size[1]
            else:
                image = await asyncio.to_thread(decode_jpeg, frame.jpeg)
        if image is not None:
            w = image.shape[1]
            scale = min(scale, self.max_width / w)
            jpeg, width, height = await asyncio.to_thread(
                encode_jpeg, image, max(10, self.jpeg_quality + dq), scale
            )
        sx = width / w
        meta = FrameMeta(
            drone_id=self.drone_id,
            frame_id=frame.frame_id,
            capture_time=frame.capture_time,
            width=width,
            height=height,
            pose=frame.pose,
            detections=[
                d.model_copy(update={"x1": d.x1 * sx, "y1": d.y1 * sx, "x2": d.x2 * sx, "y2": d.y2 * sx})
                for d in frame.detections
            ],
            frames_dropped=self.counters.frames_dropped,
        )
        data = pack_binary(meta, jpeg)
        await ws.send(data)
        self.counters.frames_sent += 1
        self.counters.bytes_sent += len(data)

    def _adapt(self, buffered: int) -> None:
        c = self.counters
        if buffered > CONGESTED_BYTES // 2 and c.quality_level < len(QUALITY_LADDER) - 1:
            c.quality_level += 1
            log.info(
                "uplink: link slow (%d KiB queued): frame quality level %d", buffered >> 10, c.quality_level
            )
        elif buffered < IDLE_BYTES and c.quality_level > 0 and c.frames_sent - self._level_since >= 25:
            c.quality_level -= 1  # 25 frames through an idle link: try one step better
        else:
            return
        self._level_since = c.frames_sent


def _buffered(ws: Any) -> int:
    transport = getattr(ws, "transport", None)
    return int(transport.get_write_buffer_size()) if transport is not None else 0


def rss_mb(pid: int | None = None) -> float:
    """Resident memory of a process (this one by default), from /proc."""
    try:
        with open(f"/proc/{pid or os.getpid()}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")
