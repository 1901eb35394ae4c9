from __future__ import annotations

from datetime import datetime

from sqlalchemy import BigInteger, Boolean, Float, ForeignKey, Index, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from backend.models.base import Base, UtcDateTime, utcnow

# SQLite only auto-increments a column declared exactly INTEGER PRIMARY KEY.
BigId = BigInteger().with_variant(Integer(), "sqlite")


class Flight(Base):
    """From arming to disarming (or to the link-loss timeout) of one drone."""

    __tablename__ = "flights"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    drone_id: Mapped[int] = mapped_column(ForeignKey("drones.id"), index=True)
    started_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow, index=True)
    ended_at: Mapped[datetime | None] = mapped_column(UtcDateTime)
    end_reason: Mapped[str | None] = mapped_column(String(32), doc="disarm, link_lost or shutdown")
    tlog_name: Mapped[str | None] = mapped_column(String(255), doc="file name under the flight log folder")


class TelemetrySample(Base):
    """Downsampled telemetry of a drone: what the flight track and the telemetry export show."""

    __tablename__ = "telemetry_samples"
    __table_args__ = (
        Index("ix_telemetry_samples_drone_time", "drone_id", "time"),
        Index("ix_telemetry_samples_flight_time", "flight_id", "time"),
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    drone_id: Mapped[int] = mapped_column(ForeignKey("drones.id"))
    flight_id: Mapped[int | None] = mapped_column(ForeignKey("flights.id", ondelete="CASCADE"))
    time: Mapped[datetime] = mapped_column(UtcDateTime)
    armed: Mapped[bool] = mapped_column(Boolean, default=False)
    lat_deg: Mapped[float | None] = mapped_column(Float)
    lon_deg: Mapped[float | None] = mapped_column(Float)
    alt_m: Mapped[float | None] = mapped_column(Float, doc="above mean sea level")
    relative_alt_m: Mapped[float | None] = mapped_column(Float, doc="above the launch point")
    roll_deg: Mapped[float | None] = mapped_column(Float)
    pitch_deg: Mapped[float | None] = mapped_column(Float)
    yaw_deg: Mapped[float | None] = mapped_column(Float)
    distance_m: Mapped[float | None] = mapped_column(Float, doc="downward rangefinder")
    voltage_v: Mapped[float | None] = mapped_column(Float)
    battery_pct: Mapped[float | None] = mapped_column(Float)


class Event(Base):
    """Something an operator must be able to look back on: arming, failsafes, link loss."""

    __tablename__ = "events"

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    time: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow, index=True)
    drone_id: Mapped[int | None] = mapped_column(ForeignKey("drones.id"), index=True)
    flight_id: Mapped[int | None] = mapped_column(ForeignKey("flights.id", ondelete="SET NULL"), index=True)
    kind: Mapped[str] = mapped_column(String(32))
    severity: Mapped[str] = mapped_column(String(16), default="info")
    message: Mapped[str] = mapped_column(Text, default="")
