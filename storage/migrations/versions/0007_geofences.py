"""Geofences: a map's site fence, and the fence each plan was made inside (GeoJSON in the map frame)

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-24 16:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("maps") as batch:
        batch.add_column(sa.Column("fence", sa.JSON(), nullable=True))
    with op.batch_alter_table("plans") as batch:
        batch.add_column(sa.Column("fence", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("plans") as batch:
        batch.drop_column("fence")
    with op.batch_alter_table("maps") as batch:
        batch.drop_column("fence")
