"""FastAPI dependencies, named as types."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from backend.drones.state import DroneRegistry
from backend.station import GroundStation


def get_station(request: Request) -> GroundStation:
    station: GroundStation = request.app.state.station
    return station


def get_registry(request: Request) -> DroneRegistry:
    return get_station(request).registry


def get_session(request: Request) -> Iterator[Session]:
    """One session per request; it owns the transaction (commit on success, roll back on error)."""
    with get_station(request).sessions() as session, session.begin():
        yield session


StationDep = Annotated[GroundStation, Depends(get_station)]
RegistryDep = Annotated[DroneRegistry, Depends(get_registry)]
SessionDep = Annotated[Session, Depends(get_session)]
