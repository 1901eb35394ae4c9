"""SQLAlchemy 2 typed models. Import from here so Alembic sees every table."""

from backend.models.base import Base
from backend.models.drone import Drone

__all__ = ["Base", "Drone"]
