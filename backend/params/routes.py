"""The gains bridge: read and change a drone's parameters, arm, disarm, run a step test."""

from __future__ import annotations

import asyncio
from typing import Annotated

from fastapi import APIRouter, Path, Query

from backend.auth.deps import CurrentOperator, EngineerDep
from backend.db import transaction
from backend.deps import DroneId, SessionDep, StationDep
from backend.errors import DroneTimeoutError, NotFoundError, RefusedError
from backend.flights import service as flights_service
from backend.flights.schemas import EventOut
from backend.ingest.mavlink_listener import mavlink
from backend.params import service
from backend.params.bridge import CommandResult
from backend.params.schemas import (
    PARAM_NAME_PATTERN,
    CommandOut,
    ParamChangeOut,
    ParamOut,
    ParamSet,
    StepTest,
)
from backend.station import GroundStation
from drone_agent.link.commands import CMD_STEP_TEST, STEP_AXES

router = APIRouter(prefix="/api/drones/{drone_id}", tags=["gains and commands"])

# The agent's step test (drone_agent.link.commands): COMMAND_LONG MAV_CMD_USER_1 with param1 = axis
# (0 roll, 1 pitch, 2 yaw, 3 alt) and param2 = size (deg, deg, deg/s, m); the agent's table of
# axes is the one used here.
MAV_CMD_STEP_TEST = CMD_STEP_TEST
AXES = {name: i for i, name in enumerate(STEP_AXES)}

ParamName = Annotated[str, Path(pattern=PARAM_NAME_PATTERN, description="MAVLink param id, e.g. RLL_RATE_P")]


def _known(station: GroundStation, drone_id: int) -> None:
    if station.registry.live(drone_id) is None:
        raise NotFoundError(f"no drone with system id {drone_id} has been heard")


@router.get("/params", response_model=list[ParamOut])
async def list_params(drone_id: DroneId, station: StationDep, _who: CurrentOperator) -> list[ParamOut]:
    """Every parameter, read from the drone (PARAM_REQUEST_LIST) unless already complete here."""
    _known(station, drone_id)
    values = await station.bridge.fetch_all(drone_id)
    if values is None:
        raise DroneTimeoutError(f"drone {drone_id} did not send its parameters")
    return [ParamOut(name=p.name, value=p.value, type=p.type, index=p.index) for p in values]


@router.put("/params/{name}", response_model=ParamChangeOut)
async def set_param(
    drone_id: DroneId, name: ParamName, body: ParamSet, station: StationDep, who: EngineerDep
) -> ParamChangeOut:
    """PARAM_SET, resent on silence. 200: the acknowledged value; 422: refused, with the drone's reason;
    504: no answer. Every attempt is recorded."""
    _known(station, drone_id)
    result = await station.bridge.set(drone_id, name, body.value)

    def store() -> ParamChangeOut:
        with transaction(station.sessions) as session:
            return ParamChangeOut.model_validate(
                service.record(session, drone_id, name, body.value, result, who.username)
            )

    change = await asyncio.to_thread(store)
    station.hub.publish_json({"type": "param", "data": change.model_dump(mode="json")})
    if result.outcome == "refused":
        raise RefusedError(f"drone {drone_id} refused {name} = {body.value:g}: {result.reason}")
    if result.outcome == "timeout":
        raise DroneTimeoutError(f"drone {drone_id} did not answer the change of {name}")
    return change


@router.get("/param-changes", response_model=list[ParamChangeOut])
def param_changes(
    drone_id: DroneId,
    session: SessionDep,
    _who: CurrentOperator,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 200,
) -> list[ParamChangeOut]:
    """Newest first: who changed what, from what to what, and what the drone said."""
    return [ParamChangeOut.model_validate(c) for c in service.history(session, drone_id, limit)]


async def _command(
    station: GroundStation, drone_id: int, name: str, command: int, params: tuple[float, ...], who: str
) -> CommandResult:
    _known(station, drone_id)
    result = await station.bridge.command(drone_id, command, params)
    text = {
        "accepted": f"{name} accepted (by {who})",
        "refused": f"{name} refused: {result.reason} (asked by {who})",
        "timeout": f"{name}: no answer (asked by {who})",
    }[result.outcome]

    def store() -> EventOut:
        with transaction(station.sessions) as session:
            event = flights_service.add_event(
                session,
                "command",
                text,
                drone_id=drone_id,
                flight_id=station.recorder.flight_of(drone_id),
                severity="info" if result.outcome == "accepted" else "warning",
            )
            return EventOut.model_validate(event)

    event = await asyncio.to_thread(store)
    station.hub.publish_json({"type": "event", "data": event.model_dump(mode="json")})
    if result.outcome == "refused":
        raise RefusedError(f"drone {drone_id} refused {name}: {result.reason}")
    if result.outcome == "timeout":
        raise DroneTimeoutError(f"drone {drone_id} did not answer {name}")
    return result


@router.post("/commands/arm", response_model=CommandOut)
async def arm(drone_id: DroneId, station: StationDep, who: EngineerDep) -> CommandOut:
    await _command(station, drone_id, "arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), who.username)
    return CommandOut(command="arm", result="accepted")


@router.post("/commands/disarm", response_model=CommandOut)
async def disarm(drone_id: DroneId, station: StationDep, who: EngineerDep) -> CommandOut:
    await _command(station, drone_id, "disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,), who.username)
    return CommandOut(command="disarm", result="accepted")


@router.post("/commands/step-test", response_model=CommandOut)
async def step_test(drone_id: DroneId, body: StepTest, station: StationDep, who: EngineerDep) -> CommandOut:
    params = (float(AXES[body.axis]), body.value)
    await _command(station, drone_id, "step test", MAV_CMD_STEP_TEST, params, who.username)
    return CommandOut(command="step-test", result="accepted")
