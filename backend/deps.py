"""Dependency aliases used by the routers (one place, so routers stay thin)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from sqlalchemy.orm import Session

from backend.context import AppContext


def get_context(request: Request) -> AppContext:
    return request.app.state.ctx  # type: ignore[no-any-return]


def get_session(request: Request) -> Iterator[Session]:
    """A session whose work commits when the request succeeds and rolls back whole when it fails."""
    ctx: AppContext = request.app.state.ctx
    with ctx.sessions() as session, session.begin():
        yield session


ContextDep = Annotated[AppContext, Depends(get_context)]
SessionDep = Annotated[Session, Depends(get_session)]

MAX_ID = 2**31 - 1
"""Largest row id (PostgreSQL ``integer``): a larger id is a 422, not a database overflow."""
PathId = Annotated[int, Path(ge=1, le=MAX_ID)]
QueryId = Annotated[int | None, Query(ge=1, le=MAX_ID)]
