"""API tokens and roles: viewer (see) < analyst (see, export) < operator (plan, command the fleet) < admin
(manage tokens).

Clients send ``Authorization: Bearer <token>``; the browser page logs in once and then carries the token in
an HttpOnly, SameSite=Strict cookie, which also reaches the 3-D view's iframe, WebSockets and downloads.
Tokens are random (256 bits), so a SHA-256 of each is all the database keeps.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import Depends, WebSocketException
from sqlalchemy import select
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker
from starlette.requests import HTTPConnection

from backend.errors import DatabaseUnavailable, DomainError, TooManyRequests, database_error
from backend.settings import Settings
from storage.models import ApiToken, utcnow

log = logging.getLogger("harp.auth")

Role = Literal["viewer", "analyst", "operator", "admin"]
ROLES: tuple[str, ...] = ("viewer", "analyst", "operator", "admin")
MAP_WRITE_ROLE: Role = "operator"
"""Who may upload, change and delete maps (the request guard checks uploads before their bodies)."""
COOKIE = "harp_token"
CALLER_SCOPE_KEY = "harp.caller"
"""Where a request's authenticated caller is kept in its ASGI scope (a dict of that one request)."""
TOKEN_PREFIX = "harp_"


class Unauthorized(DomainError):
    status_code = 401


class Forbidden(DomainError):
    status_code = 403


@dataclass(frozen=True)
class Caller:
    token_id: int
    name: str
    role: str
    person: str = ""
    """Who acts: the token's name, or for a page session the name of the token that logged in (what an
    intervention records as its operator and a view change as its author)."""

    def __post_init__(self) -> None:
        if not self.person:
            object.__setattr__(self, "person", self.name)

    def allows(self, role: str) -> bool:
        return ROLES.index(self.role) >= ROLES.index(role)


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def new_token() -> str:
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def add_token(session: Session, name: str, role: str, token: str | None = None) -> tuple[ApiToken, str]:
    """Store a token (a new random one unless given); returns the row and the token, shown this once."""
    token = token or new_token()
    row = ApiToken(name=name, role=role, token_hash=hash_token(token), prefix=token[:10])
    session.add(row)
    session.flush()
    return row, token


def ensure_admin(sessions: sessionmaker[Session], settings: Settings) -> str | None:
    """On a first start (no active admin token), make one; returns it when it was generated here.

    ``HARP_BOOTSTRAP_TOKEN``, when set, is that admin token (and is added if missing). A generated token is
    written to ``<data_dir>/admin-token`` readable by the user alone, and printed once by the caller.
    """
    bootstrap = settings.bootstrap_token.get_secret_value() if settings.bootstrap_token else None
    with sessions() as session, session.begin():
        if bootstrap is not None:
            if session.scalar(select(ApiToken.id).where(ApiToken.token_hash == hash_token(bootstrap))) is None:
                add_token(session, "bootstrap admin", "admin", bootstrap)
            return None
        active = select(ApiToken.id).where(
            ApiToken.role == "admin", ApiToken.revoked_at.is_(None), ApiToken.expires_at.is_(None)
        )
        if session.scalar(active.limit(1)) is not None:
            return None
        _, token = add_token(session, "first admin", "admin")
    write_private(settings.data_dir / "admin-token", token + "\n")
    return token


