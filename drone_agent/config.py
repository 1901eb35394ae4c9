"""The agent's typed, bounded settings: units and ranges live here, in one place."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar, Literal

from pydantic import AnyHttpUrl, Field, SecretStr, field_validator, model_validator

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
    gcs_token: SecretStr | None = Field(
        None, description="the ground station's agent token (its SEARCHLIGHT_AGENT_TOKEN), sent on the stream"
    )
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
    # The simulated search mission (with --sim).
    sim_mission: bool = Field(
        True, description="in the simulator, fly a lawnmower search with the camera and the detector"
    )
    mission_altitude_m: float = Field(20.0, ge=3.0, le=35.0, description="search height above ground")
    mission_speed_mps: float = Field(3.0, gt=0.0, le=8.0, description="cruise speed along the lanes")
    mission_area_m: tuple[float, float, float, float] = Field(
        (-25.0, 25.0, -20.0, 20.0),
        description="search rectangle: north_min, north_max, east_min, east_max, metres of launch point",
    )
    mission_lane_spacing_m: float | None = Field(
        None, gt=0.0, le=100.0, description="distance between lanes (default: the camera footprint's)"
    )
    mission_min_observations: int = Field(
        2, ge=1, le=20, description="frames a person must be seen in before the sighting is reported"
    )
    mission_high_score: float = Field(
        0.9, ge=0.0, le=1.0, description="one detection at least this sure is reported at once"
    )
    sim_people: int = Field(6, ge=0, le=100, description="people placed at random in the search area")
    sim_people_at: list[tuple[float, float]] = Field(
        default_factory=list, description="people at these (north_m, east_m) instead of at random"
    )
    sim_people_sprite: Literal["astronaut", "camera", "grace_hopper"] | None = Field(
        None, description="the photograph every placed person wears (default: the three in turn)"
    )
    camera_fps: float = Field(4.0, gt=0.0, le=30.0, description="simulated camera frame rate")
    detector: str | None = Field(None, description="person detector (default: the best registered)")
    detector_threshold: float | None = Field(
        None, gt=0.0, lt=1.0, description="detector score threshold (default: the model's operating point)"
    )
    detector_tile_px: int | None = Field(
        None, ge=0, le=1280, description="tiled inference tile side, 0: whole frame (default: the model's)"
    )

    @model_validator(mode="after")
    def _area_increasing(self) -> AgentSettings:
        n0, n1, e0, e1 = self.mission_area_m
        if not (n1 > n0 and e1 > e0):
            raise ValueError("mission_area_m: north_max must exceed north_min and east_max east_min")
        return self

    @field_validator("mavlink")
    @classmethod
    def _known_transport(cls, value: str) -> str:
        if not value.startswith(MAVLINK_SCHEMES):
            raise ValueError(f"unknown MAVLink connection {value!r}; use udpout:HOST:PORT or udpin:HOST:PORT")
        return value
