"""A mission's rows, written in the order they were made by a journal on a thread of its own.

Everything a run stores (events, telemetry, segment executions, the mission row) goes through one
:class:`Journal`. Records (events, segments, the mission row) are committed at once while the database
answers, as they always were; telemetry is committed by the journal's thread. When the database goes away,
records queue behind each other too, so neither the event loop, the stream nor the team waits for it. Its
rules:

- **In order.** Records are committed in the order they were made, and telemetry in its own order.
- **Nothing lost.** A database that cannot be reached (PostgreSQL restarting, a network cut, SQLite locked
  or its disk full) is waited for: the writes wait in memory, in order, and go in when it answers again.
  Telemetry beyond ``max_backlog_rows`` waiting is the one thing let go (counted and noted): a bound on memory
  through an outage of an hour or more.
- **Nothing twice.** A lost connection may have lost the answer to a commit rather than the commit, so each
  transaction also counts itself on the mission row (``recorded_batches``); a retry first reads the count.
- **Bad data costs its rows only.** A write the database refuses for what it holds (not for being away) is
  logged and left out; the mission goes on.

:meth:`Recorder.committed` waits until everything written so far is in (the executor waits for it before
each command, so the database always knows which commands are done); :meth:`Recorder.close` drains the
journal before a final state.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import itertools
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from sqlalchemy import insert, select, update
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from backend.missions import alerts
from fleet.commands import Command
from fleet.telemetry import FleetEvent, TeamTelemetry
from storage.db import unavailable
from storage.models import (
    AlertRecord,
    DockingAttemptRecord,
    EventRecord,
    Intervention,
    MissionRecord,
    SegmentExecution,
    TelemetrySample,
)

log = logging.getLogger("harp.recorder")

WRITES_PER_TRANSACTION = 200
TELEMETRY_AHEAD = 64
"""Telemetry writes (one per executor pump, 20 ms) that may wait for a database that answers before the
executor waits for the writer, as it always waited for the database (a simulation far faster than real time
is held to what the database can take). A database that is away is not waited for."""
ROWS_PER_TRANSACTION = 5_000
MAX_BACKLOG_ROWS = 600_000
"""Telemetry rows that may wait for the database (about 0.6 GB): at the default 5 Hz for six modules, 5.5 hours
of a database away; at a high simulation speed factor much less."""
RETRY_FIRST_S, RETRY_MAX_S = 0.2, 2.0


@dataclasses.dataclass
class Write:
    """One write of the journal: ``apply(session)`` inside a transaction; ``after(result)`` once committed."""

    apply: Callable[[Session], Any]
    rows: int = 1
    after: Callable[[Any], None] | None = None


_REFUSED = object()
"""The result of a write the database refused for its data."""


class Journal:
    """A mission's writes, committed in order on a thread of its own, waiting out a database that is away.

    Two lanes, each in order: records (events, segments, the mission row: few, and what a resume reads) and
    telemetry (the bulk). A transaction takes the records waiting first, so :meth:`committed` waits for
    them alone and a command is not held up behind a backlog of samples."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        mission_id: int,
        *,
        max_backlog_rows: int = MAX_BACKLOG_ROWS,
        on_availability: Callable[[bool, float], None] | None = None,
    ) -> None:
        self.sessions = sessions
        self.mission_id = mission_id
        self.max_backlog_rows = max_backlog_rows
        self.on_availability = on_availability
        """Told ``(False, since)`` when the database stops answering, ``(True, since)`` when it answers again
        (``since``: ``time.time()`` the outage began), on the journal's thread."""
        self._records: collections.deque[Write] = collections.deque()
        self._telemetry: collections.deque[Write] = collections.deque()
        self._lock = threading.Condition()
        self._transacting = threading.Lock()
        self._records_made = self._records_done = 0
        self._closing = False
        self._waiters: list[tuple[int, asyncio.AbstractEventLoop, asyncio.Future[None]]] = []
        self._batches: int | None = None
        """``recorded_batches`` as of this journal's last commit (None until read)."""
        self.backlog_rows = 0
        self.refused_rows = 0
        """Rows the database refused for their data (logged); the mission goes on without them."""
        self.dropped_rows = 0
        """Telemetry rows let go because ``max_backlog_rows`` were waiting for the database already."""
        self.unavailable_since: float | None = None
        self._thread = threading.Thread(target=self._run, name=f"recorder-{mission_id}", daemon=True)
        self._thread.start()

    # -- the caller's side ------------------------------------------------------------------------------------

    def record(self, write: Write) -> None:
        """A record (never dropped): committed at once in the caller's thread while the database answers and
        no record waits (the executor goes on from what is stored, as it always did), else queued behind the
        records waiting."""
        with self._lock:
            queue = bool(self._records) or self.unavailable_since is not None or self._closing
            if queue:
                self._queue_record(write)
                return
        try:
            (result,) = self._transaction([write])
        except SQLAlchemyError as exc:
            why = unavailable(exc)
            if why is None:
                self._refused(write, exc)
                return
            self._away(why, exc)
            with self._lock:
                self._queue_record(write)  # retried by the journal's thread (which sees if it went in after all)
            return
        _follow_up(self.mission_id, write, result)

    def _queue_record(self, write: Write) -> None:
        self._records.append(write)
        self._records_made += 1
        self.backlog_rows += write.rows
        self._lock.notify_all()

    def telemetry(self, write: Write) -> bool:
        """Queue telemetry rows; False (and counted) if ``max_backlog_rows`` wait already. Blocks while
        :data:`TELEMETRY_AHEAD` writes wait for a database that answers."""
        with self._lock:
            while len(self._telemetry) >= TELEMETRY_AHEAD and self.unavailable_since is None and not self._closing:
                self._lock.wait(1.0)
            if self.backlog_rows + write.rows > self.max_backlog_rows:
                self.dropped_rows += write.rows
                return False
            self._telemetry.append(write)
            self.backlog_rows += write.rows
            self._lock.notify_all()
        return True

    async def committed(self) -> None:
        """Until every record queued so far is committed (or refused for its data)."""
        loop = asyncio.get_running_loop()
        with self._lock:
            if self._records_done >= self._records_made:
                return
            future: asyncio.Future[None] = loop.create_future()
            self._waiters.append((self._records_made, loop, future))
        await future

    def finish(self) -> None:
        """No more writes: the thread commits what is queued, then stops (see :meth:`wait`)."""
        with self._lock:
            self._closing = True
            self._lock.notify_all()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Whether everything queued is committed and the thread stopped, within ``timeout_s`` (blocks)."""
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def close(self, timeout_s: float | None = None) -> int:
        """:meth:`finish`, then :meth:`wait` (blocks: call it off the event loop). With a timeout (a server
        stopping while the database is away), what is still waiting then is given up; returns how many rows
        were."""
        self.finish()
        self.wait(timeout_s)
        with self._lock:
            lost = self.backlog_rows
        if lost:
            log.error("mission %s: %d rows were still waiting for the database and are lost", self.mission_id, lost)
        return lost

    # -- the journal's thread ---------------------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            with self._lock:
                while not self._records and not self._telemetry and not self._closing:
                    self._lock.wait()
                if not self._records and not self._telemetry:
                    return
                records = list(itertools.islice(self._records, WRITES_PER_TRANSACTION))
                samples, rows = [], sum(w.rows for w in records)
                for write in itertools.islice(self._telemetry, WRITES_PER_TRANSACTION - len(records)):
                    if samples and rows + write.rows > ROWS_PER_TRANSACTION:
                        break  # short transactions: a record committed at once waits for one at most
                    samples.append(write)
                    rows += write.rows
            batch = records + samples
            results = self._commit(batch)
            with self._lock:
                for _ in records:
                    self._records.popleft()
                for _ in samples:
                    self._telemetry.popleft()
                self._records_done += len(records)
                self.backlog_rows -= sum(w.rows for w in batch)
                self._wake()
                self._lock.notify_all()
            for write, result in zip(batch, results, strict=True):
                if result is not _REFUSED:
                    _follow_up(self.mission_id, write, result)

    def _wake(self) -> None:
        waiting = []
        for target, loop, future in self._waiters:
            if target <= self._records_done:
                with contextlib.suppress(RuntimeError):  # its loop closed (the server stopped): nobody waits
                    loop.call_soon_threadsafe(_resolve, future)
            else:
                waiting.append((target, loop, future))
        self._waiters = waiting

    def _commit(self, batch: list[Write]) -> list[Any]:
        """``batch`` in one transaction, retried while the database is away; a batch it refuses is tried a
        write at a time, so only the refused write is left out."""
        delay = RETRY_FIRST_S
        while True:
            try:
                results = self._transaction(batch)
            except SQLAlchemyError as exc:
                why = unavailable(exc)
                if why is None:
                    if len(batch) > 1:
                        return [r for write in batch for r in self._commit([write])]
                    self._refused(batch[0], exc)
                    return [_REFUSED]
                self._away(why, exc)
                time.sleep(delay)
                delay = min(RETRY_MAX_S, 2 * delay)
                continue
            self._back()
            return results

    def _refused(self, write: Write, exc: SQLAlchemyError) -> None:
        self.refused_rows += write.rows
        log.error("mission %s: a write of %d rows was refused: %s", self.mission_id, write.rows, exc)

    def _transaction(self, batch: list[Write]) -> list[Any]:
        """``batch`` in one transaction that counts itself (one at a time: the count is this journal's)."""
        with self._transacting:
            return self._counted_transaction(batch)

    def _counted_transaction(self, batch: list[Write]) -> list[Any]:
        if self._batches is None:  # read on its own: SQLite refuses a read transaction's later write at once
            with self.sessions() as session:
                self._batches = session.scalar(
                    select(MissionRecord.recorded_batches).where(MissionRecord.id == self.mission_id)
                )
        with self.sessions() as session, session.begin():
            count = session.scalar(
                update(MissionRecord)
                .where(MissionRecord.id == self.mission_id)
                .values(recorded_batches=MissionRecord.recorded_batches + 1)
                .returning(MissionRecord.recorded_batches)
            )
            if count is not None and self._batches is not None and count > self._batches + 1:
                # the last try was committed and only its answer lost: this one counted it again
                session.rollback()
                self._batches += 1
                return [None] * len(batch)
            results = [write.apply(session) for write in batch]
        self._batches = count
        return results

    def _away(self, why: str, exc: SQLAlchemyError) -> None:
        if self.unavailable_since is None:
            with self._lock:
                self.unavailable_since = time.time()
                self._lock.notify_all()  # a writer held back for the database goes on
            log.warning("mission %s: the database is %s (%s); writes wait, in order", self.mission_id, why, exc.orig)
            if self.on_availability is not None:
                self.on_availability(False, self.unavailable_since)

    def _back(self) -> None:
        if self.unavailable_since is not None:
            since, self.unavailable_since = self.unavailable_since, None
            log.warning("mission %s: the database answers again after %.1f s", self.mission_id, time.time() - since)
            if self.on_availability is not None:
                self.on_availability(True, since)


def _follow_up(mission_id: int, write: Write, result: Any) -> None:
    if write.after is not None:
        try:
            write.after(result)
        except Exception:
            log.exception("mission %s: a committed write's follow-up failed", mission_id)


def _resolve(future: asyncio.Future[None]) -> None:
    if not future.done():
        future.set_result(None)


@dataclasses.dataclass(frozen=True)
class SegmentKey:
    """Which segment execution row a command's end updates: the mission's command ``index`` started at
    ``started_t_s`` (a failed command tried again is another row)."""

    index: int
    started_t_s: float


class Recorder:
    """Writes a mission's rows through its :class:`Journal`."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        mission_id: int,
        telemetry_rate_hz: float,
        owner: str,
        *,
        max_backlog_rows: int = MAX_BACKLOG_ROWS,
    ) -> None:
        self.mission_id = mission_id
        self.owner = owner
        self.period_s = 1.0 / telemetry_rate_hz
        self._last_sample_t = -1e9
        self.on_alert: Callable[[dict[str, Any]], None] | None = None
        """Told of every alert an event raised or changed, once committed (the run streams them to the page)."""
        self.on_availability: Callable[[bool, float], None] | None = None
        """Told when the database stops and starts answering the journal (see :class:`Journal`)."""
        self.journal = Journal(
            sessions, mission_id, max_backlog_rows=max_backlog_rows, on_availability=self._availability
        )

    def _availability(self, up: bool, since: float) -> None:
        if self.on_availability is not None:
            self.on_availability(up, since)

    async def committed(self) -> None:
        await self.journal.committed()

    def close(self, timeout_s: float | None = None) -> int:
        """Commit everything written (blocks: call it off the event loop); see :meth:`Journal.close`."""
        return self.journal.close(timeout_s)

    # -- what a run writes ------------------------------------------------------------------------------------

    def events(self, events: list[FleetEvent], command_index: int | None) -> None:
        if events:
            self.journal.record(Write(lambda s: self._add_events(s, events, command_index), len(events), self._tell))

    def note(self, t_s: float, kind: str, data: dict[str, Any] | None = None, module: str | None = None) -> None:
        """An executor's own event (state changes, operator actions)."""
        self.journal.record(Write(lambda s: self._add_event(s, t_s, kind, module, data or {}), 1, self._tell))

    def telemetry(self, frames: list[TeamTelemetry]) -> None:
        """The frames due at the recording rate."""
        rows = []
        for frame in frames:
            if frame.t_s - self._last_sample_t < self.period_s - 1e-9:
                continue
            self._last_sample_t = frame.t_s
            rows += [self._row(m) for m in frame.modules]
        if rows:
            self.journal.telemetry(Write(lambda s: s.execute(insert(TelemetrySample), rows), len(rows)))

    def mission(self, **values: Any) -> None:
        """Update the mission row, if this process still owns it."""
        fenced = (MissionRecord.id == self.mission_id, MissionRecord.owner == self.owner)
        self.journal.record(Write(lambda s: s.execute(update(MissionRecord).where(*fenced).values(**values))))

    def segment_started(
        self, index: int, command: Command, t_s: float, planned_wh: float, length_m: float
    ) -> SegmentKey:
        row = {
            "mission_id": self.mission_id, "index": index, "kind": command.kind, "mode": _command_mode(command),
            "state": "running", "started_t_s": t_s, "length_m": length_m, "planned_energy_wh": planned_wh,
        }  # fmt: skip
        self.journal.record(Write(lambda s: s.execute(insert(SegmentExecution), [row])))
        return SegmentKey(index, t_s)

    def segment_finished(
        self,
        key: SegmentKey,
        state: str,
        t_s: float,
        energy: dict[str, float],
        failure: Any,
        mission: dict[str, Any] | None = None,
    ) -> None:
        """The segment's end, and with it (one transaction) the mission row's ``mission`` values."""
        which = (
            SegmentExecution.mission_id == self.mission_id,
            SegmentExecution.index == key.index,
            SegmentExecution.started_t_s == key.started_t_s,
            SegmentExecution.state == "running",  # not the row of the same command cut short before a resume
        )
        values = {"state": state, "ended_t_s": t_s, "energy_wh": energy, "failure": failure}
        fenced = (MissionRecord.id == self.mission_id, MissionRecord.owner == self.owner)

        def apply(session: Session) -> None:
            session.execute(update(SegmentExecution).where(*which).values(**values))
            if mission:
                session.execute(update(MissionRecord).where(*fenced).values(**mission))

        self.journal.record(Write(apply))

    def segments_cut_short(self, t_s: float) -> None:
        """Close the rows of commands a stopped server left running: a resumed run flies such a command again,
        from the same mission time, and its end must not be taken for theirs."""
        running = (SegmentExecution.mission_id == self.mission_id, SegmentExecution.state == "running")
        failure = {"code": "interrupted", "message": "the server executing the mission stopped"}
        self.journal.record(
            Write(
                lambda s: s.execute(
                    update(SegmentExecution).where(*running).values(state="interrupted", ended_t_s=t_s, failure=failure)
                )
            )
        )

    def intervention_ended(self, row_id: int, t_s: float) -> None:
        self.journal.record(
            Write(lambda s: s.execute(update(Intervention).where(Intervention.id == row_id).values(ended_t_s=t_s)))
        )

    # -- inside the journal's transactions --------------------------------------------------------------------

    def _add_events(self, session: Session, events: list[FleetEvent], command_index: int | None) -> list[AlertRecord]:
        changed: dict[int, AlertRecord] = {}
        for event in events:
            data = {**event.data, "seq": event.seq, "command_id": event.command_id}
            for row in self._add_event(session, event.t_s, event.kind, event.module, data, event.data):
                changed[row.id] = row
            if event.kind == "docking_attempt":
                a = event.data
                session.add(
                    DockingAttemptRecord(
                        mission_id=self.mission_id,
                        segment_index=command_index if command_index is not None else -1,
                        attempt=int(a.get("attempt", 1)),
                        t_s=float(a.get("t_s", event.t_s)),
                        touchdown_error_m=float(a["touchdown_error_m"]),
                        locks_engaged=list(a.get("locks_engaged", [])),
                        success=bool(a.get("success", False)),
                    )
                )
        return list(changed.values())

    def _add_event(
        self,
        session: Session,
        t_s: float,
        kind: str,
        module: str | None,
        data: dict[str, Any],
        judged: dict[str, Any] | None = None,
    ) -> list[AlertRecord]:
        """The event row and the alerts it raises or changes (judged on ``judged``, else ``data``)."""
        session.add(EventRecord(mission_id=self.mission_id, t_s=t_s, kind=kind, module=module, data=data))
        return alerts.apply(session, self.mission_id, t_s, kind, module, data if judged is None else judged)

    def _tell(self, changed: list[AlertRecord] | None) -> None:
        """The alerts an event changed, once committed, to ``on_alert``."""
        if self.on_alert is not None:
            for row in changed or ():
                self.on_alert(alerts.alert_dict(row))

    def _row(self, m: Any) -> dict[str, Any]:
        geo = m.geo or (None, None, None)
        return {
            "mission_id": self.mission_id,
            "t_s": m.t_s,
            "module": m.module,
            "x_m": m.position_m[0],
            "y_m": m.position_m[1],
            "z_m": m.position_m[2],
            "yaw_deg": m.yaw_deg,
            "vx_mps": m.velocity_mps[0],
            "vy_mps": m.velocity_mps[1],
            "vz_mps": m.velocity_mps[2],
            "mode": m.mode,
            "battery_fraction": m.battery_soc,
            "energy_used_wh": m.energy_used_wh,
            "link_ok": m.link == "ok",
            "locks": list(m.locks),
            "lat_deg": geo[0],
            "lon_deg": geo[1],
            "alt_m": geo[2],
        }


def _command_mode(command: Command) -> str | None:
    return {"drive_assembled": "ground", "fly_formation": "air"}.get(command.kind)
