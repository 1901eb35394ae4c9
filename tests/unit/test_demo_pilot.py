"""The simulator's demo pilot arms once calibrated and takes the drone to its hover height."""

from __future__ import annotations

from drone_agent.agent import DemoPilot
from drone_agent.control.loop import FlightConfig, FlightLoop
from drone_agent.sim.hardware import SimHardware, fly


def test_demo_pilot_arms_climbs_and_sways() -> None:
    hw = SimHardware(seed=3)
    loop = FlightLoop(FlightConfig(), hw)
    pilot = DemoPilot(loop)
    ticks = 0

    def supervise(now_s: float) -> None:
        nonlocal ticks
        ticks += 1
        if ticks % 25 == 0:  # the agent's supervisor runs at 10 Hz
            pilot.step(now_s)

    fly(loop.tick, hw, 12.0, on_tick=supervise)
    state = loop.snapshot()
    assert state.armed
    assert abs(hw.truth().altitude_m - DemoPilot.HOVER_M) < 0.4, hw.truth()
