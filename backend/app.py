"""The FastAPI app factory. Long-lived things are opened and closed in the lifespan, so tests can start
and stop the app many times."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import APIRouter, FastAPI
from fastapi.middleware.cors import CORSMiddleware

from backend.context import AppContext
from backend.errors import install_error_handlers
from backend.executor import MissionManager
from backend.routers import health, logs, maps, missions
from backend.services.files import ContentStore
from backend.services.maps import load_terrain
from backend.settings import Settings
from storage.db import make_engine, migrate, session_factory

log = logging.getLogger("harp")
API_PREFIX = "/api/v1"


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        engine = make_engine(settings.resolved_database_url)
        migrate(engine)
        sessions = session_factory(engine)
        store = ContentStore(settings.data_dir)
        manager = MissionManager(
            sessions,
            telemetry_rate_hz=settings.telemetry_rate_hz,
            docking_retries=settings.docking_retries,
            load_terrain=lambda record: load_terrain(store, record),
        )
        interrupted = manager.recover()
        if interrupted:
            log.warning("missions %s were left unfinished by a stopped server: marked interrupted", interrupted)
        ctx = AppContext(settings=settings, engine=engine, sessions=sessions, store=store, missions=manager)
        app.state.ctx = ctx
        try:
            yield
        finally:
            await manager.close()
            engine.dispose()

    app = FastAPI(
        title="HARP Mission Control",
        version="0.1.0",
        summary="Terrain maps, energy-aware air-ground plans and missions for the HARP robot team.",
        lifespan=lifespan,
    )
    install_error_handlers(app)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"], allow_headers=["*"]
        )
    api = APIRouter(prefix=API_PREFIX)
    for module in (health, maps, missions, logs):
        api.include_router(module.router)
    app.include_router(api)
    return app
