"""The drone agent's process: stages started in order and stopped in reverse.

    flight loop (own thread, fixed rate)  ->  snapshot()  ->  MAVLink link (own thread)  ->  GCS
    camera/detector  ->  uplink (own thread: frames, sightings via the on-disk spool)   ->  GCS

In the simulator the search mission (:mod:`drone_agent.mission.live`) flies a lawnmower plan over a
field with people; its camera and detector run in their own process, and what they find goes out
as sightings with positions, and as searched-area footprints. ``--no-sim-mission`` keeps the
synthetic camera instead.

The flight loop never waits for anything else: the link reads frozen snapshots and hands requests
back through ``FlightLoop.call_soon``, which the next tick runs on the loop's own thread.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import signal
import threading
import time
from concurrent.futures import Future
from types import FrameType

from drone_agent.config import AgentSettings
from drone_agent.control.loop import (
    FlightConfig,
    FlightLoop,
    FlightMode,
    LoopStats,
    run_fixed_rate,
    try_realtime_priority,
)
from drone_agent.errors import StartupError
from drone_agent.geo.geolocate import LocalTangentPlane
from drone_agent.link.mavlink import GlobalFix, MavlinkEndpoint
from drone_agent.link.params import ParamDef, ParamStore
from drone_agent.link.signing import load_key
from drone_agent.link.telemetry import LinkStage
from drone_agent.mission.live import LiveMission, LiveMissionSettings
from drone_agent.protocol import Pose
from drone_agent.sensors.base import FlightHardware

log = logging.getLogger(__name__)

SUPERVISOR_PERIOD_S = 0.1
# The ground station's heartbeat comes once a second: a link is lost after three missed ones (as
# the station's own link timeout), not one late beat on a busy machine.
LINK_TIMEOUT_S = 3.0


EARTH_RADIUS_M = 6_371_000.0


def build_hardware(settings: AgentSettings) -> FlightHardware:
    if settings.sim:
        from drone_agent.sim.hardware import SimHardware
        from drone_agent.sim.sensors import SonarNoise

        # At search height the sonar hears nothing; a spurious short echo up there would pull the
        # height estimate down, so the mission's simulated sonar has no outliers (as the bench's).
        noise = SonarNoise(outlier_p=0.0) if settings.sim_mission else None
        return SimHardware(seed=settings.seed, realtime=True, sonar_noise=noise)
    try:
        from drone_agent.sensors.pi import PiHardware

        hardware: FlightHardware = PiHardware()
        return hardware
    except Exception as e:  # no I2C bus, no GPIO, not a Pi: say so plainly
        raise StartupError(f"cannot open the drone's hardware ({e}); use --sim to run the simulator") from e


class FlightStage:
    """The fixed-rate control loop in its own thread."""

    def __init__(self, flight: FlightLoop, rate_hz: float) -> None:
        self.flight = flight
        self.rate_hz = rate_hz
        self.stats: LoopStats | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flight-loop", daemon=True)

    def _run(self) -> None:
        # Real-time priority keeps the period p99 within 1 ms of nominal beside the detector; without
        # the capability (not root, no CAP_SYS_NICE) the loop still runs, with more jitter.
        if not try_realtime_priority():
            log.warning("flight loop runs without real-time priority (needs CAP_SYS_NICE): expect jitter")
        self.stats = run_fixed_rate(self.flight, self.rate_hz, self._stop)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.stats is not None:
            log.info("flight loop: %.1f Hz, period p99 %.2f ms", self.stats.rate_hz, self.stats.period_p99_ms)


class SimGps:
    """The simulator's true position as a GPS fix around a configured launch point."""

    def __init__(self, hardware: FlightHardware, home: GlobalFix) -> None:
        from drone_agent.sim.hardware import SimHardware

        assert isinstance(hardware, SimHardware)
        self.hardware = hardware
        self.home_fix = home
        # The same local tangent plane as the sightings' positions, so drone and pins line up.
        self.ltp = LocalTangentPlane(home.lat_deg, home.lon_deg, home.alt_msl_m)

    def fix(self) -> GlobalFix:
        t = self.hardware.truth()
        north, east, down = t.position_ned_m
        lat, lon, _ = self.ltp.to_geodetic(north, east)
        return GlobalFix(
            lat_deg=lat,
            lon_deg=lon,
            alt_msl_m=self.home_fix.alt_msl_m - down,
            relative_alt_m=-down,
            velocity_ned_mps=t.velocity_ned_mps,
            heading_cdeg=round(math.degrees(t.yaw_rad) % 360.0 * 100) % 36000,
        )

    def home(self) -> GlobalFix:
        return self.home_fix


