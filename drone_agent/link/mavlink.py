"""The agent's MAVLink endpoint: the only module of the agent that imports pymavlink.

The agent speaks first (standard clients wait for a heartbeat), identifies itself as component 1 of a
quadrotor autopilot, and never blocks: every receive has a timeout, and a malformed packet is counted
and dropped. The same :func:`read_tlog` reads back what :meth:`MavlinkEndpoint.record` wrote, so tests
can replay a session.
"""

from __future__ import annotations

import logging
import math
import os
import select
import struct
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Protocol

from searchlight.errors import StartupError
from searchlight.param_wire import CAPABILITY_PARAM_ENCODE_C_CAST, ParamEncoding, encode_param
from searchlight.signing import SignatureCheck, signature_of, timestamp_now

# Speak MAVLink 2 before pymavlink picks its dialect. mavutil also imports the MAVLink 1 "all"
# dialect, for bundlers, and carries on without it: 10 MB of the agent's memory that it never uses
# (a None in sys.modules makes that import fail).
os.environ.setdefault("MAVLINK20", "1")
_V1_ALL = "pymavlink.dialects.v10.all"
_blocked = _V1_ALL not in sys.modules
if _blocked:
    sys.modules[_V1_ALL] = None  # type: ignore[assignment]
try:
    from pymavlink import mavutil
finally:
    if _blocked:
        del sys.modules[_V1_ALL]

mavlink2 = mavutil.mavlink

log = logging.getLogger(__name__)

AUTOPILOT_COMPONENT_ID = 1  # MAVSDK treats only component 1 as an autopilot
# The custom_mode numbers are ArduCopter's (searchlight.modes), and clients read them by the
# autopilot type: MAVSDK names ArduCopter modes only for ARDUPILOTMEGA (any other type it reads as
# PX4's layout: UNKNOWN), MAVProxy and the station for ARDUPILOTMEGA and GENERIC alike. So the
# heartbeat says ArduPilot; parameters, commands and missions follow ArduPilot's conventions too
# (C cast declared, item 0 of a mission is home).
AUTOPILOT_TYPE = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
TEXT_CHUNK = 50  # STATUSTEXT text[50]
# Every parameter travels as MAV_PARAM_TYPE_REAL32 whose float is its value; integer parameters hold
# whole values only (all within 2^24, so exact). Declared as C cast in AUTOPILOT_VERSION. Why not an
# integer type: clients decode integer types by the autopilot's brand, not by that declaration
# (MAVSDK bytewise and MAVProxy C cast for any autopilot but ArduPilot and PX4 respectively), so with
# a generic autopilot one of them always showed garbage; a float value reads right in every client.
PARAM_ENCODING = ParamEncoding.C_CAST
PARAM_WIRE_TYPE = mavlink2.MAV_PARAM_TYPE_REAL32
REFUSAL_REPORT_S = 5.0
FTP_OPCODE_NAK = 129
FTP_ERROR_UNKNOWN_COMMAND = 7  # refused frames are told (log line, STATUSTEXT) at most this often

# Messages a signed link accepts only when correctly signed: everything that changes the vehicle.
PROTECTED_MESSAGES = frozenset(
    {
        mavlink2.MAVLINK_MSG_ID_PARAM_SET,
        mavlink2.MAVLINK_MSG_ID_COMMAND_LONG,
        mavlink2.MAVLINK_MSG_ID_COMMAND_INT,
        mavlink2.MAVLINK_MSG_ID_PARAM_EXT_SET,
        mavlink2.MAVLINK_MSG_ID_SET_MODE,
        mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        mavlink2.MAVLINK_MSG_ID_MANUAL_CONTROL,
        mavlink2.MAVLINK_MSG_ID_MISSION_COUNT,
        mavlink2.MAVLINK_MSG_ID_MISSION_ITEM_INT,
        mavlink2.MAVLINK_MSG_ID_MISSION_ITEM,
        mavlink2.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
        mavlink2.MAVLINK_MSG_ID_MISSION_SET_CURRENT,
    }
)


