"""FastAPI dependencies and request parameters, named as types."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from sqlalchemy.orm import Session

from backend.drones.state import DroneRegistry
from backend.station import GroundStation


# Dependencies that only look something up are coroutines: FastAPI runs a plain function in a
# worker thread, and under load each such hop costs milliseconds waiting for the GIL.
async def get_station(request: Request) -> GroundStation:
    station: GroundStation = request.app.state.station
    return station


async def get_registry(request: Request) -> DroneRegistry:
    station: GroundStation = request.app.state.station
    return station.registry


def get_session(request: Request) -> Iterator[Session]:
    """One session per request; it owns the transaction (commit on success, roll back on error)."""
    station: GroundStation = request.app.state.station
    with station.sessions() as session, session.begin():
        yield session


StationDep = Annotated[GroundStation, Depends(get_station)]
RegistryDep = Annotated[DroneRegistry, Depends(get_registry)]
SessionDep = Annotated[Session, Depends(get_session)]

# Ids within what the database stores (MAVLink system ids; 32-bit row ids): a value out of range is
# a 422 for the caller, never a database error (PostgreSQL refuses integers SQLite would take).
ROW_ID_MAX = 2**31 - 1
DroneId = Annotated[int, Path(ge=1, le=255, description="MAVLink system id of the drone")]
FlightId = Annotated[int, Path(ge=1, le=ROW_ID_MAX)]
DroneFilter = Annotated[int | None, Query(ge=1, le=255, description="only this drone")]
FlightFilter = Annotated[int | None, Query(ge=1, le=ROW_ID_MAX, description="only this flight")]
Offset = Annotated[int, Query(ge=0, le=ROW_ID_MAX)]
