"""The mission recorder: telemetry stored in order and in full by its writer thread, never by the caller's."""

from __future__ import annotations

import threading

from sqlalchemy import event, func, select

from backend.missions.recorder import Recorder
from fleet.geometry import MODULES
from fleet.telemetry import ModuleTelemetry, TeamTelemetry
from storage.models import TelemetrySample


def frame(t_s: float) -> TeamTelemetry:
    modules = tuple(
        ModuleTelemetry(m, t_s, (t_s, 1.0, 0.5), 0.0, (1.0, 0.0, 0.0), "flying", (True,), 0.9, 0.1 * t_s, "ok", None)
        for m in MODULES
    )
    return TeamTelemetry(t_s, modules)


def test_telemetry_is_stored_in_full_and_in_order_by_the_writer_thread(db_engine, db_session_factory, add_mission):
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
    recorder.close()
    with db_session_factory() as session:
        rows = session.execute(
            select(TelemetrySample.t_s, TelemetrySample.module)
            .where(TelemetrySample.mission_id == mission_id)
            .order_by(TelemetrySample.id)
        ).all()
    assert len(rows) == 20 * len(MODULES)
    assert [t for t, _ in rows] == sorted(t for t, _ in rows)
    assert inserting == {f"telemetry-{mission_id}"}  # never the caller's thread (the event loop's)
    event.remove(db_engine, "before_cursor_execute", watch)


def test_a_database_error_costs_its_rows_not_the_mission(db_session_factory, add_mission):
    with db_session_factory() as session, session.begin():
        mission_id = add_mission(session, state="running").id
    recorder = Recorder(db_session_factory, mission_id, telemetry_rate_hz=10.0, owner="test")
    recorder.telemetry([frame(0.0)])
    assert recorder._writer is not None
    recorder._writer.submit([{"mission_id": mission_id, "t_s": "not a time", "module": None}])  # refused
    recorder.telemetry([frame(1.0)])
    writer = recorder._writer
    recorder.close()
    assert writer.failed_rows == 1
    with db_session_factory() as session:
        stored = session.scalar(
            select(func.count()).select_from(TelemetrySample).where(TelemetrySample.mission_id == mission_id)
        )
    assert stored == 2 * len(MODULES)