class DemoPilot:
    """In the simulator: arm once calibrated, climb to hover and sway gently so the attitude is visible."""

    HOVER_M = 1.5
    SWAY_RAD = math.radians(6.0)

    def __init__(self, flight: FlightLoop) -> None:
        self.flight = flight
        self.started: float | None = None
        self._arming: Future[tuple[bool, str]] | None = None

    def step(self, now_s: float) -> None:
        # The arming answer first: by the time it is read the snapshot may already say "armed".
        if self._arming is not None and self._arming.done():
            ok, _reason = self._arming.result()
            self._arming = None
            if ok:
                self.started = now_s
                self.flight.set_setpoints(altitude_m=self.HOVER_M)
        state = self.flight.snapshot()
        if not state.armed:
            self.started = None
            if self._arming is None and state.mode != FlightMode.CALIBRATING and state.health.gyro_calibrated:
                self._arming = self.flight.call_soon(self.flight.request_arm)
            return
        if self.started is None:
            return
        t = now_s - self.started
        if t > 4.0:  # airborne: a slow figure of eight in roll and pitch, and a slow turn
            self.flight.set_setpoints(
                roll_rad=self.SWAY_RAD * math.sin(0.5 * t),
                pitch_rad=self.SWAY_RAD * math.sin(0.25 * t),
                yaw_rate_rps=0.2,
            )


