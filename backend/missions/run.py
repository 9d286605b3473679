"""One mission as this server process executes it: its commands through a fleet adapter, everything recorded,
and its stream of telemetry, events and state changes for WebSocket clients.

Rules it keeps:

- Every fleet event is committed to the database before the next command is submitted. While the database
  is away, the running command flies on (its rows wait in the recorder's journal, in order) and the team
  holds at its end until they are in: a server lost meanwhile resumes from the right command.
- A docking failure is retried inside the dock command (``settings.docking_retries``: re-ascend, re-align,
  descend); when those are used up, that site is left out for the rest of the mission and the route re-planned
  through the next best one (:mod:`backend.missions.replan`; the team holds during the search). When there
  is none, or a link is lost or a module fails, the team holds and the mission pauses with an intervention
  request. The operator takes over (an intervention, timed for the autonomy ratio) and hands back; the
  route is then re-planned from where the team is, in the mode it is in (the failed command is tried again
  only if there is no plan to re-plan from).
- A run's state moves only as :mod:`backend.missions.state` allows; the final row is committed before the run
  reports a final state, so a reader that sees it finds the row too.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import time
from collections.abc import Callable
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from backend.errors import Conflict, InvalidInput
from backend.heavy import blocking
from backend.missions.recorder import Recorder
from backend.missions.replan import REPLAN_FAILED, REPLANNED, TeamState, replan_event, site_exclusion_radius_m
from backend.missions.state import MissionState, checked
from fleet.adapter import Broadcast, CommandHandle, FleetAdapter, MissionSetup, Subscription, adapter_class
from fleet.commands import Command, Dock, FlySurvey, commands_with_replans
from fleet.errors import Collision, CommandAborted, CommandFailure, CommandRejected, DockingFailed
from fleet.telemetry import FleetEvent, TeamTelemetry
from planner.energy import reserve_shortfalls
from planner.errors import InputError
from planner.fence import Fence
from planner.plan import Planner
from planner.platforms import PlatformParams, default_platform_params
from planner.route import Route
from planner.terrain import TerrainMap
from storage.models import Intervention, MissionRecord, utcnow

log = logging.getLogger("harp.executor")

COMMAND_RECORD_WAIT_S = 2.0
"""Seconds an operator command's answer waits for its record to be stored."""
CLOSE_WAIT_S = 10.0
"""Seconds a run stopped with the server waits for its last rows (a database that is away is not waited out)."""
STREAM_QUEUE = 4096
"""Messages buffered per WebSocket client; one that falls further behind loses its oldest telemetry frames
(events and state changes are kept: they are few, and a client must not miss them)."""
TELEMETRY_PREFIX = '{"type":"telemetry"'
FAILED_SITES_BEFORE_OPERATOR = 2
"""Docking sites that may fail (after their retries) before a person is asked: when a second site fails too,
the fault is more likely the team's than the ground's."""


def is_telemetry_message(message: str) -> bool:
    """A stream message that a slow client may lose (a newer frame supersedes it)."""
    return message.startswith(TELEMETRY_PREFIX)


@dataclasses.dataclass(frozen=True)
class RunServices:
    """What a run needs from the process that runs it (the :class:`~backend.missions.manager.MissionManager`)."""

    sessions: sessionmaker[Session]
    owner: str
    telemetry_rate_hz: float
    docking_retries: int
    notify_telemetry: Callable[[int, TeamTelemetry], None]
    """Called with every newest telemetry frame (the 3-D view follows it)."""
    finished: Callable[[int], None]
    """Called once the run has ended and committed its final state."""
    load_planner: Callable[[int], Planner] | None = None
    """``load_planner(plan_id)``, blocking: the plan's :class:`Planner` (cached, or searched again), for
    re-planning in flight; None: no re-plans, a failed command is tried again after a hand-back."""
    energy_margin: float = 0.25
    """How far energy may run ahead of the plan before the reserves are checked on the rest of the route."""
    make_survey_map: Callable[[int, list[list[float]]], dict[str, Any]] | None = None
    """``make_survey_map(mission_id, scan)``, blocking: a survey's map from its scout's LiDAR poses (the new
    map's id, name and quality); None: a survey's cloud is awaited as an upload."""


