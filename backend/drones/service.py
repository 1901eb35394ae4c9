"""Drone queries, in one place."""

from __future__ import annotations

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from backend.db import insert_ignoring_duplicates
from backend.models import Drone
from backend.models.base import utcnow


def record_seen(session: Session, system_id: int) -> None:
    ensure(session, system_id)
    session.execute(update(Drone).where(Drone.id == system_id).values(last_seen=utcnow()))


def list_known(session: Session) -> list[Drone]:
    return list(session.scalars(select(Drone).order_by(Drone.id)))


def ensure(session: Session, *system_ids: int) -> None:
    """Make sure each drone has a row, whichever writer (MAVLink or agent stream) hears it first;
    one statement for them all."""
    now = utcnow()
    insert_ignoring_duplicates(
        session,
        Drone.__table__,  # type: ignore[arg-type]
        [{"id": i, "name": f"drone {i}", "first_seen": now, "last_seen": now} for i in sorted({*system_ids})],
    )