class Agent:
    def __init__(self, settings: AgentSettings) -> None:
        self.settings = settings
        self.signing_key = load_key(settings.signing_key_file) if settings.signing_key_file else None
        self.params = ParamStore(
            settings.params_file or settings.data_dir / "params.json",
            defaults={"SR_ATT_HZ": settings.attitude_hz},
        )
        self.hardware = build_hardware(settings)
        mission = settings.sim and settings.sim_mission
        config = FlightConfig(rate_hz=self.params.get("LOOP_RATE"), link_timeout_s=LINK_TIMEOUT_S)
        if mission:  # the laser rangefinder holds height above the sonar's reach
            config = dataclasses.replace(config, max_altitude_m=settings.mission_altitude_m + 5.0)
        self.flight = FlightLoop(config, self.hardware)
        current = self.flight.gains()
        for name, value in self.params.gains().items():  # before the loop runs: no race
            if value != current[name]:
                self.flight.set_gain(name, value)
        self.flight_stage = FlightStage(self.flight, self.flight.config.rate_hz)
        self.gps: SimGps | None = None
        if settings.sim:
            home = GlobalFix(
                settings.sim_home_lat_deg, settings.sim_home_lon_deg, settings.sim_home_alt_m, 0.0
            )
            self.gps = SimGps(self.hardware, home)
        self.endpoint = MavlinkEndpoint(settings.mavlink, settings.system_id)
        self.link = LinkStage(
            self.endpoint,
            self.flight,
            self.params,
            heartbeat_hz=settings.heartbeat_hz,
            position=self.gps.fix if self.gps else None,
            home=self.gps.home if self.gps else None,
            on_param=self._on_param,
        )
        self.uplink = None
        self.camera = None
        if settings.gcs is not None:
            from drone_agent.link.spool import Spool
            from drone_agent.link.uplink import Uplink

            spool = Spool(settings.data_dir / "spool", int(settings.spool_max_mb * 1024 * 1024))
            self.uplink = Uplink(
                str(settings.gcs),
                settings.system_id,
                spool,
                frame_hz=settings.frame_hz,
                frame_buffer=settings.frame_buffer,
                jpeg_quality=round(self.params.get("UPL_JPEG_Q")),
                max_width=round(self.params.get("UPL_MAX_W")),
                token=settings.gcs_token.get_secret_value() if settings.gcs_token else None,
            )
            if settings.sim and not mission:
                from drone_agent.link.synthetic import SyntheticCamera

                self.camera = SyntheticCamera(
                    self.uplink.offer, fps=settings.frame_hz, pose=self.pose, seed=settings.seed
                )
        self.mission: LiveMission | None = None
        if mission:
            self.mission = LiveMission(
                mission_settings(settings),
                self.flight,
                self.hardware,
                self.uplink,
                settings.system_id,
                self.gps.ltp if self.gps else None,
            )
        self.pilot = (
            DemoPilot(self.flight) if settings.sim and settings.sim_autopilot and not mission else None
        )
        self.stopping = threading.Event()
        self._links_up = False
        self._signalled: int | None = None

    def pose(self) -> Pose:
        """The pose a frame is tagged with at capture."""
        s = self.flight.snapshot()
        fix = self.gps.fix() if self.gps else None
        return Pose(
            roll_rad=s.roll_rad,
            pitch_rad=s.pitch_rad,
            yaw_rad=s.yaw_rad,
            altitude_m=s.altitude_m,
            lat_deg=fix.lat_deg if fix else None,
            lon_deg=fix.lon_deg if fix else None,
            north_m=None,
            east_m=None,
        )

    def _on_param(self, definition: ParamDef, value: float) -> None:
        if self.uplink is not None and definition.id == "UPL_JPEG_Q":
            self.uplink.jpeg_quality = round(value)
        elif self.uplink is not None and definition.id == "UPL_MAX_W":
            self.uplink.max_width = round(value)

    def run(self) -> int:
        self.endpoint.open()
        if self.signing_key is not None:
            self.endpoint.enable_signing(self.signing_key)
        if self.settings.tlog is not None:
            self.endpoint.record(self.settings.tlog)
        self.flight_stage.start()
        self.link.start()
        self._links_up = True
        if self.uplink is not None:
            self.uplink.start()
        if self.camera is not None:
            self.camera.start()
        if self.mission is not None:
            try:
                self.mission.start()
            except StartupError:
                self._stop_stages()
                raise
        log.info(
            "agent %d up: MAVLink %s%s",
            self.settings.system_id,
            self.settings.mavlink,
            " (signed)" if self.signing_key else "",
        )
        try:
            while not self.stopping.is_set():
                if self._signalled is not None:
                    log.info("stopping on signal %d", self._signalled)
                    break
                time.sleep(SUPERVISOR_PERIOD_S)
                if self.pilot is not None:
                    self.pilot.step(time.monotonic())
        finally:
            self._stop_stages()
        return 0

    def _stop_stages(self) -> None:
        """In reverse order of starting."""
        if self.mission is not None:
            self.mission.stop()
            self.mission = None
        if self.camera is not None:
            self.camera.stop()
        if self.uplink is not None:
            self.uplink.stop()
            stats = self.uplink.stats()
            log.info("uplink: %s", stats)
            (self.settings.data_dir / "uplink-stats.json").write_text(json.dumps(stats))
            self.uplink = None
        if self._links_up:
            self._links_up = False
            self.link.stop()
            self.flight_stage.stop()
            self.endpoint.close()
            c = self.endpoint.counters
            log.info(
                "agent stopped: MAVLink sent %d, received %d, malformed %d, refused unsigned %d",
                c.sent,
                c.received,
                c.malformed,
                c.signing_refused,
            )

    def request_stop(self, signum: int, _frame: FrameType | None) -> None:
        # Only a flag: a handler runs between two bytecodes of the main thread, which may hold the
        # very lock that Event.set() or logging would take (Event.set() during Event.wait() there
        # deadlocks, and did, under load). The supervisor loop sees the flag within a period.
        self._signalled = signum


def mission_settings(settings: AgentSettings) -> LiveMissionSettings:
    """The real-time mission from the agent's settings."""
    from drone_agent.geo.cluster import ClusterConfig
    from drone_agent.mission.detection import default_detector
    from drone_agent.mission.planner import SearchArea
    from drone_agent.mission.run import MissionConfig

    cfg = MissionConfig(
        area=SearchArea(*settings.mission_area_m),
        altitude_m=settings.mission_altitude_m,
        speed_mps=settings.mission_speed_mps,
        lane_spacing_m=settings.mission_lane_spacing_m,
        cluster=ClusterConfig(
            min_observations=settings.mission_min_observations, high_score=settings.mission_high_score
        ),
        seed=settings.seed,
    )
    return LiveMissionSettings(
        mission=cfg,
        people=settings.sim_people,
        placed=tuple(settings.sim_people_at),
        sprite=settings.sim_people_sprite,
        world_seed=settings.seed,
        camera_fps=settings.camera_fps,
        detector=default_detector(settings.detector, settings.detector_threshold, settings.detector_tile_px),
        detector_explicit=settings.detector is not None,
        fly=settings.sim_autopilot,
    )


def run_agent(settings: AgentSettings) -> int:
    agent = Agent(settings)
    signal.signal(signal.SIGTERM, agent.request_stop)
    signal.signal(signal.SIGINT, agent.request_stop)
    return agent.run()
