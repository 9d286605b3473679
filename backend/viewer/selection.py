"""The database side of the one 3-D view a server shows, however many worker processes it runs.

Each worker process runs its own viser view (a browser's view is bridged to whichever worker its WebSocket
reached), so what the view shows is kept in one database row, :class:`storage.models.ViewerSelection`:

- a worker that changes the view (``PUT /viewer``, a pick target) or receives a pick on the terrain writes
  the row and bumps its version;
- every worker polls the row every :data:`SYNC_S` and redraws what another worker chose, and hands picks
  made in another worker's view to its own ``/viewer/events`` clients;
- a mission that another worker executes is drawn from the telemetry that worker commits, and "follow
  missions" switches to a mission that started anywhere.

This module only reads and writes the database (:class:`SelectionStore`); the view that follows it is
:class:`backend.viewer.service.ViewerService`. With one process the row only carries the view across restarts.
"""

from __future__ import annotations

import logging
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError, SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from backend.mission_feed import samples_after
from backend.missions.state import ACTIVE
from fleet.commands import Command, commands_with_replans
from planner.route import Route
from storage.metrics import stored_replans
from storage.models import MissionRecord, PlanRecord, ViewerSelection

log = logging.getLogger("harp.viewer")
SYNC_S = 0.25
"""How often a worker looks at the shared selection and at the telemetry of a mission run elsewhere."""
ROW_ID = 1
LIVE_ROWS = 120
"""Most telemetry rows drawn per poll (20 frames of 6 modules); a view that fell behind skips older ones."""


class SelectionStore:
    """The shared selection row, as one worker sees it, and the missions other workers run."""

    def __init__(self, sessions: sessionmaker[Session], me: str) -> None:
        self.sessions = sessions
        self.me = me
        """This worker's name in ``updated_by`` (its missions' owner name)."""
        self.version = -1
        """The row's version this worker has seen (its own writes included)."""
        self.pick_seq = 0
        self._last_sample: dict[int, int] = {}
        self._commands: dict[int, tuple[int, list[Command], list[tuple[int, Route]]]] = {}
        """Per mission: (re-plans seen, its commands, the routes they come from)."""

    def publish(self, values: dict[str, Any], pick: dict[str, Any] | None = None) -> None:
        """Write this worker's selection (``values`` are row columns; ``pick`` a pick to hand to the others).
        A database that fails is logged, not raised: this view is right, the others catch up at the next change."""
        values = {**values, "updated_by": self.me}
        picks = 0
        if pick is not None:
            values["last_pick"], picks = pick, 1
        try:
            try:
                self.version, self.pick_seq = self._write(values, picks)
            except IntegrityError:  # another worker made the row at the same moment: update it instead
                self.version, self.pick_seq = self._write(values, picks)
        except SQLAlchemyError as exc:
            log.warning("the view's selection could not be shared with the other workers: %s", exc)

    def _write(self, values: dict[str, Any], picks: int) -> tuple[int, int]:
        """One UPDATE, no read first: on SQLite a read-then-write transaction fails outright when another
        connection wrote in between. The first publish anywhere makes the row."""
        bump = {"version": ViewerSelection.version + 1, "pick_seq": ViewerSelection.pick_seq + picks}
        with self.sessions() as session, session.begin():
            row = session.execute(
                update(ViewerSelection)
                .where(ViewerSelection.id == ROW_ID)
                .values(**values, **bump)
                .returning(ViewerSelection.version, ViewerSelection.pick_seq)
            ).first()
            if row is not None:
                return int(row[0]), int(row[1])
            session.add(ViewerSelection(id=ROW_ID, version=0, pick_seq=picks, **values))
        return 0, picks

    def changed_elsewhere(self) -> dict[str, Any] | None:
        """The row, when another worker changed it since this one last looked (None otherwise). Its
        ``new_pick`` says whether it carries a pick this worker has not handed on yet."""
        with self.sessions() as session:
            row = session.get(ViewerSelection, ROW_ID)
            selection = _as_dict(row) if row is not None else None
        if selection is None or selection["version"] == self.version:
            return None
        self.version = selection["version"]
        if selection["updated_by"] == self.me:
            return None
        selection["new_pick"] = selection["pick_seq"] != self.pick_seq
        self.pick_seq = selection["pick_seq"]
        return selection

    def newest_active_mission(self) -> int | None:
        with self.sessions() as session:
            return session.scalar(
                select(MissionRecord.id)
                .where(MissionRecord.state.in_(ACTIVE))
                .order_by(MissionRecord.started_at.desc(), MissionRecord.id.desc())
                .limit(1)
            )

    def new_samples(self, mission_id: int) -> tuple[list[Any], int | None, list[Command], list[tuple[int, Route]]]:
        """The telemetry rows of an active mission run elsewhere since the last ones returned, its current
        command index, its commands and the routes they come from (with its re-plans in flight)."""
        with self.sessions() as session:
            mission = session.get(MissionRecord, mission_id)
            if mission is None or mission.state not in ACTIVE:
                return [], None, [], []
            rows = samples_after(session, mission_id, self._last_sample.get(mission_id, 0), LIVE_ROWS)
            if rows:
                self._last_sample[mission_id] = rows[-1].id
            return rows, mission.current_segment, *self._commands_of(session, mission)

    def _commands_of(self, session: Session, mission: MissionRecord) -> tuple[list[Command], list[tuple[int, Route]]]:
        replans = stored_replans(session, mission.id)
        cached = self._commands.get(mission.id)
        if cached is None or cached[0] != len(replans):
            plan = session.get(PlanRecord, mission.plan_id) if mission.plan_id is not None else None
            route = Route.from_dict(plan.routes[mission.route_index]) if plan is not None else None
            commands, pieces = commands_with_replans(route, replans) if route is not None else ([], [])
            self._commands[mission.id] = (len(replans), commands, pieces)
        _, commands, pieces = self._commands[mission.id]
        return commands, pieces


def _as_dict(row: ViewerSelection) -> dict[str, Any]:
    keys = ("version", "updated_by", "map_id", "plan_id", "mission_id", "follow_missions", "layers")
    return {k: getattr(row, k) for k in (*keys, "pick_target", "last_pick", "pick_seq")}
