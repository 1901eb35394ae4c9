"""The link stage: streams telemetry at fixed rates and serves what the ground sends, in one thread.

It reads the flight loop only through ``snapshot()`` (a frozen copy) and talks back only through the
loop's thread-safe requests, so a slow or dead link never delays a control tick.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

from drone_agent.link.mavlink import AttitudeSource, MavlinkEndpoint, Stream, mavlink2

log = logging.getLogger(__name__)

MAX_RECEIVE_WAIT_S = 0.02


class FlightView(Protocol):
    def snapshot(self) -> Any: ...

    def note_link_alive(self, now_s: float) -> None: ...


def system_status(state: AttitudeSource) -> int:
    return int(mavlink2.MAV_STATE_ACTIVE if state.armed else mavlink2.MAV_STATE_STANDBY)


class LinkStage:
    def __init__(
        self,
        endpoint: MavlinkEndpoint,
        flight: FlightView,
        *,
        heartbeat_hz: float,
        attitude_hz: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.endpoint = endpoint
        self.flight = flight
        self.clock = clock
        self.streams = [
            Stream(1.0 / heartbeat_hz, self._send_heartbeat),
            Stream(1.0 / attitude_hz, self._send_attitude),
        ]
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def _send_heartbeat(self) -> None:
        state = self.flight.snapshot()
        self.endpoint.send_heartbeat(state.armed, system_status(state))

    def _send_attitude(self) -> None:
        self.endpoint.send_attitude(self.flight.snapshot())

    def handle(self, msg: Any) -> None:
        if msg.get_type() == "HEARTBEAT" and msg.type == mavlink2.MAV_TYPE_GCS:
            self.flight.note_link_alive(self.clock())

    def step(self) -> None:
        """Send what is due, then wait for incoming messages until the next stream is due."""
        now = self.clock()
        for stream in self.streams:
            if now >= stream.next_due:
                stream.send()
                # Skip missed slots instead of bursting after a stall.
                stream.next_due = max(stream.next_due + stream.interval_s, now)
        wait = min(s.next_due for s in self.streams) - self.clock()
        for msg in self.endpoint.receive(min(max(wait, 0.0), MAX_RECEIVE_WAIT_S)):
            self.handle(msg)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="mavlink-link", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.step()
            except Exception:  # the link must outlive any single bad message
                log.exception("link step failed")
                self._stop.wait(0.1)
