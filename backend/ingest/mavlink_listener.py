"""MAVLink from the drones: one UDP socket for all of them, told apart by system id.

The ground station identifies itself as a GCS with system id 254, so QGroundControl (255) can share
the link, and sends each drone a heartbeat at 1 Hz (drones use it for their link-loss failsafe). A
malformed packet is counted and dropped; nothing a drone sends can stop the listener. Each datagram
is parsed on its own (UDP keeps datagrams whole; senders put whole packets in each).
"""

from __future__ import annotations

import logging
import os
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from drone_agent.errors import StartupError

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

mavlink = mavutil.mavlink

log = logging.getLogger(__name__)

GCS_SYSTEM_ID = 254
GCS_COMPONENT_ID = mavutil.mavlink.MAV_COMP_ID_MISSIONPLANNER
HEARTBEAT_INTERVAL_S = 1.0


@dataclass
class ListenerCounters:
    received: int = 0
    malformed: int = 0
    sent: int = 0


class MavlinkListener:
    """Receives on ``connection`` in its own thread and hands each message to ``on_message``."""

    def __init__(self, connection: str, on_message: Callable[[Any], None]) -> None:
        self.connection = connection
        self.on_message = on_message
        self.counters = ListenerCounters()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._conn: Any = None
        self._addresses: dict[int, tuple[str, int]] = {}
        self._send_lock = threading.Lock()

    def open(self) -> None:
        try:
            self._conn = mavutil.mavlink_connection(
                self.connection, source_system=GCS_SYSTEM_ID, source_component=GCS_COMPONENT_ID
            )
        except OSError as e:
            raise StartupError(f"cannot listen for MAVLink on {self.connection}: {e.strerror or e}") from e
        self._conn.mav.robust_parsing = True

    def _datagram(self, timeout_s: float) -> tuple[bytes, tuple[str, int]] | None:
        """The next datagram and who sent it (pymavlink's UDP server does not keep the sender of
        the last datagram; we need it to answer each drone at its own address)."""
        port = self._conn.port
        if not select.select([port], [], [], timeout_s)[0]:
            return None
        try:
            data, address = port.recvfrom(65535)
        except (BlockingIOError, ConnectionRefusedError, InterruptedError):
            return None
        return bytes(data), address

    def _parse(self, data: bytes) -> list[Any]:
        """Every message in one datagram. Each datagram gets a fresh parser: the tail of a truncated
        packet from one sender must never join the next datagram, perhaps another drone's, and
        make its message look as if it came from the wrong address."""
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        messages = parser.parse_buffer(data) or []
        if parser.buf_len() > 0:
            self.counters.malformed += 1  # a packet cut short at the end of the datagram
        return messages

    @property
    def mav(self) -> Any:
        """The encoder (``mav.param_set_encode(...)``); valid once :meth:`open` has run."""
        return self._conn.mav

    def start(self) -> None:
        if self._conn is None:
            self.open()
        self._thread = threading.Thread(target=self._run, name="mavlink-listener", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._conn is not None:
            self._conn.close()

    def send_to(self, system_id: int, message: Any) -> bool:
        """Send one encoded message to the address the drone last spoke from; False if unknown."""
        address = self._addresses.get(system_id)
        if address is None or self._conn is None:
            return False
        with self._send_lock:
            try:
                self._conn.port.sendto(message.pack(self._conn.mav), address)
            except OSError:
                return False
        self.counters.sent += 1
        return True

    def _heartbeat_all(self) -> None:
        beat = self._conn.mav.heartbeat_encode(
            mavutil.mavlink.MAV_TYPE_GCS,
            mavutil.mavlink.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavutil.mavlink.MAV_STATE_ACTIVE,
        )
        for system_id in list(self._addresses):
            self.send_to(system_id, beat)

    def _run(self) -> None:
        next_heartbeat = time.monotonic()
        while not self._stop.is_set():
            if time.monotonic() >= next_heartbeat:
                self._heartbeat_all()
                next_heartbeat += HEARTBEAT_INTERVAL_S
            try:
                received = self._datagram(0.1)
                if received is None:
                    continue
                messages = self._parse(received[0])
            except Exception:  # a hostile packet must never end ingest
                self.counters.malformed += 1
                log.debug("malformed MAVLink datagram dropped", exc_info=True)
                continue
            for msg in messages:
                self._handle(msg, received[1])

    def _handle(self, msg: Any, address: tuple[str, int]) -> None:
        if msg.get_type() == "BAD_DATA":
            self.counters.malformed += 1
            return
        self.counters.received += 1
        if msg.get_srcSystem() != GCS_SYSTEM_ID:
            self._addresses[msg.get_srcSystem()] = address
        try:
            self.on_message(msg)
        except Exception:
            log.exception("handling %s failed", msg.get_type())
