"""What REST clients and the browser see of the searched area and the search area."""

from __future__ import annotations

import math
from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

CoverageFormat = Literal["json", "geojson", "kml"]
# A small drone searches a few square kilometres: larger areas are a typo (or an attack on the
# station's memory: the area is sampled on a grid to measure the share searched).
MAX_AREA_EXTENT_M = 10_000.0
_M_PER_DEG = 111_195.0
AreaFrame = Literal["wgs84", "local"]


class SearchAreaIn(BaseModel):
    """The polygon to search: ``wgs84`` vertices are [lat_deg, lon_deg]; ``local`` vertices are
    [north_m, east_m] of the launch point (a drone without GPS)."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(default="", max_length=128)
    frame: AreaFrame = "wgs84"
    polygon: list[tuple[float, float]] = Field(min_length=3, max_length=1000)

    @model_validator(mode="after")
    def _on_the_ground(self) -> SearchAreaIn:
        if not all(math.isfinite(v) for p in self.polygon for v in p):
            raise ValueError("polygon vertices must be finite numbers")
        a = [p[0] for p in self.polygon]
        b = [p[1] for p in self.polygon]
        if self.frame == "wgs84":
            if not (all(-90.0 <= v <= 90.0 for v in a) and all(-180.0 <= v <= 180.0 for v in b)):
                raise ValueError("wgs84 vertices are [lat_deg (-90..90), lon_deg (-180..180)]")
            lat = math.radians(sum(a) / len(a))
            extent = max((max(a) - min(a)) * _M_PER_DEG, (max(b) - min(b)) * _M_PER_DEG * math.cos(lat))
        else:
            extent = max(max(a) - min(a), max(b) - min(b))
        if extent > MAX_AREA_EXTENT_M:
            raise ValueError(
                f"the area spans {extent / 1000:.1f} km; at most {MAX_AREA_EXTENT_M / 1000:.0f} km"
            )
        return self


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
