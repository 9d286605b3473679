"""Operator commands sent with an ``Idempotency-Key``: a repeat is the same command, with the same answer.

A page that times out does not know whether its Pause arrived; it sends the command again with the same key
and must not pause twice, nor be told "the mission is paused already". The first request with a key stores a
receipt (``command_receipts``, shared by every server process), runs the command and writes its answer there;
a repeat waits for that answer and returns it with ``Idempotent-Replayed: true``. Refusals (4xx) are answered
again the same; a 5xx means nothing was done, so its receipt is dropped and a repeat runs the command.

After the IETF draft "The Idempotency-Key HTTP Header Field": a key reused for another request is 422, a
repeat whose first request has not finished after the command timeout is 409.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
from collections.abc import Awaitable, Callable
from typing import Annotated, Any, TypeVar

from fastapi import Header, Response
from pydantic import BaseModel
from sqlalchemy import delete, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from backend.errors import Conflict, DomainError, InvalidInput, NotFound
from backend.heavy import blocking
from storage.models import CommandReceipt, MissionRecord

M = TypeVar("M", bound=BaseModel)

KEY_PATTERN = r"^[A-Za-z0-9._:-]{1,64}$"
REPLAYED_HEADER = "Idempotent-Replayed"
POLL_S = 0.05

IdempotencyKey = Annotated[
    str | None,
    Header(
        alias="Idempotency-Key",
        pattern=KEY_PATTERN,
        description="A client-made id of this command (a UUID, say): a repeat with the same key is the same "
        "command, answered as the first time, with `Idempotent-Replayed: true`",
    ),
]


def fingerprint(action: str, caller: str, body: dict[str, Any]) -> str:
    """What makes two requests the same command."""
    text = json.dumps({"action": action, "caller": caller, "body": body}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class Receipts:
    """The receipts of one database, and the wait for a first request's answer."""

    def __init__(self, sessions: sessionmaker[Session], wait_s: float) -> None:
        self.sessions = sessions
        self.wait_s = wait_s

    async def once(
        self,
        mission_id: int,
        key: str | None,
        *,
        action: str,
        caller: str,
        body: dict[str, Any],
        model: type[M],
        response: Response,
        run: Callable[[], Awaitable[M]],
    ) -> M:
        """``run()`` unless a request with ``key`` ran it already: then that request's answer."""
        if key is None:
            return await run()
        mark = fingerprint(action, caller, body)
        receipt_id = await blocking(self._claim, mission_id, key, mark, caller)
        if receipt_id is None:
            response.headers[REPLAYED_HEADER] = "true"
            status, answer = await self._first_answer(mission_id, key, mark)
            if status >= 400:
                raise _error(status, answer)
            return model.model_validate(answer)
        try:
            result = await run()
        except DomainError as exc:
            if exc.status_code >= 500:
                await blocking(self._drop, receipt_id)
            else:
                await blocking(self._answer, receipt_id, exc.status_code, {"error": exc.message})
            raise
        except BaseException:
            await blocking(self._drop, receipt_id)
            raise
        await blocking(self._answer, receipt_id, 200, result.model_dump(mode="json"))
        return result

    def _claim(self, mission_id: int, key: str, mark: str, caller: str) -> int | None:
        """A new receipt's id, or None when the key has one already."""
        with self.sessions() as session:
            if session.get(MissionRecord, mission_id) is None:
                raise NotFound(f"mission {mission_id} not found")
        try:
            with self.sessions() as session, session.begin():
                row = CommandReceipt(mission_id=mission_id, key=key, fingerprint=mark, caller=caller, state="running")
                session.add(row)
                session.flush()
                return row.id
        except IntegrityError:
            return None

    async def _first_answer(self, mission_id: int, key: str, mark: str) -> tuple[int, dict[str, Any]]:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.wait_s
        while True:
            row = await blocking(self._read, mission_id, key)
            if row is None:  # the first request failed on the server's side and left nothing done: run it now
                raise Conflict("the first request with this Idempotency-Key did nothing; send the command again")
            if row.fingerprint != mark:
                raise InvalidInput("this Idempotency-Key was used for another request; make a new key per command")
            if row.state == "done":
                assert row.status_code is not None and row.response is not None
                return row.status_code, row.response
            if loop.time() > deadline:
                raise Conflict("the first request with this Idempotency-Key is still being run; ask again later")
            await asyncio.sleep(POLL_S)

    def _read(self, mission_id: int, key: str) -> CommandReceipt | None:
        with self.sessions() as session:
            return session.scalar(
                select(CommandReceipt).where(CommandReceipt.mission_id == mission_id, CommandReceipt.key == key)
            )

    def _answer(self, receipt_id: int, status: int, answer: dict[str, Any]) -> None:
        with self.sessions() as session, session.begin():
            row = session.get(CommandReceipt, receipt_id)
            if row is not None:
                row.state, row.status_code, row.response = "done", status, answer

    def _drop(self, receipt_id: int) -> None:
        with self.sessions() as session, session.begin():
            session.execute(delete(CommandReceipt).where(CommandReceipt.id == receipt_id))


def _error(status: int, answer: dict[str, Any]) -> DomainError:
    error = DomainError(str(answer.get("error", "the command was refused")))
    error.status_code = status
    return error
