"""The drone agent's process: stages started in order and stopped in reverse.

    flight loop (own thread, fixed rate)  ->  snapshot()  ->  link (own thread)  ->  ground station

The flight loop never waits for anything else: the link reads frozen snapshots and hands requests
back through the loop's small setters, which the next tick picks up.
"""

from __future__ import annotations

import logging
import math
import signal
import threading
import time
from types import FrameType

from drone_agent.config import AgentSettings
from drone_agent.control.loop import (
    FlightConfig,
    FlightLoop,
    FlightMode,
    LoopStats,
    Severity,
    run_fixed_rate,
)
from drone_agent.errors import StartupError
from drone_agent.link.mavlink import MavlinkEndpoint
from drone_agent.link.telemetry import LinkStage
from drone_agent.sensors.base import FlightHardware

log = logging.getLogger(__name__)

SUPERVISOR_PERIOD_S = 0.1


def build_hardware(settings: AgentSettings) -> FlightHardware:
    if settings.sim:
        from drone_agent.sim.hardware import SimHardware

        return SimHardware(seed=settings.seed, realtime=True)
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
        self.stats = run_fixed_rate(self.flight, self.rate_hz, self._stop)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.stats is not None:
            log.info("flight loop: %.1f Hz, period p99 %.2f ms", self.stats.rate_hz, self.stats.period_p99_ms)


class DemoPilot:
    """In the simulator: arm once calibrated, climb to hover and sway gently so the attitude is visible."""

    HOVER_M = 1.5
    SWAY_RAD = math.radians(6.0)

    def __init__(self, flight: FlightLoop) -> None:
        self.flight = flight
        self.started: float | None = None

    def step(self, now_s: float) -> None:
        state = self.flight.snapshot()
        if not state.armed:
            if state.mode != FlightMode.CALIBRATING and state.health.gyro_calibrated:
                ok, _reason = self.flight.request_arm()
                if ok:
                    self.started = now_s
                    self.flight.set_setpoints(altitude_m=self.HOVER_M)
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
        self.hardware = build_hardware(settings)
        self.flight = FlightLoop(FlightConfig(), self.hardware)
        self.flight_stage = FlightStage(self.flight, self.flight.config.rate_hz)
        self.endpoint = MavlinkEndpoint(settings.mavlink, settings.system_id)
        self.link = LinkStage(
            self.endpoint, self.flight, heartbeat_hz=settings.heartbeat_hz, attitude_hz=settings.attitude_hz
        )
        self.pilot = DemoPilot(self.flight) if settings.sim else None
        self.stopping = threading.Event()

    def run(self) -> int:
        self.endpoint.open()
        self.flight_stage.start()
        self.link.start()
        log.info("agent %d up: MAVLink %s", self.settings.system_id, self.settings.mavlink)
        try:
            while not self.stopping.wait(SUPERVISOR_PERIOD_S):
                if self.pilot is not None:
                    self.pilot.step(time.monotonic())
                for event in self.flight.drain_events():
                    log.log(
                        logging.WARNING if event.severity is not Severity.INFO else logging.INFO,
                        "flight: %s",
                        event.text,
                    )
        finally:
            self.link.stop()
            self.flight_stage.stop()
            self.endpoint.close()
            log.info("agent stopped")
        return 0

    def request_stop(self, signum: int, _frame: FrameType | None) -> None:
        log.info("stopping on signal %d", signum)
        self.stopping.set()


def run_agent(settings: AgentSettings) -> int:
    agent = Agent(settings)
    signal.signal(signal.SIGTERM, agent.request_stop)
    signal.signal(signal.SIGINT, agent.request_stop)
    return agent.run()
