"""What REST clients and the browser see of flights, telemetry and events."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict


class FlightOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    drone_id: int
    started_at: datetime
    ended_at: datetime | None
    end_reason: str | None


class FlightDetail(FlightOut):
    samples: int
    sightings: int
    has_tlog: bool


class FlightPage(BaseModel):
    items: list[FlightOut]
    total: int


class EventOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    time: datetime
    drone_id: int | None
    flight_id: int | None
    kind: str
    severity: str
    message: str


class TelemetryOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    time: datetime
    armed: bool
    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None
    relative_alt_m: float | None
    roll_deg: float | None
    pitch_deg: float | None
    yaw_deg: float | None
    distance_m: float | None
    voltage_v: float | None
    battery_pct: float | None


TELEMETRY_COLUMNS = list(TelemetryOut.model_fields)
TelemetryFormat = Literal["json", "csv"]
TrackFormat = Literal["geojson", "kml", "gpx"]
