"""The mission executor: runs a mission's segment commands through a fleet adapter, records everything, and
fans telemetry and events out to WebSocket clients and the 3-D view.

One :class:`MissionRun` per running mission, owned by the :class:`MissionManager` of this server process.
Rules it keeps:

- Every fleet event is committed to the database before the next command is submitted.
- A docking failure is retried inside the dock command (``settings.docking_retries``: re-ascend, re-align,
  descend); when those are used up, or a link is lost or a module fails, the team holds and the mission
  pauses with an intervention request. The operator takes over (an intervention, timed for the autonomy
  ratio) and hands back; the failed segment is then tried again.
- A server that stops mid-mission loses nothing committed; once its lease lapses (or at once, when the next
  server on this host sees the process is gone) its unfinished missions are marked ``interrupted`` and can
  be resumed from the segment after the last completed one, by any server process sharing the database.
- Writes to the mission row are fenced by the owner: a process whose lease was taken over writes nothing
  more there (:mod:`backend.coordination`).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import math
import os
import socket
import time
import uuid
from typing import Any

import numpy as np
from sqlalchemy import update
from sqlalchemy.orm import Session, sessionmaker

from backend.errors import Conflict, InvalidInput, NotFound
from backend.heavy import blocking
from backend.recorder import Recorder
from fleet.adapter import Broadcast, CommandHandle, FleetAdapter, Subscription, create_adapter
from fleet.commands import Command, Dock, DriveAssembled, FlyFormation, Undock, commands_from_route
from fleet.errors import CommandAborted, CommandFailure, CommandRejected
from fleet.geometry import AssemblyGeometry
from fleet.sim.params import SimParams
from fleet.sim.team import StartPose, start_pose_for_route
from fleet.telemetry import FleetEvent, TeamTelemetry
from planner.platforms import PlatformParams, default_platform_params, recorded_params
from planner.route import Route
from planner.terrain import TerrainMap
from storage.models import (
    Intervention,
    MissionRecord,
    PlanRecord,
    utcnow,
)

log = logging.getLogger("harp.executor")

ACTIVE_STATES = ("running", "paused")
FINAL_STATES = ("completed", "failed", "aborted")
STREAM_QUEUE = 4096
"""Messages buffered per WebSocket client; one that falls further behind loses its oldest telemetry frames
(events and state changes are kept: they are few, and a client must not miss them)."""
TELEMETRY_PREFIX = '{"type":"telemetry"'


def is_telemetry_message(message: str) -> bool:
    """A stream message that a slow client may lose (a newer frame supersedes it)."""
    return message.startswith(TELEMETRY_PREFIX)


@dataclasses.dataclass
class SegmentPlan:
    """What the planner expected of one command: length (m) and team energy (Wh)."""

    length_m: float = 0.0
    team_energy_wh: float = 0.0


class MissionRun:
    """A mission being executed by this process."""

    def __init__(
        self,
        manager: MissionManager,
        record: MissionRecord,
        route: Route,
        *,
        start_at: int,
        terrain: TerrainMap | None = None,
        params: PlatformParams | None = None,
    ) -> None:
        self.terrain = terrain
        self.params = params or default_platform_params("harp")
        """What the plan was made with: the simulated team flies by the same energy, flight and drive figures."""
        self.manager = manager
        self.mission_id = record.id
        self.fleet = record.fleet
        self.fleet_options = dict(record.fleet_options or {})
        self.route = route
        retries = manager.docking_retries
        self.commands = [
            dataclasses.replace(c, max_attempts=retries + 1) if isinstance(c, Dock) else c
            for c in commands_from_route(route)
        ]
        self.expected = [self._expected(c) for c in self.commands]
        self.next_index = start_at
        self.streamed_done = start_at
        """Segments whose completion the stream has carried: the pump can relay a ``segment_completed`` before
        the command's handle resolves, and a client joining in between must not wait for it again."""
        self.recorder = Recorder(manager.sessions, record.id, manager.telemetry_rate_hz, manager.owner)
        self.stream: Broadcast[str] = Broadcast()
        """Messages for WebSocket clients, serialized once as JSON text however many clients listen."""
        self.state = "running"
        self.phase = "starting"
        self.adapter: FleetAdapter | None = None
        self.handle: CommandHandle | None = None
        self.latest: TeamTelemetry | None = None
        self.awaiting_operator = asyncio.Event()
        self.awaiting_operator.set()  # set = not waiting
        self.abort_requested = False
        self.open_intervention: int | None = None
        self.task: asyncio.Task[None] | None = None
        self.lease_lost = False
        """Another process took the mission over (this one stalled past its lease): stop, write nothing more."""

    def _expected(self, command: Command) -> SegmentPlan:
        """What the route priced the command at: a segment's length and energy, a transition's energy."""
        if command.segment_index is not None:
            seg = self.route.segments[command.segment_index]
            return SegmentPlan(seg.length_m, seg.team_energy_wh)
        if command.transition_index is not None:
            return SegmentPlan(0.0, self.route.transitions[command.transition_index].team_energy_wh)
        return SegmentPlan()

    @property
    def t_s(self) -> float:
        if self.adapter is not None:
            return float(self.adapter.telemetry().t_s)
        return self.latest.t_s if self.latest else 0.0

    # -- the run -------------------------------------------------------------------------------------------

    async def run(self) -> None:
        outcome = "failed"
        failure: dict[str, Any] | None = None
        try:
            adapter = create_adapter(self.fleet, **self._adapter_options())
            async with adapter:
                self.adapter = adapter
                events = adapter.subscribe_events()
                telemetry = adapter.subscribe_telemetry(maxsize=1024)
                pump = asyncio.create_task(self._pump(events, telemetry))
                try:
                    outcome, failure = await self._execute(adapter, events)
                finally:
                    pump.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await pump
                    self._persist(events.pending(), telemetry.pending())
        except asyncio.CancelledError:
            await blocking(self.recorder.close)
            self._finish("interrupted", {"code": "interrupted", "message": "the server stopped during the mission"})
            raise
        except (ValueError, TypeError) as exc:
            failure = {"code": "bad_fleet_options", "message": str(exc)}
        except Exception as exc:
            log.exception("mission %s failed unexpectedly", self.mission_id)
            failure = {"code": "internal", "message": f"the executor failed: {exc}"}
        await blocking(self.recorder.close)  # every telemetry row is stored before the final state
        self._finish(outcome, failure)

    def _adapter_options(self) -> dict[str, Any]:
        """Constructor options of the chosen fleet backend, from the mission's fleet options."""
        options = dict(self.fleet_options)
        if self.fleet == "mavlink":
            return {"terrain": self.terrain, **options}  # the adapter takes its geo origin from the map
        if self.fleet != "sim":
            return options
        speed = options.pop("speed", 1.0)
        telemetry_hz = options.pop("telemetry_hz", None)
        p = self.params
        sim = SimParams(
            energy=p.energy, flight=p.flight, drive=p.drive, geometry=AssemblyGeometry.from_energy(p.energy)
        )
        options["params"] = sim if telemetry_hz is None else dataclasses.replace(sim, telemetry_hz=float(telemetry_hz))
        return {
            **options,
            "speed_factor": float(speed),
            "start": sim_start_pose(self.route, self.commands, self.next_index, self.terrain),
            "terrain": self.terrain,
            "geo_origin": self.terrain.geo_origin if self.terrain is not None else None,
        }

    async def _execute(self, adapter: FleetAdapter, events: Subscription[FleetEvent]) -> tuple[str, Any]:
        self._set_state("running")
        while self.next_index < len(self.commands):
            index = self.next_index
            command = self.commands[index]
            await self.awaiting_operator.wait()
            if self.abort_requested:
                return "aborted", None
            self.phase = _phase(command)
            self.recorder.mission(current_segment=index, mission_time_s=self.t_s, phase=self.phase)
            row = self.recorder.segment_started(
                index, command, self.t_s, self.expected[index].team_energy_wh, self.expected[index].length_m
            )
            self._publish({"type": "segment", "index": index, "kind": command.kind, "phase": self.phase})
            try:
                self.handle = await adapter.submit(command)
            except CommandRejected as exc:
                self.recorder.segment_finished(row, "failed", self.t_s, {}, {"code": "rejected", "message": str(exc)})
                return "failed", {"code": "rejected", "message": str(exc)}
            result = await self.handle.wait()
            self.handle = None
            # Every event of this command is committed before anything else is decided or submitted.
            self._persist(events.pending(), [])
            state = "succeeded" if result.ok else "failed"
            fail = result.failure.to_dict() if result.failure else None
            self.recorder.segment_finished(row, state, result.ended_s, result.energy_wh, fail)
            if result.ok:
                self.next_index = index + 1
                self.recorder.mission(last_completed_segment=index, mission_time_s=self.t_s)
                continue
            if isinstance(result.failure, CommandAborted) or self.abort_requested:
                return "aborted", fail
            await self._ask_operator(result.failure)
        return "completed", None

    async def _ask_operator(self, failure: CommandFailure | None) -> None:
        """Hold the team, pause the mission and wait until an operator hands back (or aborts)."""
        reason = failure.message if failure else "the command failed"
        data = {"reason": reason, "failure": failure.to_dict() if failure else None}
        self.recorder.note(self.t_s, "intervention_requested", data, failure.module if failure else None)
        self._publish({"type": "event", "data": {"kind": "intervention_requested", "t_s": self.t_s, **data}})
        self.awaiting_operator.clear()
        self._set_state("paused")

    async def _pump(self, events: Subscription[FleetEvent], telemetry: Subscription[TeamTelemetry]) -> None:
        """Move fleet output to the database and the stream, in small batches."""
        while True:
            await asyncio.sleep(0.02)
            self._persist(events.pending(), telemetry.pending())

    def _persist(self, events: list[FleetEvent], frames: list[TeamTelemetry]) -> None:
        if events:
            self.recorder.events(
                events, self.commands[self.next_index].segment_index if self.next_index < len(self.commands) else None
            )
            for event in events:
                if event.kind == "segment_completed":
                    self.streamed_done = self.next_index + 1
                self._publish({"type": "event", "data": event.to_dict()})
        if frames:
            self.latest = frames[-1]
            self.recorder.telemetry(frames)
            for frame in frames:
                self._publish({"type": "telemetry", "data": frame.to_dict()})
            self.manager.notify_telemetry(self.mission_id, frames[-1])

    def _publish(self, message: dict[str, Any]) -> None:
        message["wall_time"] = time.time()  # lets a client see how far behind it is
        if self.stream.subscribers:
            self.stream.publish(json.dumps(message, separators=(",", ":")))

    def _set_state(self, state: str) -> None:
        self.state = state
        self.recorder.mission(
            state=state, mission_time_s=self.t_s, awaiting_operator=not self.awaiting_operator.is_set()
        )
        self._publish({"type": "state", "state": state, "t_s": self.t_s})

    def _finish(self, outcome: str, failure: dict[str, Any] | None) -> None:
        t = self.t_s
        if self.open_intervention is not None:
            self._close_intervention(t)
        self.recorder.mission(
            state=outcome,
            ended_at=utcnow(),
            mission_time_s=t,
            failure=failure,
            current_segment=None,
            phase=None,
            awaiting_operator=False,
            owner=None,
        )
        # only now: a reader on another thread that sees the final state finds its row committed too
        self.state = outcome
        self.phase = outcome
        self.recorder.note(t, f"mission_{outcome}", {"failure": failure} if failure else {})
        self._publish({"type": "state", "state": outcome, "t_s": t, "failure": failure})
        self.manager.mission_finished(self.mission_id)
        self.stream.close()

    # -- operator commands ---------------------------------------------------------------------------------

    async def pause(self) -> None:
        if self.state != "running":
            raise Conflict(f"mission {self.mission_id} is {self.state}; only a running mission can be paused")
        await self._hold()
        self.recorder.note(self.t_s, "paused_by_operator")
        self._set_state("paused")

    async def resume(self) -> None:
        if self.state != "paused":
            raise Conflict(f"mission {self.mission_id} is {self.state}; only a paused mission can be resumed")
        if self.open_intervention is not None:
            raise Conflict("an intervention is open: end it (hand back) to resume autonomy")
        await self._release()
        self.recorder.note(self.t_s, "resumed_by_operator")
        self._set_state("running")

    async def abort(self) -> None:
        self.abort_requested = True
        self.awaiting_operator.set()
        if self.adapter is not None:
            with contextlib.suppress(CommandRejected):
                await self.adapter.abort()
        self.recorder.note(self.t_s, "abort_requested")

    async def begin_intervention(self, reason: str, operator: str, module: str | None) -> int:
        if self.open_intervention is not None:
            raise Conflict("an intervention is already open on this mission")
        if self.state not in ACTIVE_STATES:
            raise Conflict(f"mission {self.mission_id} is {self.state}; there is nothing to take over")
        await self._hold()
        t = self.t_s
        with self.manager.sessions() as session, session.begin():
            row = Intervention(
                mission_id=self.mission_id,
                started_t_s=t,
                module=module,
                reason=reason,
                operator=operator,
                requested_by_system=not self.awaiting_operator.is_set(),  # it answers the executor's call for help
            )
            session.add(row)
            session.flush()
            self.open_intervention = row.id
        self.recorder.note(t, "intervention_begin", {"reason": reason, "operator": operator}, module)
        self._set_state("paused")
        return self.open_intervention

    async def end_intervention(self, operator: str) -> int:
        if self.open_intervention is None:
            raise Conflict("no intervention is open on this mission")
        row_id = self._close_intervention(self.t_s)
        self.recorder.note(self.t_s, "intervention_end", {"operator": operator})
        await self._release()
        self._set_state("running")
        return row_id

    def _close_intervention(self, t: float) -> int:
        row_id = self.open_intervention
        assert row_id is not None
        with self.manager.sessions() as session, session.begin():
            session.execute(update(Intervention).where(Intervention.id == row_id).values(ended_t_s=t))
        self.open_intervention = None
        return row_id

    async def _hold(self) -> None:
        if self.adapter is not None and self.handle is not None and not self.handle.done():
            with contextlib.suppress(CommandRejected):
                await self.adapter.hold()

    async def _release(self) -> None:
        if not self.awaiting_operator.is_set():
            self.awaiting_operator.set()  # the failed segment is tried again
        elif self.adapter is not None and self.handle is not None and not self.handle.done():
            with contextlib.suppress(CommandRejected):
                await self.adapter.resume()

    def snapshot(self) -> dict[str, Any]:
        frame = self.adapter.telemetry() if self.adapter is not None else self.latest
        return {
            "type": "snapshot",
            "mission_id": self.mission_id,
            "state": self.state,
            "phase": self.phase,
            "current_segment": max(self.next_index, self.streamed_done) if self.state in ACTIVE_STATES else None,
            "segments": len(self.commands),
            "awaiting_operator": not self.awaiting_operator.is_set(),
            "telemetry": frame.to_dict() if frame is not None else None,
        }


