"""The missions this server process executes: started, looked up, finished and measured, stopped with the server.

A server that stops mid-mission loses nothing committed; once its lease lapses (or at once, when the next
server on this host sees the process is gone) its unfinished missions are marked ``interrupted`` and can be
resumed from the segment after the last completed one, by any server process sharing the database. Writes to
the mission row are fenced by the owner: a process whose lease was taken over writes nothing more there
(:mod:`backend.coordination`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
import uuid
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import update
from sqlalchemy.orm import Session, sessionmaker

from backend.errors import Conflict, InvalidInput, NotFound
from backend.heavy import blocking
from backend.missions.run import MissionRun, RunServices
from backend.missions.state import STARTABLE, MissionState
from fleet.commands import FlySurvey, commands_from_route
from fleet.telemetry import TeamTelemetry
from planner.fence import Fence, fence_from_geojson
from planner.platforms import PlatformParams, default_platform_params, recorded_params
from planner.route import Route
from storage.db import unavailable
from storage.metrics import stored_charge, stored_end_t, stored_replans
from storage.models import MapRecord, MissionRecord, PlanRecord, utcnow

log = logging.getLogger("harp.executor")


class MissionManager:
    """The missions this server process executes; created and closed in the app's lifespan."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        *,
        telemetry_rate_hz: float,
        docking_retries: int,
        energy_margin: float = 0.25,
        load_terrain: Any = None,
        load_world: Any = None,
        load_planner: Any = None,
        make_survey_map: Any = None,
    ) -> None:
        self.sessions = sessions
        self.load_terrain = load_terrain
        """``load_terrain(map_record) -> TerrainMap`` for the fleet's ground heights and geo origin."""
        self.load_world = load_world
        """``load_world(map_record) -> (N, 3) points or None``: the map's source cloud, the world a simulated
        fleet can hit."""
        self.telemetry_rate_hz = telemetry_rate_hz
        self.docking_retries = docking_retries
        self.owner = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        """This process's name as a mission owner (see :mod:`backend.coordination`)."""
        self.runs: dict[int, MissionRun] = {}
        self.telemetry_listeners: list[Any] = []
        self.services = RunServices(
            sessions, self.owner, telemetry_rate_hz, docking_retries, self.notify_telemetry, self.mission_finished,
            load_planner, energy_margin, make_survey_map,
        )  # fmt: skip

    async def start(self, mission_id: int) -> MissionRun:
        """Start a new mission, or resume an interrupted one. Its record is read and its map and world loaded
        off the event loop (a site's terrain and cloud take seconds to read, and every live page waits on the
        loop), then it is claimed with a compare-and-set on the state that was read."""
        if mission_id in self.runs:
            raise Conflict(f"mission {mission_id} is already running")
        start = await blocking(self._prepare, mission_id)
        if mission_id in self.runs:  # started by a second request while this one read
            raise Conflict(f"mission {mission_id} is already running")
        with self.sessions() as session, session.begin():
            claimed = session.execute(
                update(MissionRecord)
                .where(MissionRecord.id == mission_id, MissionRecord.state == start.state)
                .values(
                    state=MissionState.RUNNING,
                    owner=self.owner,
                    owner_seen_at=utcnow(),
                    phase=None,
                    awaiting_operator=False,
                    started_at=start.record.started_at or utcnow(),
                )
            )
            if claimed.rowcount != 1:  # type: ignore[attr-defined]
                raise Conflict(f"mission {mission_id} was started by another process")
        run = MissionRun(
            self.services, start.record, start.route, start_at=start.start_at, terrain=start.terrain,
            params=start.params, replans=start.replans, survey=start.survey, resumed_charge=start.charge,
            start_t_s=start.start_t_s, fence=start.fence, world=start.world,
        )  # fmt: skip
        self.runs[mission_id] = run
        data: dict[str, Any] = {"from_segment": start.start_at, "owner": self.owner}
        if start.resumed:
            run.recorder.segments_cut_short(start.start_t_s)
            data["battery_soc"] = {m: round(soc, 4) for m, soc in sorted((start.charge or {}).items())}
        run.recorder.note(start.start_t_s, "mission_resumed" if start.resumed else "mission_started", data)
        run.task = asyncio.create_task(run.run(), name=f"mission-{mission_id}")
        return run

    def _prepare(self, mission_id: int) -> _Start:
        """What a run starts from: the record as read, its route or survey, and its map, fence and world."""
        with self.sessions() as session:
            record = session.get(MissionRecord, mission_id)
            if record is None:
                raise NotFound(f"mission {mission_id} not found")
            if record.state not in STARTABLE:
                raise Conflict(f"mission {mission_id} is {record.state}; only a new or interrupted mission starts")
            resumed = record.state == MissionState.INTERRUPTED
            start = _Start(
                record=record, state=MissionState(record.state), start_at=record.last_completed_segment + 1,
                charge=stored_charge(session, mission_id) if resumed else None,
                start_t_s=stored_end_t(session, mission_id) if resumed else 0.0,  # the clock goes on, not from 0
            )  # fmt: skip
            if record.kind == "survey":  # one command: flown again from its start after an interruption
                start.survey, start.start_at = FlySurvey.from_dict((record.survey or {})["command"]), 0
                reference = session.get(MapRecord, record.map_id)
                start.terrain = self.load_terrain(reference) if self.load_terrain is not None and reference else None
                start.fence = _stored_fence(reference.fence) if reference is not None else None
                start.world = self._world(reference, record.fleet)
                return start
            plan = session.get(PlanRecord, record.plan_id)
            assert plan is not None
            start.route = Route.from_dict(plan.routes[record.route_index])
            try:
                commands_from_route(start.route)
            except ValueError as exc:
                raise InvalidInput(f"the plan's route cannot be executed: {exc}") from None
            start.replans = stored_replans(session, mission_id)
            start.terrain = self.load_terrain(plan.map) if self.load_terrain is not None else None
            start.params = recorded_params(plan.params)
            # the site's fence as it is now (an operator may have drawn it since the plan), else the plan's
            start.fence = _stored_fence(plan.map.fence) or _stored_fence(plan.fence)
            start.world = self._world(plan.map, record.fleet)
            return start

    def _world(self, record: MapRecord | None, fleet: str) -> Any:
        """The world a simulated fleet flies against: the map's source cloud (None for real vehicles)."""
        if fleet != "sim" or record is None or self.load_world is None:
            return None
        return self.load_world(record)

    def get(self, mission_id: int) -> MissionRun | None:
        return self.runs.get(mission_id)

    def running(self, mission_id: int) -> MissionRun:
        run = self.runs.get(mission_id)
        if run is None:
            raise Conflict(f"mission {mission_id} is not running on this server")
        return run

    def mission_finished(self, mission_id: int) -> None:
        run = self.runs.pop(mission_id, None)
        if run is not None and run.lease_lost:
            return  # another process owns it now, and will measure it when it ends
        from storage.metrics import store_mission_metrics

        try:
            with self.sessions() as session, session.begin():
                store_mission_metrics(session, mission_id)
        except Exception as exc:
            if unavailable(exc) is None:
                log.exception("metrics of mission %s could not be computed", mission_id)
            else:  # a server stopping while its database is away: the mission is measured when it ends
                log.warning("metrics of mission %s wait for the database: %s", mission_id, getattr(exc, "orig", exc))

    def notify_telemetry(self, mission_id: int, frame: TeamTelemetry) -> None:
        for listener in list(self.telemetry_listeners):
            listener(mission_id, frame)

    async def close(self) -> None:
        """Stop every run: each is marked interrupted and can be resumed by the next server."""
        for run in list(self.runs.values()):
            if run.task is not None:
                run.task.cancel()
        for run in list(self.runs.values()):
            if run.task is not None:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await run.task
        self.runs.clear()


@dataclass
class _Start:
    """A mission as it is about to start or resume (:meth:`MissionManager.start`)."""

    record: MissionRecord
    state: MissionState
    """The state it was read in: the claim succeeds only if it is still in it."""
    start_at: int
    charge: dict[str, float] | None
    start_t_s: float
    route: Route | None = None
    survey: FlySurvey | None = None
    replans: list[dict[str, Any]] = field(default_factory=list)
    terrain: Any = None
    params: PlatformParams = field(default_factory=lambda: default_platform_params("harp"))
    fence: Fence | None = None
    world: Any = None

    @property
    def resumed(self) -> bool:
        return self.state == MissionState.INTERRUPTED


def _stored_fence(geojson: dict[str, Any] | None) -> Fence | None:
    """A fence as the database keeps it (GeoJSON, map frame), or None."""
    return fence_from_geojson(geojson) if geojson else None
