from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

PARAM_NAME_PATTERN = r"^[A-Za-z0-9_]{1,16}$"


class ParamOut(BaseModel):
    name: str
    value: float
    type: int = Field(description="MAV_PARAM_TYPE")
    index: int


class ParamSet(BaseModel):
    model_config = ConfigDict(extra="forbid")

    value: float = Field(allow_inf_nan=False)


class ParamChangeOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    time: datetime
    drone_id: int
    name: str
    old_value: float | None
    requested_value: float
    value: float | None
    outcome: Literal["acknowledged", "refused", "timeout"]
    reason: str | None
    operator: str


class StepTest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    axis: Literal["roll", "pitch", "yaw"] = "roll"
    size_deg: float = Field(10.0, gt=0, le=45, description="size of the attitude step")
    duration_s: float = Field(2.0, gt=0, le=10, description="how long the step is held")


class CommandOut(BaseModel):
    command: Literal["arm", "disarm", "step-test"]
    result: Literal["accepted"]
