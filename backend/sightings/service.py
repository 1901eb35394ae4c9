"""Sighting ingest, queries and review, in one place."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import ColumnElement, Select, bindparam, func, select, update
from sqlalchemy.orm import Session, undefer

from backend.db import insert_ignoring_duplicates
from backend.drones import service as drones_service
from backend.errors import NotFoundError
from backend.models import Observation, Sighting
from backend.models.base import utcnow
from backend.sightings import geolocate
from backend.sightings.schemas import (
    Box,
    EstimatedPosition,
    SightingFilter,
    SightingOut,
    SightingReview,
    SortKey,
)
from drone_agent import protocol
from drone_agent.geo.geolocate import CHI2_95_2D_SQRT, ErrorModel

DEFAULT_FRAME_SIZE = (640.0, 480.0)


class Geolocator:
    """A sighting's position: the agent's fused one when it sent it, else one frame's estimate by
    :mod:`drone_agent.geo` with the ground station's camera settings (downward camera)."""

    def __init__(
        self, hfov_deg: float, vfov_deg: float, position_sigma_m: float, depression_deg: float = 90.0
    ) -> None:
        self.hfov_deg = hfov_deg
        self.vfov_deg = vfov_deg
        self.depression_deg = depression_deg
        self.errors = ErrorModel(position_m=position_sigma_m)

    def locate(
        self, sighting: protocol.Sighting, frame_size: tuple[float, float]
    ) -> geolocate.GroundFix | None:
        if sighting.position is not None:
            return geolocate.from_agent(sighting.position, sighting.observations)
        pose = sighting.pose
        if pose is None or pose.altitude_m is None:
            return None
        camera = geolocate.camera_for(frame_size, self.hfov_deg, self.vfov_deg, self.depression_deg)
        # Straight down, a person's box centre is where they are; obliquely, their feet.
        anchor = "centre" if self.depression_deg >= 80.0 else "bottom"
        return geolocate.locate_pose(camera, pose, sighting.detection, self.errors, anchor)


def _utc(unix_s: float) -> datetime:
    return datetime.fromtimestamp(unix_s, UTC)


@dataclass
class Ingested:
    changed: list[str] = field(default_factory=list)
    """Ids of the sightings that are new or gained an observation, in arrival order."""
    new: dict[str, Sighting] = field(default_factory=dict)
    """The new ones as stored (not attached to the session): nothing to read back."""


