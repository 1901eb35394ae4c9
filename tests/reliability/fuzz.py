"""Hostile MAVLink: random bytes, well-formed packets of every message type with random payloads
(valid CRC, so they reach the handlers with NaNs, huge counts and unknown enums), and mutations of
those (bit flips, truncation, a lying length, a junk signature, a packet split across datagrams).

Deterministic for a seed; fast enough to make 100 000 packets in a second or two.
"""

from __future__ import annotations

import os
import random
import struct
from collections.abc import Iterator

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

mavlink = mavutil.mavlink

MESSAGE_IDS = sorted(mavlink.mavlink_map)
# Messages a drone or the ground station acts on: weighted up so handlers see many of them.
INTERESTING = [
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink.MAVLINK_MSG_ID_PARAM_VALUE,
    mavlink.MAVLINK_MSG_ID_PARAM_SET,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
    mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT,
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR,
    mavlink.MAVLINK_MSG_ID_PID_TUNING,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
]


def well_formed(rng: random.Random, msg_id: int | None = None, system_id: int | None = None) -> bytes:
    """A MAVLink 2 packet with a correct CRC and a random payload."""
    if msg_id is None:
        msg_id = rng.choice(INTERESTING) if rng.random() < 0.6 else rng.choice(MESSAGE_IDS)
    cls = mavlink.mavlink_map[msg_id]
    payload = rng.randbytes(cls.unpacker.size)
    if rng.random() < 0.3:  # MAVLink 2 trims trailing zeros; so may an attacker, anywhere
        payload = payload[: rng.randint(1, len(payload))]
    # Up to 200: tests speak as a real drone above that, which the fuzz never impersonates.
    sysid = system_id if system_id is not None else rng.randint(1, 200)
    header = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, 0, rng.randrange(256), sysid, rng.randrange(256),
        msg_id & 0xFFFF, msg_id >> 16,
    )  # fmt: skip
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(bytes([cls.crc_extra]))
    return header + payload + struct.pack("<H", crc.crc)


def mutate(rng: random.Random, packet: bytes) -> bytes:
    data = bytearray(packet)
    kind = rng.randrange(6)
    if kind == 0:  # flip a few bits
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    elif kind == 1:  # truncated
        del data[rng.randint(1, len(data) - 1) :]
    elif kind == 2:  # the length field lies
        data[1] = rng.randrange(256)
    elif kind == 3:  # claims to be signed, with a junk signature
        data[2] |= 0x01
        data += rng.randbytes(13)
    elif kind == 4:  # two packets glued, garbage between
        data += rng.randbytes(rng.randint(0, 8)) + well_formed(rng)
    else:  # MAVLink 1 start byte on a v2 body
        data[0] = 0xFE
    return bytes(data)


def packets(count: int, seed: int = 0) -> Iterator[bytes]:
    rng = random.Random(seed)
    for _ in range(count):
        r = rng.random()
        if r < 0.25:
            yield rng.randbytes(rng.randint(0, 300))
        elif r < 0.55:
            yield well_formed(rng)
        else:
            yield mutate(rng, well_formed(rng))
