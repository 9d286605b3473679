"""Small domain exceptions raised by services, and the handlers that turn every error into a JSON 4xx.

A client never sees a traceback: request validation errors become 422 with a readable message, domain
errors their status, and anything unexpected a logged 500 with a generic message.
"""

from __future__ import annotations

import errno
import itertools
import logging
from collections.abc import Iterator
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from sqlalchemy.exc import SQLAlchemyError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match, Mount

from planner.errors import InputError
from storage.db import unavailable

log = logging.getLogger("harp.api")


class DomainError(Exception):
    status_code = 400

    def __init__(self, message: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.headers = headers


class TooManyRequests(DomainError):
    status_code = 429


class NotFound(DomainError):
    status_code = 404


class Conflict(DomainError):
    status_code = 409


class InvalidInput(DomainError):
    status_code = 422


class TooLarge(DomainError):
    status_code = 413


class DatabaseUnavailable(DomainError):
    """The database cannot take work now (restarting, cut off, locked): 503, try again shortly."""

    status_code = 503
    RETRY_AFTER_S = 5


class StorageFull(DatabaseUnavailable):
    """The database has no space left: 507 until an administrator frees some."""

    status_code = 507
    RETRY_AFTER_S = 60


def disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` is a write refused for want of space (or of quota)."""
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


def database_error(exc: BaseException) -> DatabaseUnavailable | None:
    """The client's answer to a database error that waiting may cure (see :func:`storage.db.unavailable`);
    None for any other error."""
    why = unavailable(exc)
    if why is None:
        return None
    kind = StorageFull if why == "full" else DatabaseUnavailable
    message = {
        "full": "the server's database has no space left: nothing was changed; an administrator must free space",
        "busy": "the server's database is busy: nothing was changed; try again shortly",
        "unreachable": "the server cannot reach its database: nothing was changed; try again shortly "
        "(running missions go on, their records wait)",
    }[why]
    return kind(message, headers={"Retry-After": str(kind.RETRY_AFTER_S)})


def streamed(chunks: Iterator[bytes]) -> Iterator[bytes]:
    """``chunks`` with its first one read now, in the handler: a database error before the first byte gets
    its status (503) and message, where a response already started could only be cut off."""
    first = next(chunks, None)
    return chunks if first is None else itertools.chain([first], chunks)


def _body(status: int, message: str, detail: Any = None, headers: dict[str, str] | None = None) -> JSONResponse:
    content: dict[str, Any] = {"error": message}
    if detail is not None:
        content["detail"] = detail
    return JSONResponse(status_code=status, content=content, headers=headers)


def _validation_message(errors: list[dict[str, Any]]) -> str:
    parts = []
    for error in errors[:5]:
        where = ".".join(str(p) for p in error.get("loc", ()) if p not in ("body", "query", "path", "form"))
        parts.append(f"{where or 'request'}: {error.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(DomainError)
    async def domain_error(_: Request, exc: DomainError) -> JSONResponse:
        return _body(exc.status_code, exc.message, headers=exc.headers)

    @app.exception_handler(InputError)
    async def input_error(_: Request, exc: InputError) -> JSONResponse:
        return _body(422, str(exc))

    @app.exception_handler(RequestValidationError)
    async def validation_error(_: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {k: v for k, v in e.items() if k in ("loc", "msg", "type")} for e in exc.errors()
        ]  # the raw input may hold NaN or bytes that JSON cannot carry
        return _body(422, _validation_message(errors), errors)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        if exc.status_code == 405 and request.url.path.startswith("/api/"):
            return _method_not_allowed(request)
        return _body(exc.status_code, str(exc.detail), headers=exc.headers)

    @app.exception_handler(SQLAlchemyError)
    async def database_failed(request: Request, exc: SQLAlchemyError) -> JSONResponse:
        answer = database_error(exc)
        if answer is None:
            return await unexpected(request, exc)
        log.warning("%s %s: %s (%s)", request.method, request.url.path, answer.message, exc.orig)
        return _body(answer.status_code, answer.message, headers=answer.headers)

    @app.exception_handler(OSError)
    async def os_error(request: Request, exc: OSError) -> JSONResponse:
        if not disk_full(exc):
            return await unexpected(request, exc)
        log.error("%s %s: the data disk is full (%s)", request.method, request.url.path, exc)
        message = "the server's disk is full: nothing was stored; an administrator must free space"
        return _body(StorageFull.status_code, message, headers={"Retry-After": str(StorageFull.RETRY_AFTER_S)})

    @app.exception_handler(Exception)
    async def unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return _body(500, "internal server error; the server log has the details")


def _method_not_allowed(request: Request) -> Response:
    """A method an API path does not take: 405 naming every method it does take (Starlette names those of
    the first route that matched, and FastAPI makes a route per method), 204 with them for ``OPTIONS``, and
    404 for a path no route has (the page's static files would answer it as a file's path)."""
    methods = {
        method
        for method in ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")
        for route in request.app.routes
        if not isinstance(route, Mount)  # the page's files, mounted at /, take any path
        and route.matches({**request.scope, "method": method})[0] == Match.FULL
    }
    if not methods:
        return _body(404, f"no API path {request.url.path}")
    allow = ", ".join(sorted(methods | {"OPTIONS"}))
    if request.method == "OPTIONS":
        return Response(status_code=204, headers={"Allow": allow})
    return _body(405, f"{request.method} is not allowed here; allowed: {allow}", headers={"Allow": allow})
