"""COMMAND_LONG / COMMAND_INT: arm, disarm, the bench step test, message requests and intervals.

Every command gets a COMMAND_ACK. Commands that change the vehicle are handed to the flight loop's
thread (``FlightLoop.call_soon``) and acknowledged when the loop has run them, without blocking the
link; one the loop does not answer within :data:`LOOP_ANSWER_S` is acknowledged as temporarily
rejected. Parameters are named, never ``param1``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, Protocol

from drone_agent.control.loop import FlightMode
from drone_agent.link.mavlink import mavlink2

log = logging.getLogger(__name__)

LOOP_ANSWER_S = 1.0
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force

CMD_ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
CMD_STEP_TEST = mavlink2.MAV_CMD_USER_1
"""Bench step test: param1 axis (0 roll, 1 pitch, 2 yaw, 3 altitude), param2 size (deg for roll and
pitch, deg/s for yaw, m for altitude). The step lasts ``FlightConfig.step_duration_s``."""
CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE
CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
CMD_REQUEST_CAPABILITIES = mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
CMD_GET_HOME_POSITION = mavlink2.MAV_CMD_GET_HOME_POSITION

STEP_AXES = ("roll", "pitch", "yaw", "alt")
# Largest step per axis, in the command's units (deg, deg/s, m), and the conversion to the loop's.
# The ground station validates against the same table before it sends.
STEP_LIMITS = {"roll": 20.0, "pitch": 20.0, "yaw": 90.0, "alt": 1.0}
STEP_UNITS = {"roll": "deg", "pitch": "deg", "yaw": "deg/s", "alt": "m"}
STEP_TO_SI = {"roll": math.radians(1.0), "pitch": math.radians(1.0), "yaw": math.radians(1.0), "alt": 1.0}

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
DENIED = mavlink2.MAV_RESULT_DENIED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
FAILED = mavlink2.MAV_RESULT_FAILED
TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED


class FlightCommands(Protocol):
    def call_soon(self, fn: Callable[[], Any]) -> Future[Any]: ...

    def request_arm(self) -> tuple[bool, str]: ...

    def disarm(self, reason: str) -> None: ...

    def start_step_test(self, axis: str, size: float) -> None: ...

    @property
    def mode(self) -> FlightMode: ...

    @property
    def armed(self) -> bool: ...


@dataclass(frozen=True, slots=True)
class CommandLong:
    """The fields of COMMAND_LONG (or COMMAND_INT, whose x/y/z are read as param5..7)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source: tuple[int, int]

    @classmethod
    def from_message(cls, msg: Any) -> CommandLong:
        if msg.get_type() == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        else:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        a, b, c, d, e, f, g = (float(v) for v in p)
        return cls(int(msg.command), (a, b, c, d, e, f, g), (msg.get_srcSystem(), msg.get_srcComponent()))


@dataclass(frozen=True, slots=True)
class Outcome:
    result: int
    reason: str = ""
    then: Callable[[], None] | None = None  # sent after the ACK (a requested message follows its ACK)


@dataclass
class _Pending:
    cmd: CommandLong
    future: Future[Outcome]
    deadline: float


# What commands need from the rest of the link (streams, one-off messages, text). A message request
# answers with the sender to call after the ACK, or None when there is no such message.
RequestMessage = Callable[[int], Callable[[], None] | None]
SetInterval = Callable[[int, float], bool]
SendText = Callable[[int, str], None]


def _whole(value: float) -> int | None:
    """A command parameter as an integer; unused parameters arrive as NaN (MAVSDK sends them so)."""
    return round(value) if math.isfinite(value) else None


def _arm(flight: FlightCommands) -> Outcome:
    ok, reason = flight.request_arm()
    return Outcome(ACCEPTED if ok else DENIED, "" if ok else f"arming refused: {reason}")


def _disarm(flight: FlightCommands, force: bool) -> Outcome:
    if flight.armed and flight.mode == FlightMode.FLYING and not force:
        return Outcome(DENIED, "disarm refused: flying (land first, or force)")
    flight.disarm("requested")
    return Outcome(ACCEPTED)


def _step(flight: FlightCommands, axis: str, size_si: float) -> Outcome:
    if not flight.armed:
        return Outcome(DENIED, "step test refused: not armed")
    flight.start_step_test(axis, size_si)
    return Outcome(ACCEPTED)