class AttitudeSource(Protocol):
    """What the link needs from the flight loop's latest snapshot."""

    @property
    def roll_rad(self) -> float: ...
    @property
    def pitch_rad(self) -> float: ...
    @property
    def yaw_rad(self) -> float: ...
    @property
    def rate_body_rps(self) -> tuple[float, float, float]: ...


@dataclass
class LinkCounters:
    sent: int = 0
    received: int = 0
    malformed: int = 0
    send_errors: int = 0
    signing_refused: int = 0


@dataclass
class Stream:
    """A message sent at a fixed interval (0 = off); ``next_due`` is on the link's monotonic clock."""

    interval_s: float
    send: Callable[[], None]
    next_due: float = 0.0


def param_id_text(raw: str | bytes) -> str:
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else raw
    return text.split("\x00", 1)[0]


def text_chunks(text: str) -> list[str]:
    """STATUSTEXT carries 50 characters; longer texts go out as numbered chunks."""
    data = text.encode("ascii", "replace").decode()
    return [data[i : i + TEXT_CHUNK] for i in range(0, max(len(data), 1), TEXT_CHUNK)]


@dataclass
class MavlinkEndpoint:
    """One MAVLink connection (``udpout:``/``udpin:``/serial) with the agent's identity."""

    connection: str
    system_id: int
    boot_monotonic: float = field(default_factory=time.monotonic)
    counters: LinkCounters = field(default_factory=LinkCounters)
    wall_clock: Callable[[], float] = time.time
    _conn: Any = None
    _tx: Any = None  # the signing encoder, when signing is on
    _check: SignatureCheck | None = None
    _tlog: IO[bytes] | None = None
    _text_id: int = 0
    _refusals_untold: int = 0
    _refusal_told_at: float = -REFUSAL_REPORT_S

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
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    @property
    def mav(self) -> Any:
        """The encoder every message is sent with (signing, when it is on)."""
        return self._tx if self._tx is not None else self._conn.mav

    def enable_signing(self, key: bytes) -> None:
        """MAVLink 2 signing with a shared 32-byte key: everything sent is signed; a frame with a
        wrong signature is dropped, and PARAM_SET, commands and mission changes that arrive unsigned
        are refused, counted and told (log, STATUSTEXT).

        Incoming signatures are checked here (:class:`SignatureCheck`), not by pymavlink, whose
        check let a forged frame lock the real sender out; the parser never holds the key. Sending
        goes through an encoder of its own that does.
        """
        try:
            self._check = SignatureCheck(key, self.wall_clock)
        except ValueError as e:
            raise StartupError(str(e)) from e
        tx = mavlink2.MAVLink(self._conn, srcSystem=self.system_id, srcComponent=AUTOPILOT_COMPONENT_ID)
        tx.signing.secret_key = key
        tx.signing.sign_outgoing = True
        tx.signing.timestamp = timestamp_now(self.wall_clock())
        if self._tlog is not None:
            tx.set_send_callback(self._log)
        self._tx = tx

    def _admit(self, msg: Any) -> bool:
        """Signing's verdict on one received message (always yes without a key)."""
        if self._check is None:
            return True
        packet = bytes(msg.get_msgbuf())
        if signature_of(packet) is None:
            if msg.get_msgId() not in PROTECTED_MESSAGES:
                return True  # watching is allowed without the key
            reason = "unsigned"
        else:
            reason = self._check.refusal(packet, msg.get_srcSystem(), msg.get_srcComponent()) or ""
            if not reason:
                return True
        self.counters.signing_refused += 1
        self._refusals_untold += 1
        now = time.monotonic()
        if now - self._refusal_told_at >= REFUSAL_REPORT_S:
            text = (
                f"signing: refused {reason} {msg.get_type()} from {msg.get_srcSystem()}"
                f"/{msg.get_srcComponent()} ({self._refusals_untold} refused)"
            )
            log.warning("%s", text)
            self.send_statustext(mavlink2.MAV_SEVERITY_WARNING, text)
            self._refusal_told_at, self._refusals_untold = now, 0
        return False

    def record(self, path: Path) -> None:
        """Write both directions of the link to a ``.tlog`` (big-endian µs timestamp + packet)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        self._tlog = path.open("ab")
        # Sends come through pymavlink's send callback; receives are logged by ``receive`` (pymavlink's
        # own ``logfile`` is skipped by its UDP reader).
        self.mav.set_send_callback(self._log)

    def _log(self, msg: Any) -> None:
        if self._tlog is not None:
            usec = int(time.time() * 1.0e6) & ~3
            self._tlog.write(struct.pack(">Q", usec) + msg.get_msgbuf())

    def time_boot_ms(self) -> int:
        return int((time.monotonic() - self.boot_monotonic) * 1000) & 0xFFFFFFFF

    def send(self, build: Callable[[Any], None]) -> None:
        """Send one message; a dead link (no route, GCS gone) is counted, never raised."""
        mav = self.mav
        if mav.signing.sign_outgoing:
            # The timestamp follows real time (pymavlink only adds one per frame): a keyed listener
            # refuses a new stream more than a minute behind its clock.
            mav.signing.timestamp = max(mav.signing.timestamp, timestamp_now(self.wall_clock()))
        try:
            build(mav)
            self.counters.sent += 1
        except OSError:
            self.counters.send_errors += 1

    def receive(self, timeout_s: float) -> list[Any]:
        """Messages that arrived within ``timeout_s``; bad packets are counted and dropped."""
        messages: list[Any] = []
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                batch = self._next(max(0.0, deadline - time.monotonic()))
            except (OSError, ValueError, IndexError, TypeError, struct.error, mavutil.mavlink.MAVError):
                self.counters.malformed += 1
                batch = []
            for msg in batch:
                if msg.get_type() == "BAD_DATA":
                    self.counters.malformed += 1
                elif self._admit(msg):
                    self.counters.received += 1
                    self._log(msg)
                    messages.append(msg)
            if not batch or time.monotonic() >= deadline:
                break
        return messages

    def _next(self, timeout_s: float) -> list[Any]:
        """The next message (a stream: serial), or every message of the next datagram (UDP)."""
        if not isinstance(self._conn, mavutil.mavudp):
            msg = self._conn.recv_match(blocking=True, timeout=timeout_s)
            return [] if msg is None else [msg]
        if not select.select([self._conn.port], [], [], timeout_s)[0]:
            return []
        data = self._conn.recv()  # one datagram, with pymavlink's note of who sent it
        if not data:
            return []
        # A fresh parser for each datagram: UDP keeps packets whole, and a packet cut short (or one
        # whose length lies) must not swallow the packets of the datagrams after it, which after a
        # flood of garbage kept this link deaf for many seconds. Signatures are checked by _admit.
        parser = mavutil.mavlink.MAVLink(None)
        parser.robust_parsing = True
        messages: list[Any] = parser.parse_buffer(data) or []
        if parser.buf_len() > 0:
            self.counters.malformed += 1
        return messages

    # --- messages ---------------------------------------------------------------------------

    def send_heartbeat(self, armed: bool, system_status: int, custom_mode: int = 0) -> None:
        base_mode = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if armed:
            base_mode |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        self.send(
            lambda mav: mav.heartbeat_send(
                mavlink2.MAV_TYPE_QUADROTOR,
                AUTOPILOT_TYPE,
                base_mode,
                custom_mode,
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

    def send_distance(self, distance_m: float | None, min_m: float, max_m: float) -> None:
        """The downward ultrasonic range; an invalid reading goes out with signal_quality 1."""
        cm = round(distance_m * 100) if distance_m is not None else round(max_m * 100) + 1
        quality = 0 if distance_m is not None else 1
        self.send(
            lambda mav: mav.distance_sensor_send(
                self.time_boot_ms(),
                round(min_m * 100),
                round(max_m * 100),
                max(0, min(65535, cm)),
                mavlink2.MAV_DISTANCE_SENSOR_ULTRASOUND,
                0,
                mavlink2.MAV_SENSOR_ROTATION_PITCH_270,
                0,
                signal_quality=quality,
            )
        )

    def send_global_position(self, fix: GlobalFix) -> None:
        self.send(
            lambda mav: mav.global_position_int_send(
                self.time_boot_ms(),
                round(fix.lat_deg * 1e7),
                round(fix.lon_deg * 1e7),
                round(fix.alt_msl_m * 1000),
                round(fix.relative_alt_m * 1000),
                round(fix.velocity_ned_mps[0] * 100),
                round(fix.velocity_ned_mps[1] * 100),
                round(fix.velocity_ned_mps[2] * 100),
                fix.heading_cdeg,
            )
        )

    def send_home(self, home: GlobalFix) -> None:
        self.send(
            lambda mav: mav.home_position_send(
                round(home.lat_deg * 1e7),
                round(home.lon_deg * 1e7),
                round(home.alt_msl_m * 1000),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                time_usec=int(time.time() * 1e6),
            )
        )

    def send_gps_raw(self, fix: GlobalFix | None, speed_cms: int, course_cdeg: int) -> None:
        """GPS_RAW_INT: a 3D fix from the position source, or "no fix". The receiver's accuracy and
        satellite count are not known here: they go out as unknown (UINT16_MAX, UINT8_MAX)."""
        unknown16, unknown8 = 0xFFFF, 0xFF
        kind = mavlink2.GPS_FIX_TYPE_3D_FIX if fix is not None else mavlink2.GPS_FIX_TYPE_NO_FIX
        lat, lon, alt_mm = (
            (round(fix.lat_deg * 1e7), round(fix.lon_deg * 1e7), round(fix.alt_msl_m * 1000))
            if fix is not None
            else (0, 0, 0)
        )
        vel = max(0, min(unknown16 - 1, speed_cms)) if fix is not None else unknown16
        self.send(
            lambda mav: mav.gps_raw_int_send(
                int(self.wall_clock() * 1e6),
                kind,
                lat,
                lon,
                alt_mm,
                unknown16,
                unknown16,
                vel,
                course_cdeg,
                unknown8,
            )
        )

    def send_battery(self, voltages_mv: list[int], remaining_pct: int) -> None:
        """BATTERY_STATUS of the one pack: current, consumption and temperature are not measured (-1,
        INT16_MAX)."""
        self.send(
            lambda mav: mav.battery_status_send(
                0,
                mavlink2.MAV_BATTERY_FUNCTION_ALL,
                mavlink2.MAV_BATTERY_TYPE_LIPO,
                0x7FFF,
                voltages_mv,
                -1,
                -1,
                -1,
                remaining_pct,
            )
        )

    def send_vfr_hud(
        self, groundspeed_mps: float, heading_deg: int, throttle_pct: int, alt_msl_m: float, climb_mps: float
    ) -> None:
        """VFR_HUD; no airspeed sensor, so airspeed is NaN (unknown), as is the altitude without a fix."""
        self.send(
            lambda mav: mav.vfr_hud_send(
                math.nan, groundspeed_mps, heading_deg, throttle_pct, alt_msl_m, climb_mps
            )
        )

    def send_extended_sys_state(self, landed_state: int) -> None:
        self.send(lambda mav: mav.extended_sys_state_send(mavlink2.MAV_VTOL_STATE_UNDEFINED, landed_state))

    def send_attitude_quaternion(
        self, q: tuple[float, float, float, float], rate_body_rps: tuple[float, float, float]
    ) -> None:
        p, r, y = rate_body_rps
        self.send(
            lambda mav: mav.attitude_quaternion_send(
                self.time_boot_ms(), *q, p, r, y, repr_offset_q=(1.0, 0.0, 0.0, 0.0)
            )
        )

    def send_system_time(self) -> None:
        self.send(lambda mav: mav.system_time_send(int(self.wall_clock() * 1e6), self.time_boot_ms()))

    def send_timesync(self, ts1: int) -> None:
        """The answer to a TIMESYNC request: our time since boot (ns) with the asker's own ``ts1``."""
        tc1_ns = int((time.monotonic() - self.boot_monotonic) * 1e9)
        self.send(lambda mav: mav.timesync_send(tc1_ns, ts1))

    def send_ping(self, target: tuple[int, int], time_usec: int, seq: int) -> None:
        self.send(lambda mav: mav.ping_send(time_usec, seq, target[0], target[1]))

    def send_named_float(self, name: bytes, value: float) -> None:
        self.send(lambda mav: mav.named_value_float_send(self.time_boot_ms(), name, value))

    def send_mission_item(
        self,
        target: tuple[int, int],
        seq: int,
        frame: int,
        command: int,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        as_int: bool,
    ) -> None:
        """MISSION_ITEM_INT (degrees × 1e7, in the plain frame: the _INT frames are deprecated), or
        the older MISSION_ITEM."""
        if as_int:
            x, y = round(lat_deg * 1e7), round(lon_deg * 1e7)
            self.send(
                lambda mav: mav.mission_item_int_send(
                    target[0], target[1], seq, frame, command, 0, 1, 0, 0, 0, 0, x, y, alt_m
                )
            )
            return
        self.send(
            lambda mav: mav.mission_item_send(
                target[0], target[1], seq, frame, command, 0, 1, 0, 0, 0, 0, lat_deg, lon_deg, alt_m
            )
        )

    def send_sys_status(self, sensors: SensorBits, battery_v: float | None, battery_pct: int) -> None:
        c = self.counters
        mv = round(battery_v * 1000) if battery_v is not None else 0xFFFF
        self.send(
            lambda mav: mav.sys_status_send(
                sensors.present,
                sensors.enabled,
                sensors.healthy,
                0,
                min(mv, 0xFFFF),
                -1,
                battery_pct,
                0,
                min(c.malformed, 0xFFFF),  # errors_comm: malformed packets dropped
                min(c.signing_refused, 0xFFFF),  # errors_count1: refused for missing/bad signature
                min(c.send_errors, 0xFFFF),  # errors_count2: sends that failed
                0,
                0,
            )
        )

    def send_pid_tuning(
        self, axis: int, desired: float, achieved: float, ff: float, p: float, i: float, d: float
    ) -> None:
        self.send(lambda mav: mav.pid_tuning_send(axis, desired, achieved, ff, p, i, d))

    def send_statustext(self, severity: int, text: str) -> None:
        chunks = text_chunks(text)
        if len(chunks) == 1:
            self.send(lambda mav: mav.statustext_send(severity, chunks[0].encode()))
            return
        self._text_id = self._text_id % 0xFFFF + 1
        text_id = self._text_id
        for seq, chunk in enumerate(chunks):

            def build(mav: Any, c: str = chunk, s: int = seq) -> None:
                mav.statustext_send(severity, c.encode(), id=text_id, chunk_seq=s)

            self.send(build)

    def send_param_value(self, param_id: str, value: float, count: int, index: int) -> None:
        wire, param_type = encode_param(value, False, PARAM_ENCODING)
        self.send(lambda mav: mav.param_value_send(param_id.encode(), wire, param_type, count, index))

    def send_param_error(self, target: tuple[int, int], param_id: str, index: int, error: int) -> None:
        self.send(lambda mav: mav.param_error_send(target[0], target[1], param_id.encode(), index, error))

    def send_command_ack(
        self, command: int, result: int, target: tuple[int, int], result_param2: int = 0
    ) -> None:
        self.send(
            lambda mav: mav.command_ack_send(
                command, result, 0, result_param2, target_system=target[0], target_component=target[1]
            )
        )

    def send_mission_count(self, target: tuple[int, int], count: int, mission_type: int) -> None:
        self.send(lambda mav: mav.mission_count_send(target[0], target[1], count, mission_type))

    def send_mission_ack(self, target: tuple[int, int], result: int, mission_type: int) -> None:
        self.send(lambda mav: mav.mission_ack_send(target[0], target[1], result, mission_type))

    def send_ftp_nak(self, target: tuple[int, int], request: bytes) -> None:
        """MAVLink FTP: this agent has no file system to offer; a NAK (unknown command) for every
        request lets a client fall back at once (MAVProxy to PARAM_REQUEST_LIST) instead of timing out."""
        seq = int.from_bytes(request[0:2], "little") if len(request) >= 2 else 0
        req_opcode = request[3] if len(request) >= 4 else 0
        header = (
            ((seq + 1) & 0xFFFF).to_bytes(2, "little")
            + bytes([request[2] if len(request) >= 3 else 0, FTP_OPCODE_NAK, 1, req_opcode, 0, 0])
            + bytes(4)
        )
        payload = list(header + bytes([FTP_ERROR_UNKNOWN_COMMAND]) + bytes(251 - len(header) - 1))
        self.send(lambda mav: mav.file_transfer_protocol_send(0, target[0], target[1], payload))

    def send_autopilot_version(self, version: tuple[int, int, int], uid: int) -> None:
        capabilities = (
            mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | CAPABILITY_PARAM_ENCODE_C_CAST
            | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        )
        sw = (
            (version[0] << 24) | (version[1] << 16) | (version[2] << 8) | 0xFF
        )  # FIRMWARE_VERSION_TYPE_OFFICIAL
        self.send(
            lambda mav: mav.autopilot_version_send(
                capabilities, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid
            )
        )


