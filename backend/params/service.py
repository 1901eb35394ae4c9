"""Parameter-change records, in one place."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.drones import service as drones_service
from backend.models import ParamChange
from backend.params.bridge import SetResult


def record(
    session: Session, drone_id: int, name: str, requested: float, result: SetResult, operator: str
) -> ParamChange:
    drones_service.ensure(session, drone_id)
    change = ParamChange(
        drone_id=drone_id,
        name=name,
        old_value=result.old_value,
        requested_value=requested,
        value=result.value,
        outcome=result.outcome,
        reason=result.reason,
        operator=operator,
    )
    session.add(change)
    session.flush()
    return change


def history(session: Session, drone_id: int, limit: int) -> Sequence[ParamChange]:
    query = select(ParamChange).where(ParamChange.drone_id == drone_id)
    return list(session.scalars(query.order_by(ParamChange.time.desc(), ParamChange.id.desc()).limit(limit)))
