"""Turns MAVLink messages into drone state, flights, database rows and live events.

A drone's state goes to the browsers at most ``live_rate_hz`` times a second (attitude arrives at
25–50 Hz per drone: every message to every browser would cost more than it shows). The newest state
always goes out: at the next message after the interval, or from the periodic link check.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from backend.db import transaction
from backend.drones import service as drones_service
from backend.drones.schemas import Battery, Position
from backend.drones.state import DroneRegistry
from backend.flights.recorder import FlightRecorder
from backend.live.hub import LiveHub
from backend.params.bridge import ParamBridge

log = logging.getLogger(__name__)

# Heartbeats from other ground stations (QGroundControl, MAVProxy) share the link: they are not drones.
_NOT_DRONES = {6, 18, 26}  # MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER, MAV_TYPE_GIMBAL
_MAV_STATE_CRITICAL, _MAV_STATE_EMERGENCY = 5, 6
_SEVERITY = {0: "emergency", 1: "alert", 2: "critical", 3: "error", 4: "warning", 5: "notice", 6: "info"}
_GCS_SYSTEM_IDS = {254, 255}


class TelemetryIngest:
    def __init__(
        self,
        registry: DroneRegistry,
        hub: LiveHub,
        sessions: sessionmaker[Session],
        recorder: FlightRecorder,
        bridge: ParamBridge,
        live_rate_hz: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.registry = registry
        self.hub = hub
        self.sessions = sessions
        self.recorder = recorder
        self.bridge = bridge
        self.live_interval_s = 1.0 / live_rate_hz
        self.clock = clock
        self._system_status: dict[int, int] = {}
        self._published_at: dict[int, float] = {}
        self._unpublished: set[int] = set()

    def handle(self, msg: Any) -> None:
        system_id = msg.get_srcSystem()
        if system_id in _GCS_SYSTEM_IDS:
            return
        try:
            self._handle(system_id, msg)
        finally:
            buf = msg.get_msgbuf()
            if buf:
                self.recorder.raw(system_id, bytes(buf))

    def _handle(self, system_id: int, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type in _NOT_DRONES or msg.get_srcComponent() != 1:
                return
            self._heartbeat(system_id, msg)
        elif kind == "ATTITUDE":
            self.registry.attitude(system_id, msg.roll, msg.pitch, msg.yaw)
        elif kind == "GLOBAL_POSITION_INT":
            if msg.lat == 0 and msg.lon == 0:
                return  # no fix yet
            heading = None if msg.hdg == 65535 else msg.hdg / 100.0
            position = Position(
                lat_deg=msg.lat / 1e7,
                lon_deg=msg.lon / 1e7,
                alt_m=msg.alt / 1000.0,
                relative_alt_m=msg.relative_alt / 1000.0,
                heading_deg=heading,
            )
            self.registry.position(system_id, position)
        elif kind == "DISTANCE_SENSOR":
            valid = msg.min_distance <= msg.current_distance <= msg.max_distance
            self.registry.distance(system_id, msg.current_distance / 100.0 if valid else None)
        elif kind == "SYS_STATUS":
            voltage = None if msg.voltage_battery in (0, 65535) else msg.voltage_battery / 1000.0
            remaining = None if msg.battery_remaining < 0 else float(msg.battery_remaining)
            self.registry.battery(system_id, Battery(voltage_v=voltage, remaining_pct=remaining))
        elif kind == "STATUSTEXT":
            self._statustext(system_id, msg)
            return
        elif kind in ("PARAM_VALUE", "PARAM_ERROR", "COMMAND_ACK"):
            self.bridge.handle(msg)
            if kind == "PARAM_VALUE":
                self._publish_param(system_id, msg)
            return
        elif kind == "PID_TUNING":
            self.registry.other_message(system_id)
            self._publish_pid(system_id, msg)
            return
        else:
            self.registry.other_message(system_id)
            return
        self._state_changed(system_id)

    def _state_changed(self, system_id: int) -> None:
        last = self._published_at.get(system_id)
        if last is None or self.clock() - last >= self.live_interval_s:
            self.publish_drone(system_id)
        else:
            self._unpublished.add(system_id)
            if self.recorder.wants_sample(system_id):
                live = self.registry.live(system_id)
                if live is not None:
                    self.recorder.sample(live)

    def _heartbeat(self, system_id: int, msg: Any) -> None:
        armed = bool(msg.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED
        changed = self.registry.heartbeat(
            system_id,
            armed=armed,
            system_status=msg.system_status,
            mav_type=msg.type,
            autopilot=msg.autopilot,
        )
        if changed:
            with transaction(self.sessions) as session:
                drones_service.record_seen(session, system_id)
            self.hub.publish_json({"type": "link", "data": {"drone": system_id, "link": "ok"}})
            self.recorder.link_back(system_id)
        self.registry.set_flight(system_id, self.recorder.armed_state(system_id, armed))
        previous = self._system_status.get(system_id)
        self._system_status[system_id] = msg.system_status
        failsafe = (_MAV_STATE_CRITICAL, _MAV_STATE_EMERGENCY)
        if msg.system_status in failsafe and previous not in failsafe:
            state = "critical" if msg.system_status == _MAV_STATE_CRITICAL else "emergency"
            self.recorder.event(system_id, "failsafe", f"drone {system_id} reports {state} state", "critical")

    def _statustext(self, system_id: int, msg: Any) -> None:
        self.bridge.handle(msg)
        text = str(msg.text).rstrip("\x00").strip()
        severity = _SEVERITY.get(int(msg.severity), "debug")
        self.hub.publish_json(
            {"type": "statustext", "data": {"drone": system_id, "severity": severity, "text": text}}
        )
        if int(msg.severity) <= 2 or "failsafe" in text.lower():
            self.recorder.event(
                system_id, "failsafe" if "failsafe" in text.lower() else "alert", text, severity
            )

    def _publish_param(self, system_id: int, msg: Any) -> None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else str(msg.param_id)
        value = float(msg.param_value)
        if not math.isfinite(value):
            return
        self.hub.publish_json(
            {"type": "param_value", "data": {"drone": system_id, "name": name, "value": value}},
            coalesce_key=f"param:{system_id}:{name}",
        )

    def _publish_pid(self, system_id: int, msg: Any) -> None:
        data = {
            "drone": system_id,
            "axis": int(msg.axis),
            "desired": float(msg.desired),
            "achieved": float(msg.achieved),
            "p": float(msg.P),
            "i": float(msg.I),
            "d": float(msg.D),
            "ff": float(msg.FF),
        }
        self.hub.publish_json({"type": "pid", "data": data}, coalesce_key=f"pid:{system_id}:{msg.axis}")

    def publish_drone(self, system_id: int) -> None:
        self._published_at[system_id] = self.clock()
        self._unpublished.discard(system_id)
        live = self.registry.live(system_id)
        if live is not None:
            self.hub.publish_json(
                {"type": "drone", "data": live.model_dump()}, coalesce_key=f"drone:{system_id}"
            )
            self.recorder.sample(live)

    def check_links(self) -> None:
        """Called periodically: announce each drone whose heartbeat went stale."""
        for system_id in self.registry.newly_lost():
            log.warning("link to drone %d lost", system_id)
            self.hub.publish_json({"type": "link", "data": {"drone": system_id, "link": "lost"}})
            self.recorder.link_lost(system_id)
            self.registry.set_flight(system_id, None)
            self.publish_drone(system_id)
        for system_id in list(self._unpublished):  # a drone that fell silent after a change
            if self.clock() - self._published_at.get(system_id, 0.0) >= self.live_interval_s:
                self.publish_drone(system_id)
        self.recorder.flush_if_due()
