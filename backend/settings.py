"""The ground station's one settings object."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from pydantic import Field, field_validator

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

    @field_validator("mavlink")
    @classmethod
    def _udp_only(cls, value: str) -> str:
        if not value.startswith(("udpin:", "udp:")):
            raise ValueError("the ground station listens for MAVLink: use udpin:HOST:PORT")
        return value

    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'searchlight.sqlite3').as_posix()}"
