"""The FastAPI app factory. Long-lived things are opened and closed in the lifespan, so tests can start
and stop the app many times."""

from __future__ import annotations

import logging
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI
from fastapi.concurrency import run_in_threadpool
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles
from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from backend.auth import ensure_admin
from backend.context import AppContext
from backend.coordination import Coordinator
from backend.errors import install_error_handlers
from backend.guard import RequestGuard, SecurityHeaders, SocketTokenWatch, documented_answers
from backend.heavy import HeavyWork
from backend.missions.manager import MissionManager
from backend.routers import alerts, auth, exports, health, maps, metrics, missions, plans
from backend.routers import viewer as viewer_routes  # the 3-D view and its bridge
from backend.schemas import ErrorBody
from backend.services.files import ContentStore
from backend.services.maps import load_demo_map, load_terrain
from backend.services.plans import PlannerCache, planner_of, prepare_planner_kernels
from backend.services.surveys import make_survey_map
from backend.settings import Settings
from backend.viewer import ViewerService
from storage.db import make_engine, migrate, session_factory, startup_lock

log = logging.getLogger("harp")
API_PREFIX = "/api/v1"
# the page's files sit beside the packages in a checkout, and in the working directory of the image
# (where pip installed the packages into site-packages without them).
_CHECKOUT_FRONTEND = Path(__file__).resolve().parents[1] / "frontend_static"
FRONTEND_DIR = _CHECKOUT_FRONTEND if _CHECKOUT_FRONTEND.is_dir() else Path.cwd() / "frontend_static"


def _source_cloud(store: ContentStore, record: Any) -> Any:
    """A map's kept source cloud (the world a simulated team can hit), or None with a warning if it is gone."""
    if not record.cloud_hash:
        return None
    try:
        return store.get_array("clouds", record.cloud_hash)
    except (OSError, ValueError) as exc:
        log.warning("map %s: its source cloud is missing (%s); the simulated team flies with no world", record.id, exc)
        return None


@asynccontextmanager
async def open_context(settings: Settings) -> AsyncIterator[AppContext]:
    """Database (migrated), data folder, mission manager; the demo map on a first start. Closed on exit."""
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    engine = make_engine(settings.resolved_database_url)
    sessions = session_factory(engine)
    store = ContentStore(settings.data_dir)
    planners = PlannerCache()
    manager = MissionManager(
        sessions,
        telemetry_rate_hz=settings.telemetry_rate_hz,
        docking_retries=settings.docking_retries,
        energy_margin=settings.energy_margin,
        load_terrain=lambda record: load_terrain(store, record),
        load_world=lambda record: _source_cloud(store, record),
        load_planner=lambda plan_id: planner_of(sessions, store, planners, plan_id),
        make_survey_map=lambda mission_id, scan: make_survey_map(
            sessions, store, mission_id, scan, max_points=settings.max_points, max_cells=settings.max_cells
        ),
    )
    await run_in_threadpool(prepare_database, settings, engine, sessions, store)
    await run_in_threadpool(prepare_planner_kernels)  # before missions: a first compile stalls the process
    coordinator = await Coordinator(
        manager, lease_s=settings.owner_lease_s, command_timeout_s=settings.command_timeout_s
    ).start()
    try:
        yield AppContext(
            settings=settings,
            engine=engine,
            sessions=sessions,
            store=store,
            planners=planners,
            missions=manager,
            coordinator=coordinator,
            heavy=HeavyWork(settings.heavy_workers, settings.heavy_queue),
        )
    finally:
        await coordinator.close()
        await manager.close()
        engine.dispose()


def prepare_database(settings: Settings, engine: Engine, sessions: sessionmaker[Session], store: ContentStore) -> None:
    """Migrate; on a first start add the demo map and the first admin token. One process at a time (several
    workers may start together on one PostgreSQL database), and idempotent, so each may run it."""
    with startup_lock(engine):
        migrate(engine)
        private_sqlite_files(engine)
        removed = store.remove_stale_temporaries()
        if removed:
            log.info("removed %d temporary files left by an earlier run", removed)
        if settings.demo_map:
            load_demo_map(sessions, store)
        first_admin = ensure_admin(sessions, settings)
    if first_admin is not None:
        print(first_admin_notice(first_admin, settings.data_dir / "admin-token", sys.stderr.isatty()), file=sys.stderr)


