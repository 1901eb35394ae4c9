"""The ground station's long-lived parts, built and started in order and stopped in reverse.

Everything that can fail at startup (database URL, migrations, the MAVLink port) is opened in
:meth:`GroundStation.open`, before the web server starts, so a bad setting is one clear line.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from backend import db
from backend.drones.state import DroneRegistry
from backend.ingest.mavlink_listener import MavlinkListener
from backend.ingest.telemetry import TelemetryIngest
from backend.live.hub import LiveHub
from backend.settings import GcsSettings

log = logging.getLogger(__name__)

LINK_CHECK_INTERVAL_S = 0.25


class GroundStation:
    def __init__(self, settings: GcsSettings) -> None:
        self.settings = settings
        self.engine: Engine = db.make_engine(settings.resolved_database_url())
        self.sessions: sessionmaker[Session] = db.make_sessionmaker(self.engine)
        self.registry = DroneRegistry(link_timeout_s=settings.link_timeout_s)
        self.hub = LiveHub()
        self.ingest = TelemetryIngest(self.registry, self.hub, self.sessions)
        self.listener = MavlinkListener(settings.mavlink, self.ingest.handle)
        self._tasks: list[asyncio.Task[None]] = []

    def open(self) -> None:
        """Migrate the database and bind the MAVLink socket; raises StartupError on failure."""
        db.migrate(self.engine)
        self.listener.open()

    async def start(self) -> None:
        self.hub.bind(asyncio.get_running_loop())
        self.listener.start()
        self._tasks.append(asyncio.create_task(self._watch_links(), name="link-watch"))
        log.info("listening for MAVLink on %s", self.settings.mavlink)

    async def stop(self) -> None:
        for task in reversed(self._tasks):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks.clear()
        self.listener.stop()
        self.engine.dispose()

    async def _watch_links(self) -> None:
        while True:
            self.ingest.check_links()
            await asyncio.sleep(LINK_CHECK_INTERVAL_S)