def sim_start_pose(route: Route, commands: list[Command], index: int, terrain: TerrainMap | None) -> StartPose:
    """Where the simulated team stands before ``commands[index]``: the route's start, or, when a mission
    resumes after an interruption, the start of the next command (assembled, or hovering for a flight)."""
    if index == 0:
        return start_pose_for_route(route)
    command = commands[index]

    def ground_z(x: float, y: float) -> float:
        if terrain is None:
            return 0.0
        i, j = terrain.grid.cell_of(x, y)
        if terrain.grid.contains(i, j) and terrain.observed[i, j]:
            return float(terrain.elevation[i, j])
        return 0.0

    if isinstance(command, DriveAssembled):
        p = command.path
        d = p[min(1, len(p) - 1), :2] - p[0, :2]
        heading = math.degrees(math.atan2(d[1], d[0])) if np.hypot(*d) > 1e-9 else 0.0
        return StartPose(float(p[0, 0]), float(p[0, 1]), float(p[0, 2]), heading)
    if isinstance(command, Undock):
        return StartPose(command.x, command.y, ground_z(command.x, command.y), command.heading_deg)
    if isinstance(command, FlyFormation):
        x, y, z = (float(v) for v in command.path[0])
        return StartPose(x, y, ground_z(x, y), command.heading_deg, flying_altitude_m=z)
    assert isinstance(command, Dock)
    previous = commands[index - 1]
    z = ground_z(command.x, command.y)
    altitude = float(previous.path[-1, 2]) if isinstance(previous, FlyFormation) else z + 3.0
    return StartPose(command.x, command.y, z, command.heading_deg, flying_altitude_m=max(altitude, z + 1.0))