@dataclasses.dataclass
class SegmentPlan:
    """What the planner expected of one command: length (m), team and payload energy (Wh)."""

    length_m: float = 0.0
    team_energy_wh: float = 0.0
    payload_energy_wh: float = 0.0
    scout_alone: bool = False
    """A survey: the scout flies it alone, and ``team_energy_wh`` is the scout's."""

    def module_energy_wh(self) -> dict[str, float]:
        """The payload's share and each rover's (a quarter of the rest); a survey's is the scout's."""
        if self.scout_alone:
            return {"scout": self.team_energy_wh}
        rover = max(0.0, self.team_energy_wh - self.payload_energy_wh) / 4
        return {"payload": self.payload_energy_wh, **{f"rover{k}": rover for k in range(1, 5)}}


class MissionRun:
    """A mission being executed by this process."""

    def __init__(
        self,
        services: RunServices,
        record: MissionRecord,
        route: Route | None,
        *,
        start_at: int,
        terrain: TerrainMap | None = None,
        params: PlatformParams | None = None,
        replans: list[dict[str, Any]] | None = None,
        survey: FlySurvey | None = None,
        resumed_charge: dict[str, float] | None = None,
        start_t_s: float = 0.0,
        fence: Fence | None = None,
        world: Any = None,
    ) -> None:
        self.terrain = terrain
        self.world = world
        """``(N, 3)`` points of what stands there (the map's source cloud) for a simulated fleet, or None."""
        self.fence = fence
        """The site's fence the fleet watches (the map's as the mission starts, else the plan's)."""
        self.start_t_s = start_t_s
        """The mission time (s) this run's clock starts at: a resumed mission's goes on from its first part's."""
        self.resumed_charge = resumed_charge
        """A resumed mission's modules' state of charge when it was interrupted (None: a fresh start): its
        simulated team goes on with it, and its batteries are checked against the rest before it flies on."""
        self.params = params or default_platform_params("harp")
        """What the plan was made with: the simulated team flies by the same energy, flight and drive figures."""
        self.services = services
        self.mission_id = record.id
        self.fleet = record.fleet
        self.fleet_options = dict(record.fleet_options or {})
        self.route = route
        self.survey = survey
        """A survey mission's one command (``route`` is None): the scout's flight, then its map."""
        self._survey_energy_wh = float((record.survey or {}).get("energy_wh", 0.0))
        self._scan: list[list[float]] | None = None
        if survey is not None:
            self.commands: list[Command] = [survey]
            self.pieces: list[tuple[int, Route]] = []
        else:
            assert route is not None
            self.commands, self.pieces = commands_with_replans(route, replans or [], services.docking_retries + 1)
        """``pieces``: ``(first command index, route)``, the route each command comes from; re-plans add pieces
        (a resumed mission's re-plans are applied again)."""
        self.excluded_sites: list[tuple[float, float]] = []
        """Docking sites that failed after their retries, left out for the rest of the mission."""
        self._replans = list(replans or [])
        if replans:
            self.excluded_sites = [(float(x), float(y)) for x, y in replans[-1].get("excluded_sites", [])]
        self.expected = [self._expected(k, c) for k, c in enumerate(self.commands)]
        self.plan_id = record.plan_id
        self.planner: Planner | None = None
        """What re-plans read: the plan's planner once loaded, with the failed docking sites left out."""
        self._planner_load: asyncio.Task[Planner | None] | None = None
        self._replan_reason: str | None = None
        self._requests: list[FleetEvent] = []
        self._flown: list[tuple[float, float]] = []
        """(planned, executed) team energy (Wh) of the commands this run completed without a hold: the rate
        the rest of the route is priced at (hovering while held or taken over is not the route's cost)."""
        self._held_in_command = False
        self._reserves_asked = False
        """The fleet's ``intervention_requested`` events held until the executor decides (see :meth:`_persist`)."""
        self.next_index = start_at
        self.streamed_done = start_at
        """Segments whose completion the stream has carried: the pump can relay a ``segment_completed`` before
        the command's handle resolves, and a client joining in between must not wait for it again."""
        self.recorder = Recorder(services.sessions, record.id, services.telemetry_rate_hz, services.owner)
        self.stream: Broadcast[str] = Broadcast()
        """Messages for WebSocket clients, serialized once as JSON text however many clients listen."""
        self._loop = _running_loop()
        self.recorder.on_alert = lambda alert: self._on_loop(self._publish, {"type": "alert", "data": alert})
        self.recorder.on_availability = lambda up, since: self._on_loop(self._database_answers, up, since)
        self.state = MissionState.RUNNING
        self.phase = "starting"
        self.adapter: FleetAdapter | None = None
        self.handle: CommandHandle | None = None
        self.latest: TeamTelemetry | None = None
        self.awaiting_operator = asyncio.Event()
        self.awaiting_operator.set()  # set = not waiting
        self.abort_requested = False
        self.unpaused = asyncio.Event()
        """Clear while an operator's pause or take-over holds the team: no command is submitted meanwhile (a pause
        between two commands, or while the fleet connects, would otherwise be run straight through)."""
        self.unpaused.set()
        self.open_intervention: int | None = None
        self.task: asyncio.Task[None] | None = None
        self.lease_lost = False
        """Another process took the mission over (this one stalled past its lease): stop, write nothing more."""
        self.finishing = False
        """The final state is being written: the mission row's owner is cleared with it, so a lease renewal
        that finds no owner now is this run's own ending, not another process taking the mission over."""

    def _expected(self, index: int, command: Command) -> SegmentPlan:
        """What the route priced command ``index`` at: a segment's length and energy, a transition's energy (a
        survey: the scout's flight and energy)."""
        if isinstance(command, FlySurvey):
            return SegmentPlan(command.flight_length_m, self._survey_energy_wh, scout_alone=True)
        route = next(r for start, r in reversed(self.pieces) if start <= index)
        if command.segment_index is not None:
            seg = route.segments[command.segment_index]
            return SegmentPlan(seg.length_m, seg.team_energy_wh, seg.payload_energy_wh)
        if command.transition_index is not None:
            t = route.transitions[command.transition_index]
            return SegmentPlan(0.0, t.team_energy_wh, t.payload_energy_wh)
        return SegmentPlan()

    @property
    def t_s(self) -> float:
        if self.adapter is not None:
            return float(self.adapter.telemetry().t_s)
        return self.latest.t_s if self.latest else self.start_t_s

    # -- the run -------------------------------------------------------------------------------------------

    async def run(self) -> None:
        outcome = MissionState.FAILED
        failure: dict[str, Any] | None = None
        try:
            setup = MissionSetup(
                self.route, tuple(self.commands), self.next_index, self.terrain, self.params, self.resumed_charge,
                self.start_t_s, self.fence, self.world,
            )  # fmt: skip
            adapter = adapter_class(self.fleet).for_mission(self.fleet_options, setup)
            async with adapter:
                self.adapter = adapter
                events = adapter.subscribe_events()
                telemetry = adapter.subscribe_telemetry(maxsize=1024)
                pump = asyncio.create_task(self._pump(events, telemetry))
                self._planner_load = asyncio.create_task(self._load_planner())
                try:
                    outcome, failure = await self._execute(adapter, events)
                finally:
                    self._planner_load.cancel()
                    pump.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await pump
                    self._persist(events.pending(), telemetry.pending())
                    self._flush_requests()
        except asyncio.CancelledError:
            await self._finish(
                MissionState.INTERRUPTED,
                {"code": "interrupted", "message": "the server stopped during the mission"},
                wait_s=CLOSE_WAIT_S,
            )
            raise
        except (ValueError, TypeError) as exc:
            failure = {"code": "bad_fleet_options", "message": str(exc)}
        except CommandFailure as exc:  # the fleet would not start (a vehicle not armable...)
            failure = exc.to_dict()
        except Exception as exc:
            log.exception("mission %s failed unexpectedly", self.mission_id)
            failure = {"code": "internal", "message": f"the executor failed: {exc}"}
        await self._finish(outcome, failure)

    async def _execute(self, adapter: FleetAdapter, events: Subscription[FleetEvent]) -> tuple[MissionState, Any]:
        self._set_state(self.state)  # running, or paused by an operator while the fleet connected
        while self.next_index < len(self.commands) or self._replan_reason is not None:
            await self._until_free()
            # The database knows every command done before the next starts (a server lost while it was away
            # resumes from the right one): with the database away, the team holds at the end of its command.
            await self.recorder.committed()
            if self.abort_requested:
                return MissionState.ABORTED, None
            if self._replan_reason is not None:  # handed back, or a new goal: on from where the team is now
                reason, self._replan_reason = self._replan_reason, None
                await self._replan(self.next_index, reason)
                if self.next_index >= len(self.commands):
                    break
            if await self._reserves_short(self.next_index):
                continue  # the team holds until an operator hands back (or aborts)
            if self.abort_requested:  # asked for while re-planning: no command was running to abort
                return MissionState.ABORTED, None
            index = self.next_index
            command = self.commands[index]
            self.phase = phase_of(command)
            self.recorder.mission(current_segment=index, mission_time_s=self.t_s, phase=self.phase)
            row = self.recorder.segment_started(
                index, command, self.t_s, self.expected[index].team_energy_wh, self.expected[index].length_m
            )
            self._publish({"type": "segment", "index": index, "kind": command.kind, "phase": self.phase})
            self._held_in_command = False
            try:
                self.handle = await adapter.submit(command)
            except CommandRejected as exc:
                self.recorder.segment_finished(row, "failed", self.t_s, {}, {"code": "rejected", "message": str(exc)})
                return MissionState.FAILED, {"code": "rejected", "message": str(exc)}
            result = await self.handle.wait()
            self.handle = None
            # Every event of this command is committed before anything else is decided or submitted.
            self._persist(events.pending(), [])
            state = "succeeded" if result.ok else "failed"
            fail = result.failure.to_dict() if result.failure else None
            # a command done and the count of commands done go in together: a server killed between the two
            # would resume by flying the command again
            done = {"last_completed_segment": index, "mission_time_s": self.t_s} if result.ok else None
            self.recorder.segment_finished(row, state, result.ended_s, result.energy_wh, fail, mission=done)
            if result.ok:
                if isinstance(command, FlySurvey):
                    self._scan = result.data.get("scan")
                if not self._held_in_command:
                    executed = sum(wh for module, wh in result.energy_wh.items() if module != "scout")
                    self._flown.append((self.expected[index].team_energy_wh, executed))
                self.next_index = index + 1
                continue
            if isinstance(result.failure, CommandAborted) or self.abort_requested:
                return MissionState.ABORTED, fail
            if isinstance(result.failure, Collision):  # a module is lost: no operator brings it back
                return MissionState.FAILED, fail
            if isinstance(result.failure, DockingFailed) and await self._replan_around(command, index, result.failure):
                self._requests.clear()  # answered by the re-plan: no person is needed
                continue
            self._flush_requests()
            await self._ask_operator(result.failure)
            if self.plan_id is not None:  # else the failed command is flown again after the hand-back
                self._replan_reason = "operator_hand_back"
        if self.survey is not None:
            return await self._map_the_survey()
        return MissionState.COMPLETED, None

    async def _map_the_survey(self) -> tuple[MissionState, Any]:
        """The survey flown: its scan becomes a new map (off the loop), or, from a fleet that cannot report its
        LiDAR (a real scout keeps its cloud on board), the mission ends asking for the cloud's upload."""
        make, t = self.services.make_survey_map, self.t_s
        if self._scan is None or make is None:
            message = f"upload the scout's cloud with survey_mission_id={self.mission_id} to make its map"
            self._note(t, "survey_cloud_awaited", {"message": message})
            return MissionState.COMPLETED, None
        self.phase = "mapping"
        self.recorder.mission(phase=self.phase, mission_time_s=t)
        self._publish({"type": "segment", "index": 0, "kind": "mapping", "phase": self.phase})
        try:
            made = await asyncio.get_running_loop().run_in_executor(None, make, self.mission_id, self._scan)
        except (InvalidInput, InputError) as exc:
            failure = {"code": "survey_map_failed", "message": str(exc)}
            self._note(t, "survey_map_failed", failure)
            return MissionState.FAILED, failure
        self._note(t, "survey_map_ready", made)
        return MissionState.COMPLETED, None

    # -- re-planning in flight -------------------------------------------------------------------------------

    async def _load_planner(self) -> Planner | None:
        """The plan's planner, loaded (or searched again) in a worker thread as the mission starts, so a
        re-plan later costs milliseconds; with the sites a resumed mission had left out, left out again."""
        load = self.services.load_planner
        if load is None or self.plan_id is None:
            return None
        loop = asyncio.get_running_loop()
        try:
            planner = await loop.run_in_executor(None, load, self.plan_id)
            if self.excluded_sites:
                planner = await loop.run_in_executor(None, self._without_sites, planner, self.excluded_sites)
        except Exception:
            log.exception("mission %s: the plan's planner could not be loaded; no re-planning", self.mission_id)
            return None
        return planner

    @staticmethod
    def _without_sites(planner: Planner, sites: list[tuple[float, float]]) -> Planner:
        model = planner.model
        return planner.without_dock_sites(
            sites, site_exclusion_radius_m(model.footprint_m, model.lattice.landing_tolerance_m)
        )

    async def _reserves_short(self, index: int) -> bool:
        """Between commands, ask an operator (once per run) and return True when a module would go below its
        battery reserve on the rest of the route: at the rate the commands this run flew without a hold ran
        ahead of their plan, once that passes the margin; or, before a resumed mission flies on, at the plan's
        own rate (its batteries are where the interruption left them, not full)."""
        if self.adapter is None or self._reserves_asked:
            return False
        planned = sum(p for p, _ in self._flown)
        executed = sum(e for _, e in self._flown)
        overrunning = planned > 0 and executed > planned * (1.0 + self.services.energy_margin)
        resuming = self.resumed_charge is not None and not self._flown
        if not (overrunning or resuming):
            return False
        rate = executed / planned if overrunning else 1.0
        remaining: dict[str, float] = {}
        for e in self.expected[index:]:
            for module, wh in e.module_energy_wh().items():
                remaining[module] = remaining.get(module, 0.0) + wh
        soc = {m.module: m.battery_soc for m in self.adapter.telemetry().modules}
        remaining = {m: wh for m, wh in remaining.items() if m in soc}  # a module not heard of yet: no figure
        short = reserve_shortfalls(remaining, soc, rate, self.params.energy)
        if not short:
            return False
        self._reserves_asked = True
        worst = max(short, key=lambda w: w.deficit_wh)
        needs = (
            f"{worst.module} needs {worst.energy_wh:.1f} Wh for the rest of the "
            f"{'survey' if self.survey is not None else 'route'} and has {worst.budget_wh:.1f} Wh above its reserve"
        )
        why = f"energy runs {100 * (rate - 1):.0f} % ahead of the plan; at that rate" if overrunning else "resumed:"
        data = {"reason": "battery_reserve", "message": f"{why} {needs}", "overrun": round(rate, 3),
                "modules": [w.to_dict() for w in short]}  # fmt: skip
        self._note(self.t_s, "intervention_requested", data)
        await self._ask_operator(None)
        return True

    async def change_goal(self, goal: tuple[float, float]) -> dict[str, Any]:
        """Search towards a new goal (off the loop) and take it at the end of the running command, from the
        team's state then. The running command goes on meanwhile: the fleet has no way to end a command
        in place short of an abort's safe stop. :class:`InvalidInput`, the old route kept, when the goal is
        unusable or cannot be reached from where the team is."""
        data = {"goal": [float(goal[0]), float(goal[1])]}
        return await self._search_again(lambda p: p.with_goal(goal), "goal_changed", data, "the goal is not changed")

    async def report_object(self, box: tuple[float, float, float, float], height_m: float) -> dict[str, Any]:
        """An object the map does not hold, reported where the team is (a parked vehicle, a fallen tree): put
        onto the plan's map and searched again (off the loop), and taken at the end of the running command,
        from the team's state then, as a new goal is. :class:`InvalidInput`, the route kept, when no route
        from where the team is goes round it."""
        data = {"box": [float(v) for v in box], "height_m": float(height_m)}
        return await self._search_again(
            lambda p: p.with_objects([(*box, height_m)]), "object_reported", data, "the route is not changed"
        )

    async def _search_again(
        self, search: Callable[[Planner], Planner], reason: str, data: dict[str, Any], refused: str
    ) -> dict[str, Any]:
        """The plan's planner changed by ``search`` (off the loop), its route read from where the team is and
        taken from the end of the running command; noted as ``reason``. :class:`InvalidInput` starting with
        ``refused``, the route kept, when there is no such route."""
        if not self.state.active:
            raise Conflict(f"mission {self.mission_id} is {self.state}; only an active mission is re-planned")
        planner = await self._current_planner()
        if planner is None or self.adapter is None:
            raise Conflict(f"mission {self.mission_id} has no plan to re-plan from")
        loop = asyncio.get_running_loop()
        state = TeamState.of(self.adapter.telemetry())
        try:
            other = await loop.run_in_executor(None, search, planner)
            route = await loop.run_in_executor(
                None, other.route_from, (state.x_m, state.y_m), state.mode, state.heading_deg
            )
        except InputError as exc:
            raise InvalidInput(f"{refused}: {exc}") from None
        if not route.feasible:
            raise InvalidInput(f"{refused}: {route.reason}")
        self.planner = other
        self._replan_reason = reason
        data = {**data, "team_energy_wh": round(route.team_energy_wh, 4)}
        self._note(self.t_s, reason, data)
        await self._recorded()
        return {**data, "applies_from_command": self.next_index + (self.handle is not None)}

    async def _current_planner(self) -> Planner | None:
        if self.planner is None and self._planner_load is not None:
            self.planner = await self._planner_load  # loading since the mission started
        return self.planner

    async def _replan_around(self, dock: Command, index: int, failure: CommandFailure) -> bool:
        """After a dock's last attempt failed: on through the next best site, this one left out (unless
        :data:`FAILED_SITES_BEFORE_OPERATOR` sites have failed)."""
        if not isinstance(dock, Dock) or len(self.excluded_sites) + 1 >= FAILED_SITES_BEFORE_OPERATOR:
            return False
        return await self._replan(index, "docking_failed", exclude=(dock.x, dock.y), failure=failure)

    async def _replan(
        self, index: int, reason: str, exclude: tuple[float, float] | None = None, failure: CommandFailure | None = None
    ) -> bool:
        """Replace the commands from ``index`` on with the minimum-energy route on from the team's state,
        leaving docking site ``exclude`` out (a new search, off the loop, while the team holds). Recorded and
        streamed as a ``replanned`` event; False, and a ``replan_failed`` event, when there is none."""
        assert self.adapter is not None
        planner = await self._current_planner()  # still loading: the team holds meanwhile
        state = TeamState.of(self.adapter.telemetry())
        sites = [*self.excluded_sites, *([exclude] if exclude else [])]
        loop = asyncio.get_running_loop()
        started = time.perf_counter()
        why = "no plan to re-plan from" if planner is None else None
        route = None
        if planner is not None:
            try:
                if exclude is not None:
                    planner = await loop.run_in_executor(None, self._without_sites, planner, sites)
                position = (state.x_m, state.y_m)
                route = await loop.run_in_executor(None, planner.route_from, position, state.mode, state.heading_deg)
                why = None if route.feasible else route.reason
            except InputError as exc:
                why = str(exc)
        t = self.t_s
        if route is None or why is not None:
            data = {"reason": reason, "from_command": index, "from_state": state.to_dict(), "why": why}
            self._note(t, REPLAN_FAILED, data)
            return False
        old = sum(e.team_energy_wh for e in self.expected[index:])
        data = replan_event(reason, index, state, route, old, 1000 * (time.perf_counter() - started), sites)
        if failure is not None:
            data["failure"] = failure.to_dict()
        self.commands, self.pieces = commands_with_replans(
            self.route, [*self._replans, data], self.services.docking_retries + 1
        )
        self._replans.append(data)
        self.expected[index:] = [self._expected(k, c) for k, c in enumerate(self.commands[index:], start=index)]
        if exclude is not None:
            self.planner, self.excluded_sites = planner, sites
        self._note(t, REPLANNED, data)
        return True

    def _note(self, t: float, kind: str, data: dict[str, Any]) -> None:
        """An executor event, stored and streamed as the fleet's events are."""
        self.recorder.note(t, kind, data)
        self._publish({"type": "event", "data": {"t_s": round(t, 3), "kind": kind, "module": None, "data": data}})

    async def _ask_operator(self, failure: CommandFailure | None) -> None:
        """Hold the team, pause the mission and wait until an operator hands back (or aborts). The request
        itself is the fleet's ``intervention_requested`` event, already recorded: it is not written twice."""
        self.awaiting_operator.clear()
        self._set_state(MissionState.PAUSED)

    async def _pump(self, events: Subscription[FleetEvent], telemetry: Subscription[TeamTelemetry]) -> None:
        """Move fleet output to the database and the stream, in small batches."""
        while True:
            await asyncio.sleep(0.02)
            self._persist(events.pending(), telemetry.pending())

    def _persist(self, events: list[FleetEvent], frames: list[TeamTelemetry]) -> None:
        # The fleet asks for a person after any failure; the executor decides (a re-plan may answer it), so
        # the request waits for that decision (:meth:`_flush_requests`).
        self._requests += [e for e in events if e.kind == "intervention_requested"]
        events = [e for e in events if e.kind != "intervention_requested"]
        self._store_events(events, frames)

    def _flush_requests(self) -> None:
        requests, self._requests = self._requests, []
        self._store_events(requests, [])

    def _store_events(self, events: list[FleetEvent], frames: list[TeamTelemetry]) -> None:
        if events:
            self.recorder.events(events, self.next_index if self.next_index < len(self.commands) else None)
            for event in events:
                if event.kind == "segment_completed":
                    self.streamed_done = self.next_index + 1
                self._publish({"type": "event", "data": event.to_dict()})
        if frames:
            self.latest = frames[-1]
            self.recorder.telemetry(frames)
            for frame in frames:
                self._publish({"type": "telemetry", "data": frame.to_dict()})
            self.services.notify_telemetry(self.mission_id, frames[-1])

    def _publish(self, message: dict[str, Any]) -> None:
        message["wall_time"] = time.time()  # lets a client see how far behind it is
        if self.stream.subscribers:
            self.stream.publish(json.dumps(message, separators=(",", ":")))

    def _set_state(self, state: MissionState) -> None:
        """Move to ``state`` (or announce the same one again), record it and tell the stream."""
        self.state = state if state == self.state else checked(self.state, state)
        self.recorder.mission(
            state=state, mission_time_s=self.t_s, awaiting_operator=not self.awaiting_operator.is_set()
        )
        self._publish({"type": "state", "state": state.value, "t_s": self.t_s})

    async def _finish(self, outcome: MissionState, failure: dict[str, Any] | None, wait_s: float | None = None) -> None:
        """Write the final state after everything else, wait until it is all committed (at most ``wait_s``: a
        stopping server does not wait for a database that is away), then report it."""
        checked(self.state, outcome)
        self.finishing = True
        t = self.t_s
        if self.open_intervention is not None:
            self._close_intervention(t)
        self.recorder.note(t, f"mission_{outcome}", {"failure": failure} if failure else {})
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
        await self._stored(wait_s)
        # only now: a reader on another thread that sees the final state finds its row committed too
        self.state = outcome
        self.phase = outcome.value
        self._publish({"type": "state", "state": outcome.value, "t_s": t, "failure": failure})
        self.services.finished(self.mission_id)
        self.stream.close()

    # -- operator commands ---------------------------------------------------------------------------------

    async def pause(self, operator: str = "") -> None:
        if self.state != MissionState.RUNNING:
            raise Conflict(f"mission {self.mission_id} is {self.state}; only a running mission can be paused")
        await self._hold()
        self.recorder.note(self.t_s, "paused_by_operator", {"operator": operator} if operator else None)
        self._set_state(MissionState.PAUSED)
        await self._recorded()

    async def resume(self) -> None:
        if self.state != MissionState.PAUSED:
            raise Conflict(f"mission {self.mission_id} is {self.state}; only a paused mission can be resumed")
        if self.open_intervention is not None:
            raise Conflict("an intervention is open: end it (hand back) to resume autonomy")
        await self._release()
        self.recorder.note(self.t_s, "resumed_by_operator")
        self._set_state(MissionState.RUNNING)
        await self._recorded()

    async def abort(self) -> None:
        self.abort_requested = True
        self.awaiting_operator.set()
        self.unpaused.set()
        if self.adapter is not None:
            with contextlib.suppress(CommandRejected):
                await self.adapter.abort()
        self.recorder.note(self.t_s, "abort_requested")
        await self._recorded()

    async def begin_intervention(self, reason: str, operator: str, module: str | None) -> int:
        if self.open_intervention is not None:
            raise Conflict("an intervention is already open on this mission")
        if not self.state.active:
            raise Conflict(f"mission {self.mission_id} is {self.state}; there is nothing to take over")
        t = self.t_s
        with self.services.sessions() as session, session.begin():  # first: a database that is away holds nothing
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
        await self._hold()
        self.recorder.note(t, "intervention_begin", {"reason": reason, "operator": operator}, module)
        self._set_state(MissionState.PAUSED)
        await self._recorded()
        return self.open_intervention

    async def end_intervention(self, operator: str) -> int:
        if self.open_intervention is None:
            raise Conflict("no intervention is open on this mission")
        row_id = self._close_intervention(self.t_s)
        self.recorder.note(self.t_s, "intervention_end", {"operator": operator})
        await self._release()
        self._set_state(MissionState.RUNNING)
        await self._recorded()
        return row_id

    def _close_intervention(self, t: float) -> int:
        row_id = self.open_intervention
        assert row_id is not None
        self.recorder.intervention_ended(row_id, t)
        self.open_intervention = None
        return row_id

    async def _stored(self, wait_s: float | None) -> None:
        """Until the recorder has committed everything (the final state last) and stopped: as long as the
        database is away, or at most ``wait_s``. Waited a second at a time, so a server that stops meanwhile
        is not held by a database that is away (the mission is then found interrupted at the next start)."""
        journal = self.recorder.journal
        journal.finish()
        deadline = None if wait_s is None else time.monotonic() + wait_s
        while not await blocking(journal.wait, 1.0):
            if deadline is not None and time.monotonic() > deadline:
                self.recorder.close(0)  # says what is given up
                return

    async def _recorded(self) -> None:
        """Until what an operator's command did is stored, so its answer's reader finds it; not longer than
        :data:`COMMAND_RECORD_WAIT_S` (a command acts on the team whether or not the database can take its
        record now: a pause or abort is never held back by a full disk)."""
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.recorder.committed(), COMMAND_RECORD_WAIT_S)

    def _on_loop(self, fn: Callable[..., None], *args: Any) -> None:
        """``fn(*args)`` on the event loop's thread (the recorder's journal calls from its own)."""
        if self._loop is None:
            fn(*args)
        else:
            with contextlib.suppress(RuntimeError):  # the loop closed (the server stopped): nobody listens
                self._loop.call_soon_threadsafe(fn, *args)

    def _database_answers(self, up: bool, since: float) -> None:
        """The journal lost or regained the database: noted (it goes in, in its place, once the database is
        back) and streamed, so the page can say so while the API cannot answer."""
        data = {"away_s": round(time.time() - since, 3)} if up else {}
        self._note(self.t_s, "database_back" if up else "database_away", data)

    async def _until_free(self) -> None:
        """Until neither a call for an operator nor an operator's pause or take-over holds the team (or an abort
        is asked for)."""
        while not self.abort_requested and not (self.awaiting_operator.is_set() and self.unpaused.is_set()):
            await self.awaiting_operator.wait()
            await self.unpaused.wait()

    async def _hold(self) -> None:
        self.unpaused.clear()
        self._held_in_command = True
        if self.adapter is not None and self.handle is not None and not self.handle.done():
            with contextlib.suppress(CommandRejected):
                await self.adapter.hold()

    async def _release(self) -> None:
        self.unpaused.set()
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
            "state": self.state.value,
            "phase": self.phase,
            "current_segment": max(self.next_index, self.streamed_done) if self.state.active else None,
            "segments": len(self.commands),
            "awaiting_operator": not self.awaiting_operator.is_set(),
            "telemetry": frame.to_dict() if frame is not None else None,
        }


def _running_loop() -> asyncio.AbstractEventLoop | None:
    try:
        return asyncio.get_running_loop()
    except RuntimeError:
        return None


def phase_of(command: Command) -> str:
    """The mission phase a command is: ground, undock, formation_flight or dock."""
    return {
        "drive_assembled": "ground",
        "undock": "undock",
        "fly_formation": "formation_flight",
        "dock": "dock",
        "fly_survey": "survey",
    }.get(command.kind, command.kind)
