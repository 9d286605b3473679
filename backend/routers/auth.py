"""Tokens and the page's login: who is calling, log in and out (a cookie), and token management (admin)."""

from __future__ import annotations

import math
from datetime import datetime
from typing import Literal

from fastapi import APIRouter, Request, Response, status
from pydantic import Field
from sqlalchemy import select

from backend.auth import (
    COOKIE,
    ROLES,
    CallerDep,
    Unauthorized,
    add_token,
    failed_logins,
    hash_token,
    open_session,
    require,
    revoke,
    usable,
    verified_callers,
)
from backend.deps import ContextDep, PathId, SessionDep
from backend.errors import Conflict, NotFound, TooManyRequests
from backend.schemas import ErrorBody, Model
from storage.models import ApiToken

router = APIRouter(tags=["auth"])
ERRORS = {code: {"model": ErrorBody} for code in (401, 403, 404, 409, 429)}
RoleName = Literal["viewer", "analyst", "operator", "admin"]


class Login(Model):
    token: str = Field(min_length=1, max_length=200, examples=["harp_..."])


class Me(Model):
    name: str = Field(examples=["first admin"], description="the token's name (a page session: its login token's)")
    role: RoleName
    roles: list[str] = Field(description="what this token may do: its role and every lower one")
    token_id: int | None = Field(None, description="the token's id (the page tells its own view changes by it)")


class TokenCreate(Model):
    name: str = Field(min_length=1, max_length=100, examples=["field laptop"])
    role: RoleName = Field(examples=["operator"])


class TokenRead(Model):
    id: int
    name: str
    role: RoleName
    prefix: str = Field(description="the token's first characters")
    created_at: datetime
    revoked_at: datetime | None
    expires_at: datetime | None = Field(None, description="page sessions (made at login) expire; API tokens do not")


class TokenCreated(TokenRead):
    token: str = Field(description="the token itself: shown this once, stored only as a hash")


@router.get("/auth/me", response_model=Me, responses=ERRORS, summary="Who the token belongs to, and its role")
def me(caller: CallerDep) -> Me:
    roles = [r for r in ROLES if caller.allows(r)]
    return Me(name=caller.person, role=caller.role, roles=roles, token_id=caller.token_id)  # type: ignore[arg-type]


@router.post("/auth/login", response_model=Me, responses=ERRORS, summary="Check a token and open a page session")
def login(body: Login, request: Request, response: Response, ctx: ContextDep) -> Me:
    """The page's login: a valid token opens a page session, kept in an HttpOnly cookie, that expires after
    ``HARP_SESSION_HOURS`` and ends at logout or when the token is revoked."""
    failures = failed_logins(ctx)
    client = request.client.host if request.client else "unknown"
    wait = failures.wait_s(client)
    if wait > 0:
        raise TooManyRequests(
            f"too many failed logins from {client}: try again in {math.ceil(wait)} s",
            headers={"Retry-After": str(math.ceil(wait))},
        )
    with ctx.sessions() as session, session.begin():
        row = session.scalar(select(ApiToken).where(ApiToken.token_hash == hash_token(body.token)))
        if not usable(row):
            failures.record(client)
            raise Unauthorized("the token is not valid (unknown, revoked or expired)")
        assert row is not None
        page_token = open_session(session, row, ctx.settings.session_hours)
        me = Me(name=row.name, role=row.role, roles=[r for r in ROLES if ROLES.index(r) <= ROLES.index(row.role)])  # type: ignore[arg-type]
    max_age = int(ctx.settings.session_hours * 3600)
    # Secure behind TLS (the scheme a trusted proxy forwards, HARP_FORWARDED_ALLOW_IPS), so it never goes in clear
    secure = request.url.scheme == "https"
    response.set_cookie(COOKIE, page_token, httponly=True, samesite="strict", path="/", max_age=max_age, secure=secure)
    return me


@router.post("/auth/logout", status_code=status.HTTP_204_NO_CONTENT, summary="End the page's session")
def logout(request: Request, response: Response, ctx: ContextDep) -> None:
    token = request.cookies.get(COOKIE)
    if token:
        with ctx.sessions() as session, session.begin():
            row = session.scalar(select(ApiToken).where(ApiToken.token_hash == hash_token(token)))
            if row is not None and row.expires_at is not None:  # a page session, never an API token
                revoke(session, row.id)
        verified_callers(ctx).forget()
    response.delete_cookie(COOKIE, path="/")


@router.get(
    "/tokens",
    response_model=list[TokenRead],
    responses=ERRORS,
    dependencies=[require("admin")],
    summary="Every token (without the secrets)",
)
def list_tokens(session: SessionDep) -> list[TokenRead]:
    rows = session.scalars(select(ApiToken).order_by(ApiToken.id))
    return [TokenRead.model_validate(r, from_attributes=True) for r in rows]


@router.post(
    "/tokens",
    response_model=TokenCreated,
    status_code=status.HTTP_201_CREATED,
    responses=ERRORS,
    dependencies=[require("admin")],
    summary="Make a token with a role; the response shows it once",
)
def create_token(body: TokenCreate, session: SessionDep, response: Response) -> TokenCreated:
    row, token = add_token(session, body.name, body.role)
    response.headers["Cache-Control"] = "no-store"  # the secret is shown once: no cache keeps a copy
    return TokenCreated(**TokenRead.model_validate(row, from_attributes=True).model_dump(), token=token)


@router.delete(
    "/tokens/{token_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=ERRORS,
    dependencies=[require("admin")],
    summary="Revoke a token (it stops working at once)",
)
def revoke_token(token_id: PathId, session: SessionDep, ctx: ContextDep) -> None:
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFound(f"token {token_id} not found")
    if row.role == "admin" and row.revoked_at is None and row.expires_at is None:
        admins = select(ApiToken.id).where(
            ApiToken.role == "admin",
            ApiToken.revoked_at.is_(None),
            ApiToken.expires_at.is_(None),  # page sessions end: they do not keep the door open
        )
        # Locked (PostgreSQL): two admins revoking each other at once are served one after the other.
        if set(session.scalars(admins.with_for_update())) <= {token_id}:
            raise Conflict("this is the last admin token: make another admin token before revoking it")
    revoke(session, token_id)
    verified_callers(ctx).forget()
