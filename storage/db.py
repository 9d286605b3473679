"""Engine and sessions: SQLite by default (WAL, foreign keys on), PostgreSQL by URL; schema by migration."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS = Path(__file__).with_name("migrations")
CONNECT_TIMEOUT_S = 10
"""Seconds a new PostgreSQL connection may take before it is given up on."""


def sqlite_url(path: str | Path) -> str:
    return f"sqlite:///{Path(path).resolve()}"


def make_engine(url: str, **kwargs: Any) -> Engine:
    """An engine for ``url``. SQLite files get WAL journaling, foreign keys and a busy timeout."""
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite":
        if parsed.database and parsed.database != ":memory:":
            Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30}, **kwargs)
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    if parsed.get_backend_name() == "postgresql":
        # a server cut off (not refusing) would otherwise hold a request's thread for the OS's TCP timeout
        kwargs["connect_args"] = {"connect_timeout": CONNECT_TIMEOUT_S, **kwargs.get("connect_args", {})}
    return create_engine(url, pool_pre_ping=True, **kwargs)


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute("PRAGMA synchronous=NORMAL")
    cursor.close()


def migrate(engine: Engine, revision: str = "head") -> None:
    """Bring the schema up to ``revision`` with Alembic (creates it on an empty database)."""
    _run_alembic(engine, "upgrade", revision)


def downgrade(engine: Engine, revision: str) -> None:
    """Take the schema back down to ``revision`` (data moved by a migration is moved back)."""
    _run_alembic(engine, "downgrade", revision)


def _run_alembic(engine: Engine, direction: str, revision: str) -> None:
    from alembic import command
    from alembic.config import Config

    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    with engine.connect() as connection:
        sqlite = connection.dialect.name == "sqlite"
        if sqlite:
            # SQLite alters a table by copying it and dropping the original: with foreign keys on, that drop
            # would cascade to every row that refers to it. The check below stands in for the enforcement.
            connection.exec_driver_sql("PRAGMA foreign_keys=OFF")
            connection.commit()
        try:
            with connection.begin():
                config.attributes["connection"] = connection
                getattr(command, direction)(config, revision)
                if sqlite and connection.exec_driver_sql("PRAGMA foreign_key_check").first() is not None:
                    raise RuntimeError(f"migration to {revision} left rows with broken foreign keys; rolled back")
        finally:
            if sqlite:
                connection.exec_driver_sql("PRAGMA foreign_keys=ON")
                connection.commit()


STARTUP_LOCK_KEY = 0x4A52_5001
"""PostgreSQL advisory-lock key held while a server process migrates and seeds the database."""


@contextmanager
def startup_lock(engine: Engine) -> Iterator[None]:
    """Serialize start-up work (migrations, the first admin token, the demo map) between server processes
    that share one PostgreSQL database. SQLite needs none: one server process owns the file."""
    if engine.dialect.name != "postgresql":
        yield
        return
    with engine.connect() as connection:
        connection.exec_driver_sql(f"SELECT pg_advisory_lock({STARTUP_LOCK_KEY})")
        connection.commit()
        try:
            yield
        finally:
            connection.exec_driver_sql(f"SELECT pg_advisory_unlock({STARTUP_LOCK_KEY})")
            connection.commit()


def session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


@contextmanager
def transaction(factory: sessionmaker[Session]) -> Iterator[Session]:
    """A session whose work is committed on success and rolled back whole on any error."""
    with factory() as session, session.begin():
        yield session


def unavailable(exc: BaseException) -> str | None:
    """Why the database cannot do any work now, for an error that waiting may cure: ``"unreachable"`` (the
    server is down, restarting or cut off), ``"busy"`` (SQLite locked) or ``"full"`` (no space left); None for
    an error of the work itself (bad data, a constraint), which no retry mends."""
    from sqlalchemy.exc import DBAPIError, InterfaceError, OperationalError

    if not isinstance(exc, DBAPIError):
        return None
    text = str(exc.orig).lower()
    if "disk is full" in text or "no space left" in text or getattr(exc.orig, "sqlstate", None) == "53100":
        return "full"
    if "database is locked" in text or "database table is locked" in text:
        return "busy"
    if exc.connection_invalidated or isinstance(exc, InterfaceError):
        return "unreachable"
    if isinstance(exc, OperationalError):
        # SQLite says "no such table" as an OperationalError too: only its I/O failures are the database's
        sqlite = exc.orig.__class__.__module__.startswith("sqlite3")
        return "unreachable" if not sqlite or "i/o" in text or "unable to open" in text else None
    return None