def first_admin_notice(token: str, saved: Path, terminal: bool) -> str:
    """What a first start says about its admin token: the token itself on a terminal only. A container's or a
    service manager's stderr is a log that others read and keep, so there it names the file alone."""
    use = "Log in on the page with it, or send 'Authorization: Bearer <token>'."
    if terminal:
        return f"HARP: first admin token (also in {saved}, readable by you alone):\n    {token}\n{use}"
    return f"HARP: first admin token written to {saved} (readable by the server's user alone; not logged). {use}"


def private_sqlite_files(engine: Engine) -> None:
    """The SQLite database holds token hashes and mission logs: readable by the server's user alone."""
    if engine.url.get_backend_name() != "sqlite" or not engine.url.database:
        return
    for suffix in ("", "-wal", "-shm", "-journal"):
        path = Path(engine.url.database + suffix)
        if path.exists():
            path.chmod(0o600)


def create_app_from_environment() -> FastAPI:
    """The app with settings from ``HARP_*`` variables: the factory each ``harp serve --workers`` process runs."""
    return create_app(Settings())


DATABASE_AWAY: dict[int | str, dict[str, Any]] = {
    503: {"model": ErrorBody, "description": "the database is away (or the server busy): try again after Retry-After"},
    507: {"model": ErrorBody, "description": "the database has no space left: nothing was changed"},
}
"""What any API operation may answer while its database cannot work (see :func:`backend.errors.database_error`)."""


def _document_the_guard(app: FastAPI) -> None:
    """Add the guard's answers (401, 403, 413...) to each operation of the OpenAPI document: the guard gives
    them before any route runs, so no route declares them, yet a client gets them."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = build()
        for path, operations in schema.get("paths", {}).items():
            for method, operation in operations.items():
                responses = operation.setdefault("responses", {})
                for code, description in documented_answers(path, method).items():
                    responses.setdefault(
                        str(code),
                        {
                            "description": description,
                            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}},
                        },
                    )
        return schema

    app.openapi = openapi  # type: ignore[method-assign]


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        async with open_context(settings) as ctx:
            app.state.ctx = ctx
            viewer = ctx.extras["viewer"] = await ViewerService(ctx).start()
            try:
                yield
            finally:
                await viewer.close()

    app = FastAPI(
        title="HARP Mission Control",
        version="0.1.0",
        summary="Terrain maps, energy-aware air-ground plans and missions for the HARP robot team.",
        lifespan=lifespan,
    )
    install_error_handlers(app)
    app.add_middleware(  # token and size checked before a body is read
        RequestGuard,
        max_upload_bytes=int(settings.max_upload_mb * 2**20),
        max_json_bytes=int(settings.max_json_kb * 1024),
        cors_origins=tuple(settings.cors_origins),
        body_timeout_s=settings.body_timeout_s,
    )
    app.add_middleware(SocketTokenWatch)  # open WebSockets end when their token is revoked
    app.add_middleware(SecurityHeaders)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"], allow_headers=["*"]
        )
    api = APIRouter(prefix=API_PREFIX, responses=DATABASE_AWAY)
    for module in (health, auth, maps, plans, missions, alerts, metrics, exports):
        api.include_router(module.router)
    api.include_router(viewer_routes.router)  # /api/v1/viewer
    app.include_router(api)
    app.include_router(viewer_routes.page_router)  # /viser page and WebSocket bridge
    _document_the_guard(app)
    # mounted last: every path the API and the view do not claim is the page
    app.mount("/", StaticFiles(directory=FRONTEND_DIR, html=True, check_dir=False), name="frontend")
    return app
