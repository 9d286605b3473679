"""How server processes that share one database (API workers on PostgreSQL) share the missions.

- **Ownership.** The process that starts a mission owns it and executes it: ``missions.owner`` names it
  (``host:pid:nonce``) and ``owner_seen_at`` is its lease, renewed every :data:`HEARTBEAT_S`. The owner's
  writes to the mission row are fenced by ``owner``, so a process that stalled past its lease and was
  taken over writes nothing more there; it notices at its next heartbeat and stops its run.
- **Dead owners.** Every process, at start and then every heartbeat, marks an active mission
  ``interrupted`` when its lease is older than ``HARP_OWNER_LEASE_S``, or at once when its owner is a
  process of this host that is gone (a restarted server need not wait out the lease). Any process may then
  resume it from the segment after the last completed one.
- **Operator commands** (pause, resume, abort, take over, hand back) are run by the process a request
  reaches when it owns the mission; otherwise they are queued in ``mission_commands``. The owner polls
  the queue every :data:`POLL_S`, runs each command once and writes its result (or its error's status and
  message), which the requesting process returns to its client unchanged.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
import time
from collections.abc import Sequence
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from backend.errors import Conflict, DomainError, NotFound
from backend.heavy import blocking
from backend.missions.manager import MissionManager
from backend.missions.run import MissionRun
from backend.missions.state import ACTIVE, MissionState
from storage.db import unavailable
from storage.metrics import stored_end_t
from storage.models import EventRecord, Intervention, MissionCommand, MissionRecord, utcnow

log = logging.getLogger("harp.coordination")

HEARTBEAT_S = 1.0
"""How often an owner renews its leases and every process looks for missions of dead owners."""
POLL_S = 0.05
"""How often an owner looks for queued commands of its missions (and a requester for their results)."""

_live_owners: set[str] = set()
"""Owners alive in this process (several apps may run in one process, e.g. in tests)."""


class OwnerUnavailable(DomainError):
    status_code = 503


async def run_command(run: MissionRun, action: str, params: dict[str, Any]) -> dict[str, Any]:
    """Run an operator command on a mission this process executes; the result is JSON-ready."""
    if action == "pause":
        await run.pause(params.get("operator", ""))
    elif action == "resume":
        await run.resume()
    elif action == "abort":
        await run.abort()
    elif action == "intervention_begin":
        return {"intervention_id": await run.begin_intervention(params["reason"], params["operator"], params["module"])}
    elif action == "intervention_end":
        return {"intervention_id": await run.end_intervention(params["operator"])}
    elif action == "goal":
        return await run.change_goal((float(params["goal"][0]), float(params["goal"][1])))
    elif action == "object":
        x0, y0, x1, y1 = (float(v) for v in params["box"])
        return await run.report_object((x0, y0, x1, y1), float(params["height_m"]))
    else:
        raise ValueError(f"unknown mission command {action!r}")
    return {}


class Coordinator:
    """One process's share of the work: leases, reaping dead owners' missions, serving queued commands."""

    def __init__(self, manager: MissionManager, *, lease_s: float, command_timeout_s: float) -> None:
        self.manager = manager
        self.sessions: sessionmaker[Session] = manager.sessions
        self.lease_s = lease_s
        self.command_timeout_s = command_timeout_s
        self._task: asyncio.Task[None] | None = None

    @property
    def owner(self) -> str:
        return self.manager.owner

    async def start(self) -> Coordinator:
        _live_owners.add(self.owner)
        interrupted = await blocking(self.reap)
        if interrupted:
            log.warning("missions %s were left unfinished by a stopped server: marked interrupted", interrupted)
        self._task = asyncio.create_task(self._loop(), name="coordination")
        return self

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        _live_owners.discard(self.owner)

    async def _loop(self) -> None:
        ticks_per_heartbeat = max(1, round(HEARTBEAT_S / POLL_S))
        tick = 0
        in_contact_since: float | None = time.monotonic()
        """Since when every step reached the database (None: the last one did not)."""
        while True:
            try:
                if self.manager.runs:
                    await self.serve_commands()
                if tick % ticks_per_heartbeat == 0:
                    await self.heartbeat()
                    # Another owner's stale lease says it is gone only if this process could have seen it
                    # renew: after an outage of our own, every lease looks stale until its owner renews.
                    trusted = in_contact_since is not None and time.monotonic() - in_contact_since >= self.lease_s
                    interrupted = await blocking(self.reap, trusted)
                    if interrupted:
                        log.warning("missions %s lost their server: marked interrupted", interrupted)
                in_contact_since = in_contact_since or time.monotonic()
            except Exception as exc:  # a database hiccup must not end coordination for the life of the process
                if unavailable(exc) is None:
                    log.exception("coordination step failed; retrying")
                elif in_contact_since is not None:  # one line per outage, not one a second
                    log.warning("coordination waits for the database: %s", getattr(exc, "orig", exc))
                in_contact_since = None
            tick += 1
            await asyncio.sleep(POLL_S)

    # -- leases ----------------------------------------------------------------------------------------------

    async def heartbeat(self) -> None:
        """Renew the lease (and the mission time others read) of every mission this process runs; stop a
        run whose mission another process took over."""
        runs = list(self.manager.runs.values())
        renewed = await blocking(self._renew, [(run.mission_id, run.t_s) for run in runs])
        for run, kept in zip(runs, renewed, strict=True):
            if not kept and not run.finishing and run.task is not None and not run.task.done():
                log.error("mission %s was taken over by another process: stopping this run", run.mission_id)
                run.lease_lost = True
                run.task.cancel()

    def _renew(self, missions: list[tuple[int, float]]) -> list[bool]:
        now = utcnow()
        renewed = []
        for mission_id, t_s in missions:
            with self.sessions() as session, session.begin():
                result = session.execute(
                    update(MissionRecord)
                    .where(MissionRecord.id == mission_id, MissionRecord.owner == self.owner)
                    .values(owner_seen_at=now, mission_time_s=t_s)
                )
                renewed.append(bool(result.rowcount))  # type: ignore[attr-defined]
        return renewed

    def reap(self, judge_leases: bool = True) -> list[int]:
        """Mark active missions whose owner is gone ``interrupted``; returns their ids. Without
        ``judge_leases``, only owners known to be gone (processes of this host that no longer run)."""
        cutoff = utcnow() - timedelta(seconds=self.lease_s)
        with self.sessions() as session:
            candidates = session.execute(
                select(MissionRecord.id, MissionRecord.owner, MissionRecord.owner_seen_at).where(
                    MissionRecord.state.in_(ACTIVE)
                )
            ).all()
        reaped = []
        for mission_id, owner, seen_at in candidates:
            if owner == self.owner:
                continue
            fresh = seen_at is not None and (seen_at >= cutoff or not judge_leases)
            if owner is not None and fresh and not owner_is_gone(owner):
                continue
            if self._interrupt(mission_id, owner, seen_at):
                reaped.append(mission_id)
        return reaped

    def _interrupt(self, mission_id: int, owner: str | None, seen_at: datetime | None) -> bool:
        """Compare-and-set on the owner and lease that were read: an owner that renewed meanwhile keeps it."""
        same_owner = MissionRecord.owner.is_(None) if owner is None else MissionRecord.owner == owner
        lease = MissionRecord.owner_seen_at
        same_lease = lease.is_(None) if seen_at is None else lease == seen_at
        with self.sessions() as session, session.begin():
            taken = session.execute(
                update(MissionRecord)
                .where(MissionRecord.id == mission_id, MissionRecord.state.in_(ACTIVE), same_owner, same_lease)
                .values(
                    state=MissionState.INTERRUPTED,
                    owner=None,
                    current_segment=None,
                    phase=None,
                    awaiting_operator=False,
                )
            ).rowcount  # type: ignore[attr-defined]
            if not taken:
                return False  # another process got there first, or the owner renewed in between
            t = stored_end_t(session, mission_id)  # where a resume's clock goes on from, too
            session.add(
                EventRecord(
                    mission_id=mission_id,
                    t_s=t,
                    kind="mission_interrupted",
                    data={"message": "the server executing the mission stopped", "owner": owner},
                )
            )
            session.execute(
                update(Intervention)
                .where(Intervention.mission_id == mission_id, Intervention.ended_t_s.is_(None))
                .values(ended_t_s=t)
            )
            session.execute(
                update(MissionCommand)
                .where(MissionCommand.mission_id == mission_id, MissionCommand.state == "pending")
                .values(state="failed", result=_error_result(Conflict(f"mission {mission_id} was interrupted")))
            )
            return True

    # -- commands ----------------------------------------------------------------------------------------------

    async def command(self, mission_id: int, action: str, params: dict[str, Any]) -> dict[str, Any]:
        """Run an operator command here when this process owns the mission, else through its owner."""
        run = self.manager.get(mission_id)
        if run is not None:
            return await run_command(run, action, params)
        command_id = await blocking(self._enqueue, mission_id, action, params)
        return await self._await_result(command_id, mission_id)

    def _enqueue(self, mission_id: int, action: str, params: dict[str, Any]) -> int:
        """Queue a command for the mission's owner, if it has a live one; returns the command's id."""
        with self.sessions() as session, session.begin():
            mission = session.get(MissionRecord, mission_id)
            if mission is None:
                raise NotFound(f"mission {mission_id} not found")
            if mission.state not in ACTIVE or mission.owner is None:
                raise Conflict(f"mission {mission_id} is {mission.state}; only a running or paused mission takes this")
            if mission.owner_seen_at is None or utcnow() - mission.owner_seen_at > timedelta(seconds=self.lease_s):
                raise Conflict(
                    f"the server executing mission {mission_id} stopped answering; the mission will be marked "
                    "interrupted, and can then be resumed"
                )
            row = MissionCommand(mission_id=mission_id, action=action, params=params, state="pending")
            session.add(row)
            session.flush()
            return row.id

    async def _await_result(self, command_id: int, mission_id: int) -> dict[str, Any]:
        """The owner's answer; a command it never took is expired (it can then never run) and refused."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.command_timeout_s
        while True:
            await asyncio.sleep(POLL_S)
            state, result, mission_state = await blocking(self._command_state, command_id, mission_id)
            if state == "done":
                return result
            if state == "failed":
                raise _error_from_result(result)
            ended = mission_state not in ACTIVE
            if not ended and loop.time() < deadline:
                continue
            if await blocking(self._expire, command_id):
                if ended:
                    raise Conflict(f"mission {mission_id} is {mission_state}; nothing was done")
                raise OwnerUnavailable(
                    f"the server executing mission {mission_id} did not take the command within "
                    f"{self.command_timeout_s:g} s; nothing was done, try again"
                )
            deadline = loop.time() + self.command_timeout_s  # the owner took it: wait for its answer

    def _command_state(self, command_id: int, mission_id: int) -> tuple[str, dict[str, Any], str | None]:
        with self.sessions() as session:
            row = session.get(MissionCommand, command_id)
            assert row is not None
            mission_state = session.scalar(select(MissionRecord.state).where(MissionRecord.id == mission_id))
            return row.state, row.result or {}, mission_state

    def _expire(self, command_id: int) -> bool:
        with self.sessions() as session, session.begin():
            return bool(
                session.execute(
                    update(MissionCommand)
                    .where(MissionCommand.id == command_id, MissionCommand.state == "pending")
                    .values(state="expired", handled_at=utcnow())
                ).rowcount  # type: ignore[attr-defined]
            )

    async def serve_commands(self) -> None:
        """Run the queued commands of the missions this process owns, oldest first, each exactly once."""
        for command_id, mission_id, action, params in await blocking(self._pending, list(self.manager.runs)):
            run = self.manager.get(mission_id)
            if run is None or not await blocking(self._claim, command_id):
                continue
            try:
                result, state = await run_command(run, action, params), "done"
            except DomainError as exc:
                result, state = _error_result(exc), "failed"
            except Exception as exc:
                log.exception("queued command %s (%s) of mission %s failed", command_id, action, mission_id)
                result, state = {"status": 500, "message": f"the command failed: {exc}"}, "failed"
            await blocking(self._answer, command_id, state, result)

    def _pending(self, mission_ids: list[int]) -> Sequence[Any]:
        with self.sessions() as session:
            return session.execute(
                select(MissionCommand.id, MissionCommand.mission_id, MissionCommand.action, MissionCommand.params)
                .where(MissionCommand.state == "pending", MissionCommand.mission_id.in_(mission_ids))
                .order_by(MissionCommand.id)
            ).all()

    def _answer(self, command_id: int, state: str, result: dict[str, Any]) -> None:
        with self.sessions() as session, session.begin():
            session.execute(
                update(MissionCommand)
                .where(MissionCommand.id == command_id)
                .values(state=state, result=result, handled_at=utcnow())
            )

    def _claim(self, command_id: int) -> bool:
        with self.sessions() as session, session.begin():
            return bool(
                session.execute(
                    update(MissionCommand)
                    .where(MissionCommand.id == command_id, MissionCommand.state == "pending")
                    .values(state="running", handled_by=self.owner)
                ).rowcount  # type: ignore[attr-defined]
            )


def owner_is_gone(owner: str) -> bool:
    """Whether ``owner`` (``host:pid:nonce``) is a process of this host that no longer runs, or an earlier
    app of this very process. Owners on other hosts are judged by their lease alone."""
    host, _, rest = owner.partition(":")
    pid_text, _, _nonce = rest.partition(":")
    if host != socket.gethostname() or not pid_text.isdigit():
        return False
    pid = int(pid_text)
    if pid == os.getpid():
        return owner not in _live_owners
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _error_result(exc: DomainError) -> dict[str, Any]:
    return {"status": exc.status_code, "message": exc.message}


def _error_from_result(result: dict[str, Any]) -> DomainError:
    error = DomainError(str(result.get("message", "the command failed")))
    error.status_code = int(result.get("status", 409))
    return error
