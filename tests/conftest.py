"""Shared fixtures: the real LiDAR samples in ../shared (skipped with a reason where absent) and databases."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from storage.db import make_engine, migrate, session_factory, sqlite_url
from storage.models import MapRecord, MissionRecord, PlanRecord

ROOT = Path(__file__).resolve().parents[1]
SHARED_LIDAR = ROOT.parent / "shared" / "data" / "lidar"


@pytest.fixture(scope="session")
def shared_lidar() -> Path:
    if not SHARED_LIDAR.is_dir():
        pytest.skip(f"real LiDAR samples not found at {SHARED_LIDAR} (a clone on its own has no ../shared)")
    return SHARED_LIDAR


pytest_plugins = ["tests.api_fixtures", "tests.pg_cluster"]  # pg_cluster: a PostgreSQL server of a test's own

# --- databases: every storage test runs on SQLite and on PostgreSQL -------------------------------------------
# PostgreSQL runs when HARP_TEST_DATABASE_URL names a database (scripts/postgres.sh starts a throwaway server
# and sets it); each test gets its own schema there, dropped afterwards, and its own SQLite file otherwise.

POSTGRES_URL_VARIABLE = "HARP_TEST_DATABASE_URL"
STORAGE_T0 = datetime(2026, 5, 1, 10, 0, tzinfo=UTC)


def _postgres_schema_url(base_url: str, schema: str) -> str:
    """``base_url`` with every connection's search_path set to ``schema``."""
    url = make_url(base_url)
    return url.update_query_dict({"options": f"-csearch_path={schema}"}).render_as_string(hide_password=False)


@pytest.fixture(params=["sqlite", "postgresql"])
def empty_database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """The URL of an empty, isolated database: a SQLite file under tmp_path, or a fresh PostgreSQL schema."""
    if request.param == "sqlite":
        yield sqlite_url(tmp_path / "harp.db")
        return
    base_url = os.environ.get(POSTGRES_URL_VARIABLE)
    if not base_url:
        pytest.skip(f"PostgreSQL tests need {POSTGRES_URL_VARIABLE} (source scripts/postgres.sh to start a server)")
    schema = f"test_{uuid.uuid4().hex[:16]}"
    admin = make_engine(base_url)
    try:
        with admin.begin() as connection:
            connection.execute(text(f'CREATE SCHEMA "{schema}"'))
        yield _postgres_schema_url(base_url, schema)
        with admin.begin() as connection:
            connection.execute(text("SET LOCAL lock_timeout = '10s'"))
            connection.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
    finally:
        admin.dispose()


@pytest.fixture
def database_url(empty_database_url: str) -> str:
    """The URL of a freshly migrated, isolated database (SQLite and PostgreSQL, see empty_database_url)."""
    engine = make_engine(empty_database_url)
    try:
        migrate(engine)
    finally:
        engine.dispose()
    return empty_database_url


@pytest.fixture
def db_engine(database_url: str) -> Iterator[Engine]:
    engine = make_engine(database_url)
    yield engine
    engine.dispose()


@pytest.fixture
def db_session_factory(db_engine: Engine) -> sessionmaker[Session]:
    return session_factory(db_engine)


@pytest.fixture
def add_mission() -> Any:
    """``add_mission(session, *, plan=None, map_id=None, routes=None, geo_origin=None, **mission_fields)``.

    Adds a mission (state ``completed`` unless given) on ``plan``, or on a new plan on map ``map_id``, or on a
    new map, flushes and returns it. Times default to 2026-05-01 10:00 UTC.
    """

    def add(
        session: Session,
        *,
        plan: PlanRecord | None = None,
        map_id: int | None = None,
        routes: list[Any] | None = None,
        geo_origin: dict[str, Any] | None = None,
        **fields: Any,
    ) -> MissionRecord:
        if plan is None:
            if map_id is None:
                terrain = MapRecord(
                    name="test map",
                    created_at=STORAGE_T0,
                    source_filename="scan.ply",
                    content_hash="0" * 64,
                    rows=10,
                    cols=20,
                    resolution_m=0.5,
                    origin_x=0.0,
                    origin_y=0.0,
                    geo_origin=geo_origin,
                    summary={},
                    meta={},
                )
                session.add(terrain)
                session.flush()
                map_id = terrain.id
            plan = PlanRecord(
                map_id=map_id,
                created_at=STORAGE_T0,
                platform="harp",
                goal=[9.0, 4.0],
                starts=[[1.0, 1.0]],
                params={},
                routes=routes if routes is not None else [],
            )
            session.add(plan)
            session.flush()
        values: dict[str, Any] = {
            "fleet": "sim",
            "state": "completed",
            "created_at": STORAGE_T0,
            "started_at": STORAGE_T0,
        }
        values.update(fields)
        mission = MissionRecord(plan_id=plan.id, map_id=plan.map_id, **values)
        session.add(mission)
        session.flush()
        return mission

    return add
