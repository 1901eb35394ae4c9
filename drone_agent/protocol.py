"""The messages the agent sends to the ground station over its WebSocket stream: the one definition.

Both sides import these models; the browser's copies are generated from their JSON schema.

Wire format (``/ws/agent`` on the ground station):

- text messages are one JSON object with a ``type`` field (``hello``, ``sighting``, ``ack``, ...);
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
    detector: str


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
    drone_id: int
    agent_version: str


class FrameMeta(_Message):
    """The header of a binary frame message."""

    type: Literal["frame"] = "frame"
    drone_id: int
    frame_id: int
    capture_time: float = Field(description="Unix time of capture, seconds")
    width: int
    height: int
    pose: Pose | None
    detections: list[Detection]
    frames_dropped: int = 0


class Sighting(_Message):
    """A detection event, durable on the agent until the ground station acknowledges its id."""

    type: Literal["sighting"] = "sighting"
    sighting_id: str = Field(min_length=8, max_length=64, description="agent-assigned, unique")
    drone_id: int
    frame_id: int
    capture_time: float
    detection: Detection
    pose: Pose | None
    has_snapshot: bool = False


class SightingSnapshot(_Message):
    """The header of a binary message carrying a sighting's snapshot crop."""

    type: Literal["sighting_snapshot"] = "sighting_snapshot"
    sighting_id: str


class Ack(_Message):
    """Ground station → agent: these sightings are stored; the agent may forget them."""

    type: Literal["ack"] = "ack"
    sighting_ids: list[str]


AgentText = Annotated[Hello | Sighting, Field(discriminator="type")]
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
