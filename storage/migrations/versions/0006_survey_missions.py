"""Survey missions: a mission kind (team or survey), the map a mission flies over, a survey's area and
pattern, and the map its scan became; a survey has no plan

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-24 04:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("missions") as batch:
        batch.add_column(sa.Column("kind", sa.String(length=16), nullable=False, server_default="team"))
        batch.add_column(sa.Column("map_id", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("survey", sa.JSON(), nullable=True))
        batch.add_column(sa.Column("result_map_id", sa.Integer(), nullable=True))
        batch.alter_column("plan_id", existing_type=sa.Integer(), nullable=True)
        batch.create_foreign_key("fk_missions_map_id_maps", "maps", ["map_id"], ["id"], ondelete="CASCADE")
        batch.create_foreign_key(
            "fk_missions_result_map_id_maps", "maps", ["result_map_id"], ["id"], ondelete="SET NULL"
        )
        batch.create_index("ix_missions_map_id", ["map_id"])
    op.execute("UPDATE missions SET map_id = (SELECT plans.map_id FROM plans WHERE plans.id = missions.plan_id)")


def downgrade() -> None:
    op.execute("DELETE FROM missions WHERE plan_id IS NULL")
    with op.batch_alter_table("missions") as batch:
        batch.drop_index("ix_missions_map_id")
        batch.drop_constraint("fk_missions_result_map_id_maps", type_="foreignkey")
        batch.drop_constraint("fk_missions_map_id_maps", type_="foreignkey")
        batch.alter_column("plan_id", existing_type=sa.Integer(), nullable=False)
        batch.drop_column("result_map_id")
        batch.drop_column("survey")
        batch.drop_column("map_id")
        batch.drop_column("kind")