def ingest(
    session: Session,
    sightings: Sequence[protocol.Sighting],
    geolocator: Geolocator,
    frame_size: Callable[[int], tuple[float, float]],
    flight_of: Callable[[int], int | None],
    snapshots: Mapping[str, bytes] | None = None,
) -> Ingested:
    """Store sightings; a resent id is harmless. A new sighting whose snapshot is in ``snapshots``
    is stored with it, in the same statement."""
    if not sightings:
        return Ingested()
    snapshots = snapshots or {}
    now = utcnow()
    drones_service.ensure(session, *(s.drone_id for s in sightings))
    rows: list[dict[str, Any]] = []
    for s in sightings:
        det = s.detection
        fix = geolocator.locate(s, frame_size(s.drone_id))
        rows.append(
            {
                "id": s.sighting_id,
                "drone_id": s.drone_id,
                "flight_id": flight_of(s.drone_id),
                "frame_id": s.frame_id,
                "time": _utc(s.capture_time),
                "x1": det.x1,
                "y1": det.y1,
                "x2": det.x2,
                "y2": det.y2,
                "score": det.score,
                "detector": det.detector,
                "snapshot": snapshots.get(s.sighting_id),
                "has_snapshot": s.sighting_id in snapshots,
                "lat_deg": fix.lat_deg if fix else None,
                "lon_deg": fix.lon_deg if fix else None,
                "north_m": fix.north_m if fix else None,
                "east_m": fix.east_m if fix else None,
                "uncertainty_m": fix.uncertainty_m if fix else None,
                "observations": fix.observations if fix else None,
                "position_relative": fix.relative if fix else None,
                "drone_alt_m": s.pose.altitude_m if s.pose else None,
                "status": "new",
                "created_at": now,
                "updated_at": now,
            }
        )
    # Within one batch the first copy of an id wins, as it would across batches.
    unique = list({r["id"]: r for r in reversed(rows)}.values())
    new_ids = set(insert_ignoring_duplicates(session, Sighting.__table__, unique))  # type: ignore[arg-type]
    observations = [
        {
            "sighting_id": s.sighting_id,
            "frame_id": s.frame_id,
            "time": _utc(s.capture_time),
            "x1": s.detection.x1,
            "y1": s.detection.y1,
            "x2": s.detection.x2,
            "y2": s.detection.y2,
            "score": s.detection.score,
            "detector": s.detection.detector,
        }
        for s in sightings
    ]
    observed = set(
        insert_ignoring_duplicates(
            session,
            Observation.__table__,  # type: ignore[arg-type]
            observations,
            key="sighting_id",
        )
    )
    best: dict[str, float] = {}
    for s in sightings:
        best[s.sighting_id] = max(best.get(s.sighting_id, 0.0), s.detection.score)
    # A known sighting seen in a new frame: keep its best score.
    for sighting_id in observed - new_ids:
        session.execute(
            update(Sighting)
            .where(Sighting.id == sighting_id, Sighting.score < best[sighting_id])
            .values(score=best[sighting_id], updated_at=now)
        )
    changed = new_ids | observed
    return Ingested(
        changed=list(dict.fromkeys(s.sighting_id for s in sightings if s.sighting_id in changed)),
        new={r["id"]: Sighting(**r) for r in unique if r["id"] in new_ids},
    )


def apply_updates(session: Session, updates: Sequence[protocol.SightingUpdate]) -> list[str]:
    """A raised sighting's newer state (position, observation count, best score). An update that
    is older than what is stored (fewer observations: a resend) changes nothing. Returns the ids
    that changed; unknown ids are ignored (the sighting is sent before its updates)."""
    changed: list[str] = []
    now = utcnow()
    for u in updates:
        p = u.position
        result = session.execute(
            update(Sighting)
            .where(
                Sighting.id == u.sighting_id,
                func.coalesce(Sighting.observations, 1) < u.observations,
            )
            .values(
                north_m=p.north_m,
                east_m=p.east_m,
                lat_deg=p.lat_deg,
                lon_deg=p.lon_deg,
                uncertainty_m=p.radius_m / CHI2_95_2D_SQRT,
                position_relative=p.relative,
                observations=u.observations,
                score=func.max(Sighting.score, u.best_score)
                if session.bind is not None and session.bind.dialect.name == "sqlite"
                else func.greatest(Sighting.score, u.best_score),
                updated_at=now,
            )
        )
        if result.rowcount:  # type: ignore[attr-defined]
            changed.append(u.sighting_id)
    return list(dict.fromkeys(changed))


def attach_snapshots(session: Session, snapshots: Mapping[str, bytes]) -> set[str]:
    """Stores each sighting's JPEG; returns the ids that got one. A snapshot of an unknown
    sighting (it came first, or was never sent) is left out. One statement for the lot."""
    if not snapshots:
        return set()
    known = set(session.scalars(select(Sighting.id).where(Sighting.id.in_(snapshots))))
    rows = [{"b_id": i, "b_jpeg": jpeg} for i, jpeg in snapshots.items() if i in known]
    if rows:
        table = Sighting.__table__
        session.execute(
            update(table)  # type: ignore[arg-type]
            .where(table.c.id == bindparam("b_id"))
            .values(snapshot=bindparam("b_jpeg"), has_snapshot=True, updated_at=utcnow()),
            rows,
        )
    return known


