"""A mission's rows: events, segment executions and the mission row on the event loop (short transactions
the executor waits for), telemetry on a writer thread of its own.

Telemetry is the bulk (six modules per sample; at a high speed factor thousands of rows a second). The
executor only turns frames into rows and queues them; :class:`TelemetryWriter` inserts them in order, one
transaction per batch, off the event loop, so a slow disk does not hold up requests, abort included. The
queue is bounded: a writer that falls that far behind makes the executor wait, as the database always did.
:meth:`Recorder.close` drains it; the executor calls it before the mission's final state is written, so a
finished mission has all its telemetry.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from typing import Any

from sqlalchemy import insert, update
from sqlalchemy.orm import Session, sessionmaker

from backend.missions import alerts
from fleet.commands import Command
from fleet.telemetry import FleetEvent, TeamTelemetry
from storage.models import (
    AlertRecord,
    DockingAttemptRecord,
    EventRecord,
    MissionRecord,
    SegmentExecution,
    TelemetrySample,
)

log = logging.getLogger("harp.recorder")

WRITER_QUEUE = 64
"""Telemetry batches (one per executor pump, 20 ms) queued before the executor waits for the writer."""


class TelemetryWriter:
    """Inserts batches of telemetry rows, in the order given, on a thread of its own."""

    def __init__(self, sessions: sessionmaker[Session], name: str) -> None:
        self.sessions = sessions
        self._queue: queue.Queue[list[dict[str, Any]] | None] = queue.Queue(maxsize=WRITER_QUEUE)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()
        self.failed_rows = 0
        """Rows a database error kept out (logged); the mission goes on without them."""

    def submit(self, rows: list[dict[str, Any]]) -> None:
        self._queue.put(rows)

    def close(self) -> None:
        """Write everything queued, then stop the thread (blocks: call it off the event loop)."""
        self._queue.put(None)
        self._thread.join()

    def _run(self) -> None:
        while (rows := self._queue.get()) is not None:
            try:
                with self.sessions() as session, session.begin():
                    session.execute(insert(TelemetrySample), rows)
            except Exception:
                self.failed_rows += len(rows)
                log.exception("%d telemetry rows of mission %s were not stored", len(rows), rows[0]["mission_id"])


class Recorder:
    """Writes a mission's rows. Each call is one short transaction (SQLite WAL or PostgreSQL); telemetry is
    queued for the mission's :class:`TelemetryWriter`."""

    def __init__(self, sessions: sessionmaker[Session], mission_id: int, telemetry_rate_hz: float, owner: str) -> None:
        self.sessions = sessions
        self.mission_id = mission_id
        self.owner = owner
        self.period_s = 1.0 / telemetry_rate_hz
        self._last_sample_t = -1e9
        self._writer: TelemetryWriter | None = None
        self.on_alert: Callable[[dict[str, Any]], None] | None = None
        """Told of every alert an event raised or changed (the run streams them to the page)."""

    def events(self, events: list[FleetEvent], command_index: int | None) -> None:
        if not events:
            return
        with self.sessions() as session, session.begin():
            changed: dict[int, AlertRecord] = {}
            for event in events:
                session.add(
                    EventRecord(
                        mission_id=self.mission_id,
                        t_s=event.t_s,
                        kind=event.kind,
                        module=event.module,
                        data={**event.data, "seq": event.seq, "command_id": event.command_id},
                    )
                )
                for row in alerts.apply(session, self.mission_id, event.t_s, event.kind, event.module, event.data):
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
            told = [alerts.alert_dict(r) for r in changed.values()]
        self._tell(told)

    def note(self, t_s: float, kind: str, data: dict[str, Any] | None = None, module: str | None = None) -> None:
        """An executor's own event (state changes, operator actions)."""
        with self.sessions() as session, session.begin():
            session.add(EventRecord(mission_id=self.mission_id, t_s=t_s, kind=kind, module=module, data=data or {}))
            told = [alerts.alert_dict(r) for r in alerts.apply(session, self.mission_id, t_s, kind, module, data or {})]
        self._tell(told)

    def _tell(self, told: list[dict[str, Any]]) -> None:
        """The alerts an event changed, once committed, to ``on_alert`` (the run streams them)."""
        if self.on_alert is not None:
            for alert in told:
                self.on_alert(alert)

    def telemetry(self, frames: list[TeamTelemetry]) -> None:
        """Queue the frames due at the recording rate for the writer thread."""
        rows = []
        for frame in frames:
            if frame.t_s - self._last_sample_t < self.period_s - 1e-9:
                continue
            self._last_sample_t = frame.t_s
            rows += [self._row(m) for m in frame.modules]
        if rows:
            if self._writer is None:
                self._writer = TelemetryWriter(self.sessions, f"telemetry-{self.mission_id}")
            self._writer.submit(rows)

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

    def close(self) -> None:
        """Store every queued telemetry row (blocks until the writer is done: call it off the event loop)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def mission(self, **values: Any) -> bool:
        """Update the mission row, if this process still owns it; returns whether it did."""
        with self.sessions() as session, session.begin():
            result = session.execute(
                update(MissionRecord)
                .where(MissionRecord.id == self.mission_id, MissionRecord.owner == self.owner)
                .values(**values)
            )
            return bool(result.rowcount)  # type: ignore[attr-defined]

    def segment_started(self, index: int, command: Command, t_s: float, planned_wh: float, length_m: float) -> int:
        with self.sessions() as session, session.begin():
            row = SegmentExecution(
                mission_id=self.mission_id,
                index=index,
                kind=command.kind,
                mode=_command_mode(command),
                state="running",
                started_t_s=t_s,
                length_m=length_m,
                planned_energy_wh=planned_wh,
            )
            session.add(row)
            session.flush()
            return row.id

    def segment_finished(self, row_id: int, state: str, t_s: float, energy: dict[str, float], failure: Any) -> None:
        with self.sessions() as session, session.begin():
            row = session.get(SegmentExecution, row_id)
            if row is not None:
                row.state, row.ended_t_s, row.energy_wh, row.failure = state, t_s, energy, failure


def _command_mode(command: Command) -> str | None:
    return {"drive_assembled": "ground", "fly_formation": "air"}.get(command.kind)
