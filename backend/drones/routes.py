from __future__ import annotations

from fastapi import APIRouter

from backend.auth.deps import CurrentOperator
from backend.deps import DroneId, RegistryDep
from backend.drones.schemas import DroneLive
from backend.errors import NotFoundError

router = APIRouter(prefix="/api/drones", tags=["drones"])


@router.get("", response_model=list[DroneLive])
async def list_drones(registry: RegistryDep, _who: CurrentOperator) -> list[DroneLive]:
    """Every drone heard since the ground station started, with its live state."""
    return registry.all_live()


@router.get("/{drone_id}", response_model=DroneLive)
async def get_drone(drone_id: DroneId, registry: RegistryDep, _who: CurrentOperator) -> DroneLive:
    live = registry.live(drone_id)
    if live is None:
        raise NotFoundError(f"no drone with system id {drone_id} has been heard")
    return live