class CommandHandler:
    def __init__(
        self,
        flight: FlightCommands,
        send_ack: Callable[[int, int, tuple[int, int]], None],
        send_text: SendText,
        request_message: RequestMessage,
        set_interval: SetInterval,
    ) -> None:
        self.flight = flight
        self.send_ack = send_ack
        self.send_text = send_text
        self.request_message = request_message
        self.set_interval = set_interval
        self.pending: list[_Pending] = []

    def handle(self, cmd: CommandLong, now_s: float) -> None:
        outcome = self._immediate(cmd, now_s)
        if outcome is not None:
            self._finish(cmd, outcome)

    def _immediate(self, cmd: CommandLong, now_s: float) -> Outcome | None:
        """The outcome now, or None when the flight loop will answer (see :meth:`poll`)."""
        p = cmd.params
        if cmd.command == CMD_ARM_DISARM:
            if p[0] == 1.0:
                self._to_loop(cmd, lambda: _arm(self.flight), now_s)
            elif p[0] == 0.0:
                force = _whole(p[1]) == FORCE_MAGIC
                self._to_loop(cmd, lambda: _disarm(self.flight, force), now_s)
            else:
                return Outcome(DENIED, f"arm/disarm: param1 must be 0 or 1, got {p[0]:g}")
            return None
        if cmd.command == CMD_STEP_TEST:
            axis_index, size = p[0], p[1]
            if not (
                math.isfinite(axis_index)
                and 0 <= axis_index < len(STEP_AXES)
                and axis_index == int(axis_index)
            ):
                return Outcome(DENIED, f"step test: axis must be 0..3, got {axis_index:g}")
            axis = STEP_AXES[int(axis_index)]
            if not math.isfinite(size) or abs(size) > STEP_LIMITS[axis]:
                return Outcome(DENIED, f"step test: {axis} size {size:g} beyond ±{STEP_LIMITS[axis]:g}")
            size_si = size * STEP_TO_SI[axis]
            self._to_loop(cmd, lambda: _step(self.flight, axis, size_si), now_s)
            return None
        if cmd.command == CMD_REQUEST_MESSAGE:
            return self._request(p[0], UNSUPPORTED)
        if cmd.command == CMD_REQUEST_CAPABILITIES:
            return Outcome(
                ACCEPTED if self.request_message(mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION) else FAILED
            )
        if cmd.command == CMD_GET_HOME_POSITION:
            return Outcome(
                ACCEPTED if self.request_message(mavlink2.MAVLINK_MSG_ID_HOME_POSITION) else DENIED
            )
        if cmd.command == CMD_SET_MESSAGE_INTERVAL:
            return Outcome(ACCEPTED if self._interval(p[0], p[1]) else UNSUPPORTED)
        return Outcome(UNSUPPORTED)

    def _request(self, msg_id: float, otherwise: int) -> Outcome:
        n = _whole(msg_id)
        sender = self.request_message(n) if n is not None else None
        return Outcome(ACCEPTED, then=sender) if sender is not None else Outcome(otherwise)

    def _interval(self, msg_id: float, interval_us: float) -> bool:
        n = _whole(msg_id)
        return n is not None and math.isfinite(interval_us) and self.set_interval(n, interval_us)

    def _to_loop(self, cmd: CommandLong, fn: Callable[[], Outcome], now_s: float) -> None:
        self.pending.append(_Pending(cmd, self.flight.call_soon(fn), now_s + LOOP_ANSWER_S))

    def poll(self, now_s: float) -> None:
        """Acknowledge the commands the flight loop has answered (or failed to answer in time)."""
        still: list[_Pending] = []
        for item in self.pending:
            if item.future.done():
                try:
                    outcome = item.future.result()
                except Exception as e:
                    log.exception("command %d failed in the flight loop", item.cmd.command)
                    outcome = Outcome(FAILED, f"command {item.cmd.command} failed: {e}")
                self._finish(item.cmd, outcome)
            elif now_s >= item.deadline:
                item.future.cancel()
                self._finish(item.cmd, Outcome(TEMPORARILY_REJECTED, "flight loop did not answer"))
            else:
                still.append(item)
        self.pending = still

    def _finish(self, cmd: CommandLong, outcome: Outcome) -> None:
        self.send_ack(cmd.command, outcome.result, cmd.source)
        if outcome.then is not None:
            outcome.then()
        if outcome.reason:
            # Arming refusals also reach the ground as the flight loop's own event text.
            if not outcome.reason.startswith("arming refused"):
                self.send_text(mavlink2.MAV_SEVERITY_WARNING, outcome.reason)
            log.info("command %d: %s", cmd.command, outcome.reason)
