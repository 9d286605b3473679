"""Liveness and readiness."""

from __future__ import annotations

import os

from fastapi import APIRouter, Request, Response
from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError

from backend.auth import authenticate
from backend.deps import ContextDep
from backend.errors import DomainError
from backend.schemas import Health

router = APIRouter(tags=["health"])


@router.get(
    "/health",
    response_model=Health,
    responses={503: {"model": Health}},
    summary="Is the server up and its database reachable? (details with a token)",
)
def health(ctx: ContextDep, request: Request, response: Response) -> Health:
    try:
        with ctx.engine.connect() as connection:
            connection.execute(text("SELECT 1"))
    except SQLAlchemyError:
        response.status_code = 503
        return Health(status="down")
    try:
        authenticate(request)
    except DomainError:
        return Health(status="ok")  # an anonymous caller learns up or down, not what runs here
    return Health(
        status="ok",
        database=ctx.engine.dialect.name,
        version=_version(),
        worker_pid=os.getpid(),
        started_at=ctx.started_at,
    )


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("harp-mission-control")
    except PackageNotFoundError:
        return "unknown"
