"""What the browser and REST clients see of a drone."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel

LinkState = Literal["ok", "lost"]


class Attitude(BaseModel):
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


class Position(BaseModel):
    lat_deg: float
    lon_deg: float
    alt_m: float
    relative_alt_m: float
    heading_deg: float | None


class Battery(BaseModel):
    voltage_v: float | None
    remaining_pct: float | None


class DroneLive(BaseModel):
    """Latest known state of one drone, as of ``heartbeat_age_s`` ago."""

    id: int
    link: LinkState
    heartbeat_age_s: float | None
    armed: bool
    system_status: int
    mav_type: int
    autopilot: int
    attitude: Attitude | None
    attitude_age_s: float | None
    messages_received: int
    position: Position | None = None
    distance_m: float | None = None
    battery: Battery | None = None
    flight_id: int | None = None
