"""Flights left open: a starting instance ends only those nobody is recording (behind several
instances another one may be mid-flight), and a drone that arms again ends its own old one."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy.orm import Session

from backend.drones import service as drones_service
from backend.flights import service
from backend.models import Flight, TelemetrySample
from backend.models.base import utcnow


def _flight_with_sample(session: Session, drone_id: int, age_s: float) -> Flight:
    drones_service.ensure(session, drone_id)
    now = utcnow()
    flight = Flight(drone_id=drone_id, started_at=now - timedelta(seconds=age_s + 600))
    session.add(flight)
    session.flush()
    session.add(TelemetrySample(drone_id=drone_id, flight_id=flight.id, time=now - timedelta(seconds=age_s)))
    session.flush()
    return flight


def test_only_idle_flights_are_closed_at_start(session: Session) -> None:
    live = _flight_with_sample(session, 1, age_s=2.0)
    abandoned = _flight_with_sample(session, 2, age_s=3600.0)
    assert service.close_unfinished(session, "restart", idle_s=60.0) == 1
    assert live.ended_at is None
    assert abandoned.end_reason == "restart"
    assert abandoned.ended_at is not None and abandoned.ended_at < utcnow() - timedelta(seconds=3000)


def test_arming_again_ends_the_drones_old_flight(session: Session) -> None:
    old = _flight_with_sample(session, 3, age_s=5.0)
    other = _flight_with_sample(session, 4, age_s=5.0)
    new = service.open_flight(session, 3, utcnow())
    assert old.end_reason == "restart" and old.ended_at is not None
    assert new.ended_at is None and other.ended_at is None
