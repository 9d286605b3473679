"""Schema by migration on SQLite and PostgreSQL: upgrade from empty, models match, WAL, foreign keys, cascades."""

from __future__ import annotations

import json

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import delete, func, inspect, select, text
from sqlalchemy.exc import IntegrityError

from storage.db import MIGRATIONS, downgrade, make_engine, migrate, transaction
from storage.models import (
    Base,
    DockingAttemptRecord,
    EventRecord,
    Intervention,
    MapRecord,
    MissionMetrics,
    MissionRecord,
    PlanRecord,
    SegmentExecution,
    TelemetrySample,
)

MISSION_TABLES = (SegmentExecution, EventRecord, TelemetrySample, Intervention, DockingAttemptRecord, MissionMetrics)


def alembic_config(connection) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.attributes["connection"] = connection
    return config


def head_revision() -> str:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    return ScriptDirectory.from_config(config).get_current_head()


def user_tables(engine) -> set[str]:
    return set(inspect(engine).get_table_names()) - {"alembic_version"}


def test_upgrade_from_empty_creates_every_table_at_head(empty_database_url):
    engine = make_engine(empty_database_url)
    try:
        assert user_tables(engine) == set()
        migrate(engine)
        migrate(engine)  # a second start-up finds nothing to do
        assert user_tables(engine) == set(Base.metadata.tables)
        with engine.connect() as connection:
            assert MigrationContext.configure(connection).get_current_revision() == head_revision()
    finally:
        engine.dispose()


def test_models_match_the_migrated_schema(db_engine):
    """What autogenerate would write for a new migration is nothing: models.py and the migrations agree."""
    with db_engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        assert compare_metadata(context, Base.metadata) == []


def test_downgrade_to_base_and_upgrade_again(db_engine):
    with db_engine.begin() as connection:
        command.downgrade(alembic_config(connection), "base")
    assert user_tables(db_engine) == set()
    migrate(db_engine)
    assert user_tables(db_engine) == set(Base.metadata.tables)


@pytest.mark.parametrize("empty_database_url", ["sqlite"], indirect=True)
def test_sqlite_file_is_wal_with_foreign_keys(db_engine):
    with db_engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert connection.execute(text("PRAGMA busy_timeout")).scalar() == 30_000


def add_mission_with_rows(session, add_mission) -> MissionRecord:
    mission = add_mission(session)
    mid = mission.id
    session.add_all(
        [
            SegmentExecution(mission_id=mid, index=0, kind="drive", state="succeeded", started_t_s=0.0),
            EventRecord(mission_id=mid, t_s=0.0, kind="segment_started"),
            TelemetrySample(
                mission_id=mid,
                t_s=0.0,
                module="scout",
                x_m=0.0,
                y_m=0.0,
                z_m=0.0,
                yaw_deg=0.0,
                mode="landed",
                battery_fraction=1.0,
                energy_used_wh=0.0,
            ),
            Intervention(mission_id=mid, started_t_s=0.0, reason="r", operator="o"),
            DockingAttemptRecord(
                mission_id=mid,
                segment_index=1,
                attempt=1,
                t_s=1.0,
                touchdown_error_m=0.1,
                locks_engaged=[True] * 4,
                success=True,
            ),
            MissionMetrics(mission_id=mid, metrics={}),
        ]
    )
    session.flush()
    return mission


def counts(session, mission_id: int) -> list[int]:
    return [
        session.scalar(select(func.count()).select_from(model).where(model.mission_id == mission_id))
        for model in MISSION_TABLES
    ]


def test_deleting_a_mission_cascades_in_the_database(db_session_factory, add_mission):
    with transaction(db_session_factory) as session:
        keep = add_mission_with_rows(session, add_mission).id
        gone = add_mission_with_rows(session, add_mission).id
    with transaction(db_session_factory) as session:
        session.execute(delete(MissionRecord).where(MissionRecord.id == gone))  # SQL, no ORM cascade
    with db_session_factory() as session:
        assert counts(session, gone) == [0] * len(MISSION_TABLES)
        assert counts(session, keep) == [1] * len(MISSION_TABLES)


def test_deleting_a_map_removes_its_plans_missions_and_their_rows(db_session_factory, add_mission):
    with transaction(db_session_factory) as session:
        mission = add_mission_with_rows(session, add_mission)
        map_id, plan_id, mission_id = mission.plan.map_id, mission.plan_id, mission.id
    with transaction(db_session_factory) as session:
        session.delete(session.get_one(MapRecord, map_id))
    with db_session_factory() as session:
        assert session.get(PlanRecord, plan_id) is None
        assert session.get(MissionRecord, mission_id) is None
        assert counts(session, mission_id) == [0] * len(MISSION_TABLES)


def test_foreign_keys_are_enforced(db_session_factory):
    with pytest.raises(IntegrityError), transaction(db_session_factory) as session:
        session.add(EventRecord(mission_id=12345, t_s=0.0, kind="hold"))


def test_0002_moves_each_plans_routes_into_rows_and_back(empty_database_url):
    engine = make_engine(empty_database_url)
    try:
        migrate(engine, "0001")
        routes = [{"start": [1.0, 2.0], "feasible": True}, {"start": [3.0, 4.0], "feasible": False}]
        with engine.begin() as connection:
            connection.execute(
                text(
                    "INSERT INTO maps (id, name, created_at, source_filename, content_hash, rows, cols, resolution_m, "
                    "origin_x, origin_y, summary, meta) VALUES (1, 'm', CURRENT_TIMESTAMP, 'f', 'h', 1, 1, 1, 0, 0, "
                    "'{}', '{}')"
                )
            )
            connection.execute(
                text(
                    "INSERT INTO plans (id, map_id, created_at, platform, goal, starts, params, routes) VALUES "
                    "(1, 1, CURRENT_TIMESTAMP, 'harp', '[0, 0]', '[]', '{}', :routes)"
                ),
                {"routes": json.dumps(routes)},
            )
            connection.execute(
                text(
                    "INSERT INTO missions (id, plan_id, route_index, fleet, fleet_options, state, created_at, "
                    "mission_time_s, last_completed_segment) VALUES (1, 1, 0, 'sim', '{}', 'completed', "
                    "CURRENT_TIMESTAMP, 5.0, 4)"
                )
            )
        migrate(engine)
        with engine.connect() as connection:
            rows = connection.execute(text('SELECT plan_id, "index", route FROM plan_routes ORDER BY "index"')).all()
        assert [(r[0], r[1]) for r in rows] == [(1, 0), (1, 1)]
        assert [json.loads(r[2]) if isinstance(r[2], str) else r[2] for r in rows] == routes
        with engine.connect() as connection:  # altering plans must not cascade into its missions
            assert connection.execute(text("SELECT count(*) FROM missions")).scalar_one() == 1
        downgrade(engine, "0001")
        with engine.connect() as connection:
            stored = connection.execute(text("SELECT routes FROM plans WHERE id = 1")).scalar_one()
        assert (json.loads(stored) if isinstance(stored, str) else stored) == routes
    finally:
        engine.dispose()
