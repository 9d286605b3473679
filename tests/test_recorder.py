"""The mission recorder's journal: rows stored in order and in full, telemetry by its own thread, a database
that is away waited out with nothing lost, and a commit whose answer was lost not written twice."""

from __future__ import annotations

import sqlite3
import threading
import time

import pytest
from sqlalchemy import event, insert, select
from sqlalchemy.exc import OperationalError

from backend.missions.recorder import Recorder, Write
from fleet.commands import Dock
from fleet.geometry import MODULES
from fleet.telemetry import FleetEvent, ModuleTelemetry, TeamTelemetry
from storage.db import make_engine, migrate, session_factory, sqlite_url
from storage.models import EventRecord, MissionRecord, SegmentExecution, TelemetrySample


def frame(t_s: float) -> TeamTelemetry:
    modules = tuple(
        ModuleTelemetry(m, t_s, (t_s, 1.0, 0.5), 0.0, (1.0, 0.0, 0.0), "flying", (True,), 0.9, 0.1 * t_s, "ok", None)
        for m in MODULES
    )
    return TeamTelemetry(t_s, modules)


def fleet_event(seq: int) -> FleetEvent:
    return FleetEvent(seq=seq, t_s=0.1 * seq, kind="segment_progress", command_id=1, data={"n": seq})


def stored(sessions, mission_id):
    with sessions() as session:
        samples = session.execute(
            select(TelemetrySample.t_s, TelemetrySample.module)
            .where(TelemetrySample.mission_id == mission_id)
            .order_by(TelemetrySample.id)
        ).all()
        events = session.scalars(
            select(EventRecord.data).where(EventRecord.mission_id == mission_id).order_by(EventRecord.id)
        ).all()
    return samples, [e["seq"] for e in events]


def test_telemetry_is_stored_in_full_and_in_order_by_the_journal_thread(db_engine, db_session_factory, add_mission):
    with db_session_factory() as session, session.begin():
        mission_id = add_mission(session, state="running").id
    inserting: set[str] = set()

    @event.listens_for(db_engine, "before_cursor_execute")
    def watch(conn, cursor, statement, parameters, context, executemany):
        if statement.lstrip().upper().startswith("INSERT INTO TELEMETRY"):
            inserting.add(threading.current_thread().name)

    recorder = Recorder(db_session_factory, mission_id, telemetry_rate_hz=10.0, owner="test")
    for batch in range(20):  # 20 pumps of 5 frames at 50 Hz: one in five is due at 10 Hz
        recorder.telemetry([frame(0.02 * (5 * batch + k)) for k in range(5)])
    assert recorder.close() == 0
    samples, _ = stored(db_session_factory, mission_id)
    assert len(samples) == 20 * len(MODULES)
    assert [t for t, _ in samples] == sorted(t for t, _ in samples)
    assert inserting == {f"recorder-{mission_id}"}  # never the caller's thread (the event loop's)
    event.remove(db_engine, "before_cursor_execute", watch)


def test_a_database_error_costs_its_rows_not_the_mission(db_session_factory, add_mission):
    with db_session_factory() as session, session.begin():
        mission_id = add_mission(session, state="running").id
    recorder = Recorder(db_session_factory, mission_id, telemetry_rate_hz=10.0, owner="test")
    recorder.telemetry([frame(0.0)])
    refused = [{"mission_id": mission_id, "t_s": 0.5, "module": None}]  # a sample of no module: NOT NULL
    recorder.journal.record(Write(lambda s: s.execute(insert(TelemetrySample), refused)))
    recorder.events([fleet_event(1)], None)
    recorder.telemetry([frame(1.0)])
    recorder.close()
    samples, seqs = stored(db_session_factory, mission_id)
    assert len(samples) == 2 * len(MODULES) and seqs == [1] and recorder.journal.refused_rows == 1


