"""What the page learns about the map."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class MapInfo(BaseModel):
    available: bool
    url: str | None = Field(description="the viser scene, on this station's host; None when unavailable")
    reason: str | None = None
    drones: list[int] = Field(default_factory=list, description="drones drawn in the scene")
    pins: int = Field(0, description="sighting pins drawn in the scene")
    clients: int = Field(0, description="browsers connected to the scene")
    selected: str | None = None


class MapSelect(BaseModel):
    model_config = ConfigDict(extra="forbid")

    sighting_id: str | None
