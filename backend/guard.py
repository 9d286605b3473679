"""Who is calling and how much they send, checked before a request's body is read.

FastAPI parses a body before any dependency runs: without this guard an anonymous 60 MB upload is spooled in
full before its 401, and a 300 MB JSON body is held in memory. This ASGI middleware answers 401 for a missing
or invalid token as soon as the headers arrive, 413 when ``Content-Length`` is over the limit, 413 as soon
as a streamed body passes it, 408 when it pauses too long, and 403 for an upload from a role that may not
send one. Other roles are checked by each router (the caller is known by then; their JSON bodies are small).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Any

from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException
from starlette.requests import HTTPConnection
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from backend.auth import COOKIE, MAP_WRITE_ROLE, Role, authenticate, check_role, lookup_caller, presented_token
from backend.errors import DatabaseUnavailable, DomainError

API_PREFIX = "/api/v1"
PUBLIC = {f"{API_PREFIX}/auth/login", f"{API_PREFIX}/auth/logout"}
"""Requests with a body that need no token: logging in (the body is the token) and out."""
UPLOADS: dict[str, Role] = {f"{API_PREFIX}/maps": MAP_WRITE_ROLE}
"""Paths whose bodies are point clouds (``HARP_MAX_UPLOAD_MB``), with the role that may send one: checked
here, so a viewer's 300 MB upload is refused before it is read; every other body is JSON."""
BODY_METHODS = {"POST", "PUT", "PATCH", "DELETE"}


