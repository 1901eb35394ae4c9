"""The ground station's long-lived parts, built and started in order and stopped in reverse.

Everything that can fail at startup (database URL, migrations, the MAVLink port) is opened in
:meth:`GroundStation.open`, before the web server starts, so a bad setting is one clear line.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sqlalchemy import Engine, text
from sqlalchemy.orm import Session, sessionmaker

from backend import db
from backend.auth import redact
from backend.auth.cache import LoginCache
from backend.auth.ratelimit import login_limiter
from backend.coverage.service import CoverageService
from backend.drones.state import DroneRegistry
from backend.flights import service as flights_service
from backend.flights.recorder import FlightRecorder
from backend.ingest.mavlink_listener import MavlinkListener
from backend.ingest.sighting_writer import SightingWriter
from backend.ingest.telemetry import TelemetryIngest
from backend.live.hub import LiveHub
from backend.map.service import MapService
from backend.params.bridge import ParamBridge
from backend.settings import GcsSettings
from backend.sightings.service import DEFAULT_FRAME_SIZE, Geolocator

if TYPE_CHECKING:
    from backend.live.redis_bridge import RedisBridge

log = logging.getLogger(__name__)


@dataclass
class StreamCounters:
    """What the agents' WebSocket streams delivered."""

    sightings: int = 0
    frames: int = 0
    malformed: int = 0


LINK_CHECK_INTERVAL_S = 0.25
HEALTH_INTERVAL_S = 1.0
HEALTH_TIMEOUT_S = 5.0
PRUNE_INTERVAL_S = 3600.0
# An open flight without a sample for this long is nobody's: its instance crashed or was stopped.
UNFINISHED_IDLE_S = 60.0


