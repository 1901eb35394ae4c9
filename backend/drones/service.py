"""Drone queries, in one place."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.models import Drone
from backend.models.base import utcnow


def record_seen(session: Session, system_id: int) -> Drone:
    drone = session.get(Drone, system_id)
    now = utcnow()
    if drone is None:
        drone = Drone(id=system_id, name=f"drone {system_id}", first_seen=now, last_seen=now)
        session.add(drone)
    else:
        drone.last_seen = now
    return drone


def list_known(session: Session) -> list[Drone]:
    return list(session.scalars(select(Drone).order_by(Drone.id)))
