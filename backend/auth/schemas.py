from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

Role = Literal["viewer", "operator", "engineer"]
AuthMode = Literal["open-localhost", "accounts"]


class LoginRequest(BaseModel):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=1024)


class OperatorOut(BaseModel):
    username: str
    role: Role


class LoginResponse(BaseModel):
    token: str
    operator: OperatorOut


class SessionInfo(BaseModel):
    """``open-localhost``: no accounts exist and only this machine is served, so anyone may do anything."""

    auth: AuthMode
    operator: OperatorOut | None