class BodyTooLarge(HTTPException):
    """Raised from ``receive`` when a streamed body passes its limit; an HTTP error, so FastAPI's body
    parsing passes it on as it is (it would turn any other exception into a 400)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"the request body is larger than the limit of {_size(limit)}")


class BodyTooSlow(HTTPException):
    """Raised from ``receive`` when a body pauses longer than allowed (a client trickling it holds a
    connection, and the upload's worker, for as long as it likes)."""

    def __init__(self, pause_s: float) -> None:
        super().__init__(408, f"the request body paused for more than {pause_s:g} s; send it again")


GUARD_ANSWERS = {
    401: "no token, or one unknown, revoked or expired",
    403: "the token's role may not do this, or a cross-site request",
    429: "too many invalid tokens from this address: try again after Retry-After",
}
"""What the guard (and the token check behind it) may answer any API operation that needs a token."""
BODY_ANSWERS = {
    400: "the body could not be parsed",
    403: "the token's role may not do this, or a cross-site request (another Origin, or the login cookie without one)",
    408: "the body paused too long on its way",
    413: "the body is larger than the limit",
}
"""What the guard may answer any API operation with a body, before the body reaches it."""


def documented_answers(path: str, method: str) -> dict[int, str]:
    """The guard's answers an operation may get, for its OpenAPI document (the guard answers before any
    route does, so the routes cannot declare them)."""
    if not path.startswith(API_PREFIX) or path == f"{API_PREFIX}/health":
        return {}
    answers = {} if path in PUBLIC else dict(GUARD_ANSWERS)
    if method.upper() in BODY_METHODS:
        answers |= BODY_ANSWERS
    return answers


class RequestGuard:
    def __init__(
        self,
        app: ASGIApp,
        *,
        max_upload_bytes: int,
        max_json_bytes: int,
        cors_origins: tuple[str, ...] = (),
        body_timeout_s: float = 30.0,
    ) -> None:
        self.app = app
        self.max_upload_bytes = max_upload_bytes
        self.max_json_bytes = max_json_bytes
        self.body_timeout_s = body_timeout_s
        self.cors_hosts = {_host_of(o) for o in cors_origins}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "websocket":
            refusal = self._foreign_origin(scope)
            if refusal:  # closed before it is accepted: the handshake answers 403
                await receive()  # websocket.connect
                await send({"type": "websocket.close", "code": 1008, "reason": refusal[:120]})
                return
            await self.app(scope, receive, send)
            return
        if scope["type"] != "http" or scope["method"] not in BODY_METHODS or not scope["path"].startswith(API_PREFIX):
            await self.app(scope, receive, send)
            return
        refusal = self._cross_site(scope)
        if refusal:
            await _reply(send, 403, refusal)
            return
        upload_role = UPLOADS.get(scope["path"].rstrip("/"))
        if scope["path"] not in PUBLIC:
            try:
                caller = await run_in_threadpool(authenticate, HTTPConnection(scope))
                if upload_role is not None:
                    check_role(caller, upload_role)
            except DomainError as exc:
                await _reply(send, exc.status_code, exc.message, exc.headers)
                return
        limit = self.max_upload_bytes if upload_role is not None else self.max_json_bytes
        declared = _content_length(scope)
        if declared is not None and declared > limit:
            await _reply(send, 413, f"the request body ({_size(declared)}) is larger than the limit of {_size(limit)}")
            return
        await self.app(scope, _counting(receive, limit, self.body_timeout_s), send)

    def _foreign_origin(self, scope: Scope) -> str | None:
        """Why a request's ``Origin`` is not this server (or a configured CORS origin); None if it is, or absent.

        A browser sends ``Origin`` on every WebSocket upgrade and cross-site request, with the login cookie:
        SameSite does not stop another port on this host or a sibling subdomain. Clients other than browsers
        send none, and need none.
        """
        connection = HTTPConnection(scope)
        origin = connection.headers.get("origin")
        if origin is None:
            return None
        own = connection.headers.get("host", "")
        if origin != "null" and _host_of(origin) in {own, *self.cors_hosts}:
            return None
        return f"cross-site request refused: Origin {origin[:100]} is not this server"

    def _cross_site(self, scope: Scope) -> str | None:
        """Why a state-changing request may be forged by another site, or None.

        A browser sends the login cookie with any request to this host, including a form another site posts;
        it always sends ``Origin`` on such requests. So a request from another origin is refused, and so is a
        cookie-authenticated one without ``Origin`` (bearer clients are unaffected: no page can forge a header).
        """
        connection = HTTPConnection(scope)
        foreign = self._foreign_origin(scope)
        if foreign or connection.headers.get("origin") is not None:
            return foreign
        bearer = connection.headers.get("authorization", "").lower().startswith("bearer ")
        if COOKIE in connection.cookies and not bearer and scope["path"] not in PUBLIC:
            return "a request signed by the login cookie must carry an Origin header (or use Authorization: Bearer)"
        return None


def _host_of(origin: str) -> str:
    """``host[:port]`` of an origin such as ``https://station.local:8000``."""
    return origin.split("://", 1)[-1].rstrip("/")


def _counting(receive: Receive, limit: int, pause_s: float) -> Receive:
    """``receive`` that counts the body against ``limit`` and times each of its parts; once the body is in,
    the plain ``receive`` (a streamed response waits on it for the client's disconnect, however long)."""
    received, complete = 0, False

    async def guarded() -> Message:
        nonlocal received, complete
        if complete:
            return await receive()
        try:
            message = await asyncio.wait_for(receive(), pause_s)
        except TimeoutError:
            raise BodyTooSlow(pause_s) from None
        if message["type"] == "http.request":
            received += len(message.get("body", b""))
            if received > limit:
                raise BodyTooLarge(limit)
            complete = not message.get("more_body", False)
        return message

    return guarded


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", []):
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None


async def _reply(send: Send, status: int, message: str, extra: dict[str, str] | None = None) -> None:
    body = json.dumps({"error": message}).encode()
    headers: list[Any] = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if status == 401:
        headers.append((b"www-authenticate", b"Bearer"))
    headers += [(k.lower().encode(), v.encode()) for k, v in (extra or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def _size(n: int) -> str:
    return f"{n / 2**20:.3g} MiB"


SECURITY_HEADERS = [
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"SAMEORIGIN"),
    (b"content-security-policy", b"frame-ancestors 'self'"),  # the 3-D view is framed by our own page only
]


class SecurityHeaders:
    """Headers every response carries: no MIME sniffing, no referrer, framed only by this origin."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                present = {name.lower() for name, _ in message.get("headers", [])}
                extra = [(n, v) for n, v in SECURITY_HEADERS if n not in present]
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        await self.app(scope, receive, with_headers)


class SocketTokenWatch:
    """Closes a WebSocket (1008) within ``interval_s`` of its token being revoked or expiring.

    A WebSocket is authenticated once, when it opens; a mission stream or the 3-D view may then stay open for
    hours. This re-checks the token it opened with while it is open.
    """

    def __init__(self, app: ASGIApp, *, interval_s: float = 1.0) -> None:
        self.app = app
        self.interval_s = interval_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "websocket" or presented_token(HTTPConnection(scope)) is None:
            await self.app(scope, receive, send)
            return
        served = asyncio.ensure_future(self.app(scope, receive, send))
        watch = asyncio.ensure_future(self._until_invalid(scope))
        await asyncio.wait({served, watch}, return_when=asyncio.FIRST_COMPLETED)
        if not watch.done():
            watch.cancel()
            await served  # the socket ended on its own: pass on how
            return
        with contextlib.suppress(Exception):  # first, so the client learns why (the socket may be gone already)
            await send({"type": "websocket.close", "code": 1008, "reason": "the token was revoked or expired"})
        served.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await served

    async def _until_invalid(self, scope: Scope) -> None:
        while True:
            await asyncio.sleep(self.interval_s)
            try:
                await run_in_threadpool(lookup_caller, HTTPConnection(scope))
            except DatabaseUnavailable:
                continue  # a database away revokes nothing: the socket (a running mission's stream) stays open
            except DomainError:
                return
