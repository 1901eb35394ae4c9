"""The messages the agent sends to the ground station over its WebSocket stream: the one definition.

Both sides import these models; the browser's copies are generated from their JSON schema.

Wire format (``/ws/agent`` on the ground station):

- text messages are one JSON object with a ``type`` field (``hello``, ``sighting``,
  ``sighting_update``, ``coverage``, ``ack``);
- binary messages carry a JPEG: 4-byte big-endian length of a JSON header, the header (a
  :class:`FrameMeta` or a :class:`SightingSnapshot`), then the JPEG bytes.
"""

from __future__ import annotations

import json
import struct
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

PROTOCOL_VERSION = 1
_HEADER_LEN = struct.Struct(">I")
MAX_HEADER_BYTES = 64 * 1024


# Bounds of what the ground station stores: a value outside is refused here, at the edge, rather
# than failing a database write (PostgreSQL refuses integers out of range and NUL characters).
DroneId = Annotated[int, Field(ge=1, le=255, description="MAVLink system id")]
FrameId = Annotated[int, Field(ge=0, le=2**31 - 1)]
SightingId = Annotated[str, Field(min_length=8, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]
Name = Annotated[str, Field(max_length=64, pattern=r"^[\x20-\x7e]*$")]  # printable ASCII


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Detection(_Message):
    """One person box in frame pixels."""

    x1: float
    y1: float
    x2: float
    y2: float
    score: float = Field(ge=0.0, le=1.0)
    label: Literal["person"] = "person"
    detector: Name


class Pose(_Message):
    """The drone's estimated pose at capture time. Angles in radians, NED yaw from north."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    altitude_m: float | None = Field(None, description="height above ground from the sonar estimate")
    lat_deg: float | None = None
    lon_deg: float | None = None
    north_m: float | None = Field(None, description="offset from the launch point, when no GPS")
    east_m: float | None = None


class Hello(_Message):
    type: Literal["hello"] = "hello"
    protocol: int = PROTOCOL_VERSION
    drone_id: DroneId
    agent_version: Name


class FrameMeta(_Message):
    """The header of a binary frame message."""

    type: Literal["frame"] = "frame"
    drone_id: DroneId
    frame_id: FrameId
    capture_time: float = Field(description="Unix time of capture, seconds")
    width: int
    height: int
    pose: Pose | None
    detections: list[Detection]
    frames_dropped: int = 0


class GroundPosition(_Message):
    """Where on the ground a sighting is: metres north/east of the drone's home (launch) point, the
    radius (m) of the 95 % circle, and latitude/longitude when home is known on the globe."""

    north_m: float
    east_m: float
    radius_m: float = Field(ge=0.0, description="radius of the 95 % confidence circle, m")
    relative: bool = Field(default=True, description="True: only north/east of the launch point are known")
    lat_deg: float | None = Field(default=None, ge=-90.0, le=90.0)
    lon_deg: float | None = Field(default=None, ge=-180.0, le=180.0)


class Sighting(_Message):
    """A detection event, durable on the agent until the ground station acknowledges its id.

    ``detection`` and ``frame_id`` are the best observation (its crop is the snapshot); ``position``
    is the fused estimate over ``observations`` frames, when the agent geolocated it.
    """

    type: Literal["sighting"] = "sighting"
    sighting_id: SightingId = Field(description="agent-assigned, unique")
    drone_id: DroneId
    frame_id: FrameId
    capture_time: float
    detection: Detection
    pose: Pose | None
    has_snapshot: bool = False
    position: GroundPosition | None = None
    observations: int = Field(default=1, ge=1, description="frames this person was seen in")


class SightingUpdate(_Message):
    """A raised sighting seen again: the whole current state (not a delta), so the newest wins and
    a lost update is repaired by the next. Acknowledged by ``sighting_id`` like a sighting."""

    type: Literal["sighting_update"] = "sighting_update"
    sighting_id: SightingId
    drone_id: DroneId
    last_seen: float = Field(description="Unix time of the newest observation, seconds")
    observations: int = Field(ge=1)
    position: GroundPosition
    best_score: float = Field(ge=0.0, le=1.0)


class Footprint(_Message):
    """The ground one processed frame searched: a polygon of (north, east) metres of home, and the
    same corners as (lat, lon) degrees when home is known on the globe."""

    frame_id: FrameId
    capture_time: float
    polygon_ne_m: list[tuple[float, float]] = Field(min_length=3)
    polygon_deg: list[tuple[float, float]] | None = None


class Home(_Message):
    lat_deg: float = Field(ge=-90.0, le=90.0)
    lon_deg: float = Field(ge=-180.0, le=180.0)
    alt_m: float = 0.0


class Coverage(_Message):
    """Searched-area footprints since the last coverage message (batched; a slow link delays, never
    reorders them). ``home`` is the origin of the metres; None without GPS."""

    type: Literal["coverage"] = "coverage"
    drone_id: DroneId
    home: Home | None
    footprints: list[Footprint]


class SightingSnapshot(_Message):
    """The header of a binary message carrying a sighting's snapshot crop."""

    type: Literal["sighting_snapshot"] = "sighting_snapshot"
    sighting_id: SightingId


class Ack(_Message):
    """Ground station → agent: these sightings are stored; the agent may forget them."""

    type: Literal["ack"] = "ack"
    sighting_ids: list[str]


AgentText = Annotated[Hello | Sighting | SightingUpdate | Coverage, Field(discriminator="type")]
GcsText = Ack
BinaryHeader = Annotated[FrameMeta | SightingSnapshot, Field(discriminator="type")]

agent_text = TypeAdapter(AgentText)
binary_header = TypeAdapter(BinaryHeader)


def pack_binary(header: FrameMeta | SightingSnapshot, jpeg: bytes) -> bytes:
    body = header.model_dump_json().encode()
    return _HEADER_LEN.pack(len(body)) + body + jpeg


def unpack_binary(data: bytes) -> tuple[FrameMeta | SightingSnapshot, bytes]:
    """Raises ValueError on a truncated or malformed message."""
    if len(data) < _HEADER_LEN.size:
        raise ValueError("binary message shorter than its length prefix")
    (n,) = _HEADER_LEN.unpack_from(data)
    if n > MAX_HEADER_BYTES or _HEADER_LEN.size + n > len(data):
        raise ValueError("binary message header length out of range")
    header_bytes = data[_HEADER_LEN.size : _HEADER_LEN.size + n]
    try:
        header = binary_header.validate_python(json.loads(header_bytes))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"binary message header is not JSON: {e}") from e
    return header, data[_HEADER_LEN.size + n :]
