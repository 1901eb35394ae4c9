"""Turns MAVLink messages into drone state, database rows and live events."""

from __future__ import annotations

import logging
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from backend.db import transaction
from backend.drones import service as drones_service
from backend.drones.state import DroneRegistry
from backend.live.hub import LiveHub

log = logging.getLogger(__name__)

# Heartbeats from other ground stations (QGroundControl, MAVProxy) share the link: they are not drones.
_NOT_DRONES = {6, 18, 26}  # MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER, MAV_TYPE_GIMBAL


class TelemetryIngest:
    def __init__(self, registry: DroneRegistry, hub: LiveHub, sessions: sessionmaker[Session]) -> None:
        self.registry = registry
        self.hub = hub
        self.sessions = sessions

    def handle(self, msg: Any) -> None:
        system_id = msg.get_srcSystem()
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type in _NOT_DRONES or msg.get_srcComponent() != 1:
                return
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
                self.hub.publish({"type": "link", "data": {"drone": system_id, "link": "ok"}})
        elif kind == "ATTITUDE":
            self.registry.attitude(system_id, msg.roll, msg.pitch, msg.yaw)
        else:
            self.registry.other_message(system_id)
            return
        self.publish_drone(system_id)

    def publish_drone(self, system_id: int) -> None:
        live = self.registry.live(system_id)
        if live is not None:
            self.hub.publish({"type": "drone", "data": live.model_dump()}, coalesce_key=f"drone:{system_id}")

    def check_links(self) -> None:
        """Called periodically: announce each drone whose heartbeat went stale."""
        for system_id in self.registry.newly_lost():
            log.warning("link to drone %d lost", system_id)
            self.hub.publish({"type": "link", "data": {"drone": system_id, "link": "lost"}})
            self.publish_drone(system_id)