def to_out(row: Sighting) -> SightingOut:
    located = row.lat_deg is not None or row.north_m is not None
    return SightingOut(
        id=row.id,
        drone_id=row.drone_id,
        flight_id=row.flight_id,
        frame_id=row.frame_id,
        time=row.time,
        box=Box(x1=row.x1, y1=row.y1, x2=row.x2, y2=row.y2),
        score=row.score,
        detector=row.detector,
        has_snapshot=row.has_snapshot,
        position=EstimatedPosition(
            lat_deg=row.lat_deg,
            lon_deg=row.lon_deg,
            north_m=row.north_m,
            east_m=row.east_m,
            uncertainty_m=row.uncertainty_m,
            radius_m=row.uncertainty_m * CHI2_95_2D_SQRT if row.uncertainty_m is not None else None,
            observations=row.observations or 1,
            relative=row.position_relative if row.position_relative is not None else row.lat_deg is None,
        )
        if located
        else None,
        drone_alt_m=row.drone_alt_m,
        status=row.status,  # type: ignore[arg-type]
        reviewer=row.reviewer,
        note=row.note,
        reviewed_at=row.reviewed_at,
        created_at=row.created_at,
        updated_at=row.updated_at,
    )


def get(session: Session, sighting_id: str) -> Sighting:
    row = session.get(Sighting, sighting_id)
    if row is None:
        raise NotFoundError(f"no sighting {sighting_id!r}")
    return row


def get_many(session: Session, ids: Sequence[str]) -> list[Sighting]:
    rows = {r.id: r for r in session.scalars(select(Sighting).where(Sighting.id.in_(ids)))}
    return [rows[i] for i in ids if i in rows]


def snapshot(session: Session, sighting_id: str) -> bytes:
    row = session.scalars(
        select(Sighting).where(Sighting.id == sighting_id).options(undefer(Sighting.snapshot))
    ).first()
    if row is None:
        raise NotFoundError(f"no sighting {sighting_id!r}")
    if row.snapshot is None:
        raise NotFoundError(f"sighting {sighting_id!r} has no snapshot (yet)")
    return row.snapshot


def filtered(query: Select[tuple[Sighting]], f: SightingFilter) -> Select[tuple[Sighting]]:
    if f.flight is not None:
        query = query.where(Sighting.flight_id == f.flight)
    if f.drone is not None:
        query = query.where(Sighting.drone_id == f.drone)
    if f.status:
        query = query.where(Sighting.status.in_(f.status))
    if f.min_score is not None:
        query = query.where(Sighting.score >= f.min_score)
    if f.since is not None:
        query = query.where(Sighting.time >= f.since)
    if f.until is not None:
        query = query.where(Sighting.time <= f.until)
    if f.bbox is not None:
        min_lon, min_lat, max_lon, max_lat = f.bbox
        query = query.where(
            Sighting.lat_deg.between(min_lat, max_lat), Sighting.lon_deg.between(min_lon, max_lon)
        )
    return query


_ORDER: dict[str, tuple[ColumnElement[Any], ColumnElement[Any]]] = {
    "time": (Sighting.time.asc(), Sighting.id.asc()),
    "-time": (Sighting.time.desc(), Sighting.id.desc()),
    "score": (Sighting.score.asc(), Sighting.id.asc()),
    "-score": (Sighting.score.desc(), Sighting.id.desc()),
}


def search(
    session: Session, f: SightingFilter, sort: SortKey, limit: int | None, offset: int = 0
) -> tuple[list[Sighting], int]:
    query = filtered(select(Sighting), f)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    query = query.order_by(*_ORDER[sort]).offset(offset)
    if limit is not None:
        query = query.limit(limit)
    return list(session.scalars(query)), total


def review(session: Session, sighting_id: str, change: SightingReview, reviewer: str) -> Sighting:
    row = get(session, sighting_id)
    now = utcnow()
    if change.status is not None:
        row.status = change.status
    if change.note is not None:
        row.note = change.note
    row.reviewer = reviewer
    row.reviewed_at = now
    row.updated_at = now
    session.flush()
    return row


def count_for_flight(session: Session, flight_id: int) -> int:
    return session.scalar(select(func.count()).where(Sighting.flight_id == flight_id)) or 0
