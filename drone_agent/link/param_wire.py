"""How parameter values travel in PARAM_VALUE / PARAM_SET: pure, shared by the agent and the ground station.

The message carries a float32. Integer parameters are sent *bytewise* (the int32's bits in the float),
as MAVSDK and QGroundControl read them from an autopilot that announces
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``; a plain float cast would garble any integer above 2^24
and every flag set.

Not every int32 survives a float API: the bit patterns of float NaNs (integers from 2^31 - 2^23 + 1
up, and below -2^22) can come back as another NaN, since converting a float32 NaN to a double and
back may change it. Integer parameters therefore stay within ``INT_WIRE_MIN..INT_WIRE_MAX``.
"""

from __future__ import annotations

import struct

# MAV_PARAM_TYPE values (common.xml); kept here so this module needs no MAVLink library.
MAV_PARAM_TYPE_UINT8 = 1
MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_UINT16 = 3
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_UINT32 = 5
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

INT_TYPES = frozenset(
    {
        MAV_PARAM_TYPE_UINT8,
        MAV_PARAM_TYPE_INT8,
        MAV_PARAM_TYPE_UINT16,
        MAV_PARAM_TYPE_INT16,
        MAV_PARAM_TYPE_UINT32,
        MAV_PARAM_TYPE_INT32,
    }
)


INT_WIRE_MIN = -(2**22)  # 0xFFC00000: the last negative pattern that is not a NaN
INT_WIRE_MAX = 0x7F800000  # +infinity's pattern; above it, NaNs


def encode_param(value: float, is_int: bool) -> tuple[float, int]:
    """The float that goes on the wire and its MAV_PARAM_TYPE."""
    if is_int:
        if not INT_WIRE_MIN <= value <= INT_WIRE_MAX:
            raise ValueError(
                f"{value:g} cannot travel bytewise in a float: outside {INT_WIRE_MIN}..{INT_WIRE_MAX}"
            )
        (as_float,) = struct.unpack("<f", struct.pack("<i", int(value)))
        return float(as_float), MAV_PARAM_TYPE_INT32
    return float(value), MAV_PARAM_TYPE_REAL32


def decode_param(value: float, param_type: int) -> float:
    """The number a PARAM_VALUE or PARAM_SET carries: bytewise for integer types, the float otherwise."""
    if param_type in INT_TYPES:
        (as_int,) = struct.unpack("<i", struct.pack("<f", value))
        return float(as_int)
    return float(value)
