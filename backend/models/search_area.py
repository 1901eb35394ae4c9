from __future__ import annotations

from datetime import datetime

from sqlalchemy import CheckConstraint, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from backend.models.base import Base, UtcDateTime, utcnow


class SearchArea(Base):
    """The polygon to be searched; coverage is reported as a share of it. One current area (id 1)."""

    __tablename__ = "search_areas"
    __table_args__ = (CheckConstraint("frame IN ('wgs84', 'local')", name="frame"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    name: Mapped[str] = mapped_column(String(128), default="")
    frame: Mapped[str] = mapped_column(String(8), doc="wgs84: [lat, lon] deg; local: [north, east] m")
    polygon: Mapped[str] = mapped_column(Text, doc="JSON list of vertex pairs")
    updated_by: Mapped[str | None] = mapped_column(String(64))
    updated_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow, onupdate=utcnow)