@pytest.fixture
def locked_sqlite(tmp_path):
    """A real SQLite file whose writers give up after 50 ms of a lock, and a way to hold its write lock."""
    path = tmp_path / "harp.db"
    migrate(make_engine(sqlite_url(path)))
    engine = make_engine(sqlite_url(path))
    engine.pool.dispose()
    event.listen(engine, "connect", lambda conn, _: conn.execute("PRAGMA busy_timeout = 50"))
    sessions = session_factory(engine)
    with sessions() as session, session.begin():
        session.add(MissionRecord(fleet="sim", state="running", owner="test"))
    holder = sqlite3.connect(path, timeout=5, isolation_level=None)
    yield sessions, holder
    holder.close()
    engine.dispose()


def test_a_locked_database_is_waited_out_in_order_with_nothing_lost(locked_sqlite):
    sessions, holder = locked_sqlite
    told: list[bool] = []
    recorder = Recorder(sessions, 1, telemetry_rate_hz=10.0, owner="test")
    recorder.on_availability = lambda up, since: told.append(up)
    recorder.events([fleet_event(1)], None)
    recorder.telemetry([frame(0.0)])
    holder.execute("BEGIN EXCLUSIVE")  # another process holds the database: every write fails
    for k in range(2, 40):
        recorder.events([fleet_event(k)], None)  # never blocks the caller, never raises
        recorder.telemetry([frame(0.1 * k)])
    deadline = time.monotonic() + 10
    while recorder.journal.unavailable_since is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert recorder.journal.unavailable_since is not None and recorder.journal.backlog_rows > 0
    time.sleep(0.5)
    holder.execute("COMMIT")  # it lets go
    assert recorder.close(timeout_s=30) == 0
    samples, seqs = stored(sessions, 1)
    assert seqs == list(range(1, 40))  # every event, once, in order
    assert [t for t, m in samples if m == "payload"] == pytest.approx([0.1 * k for k in [0, *range(2, 40)]])
    assert told == [False, True]


def test_a_commit_whose_answer_was_lost_is_not_written_twice(locked_sqlite):
    """The connection drops after the database committed but before it said so: the retry sees the
    transaction counted and leaves it."""
    sessions, _holder = locked_sqlite
    engine = sessions.kw["bind"]
    recorder = Recorder(sessions, 1, telemetry_rate_hz=10.0, owner="test")
    recorder.events([fleet_event(1)], None)
    lost = {"answers": 1}

    @event.listens_for(engine, "commit")
    def answer_lost(conn):
        if lost["answers"] and threading.current_thread().name.startswith("recorder-"):
            lost["answers"] -= 1
            conn.connection.commit()  # the database has it...
            raise OperationalError("COMMIT", {}, sqlite3.OperationalError("disk I/O error"))  # ...the client not

    recorder.journal.unavailable_since = time.time()  # queue the next writes for the journal's thread
    recorder.events([fleet_event(2)], None)
    recorder.events([fleet_event(3)], None)
    assert recorder.close(timeout_s=30) == 0
    event.remove(engine, "commit", answer_lost)
    assert lost["answers"] == 0
    _, seqs = stored(sessions, 1)
    assert seqs == [1, 2, 3]


def test_a_command_flown_again_after_a_resume_ends_its_own_row_only(db_session_factory, add_mission):
    """A server killed just after command 2 started leaves its row running; the resumed run starts command 2
    again at the same mission time. Only the new row may end as succeeded, the old one as interrupted."""
    with db_session_factory() as session, session.begin():
        mission_id = add_mission(session, state="running").id
    command = Dock(x=1.0, y=0.0, heading_deg=0.0)
    first = Recorder(db_session_factory, mission_id, telemetry_rate_hz=10.0, owner="first")
    first.segment_started(2, command, 12.5, 3.0, 4.0)
    first.close()  # killed here: no end for command 2

    second = Recorder(db_session_factory, mission_id, telemetry_rate_hz=10.0, owner="first")
    second.segments_cut_short(12.5)
    key = second.segment_started(2, command, 12.5, 3.0, 4.0)
    second.segment_finished(key, "succeeded", 14.0, {"rover1": 1.0}, None)
    second.close()
    with db_session_factory() as session:
        rows = session.execute(
            select(SegmentExecution.state, SegmentExecution.ended_t_s)
            .where(SegmentExecution.mission_id == mission_id)
            .order_by(SegmentExecution.id)
        ).all()
    assert [tuple(r) for r in rows] == [("interrupted", 12.5), ("succeeded", 14.0)]
