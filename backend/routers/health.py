"""Liveness and readiness."""

from __future__ import annotations

import os

from fastapi import APIRouter
from sqlalchemy import text

from backend.deps import ContextDep
from backend.schemas import Health

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, summary="Is the server up and its database reachable?")
def health(ctx: ContextDep) -> Health:
    with ctx.engine.connect() as connection:
        connection.execute(text("SELECT 1"))
    return Health(status="ok", database=ctx.engine.dialect.name, version=_version(), worker_pid=os.getpid())


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("harp-mission-control")
    except PackageNotFoundError:
        return "unknown"