def _phase(command: Command) -> str:
    return {
        "drive_assembled": "ground",
        "undock": "undock",
        "fly_formation": "formation_flight",
        "dock": "dock",
    }.get(command.kind, command.kind)


class MissionManager:
    """The missions this server process executes; created and closed in the app's lifespan."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        *,
        telemetry_rate_hz: float,
        docking_retries: int,
        load_terrain: Any = None,
    ) -> None:
        self.sessions = sessions
        self.load_terrain = load_terrain
        """``load_terrain(map_record) -> TerrainMap`` for the fleet's ground heights and geo origin."""
        self.telemetry_rate_hz = telemetry_rate_hz
        self.docking_retries = docking_retries
        self.owner = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        """This process's name as a mission owner (see :mod:`backend.coordination`)."""
        self.runs: dict[int, MissionRun] = {}
        self.telemetry_listeners: list[Any] = []

    async def start(self, mission_id: int) -> MissionRun:
        if mission_id in self.runs:
            raise Conflict(f"mission {mission_id} is already running")
        with self.sessions() as session, session.begin():
            record = session.get(MissionRecord, mission_id)
            if record is None:
                raise NotFound(f"mission {mission_id} not found")
            if record.state not in ("created", "interrupted"):
                raise Conflict(f"mission {mission_id} is {record.state}; only a new or interrupted mission starts")
            plan = session.get(PlanRecord, record.plan_id)
            assert plan is not None
            route = Route.from_dict(plan.routes[record.route_index])
            start_at = record.last_completed_segment + 1
            try:
                commands_from_route(route)
            except ValueError as exc:
                raise InvalidInput(f"the plan's route cannot be executed: {exc}") from None
            terrain = self.load_terrain(plan.map) if self.load_terrain is not None else None
            claimed = session.execute(
                update(MissionRecord)
                .where(MissionRecord.id == mission_id, MissionRecord.state == record.state)
                .values(
                    state="running",
                    owner=self.owner,
                    owner_seen_at=utcnow(),
                    phase=None,
                    awaiting_operator=False,
                    started_at=record.started_at or utcnow(),
                )
            )
            if claimed.rowcount != 1:  # type: ignore[attr-defined]
                raise Conflict(f"mission {mission_id} was started by another process")
        params = recorded_params(plan.params)
        run = MissionRun(self, record, route, start_at=start_at, terrain=terrain, params=params)
        self.runs[mission_id] = run
        run.recorder.note(
            0.0 if start_at == 0 else -1.0,
            "mission_started" if start_at == 0 else "mission_resumed",
            {"from_segment": start_at, "owner": self.owner},
        )
        run.task = asyncio.create_task(run.run(), name=f"mission-{mission_id}")
        return run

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
        except Exception:
            log.exception("metrics of mission %s could not be computed", mission_id)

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
