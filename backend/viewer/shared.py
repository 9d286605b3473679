"""One 3-D view for the whole server, however many worker processes it runs.

Each worker process runs its own viser view (a browser's view is bridged to whichever worker its WebSocket
reached), so what the view shows is kept in one database row, :class:`storage.models.ViewerSelection`:

- a worker that changes the view (``PUT /viewer``, a pick target) or receives a pick on the terrain writes
  the row and bumps its version;
- every worker polls the row every :data:`SYNC_S` and redraws what another worker chose, and hands picks
  made in another worker's view to its own ``/viewer/events`` clients;
- a mission that another worker executes is drawn from the telemetry that worker commits, and "follow
  missions" switches to a mission that started anywhere.

With one process the row only carries the view across restarts.
"""

from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING, Any

from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError, SQLAlchemyError

from backend.errors import DomainError
from backend.heavy import blocking
from backend.mission_feed import frames_of, samples_after
from backend.missions.state import ACTIVE
from fleet.commands import commands_from_route
from planner.route import Route
from storage.models import MissionRecord, PlanRecord, ViewerSelection

if TYPE_CHECKING:
    from backend.viewer.service import ViewerService

log = logging.getLogger("harp.viewer")
SYNC_S = 0.25
"""How often a worker looks at the shared selection and at the telemetry of a mission run elsewhere."""
ROW_ID = 1
LIVE_ROWS = 120
"""Most telemetry rows drawn per poll (20 frames of 6 modules); a view that fell behind skips older ones."""


class SharedView:
    """The database side of one worker's view; see the module docstring."""

    def __init__(self, viewer: ViewerService) -> None:
        self.viewer = viewer
        self.sessions = viewer.ctx.sessions
        self.me = viewer.ctx.missions.owner
        self.version = -1
        self.pick_seq = 0
        self._last_sample: dict[int, int] = {}
        self._commands: dict[int, list[Any]] = {}

    # -- this worker changed the view ---------------------------------------------------------------------------

    def publish(self, **changes: Any) -> None:
        """Write this worker's selection (``changes`` are row columns, e.g. ``last_pick``)."""
        view, scene = self.viewer.view, self.viewer.scene
        values = {
            "updated_by": self.me,
            "map_id": view.map_id,
            "plan_id": view.plan_id,
            "mission_id": view.mission_id,
            "follow_missions": view.follow_missions,
            "layers": dict(scene.visible) if scene is not None else {},
            "pick_target": scene.pick_target if scene is not None else None,
            **changes,
        }
        picks = int("last_pick" in changes)
        try:
            try:
                self.version, self.pick_seq = self._write(values, picks)
            except IntegrityError:  # another worker made the row at the same moment: update it instead
                self.version, self.pick_seq = self._write(values, picks)
        except SQLAlchemyError as exc:  # this view is right; the other workers' views catch up at the next change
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

    def publish_pick(self, pick: dict[str, Any]) -> None:
        self.publish(last_pick=pick)

    # -- following the other workers -------------------------------------------------------------------------

    async def run(self) -> None:
        while True:
            await asyncio.sleep(SYNC_S)
            try:
                await self.step()
            except Exception:  # keep the view alive through a database hiccup or a deleted record
                log.exception("the view could not follow the shared selection; retrying")

    async def step(self) -> None:
        selection = await blocking(self._read_selection)
        if selection is not None and selection["version"] != self.version:
            await self._apply(selection)
        await self._follow_missions_elsewhere()
        await self._draw_missions_elsewhere()

    def _read_selection(self) -> dict[str, Any] | None:
        with self.sessions() as session:
            row = session.get(ViewerSelection, ROW_ID)
            return _as_dict(row) if row is not None else None

    async def _apply(self, selection: dict[str, Any]) -> None:
        self.version = selection["version"]
        if selection["updated_by"] == self.me:
            return
        viewer = self.viewer
        new_pick = selection["pick_seq"] != self.pick_seq
        self.pick_seq = selection["pick_seq"]
        targets = {k: selection[k] for k in ("map_id", "plan_id", "mission_id")}
        if any(v is not None for v in targets.values()):
            try:
                await viewer.show(**targets, follow_missions=selection["follow_missions"], shared=False)
            except DomainError as exc:  # e.g. the map was deleted since another worker chose it
                log.warning("the shared view names something this worker cannot show: %s", exc.message)
        scene = viewer.scene
        if scene is not None:
            for layer, visible in selection["layers"].items():
                if scene.visible.get(layer) != visible:
                    scene.set_visible(layer, visible)
            if scene.pick_target != selection["pick_target"]:
                viewer.set_pick_target(selection["pick_target"], shared=False)
        if new_pick and selection["last_pick"] is not None:
            viewer.events.publish(selection["last_pick"])  # a click in another worker's view

    async def _follow_missions_elsewhere(self) -> None:
        viewer = self.viewer
        if not viewer.view.follow_missions:
            return
        newest = await blocking(self._newest_active_mission)
        if newest is None or newest == viewer.view.mission_id or viewer.ctx.missions.get(newest) is not None:
            return  # nothing new; a mission of this worker is followed through its own telemetry
        await viewer.show(mission_id=newest, follow_missions=True)

    def _newest_active_mission(self) -> int | None:
        with self.sessions() as session:
            return session.scalar(
                select(MissionRecord.id)
                .where(MissionRecord.state.in_(ACTIVE))
                .order_by(MissionRecord.started_at.desc(), MissionRecord.id.desc())
                .limit(1)
            )

    async def _draw_missions_elsewhere(self) -> None:
        viewer = self.viewer
        mission_id = viewer.view.mission_id
        if mission_id is None or viewer.ctx.missions.get(mission_id) is not None or viewer.scene is None:
            return
        rows, current, commands = await blocking(self._new_samples, mission_id)
        if not rows or viewer.scene is None:
            return
        self._last_sample[mission_id] = rows[-1].id
        for frame in frames_of(rows):
            viewer.scene.update_modules(frame)
        viewer.highlight_command(commands[current] if current is not None and current < len(commands) else None)

    def _new_samples(self, mission_id: int) -> tuple[list[Any], int | None, list[Any]]:
        """The telemetry rows of an active mission run elsewhere since the last drawn, its current command
        index and its commands."""
        with self.sessions() as session:
            mission = session.get(MissionRecord, mission_id)
            if mission is None or mission.state not in ACTIVE:
                return [], None, []
            rows = samples_after(session, mission_id, self._last_sample.get(mission_id, 0), LIVE_ROWS)
            return rows, mission.current_segment, self._commands_of(session, mission)

    def _commands_of(self, session: Any, mission: MissionRecord) -> list[Any]:
        if mission.id not in self._commands:
            plan = session.get(PlanRecord, mission.plan_id)
            route = Route.from_dict(plan.routes[mission.route_index]) if plan is not None else None
            self._commands[mission.id] = commands_from_route(route) if route is not None else []
        return self._commands[mission.id]


def _as_dict(row: ViewerSelection) -> dict[str, Any]:
    keys = ("version", "updated_by", "map_id", "plan_id", "mission_id", "follow_missions", "layers")
    return {k: getattr(row, k) for k in (*keys, "pick_target", "last_pick", "pick_seq")}