class GroundStation:
    def __init__(
        self,
        settings: GcsSettings,
        engine: Engine | None = None,
        sessions: sessionmaker[Session] | None = None,
    ) -> None:
        """``engine``/``sessions`` may be given (tests bind them to a connection they roll back)."""
        self.settings = settings
        self.engine: Engine = engine or db.make_engine(settings.resolved_database_url())
        self._owns_engine = engine is None
        self.sessions: sessionmaker[Session] = sessions or db.make_sessionmaker(self.engine)
        self.logins = LoginCache()
        self.registry = DroneRegistry(link_timeout_s=settings.link_timeout_s)
        self.hub = LiveHub()
        self.listener = MavlinkListener(settings.mavlink, self._on_mavlink)
        self.bridge = ParamBridge(self.listener, settings.param_timeout_s, settings.param_retries)
        self.recorder = FlightRecorder(
            self.sessions,
            settings.flight_log_dir,
            settings.telemetry_sample_interval_s,
            self.hub.publish_json,
        )
        self.ingest = TelemetryIngest(
            self.registry, self.hub, self.sessions, self.recorder, self.bridge, settings.live_rate_hz
        )
        self.geolocator = Geolocator(
            settings.camera_hfov_deg, settings.camera_vfov_deg, settings.position_sigma_m
        )
        # The frame size each drone last reported; sightings carry boxes in those pixels.
        self.frame_sizes: dict[int, tuple[float, float]] = {}
        self.agent_counters = StreamCounters()
        self.coverage = CoverageService(self.sessions, self.hub)
        self.sighting_writer = SightingWriter(self)
        self.map = MapService(settings, self.hub, self.sessions)
        self._tasks: list[asyncio.Task[None]] = []
        # Several instances behind one address: live events shared through Redis (off without a URL).
        self.redis: RedisBridge | None = None
        if settings.redis_url:
            from backend.live.redis_bridge import RedisBridge

            self.redis = RedisBridge(settings.redis_url, self.hub, settings.instance_id)
        self.database_ok = True
        self.login_limiter = login_limiter(settings.redis_url)

    def health(self) -> dict[str, Any]:
        """What ``/api/health`` and the ``status`` live message report; ``degraded`` if anything is down."""
        redis = self.redis.state if self.redis is not None else "off"
        ok = self.database_ok and redis in ("off", "ok")
        return {
            "status": "ok" if ok else "degraded",
            "database": "ok" if self.database_ok else "unreachable",
            "redis": redis,
            "instance": self.redis.instance_id if self.redis is not None else None,
        }

    def _on_mavlink(self, msg: object) -> None:
        self.ingest.handle(msg)

    def frame_size(self, drone_id: int) -> tuple[float, float]:
        return self.frame_sizes.get(drone_id, DEFAULT_FRAME_SIZE)

    def open(self, migrate: bool = True) -> None:
        """Migrate the database and bind the MAVLink socket; raises StartupError on failure."""
        if migrate:
            db.migrate(self.engine)
        with db.transaction(self.sessions) as session:
            idle_s = max(UNFINISHED_IDLE_S, 3 * self.settings.telemetry_sample_interval_s)
            closed = flights_service.close_unfinished(session, "restart", idle_s)
            pruned = flights_service.prune_telemetry(session, self.settings.telemetry_retention_days)
        if closed or pruned:
            log.info("closed %d unfinished flights, pruned %d old telemetry samples", closed, pruned)
        self.listener.open()

    async def start(self) -> None:
        redact.install()  # the web server's logging is configured by now
        self.hub.bind(asyncio.get_running_loop())
        self.listener.start()
        self._tasks.append(asyncio.create_task(self._watch_links(), name="link-watch"))
        self._tasks.append(asyncio.create_task(self._prune(), name="telemetry-retention"))
        if self.redis is not None:
            await self.redis.start()
        self._tasks.append(asyncio.create_task(self._watch_health(), name="health-watch"))
        log.info("listening for MAVLink on %s", self.settings.mavlink)
        await self.map.start()  # never raises: without the map the station still runs

    async def stop(self) -> None:
        for task in reversed(self._tasks):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks.clear()
        await self.sighting_writer.stop()
        if self.redis is not None:
            await self.redis.stop()
        await self.map.stop()
        self.listener.stop()
        try:
            self.recorder.close_all("shutdown")
        except Exception:
            log.exception("closing open flights failed")
        if self._owns_engine:
            self.engine.dispose()

    async def _watch_links(self) -> None:
        while True:
            try:
                # It writes to the database: off the event loop, like every other write.
                await asyncio.to_thread(self.ingest.check_links)
            except Exception:
                log.exception("link check failed")
            await asyncio.sleep(LINK_CHECK_INTERVAL_S)

    def _ping_database(self) -> None:
        with self.engine.connect() as conn:
            conn.execute(text("SELECT 1"))

    async def _watch_health(self) -> None:
        """Tell this instance's browsers when the database or Redis goes away and comes back."""
        reported = self.health()
        probe: asyncio.Future[None] | None = None
        while True:
            await asyncio.sleep(HEALTH_INTERVAL_S)
            if probe is None or probe.done():
                probe = asyncio.ensure_future(asyncio.to_thread(self._ping_database))
            try:
                # Shielded: a probe stuck on a dead host keeps its thread; the next waits for it.
                await asyncio.wait_for(asyncio.shield(probe), HEALTH_TIMEOUT_S)
                ok = True
            except Exception:
                ok = False
            if ok != self.database_ok:
                if ok:
                    log.info("database reachable again")
                else:
                    log.warning("database unreachable: ingest pauses and retries")
            self.database_ok = ok
            health = self.health()
            if health != reported:
                self.hub.publish_json({"type": "status", "data": health}, coalesce_key="status", relay=False)
                reported = health

    async def _prune(self) -> None:
        while True:
            await asyncio.sleep(PRUNE_INTERVAL_S)

            def prune() -> int:
                with db.transaction(self.sessions) as session:
                    return flights_service.prune_telemetry(session, self.settings.telemetry_retention_days)

            try:
                await asyncio.to_thread(prune)
            except Exception:
                log.exception("pruning telemetry failed")
