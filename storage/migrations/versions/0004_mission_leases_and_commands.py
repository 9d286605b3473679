"""Several server processes: mission leases (owner heartbeat, phase, awaiting operator), forwarded operator
commands and the shared selection of the 3-D view

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-14 05:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("missions") as batch:
        batch.add_column(sa.Column("owner_seen_at", sa.DateTime(timezone=True), nullable=True))
        batch.add_column(sa.Column("phase", sa.String(length=32), nullable=True))
        batch.add_column(sa.Column("awaiting_operator", sa.Boolean(), nullable=False, server_default=sa.false()))
    op.create_table(
        "mission_commands",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("mission_id", sa.Integer(), nullable=False),
        sa.Column("action", sa.String(length=24), nullable=False),
        sa.Column("params", sa.JSON(), nullable=False),
        sa.Column("state", sa.String(length=10), nullable=False),
        sa.Column("result", sa.JSON(), nullable=True),
        sa.Column("requested_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("handled_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("handled_by", sa.String(length=100), nullable=True),
        sa.ForeignKeyConstraint(["mission_id"], ["missions.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_mission_commands_state_mission", "mission_commands", ["state", "mission_id"])
    op.create_table(
        "viewer_selection",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("updated_by", sa.String(length=100), nullable=False),
        sa.Column("map_id", sa.Integer(), nullable=True),
        sa.Column("plan_id", sa.Integer(), nullable=True),
        sa.Column("mission_id", sa.Integer(), nullable=True),
        sa.Column("follow_missions", sa.Boolean(), nullable=False),
        sa.Column("layers", sa.JSON(), nullable=False),
        sa.Column("pick_target", sa.String(length=16), nullable=True),
        sa.Column("last_pick", sa.JSON(), nullable=True),
        sa.Column("pick_seq", sa.Integer(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )


def downgrade() -> None:
    op.drop_table("viewer_selection")
    op.drop_index("ix_mission_commands_state_mission", table_name="mission_commands")
    op.drop_table("mission_commands")
    with op.batch_alter_table("missions") as batch:
        batch.drop_column("awaiting_operator")
        batch.drop_column("phase")
        batch.drop_column("owner_seen_at")
