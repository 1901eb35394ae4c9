"""The walking skeleton, end to end: a real simulated agent, a real ground station, a real WebSocket."""

from __future__ import annotations

import json
import time
from typing import Any

import httpx
import pytest
from websockets.sync.client import connect

from tests.conftest import Gcs, ProcessGroup

pytestmark = pytest.mark.e2e


def _messages(ws: Any, until: float) -> Any:
    while time.monotonic() < until:
        try:
            raw = ws.recv(timeout=max(0.05, until - time.monotonic()))
        except TimeoutError:
            return
        yield json.loads(raw)


def test_drone_appears_and_its_attitude_updates_live(gcs: Gcs, processes: ProcessGroup) -> None:
    agent = processes.start("agent", "agent", "--sim", "--mavlink", f"udpout:127.0.0.1:{gcs.mavlink_port}")
    ws_url = gcs.url.replace("http", "ws") + "/ws/live"
    attitudes: list[tuple[float, float, float]] = []
    with connect(ws_url, open_timeout=5) as ws:
        for message in _messages(ws, time.monotonic() + 20):
            if message["type"] == "drone" and message["data"]["id"] == 1 and message["data"]["attitude"]:
                att = message["data"]["attitude"]
                attitudes.append((att["roll_deg"], att["pitch_deg"], att["yaw_deg"]))
                if len(set(attitudes)) >= 5:
                    break
    assert len(set(attitudes)) >= 5, f"attitude did not update live; agent log:\n{agent.log()}"
    drones = httpx.get(f"{gcs.url}/api/drones", timeout=5).json()
    assert [d["id"] for d in drones] == [1]
    assert drones[0]["link"] == "ok"
    assert drones[0]["heartbeat_age_s"] < 2.0
    assert drones[0]["mav_type"] == 2  # MAV_TYPE_QUADROTOR


def test_killed_agent_shows_link_lost_within_5_s(gcs: Gcs, processes: ProcessGroup) -> None:
    agent = processes.start("agent", "agent", "--sim", "--mavlink", f"udpout:127.0.0.1:{gcs.mavlink_port}")
    ws_url = gcs.url.replace("http", "ws") + "/ws/live"
    with connect(ws_url, open_timeout=5) as ws:
        seen = any(
            m["type"] == "drone" and m["data"]["id"] == 1 and m["data"]["link"] == "ok"
            for m in _messages(ws, time.monotonic() + 20)
            if m["type"] == "drone"
        )
        assert seen, agent.log()
        agent.popen.kill()
        killed_at = time.monotonic()
        lost_after = None
        for message in _messages(ws, killed_at + 8):
            if message["type"] == "link" and message["data"] == {"drone": 1, "link": "lost"}:
                lost_after = time.monotonic() - killed_at
                break
    assert lost_after is not None, "link never shown as lost"
    assert lost_after <= 5.0
    assert httpx.get(f"{gcs.url}/api/drones/1", timeout=5).json()["link"] == "lost"
