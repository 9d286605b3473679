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
    """A session whose work commits when the request succeeds and rolls back whole when it fails; it ends
    with the path operation, before the response is sent (:data:`SessionDep`)."""
    ctx: AppContext = request.app.state.ctx
    with ctx.sessions() as session, session.begin():
        yield session


ContextDep = Annotated[AppContext, Depends(get_context)]
SessionDep = Annotated[Session, Depends(get_session, scope="function")]
"""Committed before the response leaves: with FastAPI's default (``scope="request"``) the commit runs after the
response is sent, so a client could be told 201 for a token it cannot use yet, or for a row a failed commit lost."""

MAX_ID = 2**31 - 1
"""Largest row id (PostgreSQL ``integer``): a larger id is a 422, not a database overflow."""
PathId = Annotated[int, Path(ge=1, le=MAX_ID)]
QueryId = Annotated[int | None, Query(ge=1, le=MAX_ID)]
