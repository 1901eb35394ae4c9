"""The agent's MAVLink endpoint: the only module of the agent that imports pymavlink.

The agent speaks first (standard clients wait for a heartbeat), identifies itself as component 1 of a
quadrotor autopilot, and never blocks: every receive has a timeout, and a malformed packet is counted
and dropped.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from drone_agent.errors import StartupError

# Speak MAVLink 2 before pymavlink picks its dialect.
os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

mavlink2 = mavutil.mavlink

log = logging.getLogger(__name__)

AUTOPILOT_COMPONENT_ID = 1  # MAVSDK treats only component 1 as an autopilot


class AttitudeSource(Protocol):
    """What the link needs from the flight loop's latest snapshot."""

    time_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rate_body_rps: tuple[float, float, float]
    armed: bool


@dataclass
class LinkCounters:
    sent: int = 0
    received: int = 0
    malformed: int = 0
    send_errors: int = 0


@dataclass
class Stream:
    """A message sent at a fixed interval; ``next_due`` is on the link's monotonic clock."""

    interval_s: float
    send: Callable[[], None]
    next_due: float = 0.0


@dataclass
class MavlinkEndpoint:
    """One MAVLink connection (``udpout:``/``udpin:``/serial) with the agent's identity."""

    connection: str
    system_id: int
    boot_monotonic: float = field(default_factory=time.monotonic)
    counters: LinkCounters = field(default_factory=LinkCounters)
    _conn: Any = None

    def open(self) -> None:
        try:
            self._conn = mavutil.mavlink_connection(
                self.connection,
                source_system=self.system_id,
                source_component=AUTOPILOT_COMPONENT_ID,
                autoreconnect=True,
            )
        except OSError as e:
            raise StartupError(f"cannot open MAVLink connection {self.connection}: {e.strerror or e}") from e
        # pymavlink raises on bad CRCs only when asked; we want to count and drop instead.
        self._conn.mav.robust_parsing = True

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    @property
    def mav(self) -> Any:
        return self._conn.mav

    def time_boot_ms(self) -> int:
        return int((time.monotonic() - self.boot_monotonic) * 1000) & 0xFFFFFFFF

    def send(self, build: Callable[[Any], None]) -> None:
        """Send one message; a dead link (no route, GCS gone) is counted, never raised."""
        try:
            build(self._conn.mav)
            self.counters.sent += 1
        except OSError:
            self.counters.send_errors += 1

    def receive(self, timeout_s: float) -> list[Any]:
        """Messages that arrived within ``timeout_s``; bad packets are counted and dropped."""
        messages: list[Any] = []
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                msg = self._conn.recv_match(blocking=True, timeout=max(0.0, deadline - time.monotonic()))
            except (OSError, ValueError, IndexError, TypeError, mavutil.mavlink.MAVError):
                self.counters.malformed += 1
                msg = None
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                self.counters.malformed += 1
            else:
                self.counters.received += 1
                messages.append(msg)
            if time.monotonic() >= deadline:
                break
        return messages

    # --- messages ---------------------------------------------------------------------------

    def send_heartbeat(self, armed: bool, system_status: int) -> None:
        base_mode = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if armed:
            base_mode |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        self.send(
            lambda mav: mav.heartbeat_send(
                mavlink2.MAV_TYPE_QUADROTOR,
                mavlink2.MAV_AUTOPILOT_GENERIC,
                base_mode,
                0,
                system_status,
            )
        )

    def send_attitude(self, state: AttitudeSource) -> None:
        p, q, r = state.rate_body_rps
        self.send(
            lambda mav: mav.attitude_send(
                self.time_boot_ms(),
                state.roll_rad,
                state.pitch_rad,
                state.yaw_rad,
                p,
                q,
                r,
            )
        )
