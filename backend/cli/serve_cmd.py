"""``harp serve``: the API, the operator page and the 3-D view on one port."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from backend.cli.common import app, fail

if TYPE_CHECKING:
    from backend.settings import Settings


@app.command("serve")
def serve_command(
    host: Annotated[str | None, typer.Option(help="Address to bind (default HARP_HOST or 127.0.0.1).")] = None,
    port: Annotated[int | None, typer.Option(help="Port (default HARP_PORT or 8000).")] = None,
    data_dir: Annotated[Path | None, typer.Option(help="Data folder (default HARP_DATA_DIR or ./data).")] = None,
    workers: Annotated[
        int | None,
        typer.Option(help="Worker processes (default HARP_WORKERS or 1); more than one needs HARP_DATABASE_URL."),
    ] = None,
) -> None:
    """Run the mission-control server: REST API under /api/v1, SQLite under the data folder by default, the
    simulated fleet, and a demo map on first start. With --workers N, N processes share the port and a
    PostgreSQL database: each mission is executed by the worker that started it, and any worker serves reads,
    streams and operator commands for it."""
    import os

    import uvicorn
    from pydantic import ValidationError

    from backend.app import create_app
    from backend.settings import Settings

    given = {"host": host, "port": port, "data_dir": data_dir, "workers": workers}
    overrides = {k: v for k, v in given.items() if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        fail("; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()))
    typer.echo(
        f"HARP mission control on http://{settings.host}:{settings.port}/ (data in {settings.data_dir}, "
        f"{settings.workers} worker{'s' if settings.workers > 1 else ''})",
        err=True,
    )
    if settings.workers > 1 and settings.resolved_database_url.startswith("sqlite"):
        fail(
            "several workers need a shared PostgreSQL database: set HARP_DATABASE_URL=postgresql+psycopg://... "
            "(SQLite serves one worker)"
        )
    _prepare_database(settings)
    if settings.workers == 1:
        uvicorn.run(
            create_app(settings), host=settings.host, port=settings.port, log_level="info", **_uvicorn_options(settings)
        )
        return
    # The workers read the same settings from the environment.
    os.environ.update({f"HARP_{k.upper()}": str(v) for k, v in overrides.items()})
    uvicorn.run(
        "backend.app:create_app_from_environment",
        factory=True,
        host=settings.host,
        port=settings.port,
        workers=settings.workers,
        log_level="info",
        **_uvicorn_options(settings),
    )


def _uvicorn_options(settings: Settings) -> dict[str, Any]:
    """uvicorn's proxy headers from the configured proxies only (uvicorn believes loopback's by default, and
    then any local client can claim to be anyone: HARP_FORWARDED_ALLOW_IPS), and an HTTP protocol that times
    out a request head that does not come (HARP_HEADER_TIMEOUT_S)."""
    from backend.serving import TimedHttpToolsProtocol

    trusted = settings.forwarded_allow_ips.strip()
    return {
        "proxy_headers": bool(trusted),
        "forwarded_allow_ips": trusted or None,
        "http": functools.partial(TimedHttpToolsProtocol, header_timeout_s=settings.header_timeout_s),
    }


def _prepare_database(settings: Settings) -> None:
    """Migrate and seed once, before any worker starts (so the first admin token is printed once); a
    database that cannot be used is one clear line, not a traceback from inside the server."""
    from sqlalchemy.exc import SQLAlchemyError

    from backend.app import prepare_database
    from backend.services.files import ContentStore
    from storage.db import make_engine, session_factory

    engine = make_engine(settings.resolved_database_url)
    try:
        prepare_database(settings, engine, session_factory(engine), ContentStore(settings.data_dir))
    except SQLAlchemyError as exc:
        fail(f"the database at {_safe_url(settings)} cannot be used: {exc.__class__.__name__}: {exc.args[0]}")
    except OSError as exc:  # the data folder: not writable, or its disk full
        fail(f"the data folder {settings.data_dir} cannot be used: {exc.strerror or exc} ({exc.filename or ''})")
    finally:
        engine.dispose()


def _safe_url(settings: Settings) -> str:
    from sqlalchemy.engine import make_url

    return make_url(settings.resolved_database_url).render_as_string(hide_password=True)
