"""The ground station's one settings object."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from pydantic import Field, SecretStr, field_validator

from drone_agent.configfile import LayeredSettings

DEFAULT_DATA_DIR = Path("data")


class GcsSettings(LayeredSettings):
    """``searchlight gcs``: flags, ``SEARCHLIGHT_*`` variables or the ``[gcs]`` table of a TOML file."""

    toml_section: ClassVar[str] = "gcs"

    host: str = Field("127.0.0.1", description="address the web app listens on")
    port: int = Field(8000, ge=1, le=65535, description="HTTP port of the web app")
    data_dir: Path = Field(DEFAULT_DATA_DIR, description="folder for the SQLite database and flight logs")
    database_url: str | None = Field(
        None, description="SQLAlchemy URL; default sqlite:///DATA_DIR/searchlight.sqlite3"
    )
    mavlink: str = Field("udpin:0.0.0.0:14550", description="where MAVLink from the drones arrives")
    link_timeout_s: float = Field(3.0, gt=0, le=60, description="heartbeat age after which a link is lost")
    frontend_dir: Path | None = Field(None, description="serve the browser app from here (default: bundled)")
    live_rate_hz: float = Field(
        10.0, gt=0, le=50, description="drone state pushed to each browser per drone per second (at most)"
    )
    telemetry_sample_interval_s: float = Field(
        0.2, gt=0, le=60, description="one stored telemetry sample per drone per this interval"
    )
    telemetry_retention_days: float = Field(
        30.0, gt=0, description="telemetry samples older than this are deleted (flights and sightings stay)"
    )
    param_timeout_s: float = Field(1.0, gt=0, le=10, description="wait for a drone's answer per attempt")
    param_retries: int = Field(2, ge=0, le=10, description="resends of a parameter or command")
    camera_hfov_deg: float = Field(62.2, gt=1, lt=179, description="horizontal field of view (Pi camera v2)")
    camera_vfov_deg: float = Field(48.8, gt=1, lt=179, description="vertical field of view")
    position_sigma_m: float = Field(
        3.0, ge=0, description="1-sigma horizontal error of the drone's own position (GPS)"
    )
    allowed_origins: list[str] = Field(
        default_factory=list, description="extra browser origins allowed on the WebSockets"
    )
    session_hours: float = Field(12.0, gt=0, le=24 * 30, description="how long a login lasts")
    map_enabled: bool = Field(True, description="serve the detection map (a viser scene) beside the app")
    map_port: int = Field(
        8080, ge=0, le=65535, description="port of the detection map; taken: the next free one; 0: any"
    )
    redis_url: str | None = Field(
        None, description="Redis for live events shared by several instances (redis://HOST:6379/0)"
    )
    agent_token: SecretStr | None = Field(
        None,
        min_length=16,
        description="secret every drone agent presents on /ws/agent; unset: agents on this machine only",
    )
    instance_id: str | None = Field(
        None,
        max_length=64,
        pattern=r"^[A-Za-z0-9_.-]+$",
        description="name of this instance in shared live events (default: random)",
    )

    @field_validator("mavlink")
    @classmethod
    def _udp_only(cls, value: str) -> str:
        if not value.startswith(("udpin:", "udp:")):
            raise ValueError("the ground station listens for MAVLink: use udpin:HOST:PORT")
        return value

    @property
    def flight_log_dir(self) -> Path:
        """Raw MAVLink of each flight (``.tlog``), kept beside the SQLite database."""
        return self.data_dir / "flights"

    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'searchlight.sqlite3').as_posix()}"
