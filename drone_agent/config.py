"""The agent's typed, bounded settings: units and ranges live here, in one place."""

from __future__ import annotations

from pathlib import Path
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
    attitude_hz: float = Field(
        25.0, gt=0, le=100, description="ATTITUDE stream rate until the SR_ATT_HZ parameter is set"
    )
    data_dir: Path = Field(
        Path("data/agent"), description="where the agent keeps parameters and its sighting spool"
    )
    params_file: Path | None = Field(None, description="parameter file (default: DATA_DIR/params.json)")
    signing_key_file: Path | None = Field(
        None,
        description="MAVLink 2 signing key (32 raw bytes or 64 hex characters); unsigned commands refused",
    )
    tlog: Path | None = Field(None, description="record the MAVLink link to this .tlog file")
    sim_autopilot: bool = Field(
        True, description="in the simulator, arm and fly a gentle pattern on its own (off: wait for commands)"
    )
    sim_home_lat_deg: float = Field(47.3977, ge=-90, le=90, description="simulated launch point latitude")
    sim_home_lon_deg: float = Field(8.5456, ge=-180, le=180, description="simulated launch point longitude")
    sim_home_alt_m: float = Field(
        488.0, ge=-500, le=9000, description="simulated launch point altitude (MSL)"
    )
    frame_hz: float = Field(5.0, gt=0, le=30, description="frames streamed to the GCS per second (at most)")
    frame_buffer: int = Field(4, ge=1, le=64, description="frames held for a slow link before old ones drop")
    spool_max_mb: float = Field(64.0, gt=0, le=100_000, description="disk the sighting spool may use")

    @field_validator("mavlink")
    @classmethod
    def _known_transport(cls, value: str) -> str:
        if not value.startswith(MAVLINK_SCHEMES):
            raise ValueError(f"unknown MAVLink connection {value!r}; use udpout:HOST:PORT or udpin:HOST:PORT")
        return value
