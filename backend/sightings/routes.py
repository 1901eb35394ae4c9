from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Response

from backend.auth.deps import CurrentOperator, ReviewerDep
from backend.db import after_commit
from backend.deps import DroneFilter, FlightFilter, Offset, SessionDep, StationDep
from backend.errors import ApiError
from backend.export import formats
from backend.sightings import service
from backend.sightings.schemas import (
    ExportFormat,
    ReviewStatus,
    SightingFilter,
    SightingOut,
    SightingPage,
    SightingReview,
    SortKey,
)

router = APIRouter(prefix="/api/sightings", tags=["sightings"])

EXPORT_LIMIT = 100_000


async def sighting_filter(
    flight: FlightFilter = None,
    drone: DroneFilter = None,
    status: Annotated[list[ReviewStatus] | None, Query(description="repeat for several")] = None,
    min_score: Annotated[float | None, Query(ge=0, le=1)] = None,
    since: datetime | None = None,
    until: datetime | None = None,
    bbox: Annotated[str | None, Query(description="min_lon,min_lat,max_lon,max_lat")] = None,
) -> SightingFilter:
    box = None
    if bbox is not None:
        try:
            parts = tuple(float(p) for p in bbox.split(","))
        except ValueError as e:
            raise ApiError("bbox: four numbers min_lon,min_lat,max_lon,max_lat") from e
        if len(parts) != 4 or parts[0] > parts[2] or parts[1] > parts[3]:
            raise ApiError("bbox: four numbers min_lon,min_lat,max_lon,max_lat with min <= max")
        box = (parts[0], parts[1], parts[2], parts[3])
    return SightingFilter(
        flight=flight, drone=drone, status=status, min_score=min_score, since=since, until=until, bbox=box
    )


FilterDep = Annotated[SightingFilter, Depends(sighting_filter)]


@router.get("", response_model=SightingPage)
def list_sightings(
    session: SessionDep,
    _who: CurrentOperator,
    f: FilterDep,
    sort: SortKey = "-time",
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Offset = 0,
) -> SightingPage:
    rows, total = service.search(session, f, sort, limit, offset)
    return SightingPage(items=[service.to_out(r) for r in rows], total=total, limit=limit, offset=offset)


@router.get(
    "/export",
    responses={200: {"content": {t: {} for t in formats.MEDIA_TYPES.values()}}},
    response_class=Response,
)
def export_sightings(
    session: SessionDep, _who: CurrentOperator, f: FilterDep, format: ExportFormat = "geojson"
) -> Response:
    """CSV (every sighting), or GeoJSON, KML, GPX (those with a position); the list's filters apply."""
    rows, _ = service.search(session, f, "time", EXPORT_LIMIT)
    out = [service.to_out(r) for r in rows]
    writer = {
        "csv": formats.sightings_csv,
        "geojson": formats.sightings_geojson,
        "kml": formats.sightings_kml,
        "gpx": formats.sightings_gpx,
    }[format]
    return Response(
        writer(out),
        media_type=formats.MEDIA_TYPES[format],
        headers={"Content-Disposition": f'attachment; filename="sightings.{format}"'},
    )


@router.get("/{sighting_id}", response_model=SightingOut)
def get_sighting(sighting_id: str, session: SessionDep, _who: CurrentOperator) -> SightingOut:
    return service.to_out(service.get(session, sighting_id))


@router.patch("/{sighting_id}", response_model=SightingOut)
def review_sighting(
    sighting_id: str, change: SightingReview, session: SessionDep, station: StationDep, who: ReviewerDep
) -> SightingOut:
    """Set the review status and/or note; the reviewer is whoever is logged in."""
    out = service.to_out(service.review(session, sighting_id, change, who.username))
    message = {"type": "sighting", "data": out.model_dump(mode="json")}
    after_commit(session, lambda: station.hub.publish_json(message))
    return out


@router.get(
    "/{sighting_id}/snapshot.jpg",
    response_class=Response,
    responses={200: {"content": {"image/jpeg": {}}}},
)
def sighting_snapshot(sighting_id: str, session: SessionDep, _who: CurrentOperator) -> Response:
    return Response(
        service.snapshot(session, sighting_id),
        media_type="image/jpeg",
        headers={"Cache-Control": "private, max-age=86400"},
    )
