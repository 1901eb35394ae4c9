"""``/api/map``: where the detection map is, and the page's selection shown on it."""

from __future__ import annotations

from fastapi import APIRouter, Request

from backend.auth.deps import CurrentOperator
from backend.deps import StationDep
from backend.map.schemas import MapInfo, MapSelect

router = APIRouter(prefix="/api/map", tags=["map"])


@router.get("", response_model=MapInfo)
def map_info(request: Request, station: StationDep, _who: CurrentOperator) -> MapInfo:
    """The scene's URL on the host the page used (so a tablet gets a reachable address)."""
    return station.map.info(request.url.hostname)


@router.post("/select", response_model=MapInfo)
def map_select(body: MapSelect, request: Request, station: StationDep, _who: CurrentOperator) -> MapInfo:
    station.map.select(body.sighting_id)
    return station.map.info(request.url.hostname)
