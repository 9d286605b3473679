"""Routes of a plan in a table of their own, so that a new start appends a row instead of rewriting the plan

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14 02:40:00
"""

from __future__ import annotations

import json
from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "plan_routes",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("plan_id", sa.Integer(), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("start", sa.JSON(), nullable=False),
        sa.Column("route", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["plan_id"], ["plans.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("plan_routes", schema=None) as batch_op:
        batch_op.create_index("ix_plan_routes_plan_index", ["plan_id", "index"], unique=True)
    connection = op.get_bind()
    plans = sa.table("plans", sa.column("id", sa.Integer), sa.column("routes", sa.JSON))
    routes = sa.table(
        "plan_routes",
        sa.column("plan_id", sa.Integer),
        sa.column("index", sa.Integer),
        sa.column("start", sa.JSON),
        sa.column("route", sa.JSON),
        sa.column("created_at", sa.DateTime(timezone=True)),
    )
    now = datetime.now(UTC)
    for plan_id, stored in connection.execute(sa.select(plans.c.id, plans.c.routes)):
        items = json.loads(stored) if isinstance(stored, str) else (stored or [])
        rows = [
            {"plan_id": plan_id, "index": k, "start": r["start"], "route": r, "created_at": now}
            for k, r in enumerate(items)
        ]
        if rows:
            connection.execute(routes.insert(), rows)
    with op.batch_alter_table("plans", schema=None) as batch_op:
        batch_op.drop_column("routes")


def downgrade() -> None:
    with op.batch_alter_table("plans", schema=None) as batch_op:
        batch_op.add_column(sa.Column("routes", sa.JSON(), nullable=False, server_default="[]"))
    connection = op.get_bind()
    routes = sa.table(
        "plan_routes", sa.column("plan_id", sa.Integer), sa.column("index", sa.Integer), sa.column("route", sa.JSON)
    )
    plans = sa.table("plans", sa.column("id", sa.Integer), sa.column("routes", sa.JSON))
    collected: dict[int, list] = {}
    for plan_id, _, route in connection.execute(
        sa.select(routes.c.plan_id, routes.c.index, routes.c.route).order_by(routes.c.plan_id, routes.c.index)
    ):
        collected.setdefault(plan_id, []).append(json.loads(route) if isinstance(route, str) else route)
    for plan_id, items in collected.items():
        connection.execute(plans.update().where(plans.c.id == plan_id).values(routes=items))
    with op.batch_alter_table("plan_routes", schema=None) as batch_op:
        batch_op.drop_index("ix_plan_routes_plan_index")
    op.drop_table("plan_routes")
