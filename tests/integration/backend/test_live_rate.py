"""Drone state reaches the browsers at most ``live_rate_hz`` times a second however fast telemetry
arrives, and the newest state always goes out, also when the drone falls silent right after it."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from backend.station import GroundStation
from tests.conftest import FakeClock
from tests.integration.backend.conftest import make_settings

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

mavlink = mavutil.mavlink


def _parsed(packet: bytes) -> Any:
    parser = mavlink.MAVLink(None)
    (msg,) = parser.parse_buffer(packet) or []
    return msg


def test_attitude_at_50_hz_goes_out_at_10_hz_and_the_last_one_too(tmp_path: Path) -> None:
    station = GroundStation(make_settings(tmp_path, map_enabled=False, live_rate_hz=10.0))
    station.open()
    clock = FakeClock(1000.0)
    station.ingest.clock = clock
    sent: list[dict[str, Any]] = []
    station.hub.publish = lambda message, coalesce_key=None, relay=True: sent.append(  # type: ignore[method-assign]
        json.loads(message) if isinstance(message, str) else {"type": "binary"}
    )
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    try:
        station.ingest.handle(_parsed(mav.heartbeat_encode(2, 3, 0, 0, 4).pack(mav)))
        for i in range(50):  # one second of ATTITUDE at 50 Hz, the last one a distinct roll
            clock.now += 0.02
            roll = 0.5 if i == 49 else 0.01
            station.ingest.handle(_parsed(mav.attitude_encode(i, roll, 0.0, 0.0, 0, 0, 0).pack(mav)))
        drone_messages = [m for m in sent if m["type"] == "drone"]
        assert 9 <= len(drone_messages) <= 12, len(drone_messages)
        clock.now += 0.2  # silence; the periodic link check sends what is newest
        station.ingest.check_links()
        last = [m for m in sent if m["type"] == "drone"][-1]
        assert abs(last["data"]["attitude"]["roll_deg"] - 28.65) < 0.1, last
    finally:
        station.recorder.close_all("shutdown")
        station.engine.dispose()
