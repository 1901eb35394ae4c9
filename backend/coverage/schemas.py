"""What REST clients and the browser see of the searched area and the search area."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

CoverageFormat = Literal["json", "geojson", "kml"]
AreaFrame = Literal["wgs84", "local"]


class SearchAreaIn(BaseModel):
    """The polygon to search: ``wgs84`` vertices are [lat_deg, lon_deg]; ``local`` vertices are
    [north_m, east_m] of the launch point (a drone without GPS)."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(default="", max_length=128)
    frame: AreaFrame = "wgs84"
    polygon: list[tuple[float, float]] = Field(min_length=3, max_length=1000)


class SearchAreaOut(SearchAreaIn):
    area_m2: float = Field(description="the polygon's area")
    updated_by: str | None
    updated_at: datetime


class Home(BaseModel):
    lat_deg: float
    lon_deg: float


class DroneCoverage(BaseModel):
    """One drone's searched ground in one flight."""

    drone: int
    flight_id: int | None
    frames: int = Field(description="frames whose footprint was counted")
    covered_m2: float
    area_percent: float | None = Field(description="share of the search area this drone searched")
    home: Home | None = Field(description="origin of the local metres; None without GPS")


class CoverageSummary(BaseModel):
    """The live ``coverage`` message's data and ``GET /api/coverage``. ``area_percent``: share of the
    search area seen by any drone (None when no area is set or none can be related to it)."""

    drones: list[DroneCoverage]
    area_percent: float | None
    area: SearchAreaOut | None
    cell_m: float
