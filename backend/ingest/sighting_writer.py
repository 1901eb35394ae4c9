"""Every agent's sightings into the database through one writer, in shared transactions.

Each agent connection hands its batch (sightings, updates, snapshots) to :class:`SightingWriter`
and waits. While a transaction runs, the batches of all connections gather; the next transaction
takes them together. Twenty drones then cost a few transactions a second instead of a hundred, and
a sighting waits at most one transaction behind the others (the drones' batches no longer queue
for a handful of worker threads one by one).

While the database is unreachable, writing pauses and retries; nothing is acknowledged before it
is stored. A batch that fails for any other reason is retried alone, so one agent's bad message
fails only that agent's stream.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from sqlalchemy.exc import InterfaceError, OperationalError

from backend.db import transaction
from backend.sightings import service
from backend.sightings.schemas import SightingOut
from drone_agent import protocol

if TYPE_CHECKING:
    from backend.station import GroundStation

log = logging.getLogger(__name__)

Durable = protocol.Sighting | protocol.SightingUpdate
Stored = tuple[list[SightingOut], list[str]]  # the changed sightings, the ids given a snapshot

RETRY_MIN_S = 0.2
RETRY_MAX_S = 5.0
MAX_ITEMS = 2000  # per transaction: a long outage's backlog goes in several


@dataclass
class _Job:
    batch: list[Durable]
    snapshots: list[tuple[str, bytes]]
    done: asyncio.Future[Stored] = field(repr=False)

    @property
    def size(self) -> int:
        return len(self.batch) + len(self.snapshots)


class SightingWriter:
    def __init__(
        self,
        station: GroundStation,
        store: Callable[[GroundStation, list[Durable], list[tuple[str, bytes]]], Stored] | None = None,
    ) -> None:
        self.station = station
        self._store = store or store_batch
        self._jobs: list[_Job] = []
        self._wake: asyncio.Event | None = None
        self._task: asyncio.Task[None] | None = None
        self.transactions = 0

    async def store(self, batch: list[Durable], snapshots: list[tuple[str, bytes]]) -> Stored:
        """Stores one connection's batch (with whatever else is waiting); returns what changed."""
        loop = asyncio.get_running_loop()
        if self._task is None or self._task.done():
            self._wake = asyncio.Event()
            self._task = loop.create_task(self._run(), name="sighting-writer")
        job = _Job(batch, snapshots, loop.create_future())
        self._jobs.append(job)
        assert self._wake is not None
        self._wake.set()
        return await job.done

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None

    async def _run(self) -> None:
        assert self._wake is not None
        while True:
            await self._wake.wait()
            self._wake.clear()
            while self._jobs:
                jobs: list[_Job] = []
                size = 0
                while self._jobs and (not jobs or size + self._jobs[0].size <= MAX_ITEMS):
                    job = self._jobs.pop(0)
                    jobs.append(job)
                    size += job.size
                await self._write([j for j in jobs if not j.done.done()])

    async def _write(self, jobs: list[_Job]) -> None:
        if not jobs:
            return
        batch = [item for j in jobs for item in j.batch]
        snapshots = [snap for j in jobs for snap in j.snapshots]
        try:
            changed, attached = await self._retrying(batch, snapshots)
        except Exception:
            if len(jobs) == 1:
                if not jobs[0].done.done():
                    jobs[0].done.set_exception(_failure())
                return
            for job in jobs:  # alone, so only the faulty batch fails
                await self._write([job])
            return
        by_id = {out.id: out for out in changed}
        for job in jobs:
            mine = dict.fromkeys([*(s.sighting_id for s in job.batch), *(i for i, _ in job.snapshots)])
            result = ([by_id[i] for i in mine if i in by_id], [i for i, _ in job.snapshots if i in attached])
            if not job.done.done():
                job.done.set_result(result)

    async def _retrying(self, batch: list[Durable], snapshots: list[tuple[str, bytes]]) -> Stored:
        delay = RETRY_MIN_S
        while True:
            try:
                stored = await asyncio.to_thread(self._store, self.station, batch, snapshots)
                self.transactions += 1
                return stored
            except (OperationalError, InterfaceError) as e:
                self.station.database_ok = False
                log.warning(
                    "database unreachable (%s); retrying in %.1f s", type(e.orig or e).__name__, delay
                )
                await asyncio.sleep(delay)
                delay = min(RETRY_MAX_S, delay * 2)


def _failure() -> Exception:
    log.exception("storing an agent's batch failed")
    return RuntimeError("storing this batch failed (see the station's log)")


def store_batch(station: GroundStation, batch: list[Durable], snapshots: list[tuple[str, bytes]]) -> Stored:
    """One transaction: new sightings, then updates (an update in the same batch as its sighting
    finds it), then snapshots."""
    sightings = [s for s in batch if isinstance(s, protocol.Sighting)]
    updates = [u for u in batch if isinstance(u, protocol.SightingUpdate)]
    latest = dict(snapshots)  # a resent snapshot: the last copy
    with transaction(station.sessions) as session:
        ingested = service.ingest(
            session, sightings, station.geolocator, station.frame_size, station.recorder.flight_of, latest
        )
        updated = service.apply_updates(session, updates)
        session.flush()
        # Snapshots of sightings stored before this batch; the others went in with their sighting.
        late = {i: jpeg for i, jpeg in latest.items() if i not in ingested.new}
        known = ingested.new.keys() | service.attach_snapshots(session, late)
        attached = [i for i, _ in snapshots if i in known]
        for sighting_id in latest.keys() - known:
            log.warning("snapshot for unknown sighting %s dropped", sighting_id)
        changed = list(dict.fromkeys([*ingested.changed, *updated, *attached]))
        # Read back only what this transaction changed in rows that existed before it.
        as_inserted = {i: r for i, r in ingested.new.items() if i not in updated}
        reread = {r.id: r for r in service.get_many(session, [i for i in changed if i not in as_inserted])}
        rows = {**reread, **as_inserted}
        return [service.to_out(rows[i]) for i in changed if i in rows], attached
