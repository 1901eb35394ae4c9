"""The agent's typed, bounded settings: units and ranges live here, in one place."""

from __future__ import annotations

from typing import ClassVar

from pydantic import AnyHttpUrl, Field, field_validator

from drone_agent.configfile import LayeredSettings

MAVLINK_SCHEMES = ("udpout:", "udpin:", "udp:", "tcp:", "tcpin:", "/dev/", "COM")


class AgentSettings(LayeredSettings):
    """``searchlight agent``: flags, ``SEARCHLIGHT_*`` variables or the ``[agent]`` table of a TOML file."""

    toml_section: ClassVar[str] = "agent"

    system_id: int = Field(1, ge=1, le=250, description="MAVLink system id of this drone")
    mavlink: str = Field(
        "udpout:127.0.0.1:14550",
        description="pymavlink connection string: udpout:HOST:PORT sends to the GCS, udpin:HOST:PORT listens",
    )
    gcs: AnyHttpUrl | None = Field(None, description="ground station URL for the frame/detection stream")
    sim: bool = Field(False, description="run against the built-in quadcopter simulator instead of hardware")
    seed: int = Field(1, description="simulator seed (deterministic runs)")
    heartbeat_hz: float = Field(1.0, gt=0, le=10, description="HEARTBEAT rate")
    attitude_hz: float = Field(25.0, gt=0, le=100, description="ATTITUDE stream rate")

    @field_validator("mavlink")
    @classmethod
    def _known_transport(cls, value: str) -> str:
        if not value.startswith(MAVLINK_SCHEMES):
            raise ValueError(f"unknown MAVLink connection {value!r}; use udpout:HOST:PORT or udpin:HOST:PORT")
        return value