@dataclass(frozen=True, slots=True)
class GlobalFix:
    """A WGS84 position: degrees, metres above mean sea level and above home, NED velocity m/s."""

    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    relative_alt_m: float
    velocity_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    heading_cdeg: int = 0xFFFF


@dataclass(frozen=True, slots=True)
class SensorBits:
    present: int
    enabled: int
    healthy: int


S = mavlink2  # short alias for the sensor bit names below
SENSOR_GYRO = S.MAV_SYS_STATUS_SENSOR_3D_GYRO
SENSOR_ACCEL = S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSOR_RANGE = S.MAV_SYS_STATUS_SENSOR_LASER_POSITION  # MAVLink's rangefinder bit (no ultrasonic one)
SENSOR_AHRS = S.MAV_SYS_STATUS_AHRS
SENSOR_MOTORS = S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
SENSOR_BATTERY = S.MAV_SYS_STATUS_SENSOR_BATTERY
SENSOR_GPS = S.MAV_SYS_STATUS_SENSOR_GPS
SENSOR_GEOFENCE = S.MAV_SYS_STATUS_GEOFENCE


def read_tlog(path: Path) -> Iterator[Any]:
    """Every message in a ``.tlog``, in order; a truncated tail ends the iteration, never raises."""
    conn = mavutil.mavlink_connection(str(path), robust_parsing=True)
    try:
        while True:
            try:
                msg = conn.recv_match(blocking=False)
            except (mavutil.mavlink.MAVError, struct.error, ValueError):
                continue
            if msg is None:
                return
            if msg.get_type() != "BAD_DATA":
                yield msg
    finally:
        conn.close()


def connect_peer(connection: str, system_id: int = 255, component_id: int = 190) -> Any:
    """A plain pymavlink peer (tests, benchmarks, tools), MAVLink 2."""
    conn = mavutil.mavlink_connection(connection, source_system=system_id, source_component=component_id)
    conn.mav.robust_parsing = True
    return conn