def write_private(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.chmod(path, 0o600)


MAX_VOUCHED_TOKENS, MAX_VOUCHED_CLIENTS = 64, 10_000


class FailedLogins:
    """Failed logins per client address in a sliding window: past ``limit`` the client waits (429).

    Tokens are 256 random bits, but a person may have set a weaker bootstrap token; and an unthrottled login
    answered about 400 guesses a second. Kept per process: each worker counts its own.
    """

    def __init__(self, limit: int = 10, window_s: float = 60.0) -> None:
        self.limit, self.window_s = limit, window_s
        self._failures: dict[str, deque[float]] = {}
        self._vouched: dict[str, dict[str, None]] = {}  # per client: hashes of tokens it used validly, newest last
        self._lock = threading.Lock()  # logins are answered on the thread pool

    def vouch(self, client: str, token_hash: str) -> None:
        """``client`` used this token validly: it keeps working while the client's address is held back (a page
        or a script at work must not be locked out by a bad client behind the same address or proxy)."""
        with self._lock:
            known = self._vouched.setdefault(client, {})
            known.pop(token_hash, None)
            known[token_hash] = None
            while len(known) > MAX_VOUCHED_TOKENS:
                del known[next(iter(known))]
            while len(self._vouched) > MAX_VOUCHED_CLIENTS:
                del self._vouched[next(iter(self._vouched))]

    def vouched(self, client: str, token_hash: str) -> bool:
        with self._lock:
            return token_hash in self._vouched.get(client, {})

    def wait_s(self, client: str) -> float:
        """Seconds ``client`` must wait before its next attempt (0: go ahead)."""
        with self._lock:
            recent = self._recent(client)
            return 0.0 if len(recent) < self.limit else max(0.0, recent[0] + self.window_s - time.monotonic())

    def record(self, client: str) -> None:
        with self._lock:
            self._recent(client).append(time.monotonic())
            if len(self._failures) > 10_000:  # forget the quiet clients rather than grow without bound
                for key in [k for k, v in self._failures.items() if not v]:
                    del self._failures[key]

    def _recent(self, client: str) -> deque[float]:
        recent = self._failures.setdefault(client, deque())
        while recent and recent[0] < time.monotonic() - self.window_s:
            recent.popleft()
        return recent


OUTAGE_GRACE_S = 300.0
"""How recently a token must have been verified to be taken on trust, to read, while the database is away. A
token cannot be revoked meanwhile (revoking writes to the database), so a page that reconnects its stream in
an outage keeps following its team; a command still waits for the database (it must be recorded), and so
does a token verified longer ago."""
MAX_VERIFIED_TOKENS = 1024


class VerifiedCallers:
    """The callers this process verified lately, by token hash: what an outage may take on trust."""

    def __init__(self) -> None:
        self._callers: dict[str, tuple[Caller, float]] = {}  # oldest first
        self._lock = threading.Lock()

    def remember(self, token_hash: str, caller: Caller) -> None:
        with self._lock:
            self._callers.pop(token_hash, None)
            self._callers[token_hash] = (caller, time.monotonic())
            while len(self._callers) > MAX_VERIFIED_TOKENS:
                del self._callers[next(iter(self._callers))]

    def forget(self, token_hash: str | None = None) -> None:
        """Forget one token (found invalid), or all of them (one was revoked here: its page sessions too)."""
        with self._lock:
            if token_hash is None:
                self._callers.clear()
            else:
                self._callers.pop(token_hash, None)

    def recent(self, token_hash: str) -> Caller | None:
        with self._lock:
            known = self._callers.get(token_hash)
        if known is None or time.monotonic() - known[1] > OUTAGE_GRACE_S:
            return None
        return known[0]


def verified_callers(ctx: Any) -> VerifiedCallers:
    callers: VerifiedCallers = ctx.extras.setdefault("verified_callers", VerifiedCallers())
    return callers


def failed_logins(ctx: Any) -> FailedLogins:
    """The process's count of failed logins and invalid tokens, per client address (one for both: a guess is
    a guess, wherever it is sent)."""
    failures: FailedLogins = ctx.extras.setdefault("failed_logins", FailedLogins())
    return failures


def presented_token(connection: HTTPConnection) -> str | None:
    header = connection.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    return connection.cookies.get(COOKIE)


def authenticate(connection: HTTPConnection) -> Caller:
    """The caller behind the request's token; 401 without a valid one. Looked up once per request: the
    request guard's lookup is kept in the request's scope."""
    known = connection.scope.get(CALLER_SCOPE_KEY)
    if known is None:
        known = connection.scope[CALLER_SCOPE_KEY] = lookup_caller(connection)
    return known  # type: ignore[no-any-return]


def lookup_caller(connection: HTTPConnection) -> Caller:
    """:func:`authenticate` from the database, every time (an open WebSocket's token is checked again)."""
    token = presented_token(connection)
    if not token:
        raise Unauthorized("authentication required: send Authorization: Bearer <token> (or log in on the page)")
    ctx = connection.app.state.ctx
    failures, client = failed_logins(ctx), connection.client.host if connection.client else "unknown"
    hashed = hash_token(token)
    wait = failures.wait_s(client)
    if wait > 0 and not failures.vouched(client, hashed):  # guessing is limited on every endpoint, as on login
        raise TooManyRequests(
            f"too many invalid tokens from {client}: try again in {math.ceil(wait)} s",
            headers={"Retry-After": str(math.ceil(wait))},
        )
    try:
        with ctx.sessions() as session:
            row = session.scalar(select(ApiToken).where(ApiToken.token_hash == hashed))
            parent = session.get(ApiToken, row.session_of) if row is not None and row.session_of is not None else None
    except SQLAlchemyError as exc:  # the middleware and the socket watch answer it, outside the app's handlers
        away = database_error(exc)
        reading = connection.scope["type"] == "websocket" or connection.scope.get("method") in READ_METHODS
        if away is not None and reading and (trusted := verified_callers(ctx).recent(hashed)) is not None:
            return trusted  # to read: most reads need the database too, but a live run's stream does not
        raise away or exc from None
    if not usable(row):
        failures.record(client)
        verified_callers(ctx).forget(hashed)  # revoked by another process, or expired
        raise Unauthorized("the token is not valid (unknown, revoked or expired)")
    failures.vouch(client, hashed)
    assert row is not None
    caller = Caller(row.id, row.name, row.role, parent.name if parent is not None else row.name)
    verified_callers(ctx).remember(hashed, caller)
    return caller


def usable(row: ApiToken | None) -> bool:
    """A token row that exists, is not revoked and (a page session) has not expired."""
    if row is None or row.revoked_at is not None:
        return False
    return row.expires_at is None or row.expires_at > utcnow()


def open_session(session: Session, token_row: ApiToken, hours: float) -> str:
    """A page session for ``token_row``: a new token with its role that expires, for the login cookie (so
    that logging out, or revoking the API token, ends it, and the API token itself never sits in a cookie)."""
    name = f"page session of {token_row.name}"[:100]
    row, token = add_token(session, name, token_row.role)
    row.expires_at = utcnow() + timedelta(hours=hours)
    row.session_of = token_row.session_of or token_row.id
    return token


def require(role: Role) -> object:
    """A dependency that lets through callers with ``role`` or a higher one (403 otherwise)."""

    def check(caller: Annotated[Caller, Depends(authenticate)]) -> Caller:
        check_role(caller, role)
        return caller

    return Depends(check)


def check_role(caller: Caller, role: Role) -> None:
    """:class:`Forbidden` unless ``caller`` has ``role`` or a higher one."""
    if not caller.allows(role):
        raise Forbidden(f"this needs the {role} role; the token {caller.name!r} is {caller.role}")


def revoke(session: Session, token_id: int) -> ApiToken | None:
    """Revoke a token and the page sessions opened with it."""
    row = session.get(ApiToken, token_id)
    if row is not None and row.revoked_at is None:
        now = utcnow()
        row.revoked_at = now
        for page in session.scalars(
            select(ApiToken).where(ApiToken.session_of == token_id, ApiToken.revoked_at.is_(None))
        ):
            page.revoked_at = now
    return row


CallerDep = Annotated[Caller, Depends(authenticate)]


READ_METHODS = ("GET", "HEAD")


def access(read: Role, write: Role) -> object:
    """Router-wide guard: reading (GET, WebSockets) needs ``read``, anything else ``write``.

    A WebSocket without a valid token is closed with 1008 (policy violation) before it is accepted.
    """

    def check(connection: HTTPConnection) -> Caller:
        websocket = connection.scope["type"] == "websocket"
        need = read if websocket or connection.scope.get("method") in READ_METHODS else write
        try:
            caller = authenticate(connection)
            if not caller.allows(need):
                raise Forbidden(f"this needs the {need} role; the token {caller.name!r} is {caller.role}")
        except DomainError as exc:
            if websocket:  # 1013, try again later, for a database away; else a policy violation
                code = 1013 if isinstance(exc, DatabaseUnavailable) else 1008
                raise WebSocketException(code=code, reason=exc.message[:120]) from None
            raise
        return caller

    return Depends(check)
