"""sighting positions fused by the agent, search area

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-12
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

from backend.models.base import UtcDateTime

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("sightings") as batch:
        batch.add_column(sa.Column("observations", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("position_relative", sa.Boolean(), nullable=True))
    op.create_table(
        "search_areas",
        sa.Column("id", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("name", sa.String(length=128), nullable=False),
        sa.Column("frame", sa.String(length=8), nullable=False),
        sa.Column("polygon", sa.Text(), nullable=False),
        sa.Column("updated_by", sa.String(length=64), nullable=True),
        sa.Column("updated_at", UtcDateTime(), nullable=False),
        sa.CheckConstraint("frame IN ('wgs84', 'local')", name=op.f("ck_search_areas_frame")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_search_areas")),
    )


def downgrade() -> None:
    op.drop_table("search_areas")
    with op.batch_alter_table("sightings") as batch:
        batch.drop_column("position_relative")
        batch.drop_column("observations")
