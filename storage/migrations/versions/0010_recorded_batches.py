"""Recorded batches: each transaction of a mission's recorder counts itself on the mission row, so a write
retried after a lost connection is not written twice

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-25 04:30:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("missions") as batch:
        batch.add_column(sa.Column("recorded_batches", sa.Integer(), nullable=False, server_default="0"))


def downgrade() -> None:
    with op.batch_alter_table("missions") as batch:
        batch.drop_column("recorded_batches")
