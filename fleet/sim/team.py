"""The simulated HARP team: the paper's controllers flying time-stepped dynamics, with faults and watchdogs.

:class:`SimTeam` is synchronous and deterministic: the same seed, parameters, faults and commands issued
at the same simulated times give the same trajectory, events and energies. :class:`~fleet.sim.adapter.
SimFleetAdapter` wraps it in the asyncio contract of :class:`~fleet.adapter.FleetAdapter`.

It composes four parts and owns only the order of a step and the command lifecycle:

- :class:`~fleet.sim.physics.TeamPhysics`: truth, RTK estimates, wind, dynamics, energy (see its model);
- :class:`~fleet.sim.health.TeamHealth`: injected faults, links, heartbeats, acknowledgements, watchdogs;
- :class:`~fleet.sim.behaviours.TeamBehaviours`: what the team does for each command;
- :class:`~fleet.runs.CommandLifecycle`: run records, start checks, hold, resume, abort, the events.

A watchdog's failure (link loss, an unresponsive module, a battery below its reserve) or the command's time
bound ends the running command in its typed failure; afterwards the team holds position.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fleet.adapter import CommandProgress, CommandResult, CommandStatus
from fleet.commands import Abort, Command, Dock, DriveAssembled, FlyFormation, FlySurvey, Hold, Resume, Undock
from fleet.docking import DockingAttempt
from fleet.errors import Collision, CommandAborted, CommandFailure, CommandRejected
from fleet.geofence import FenceWatch
from fleet.geometry import TEAM
from fleet.runs import CommandLifecycle, CommandRun, check_mode, time_bound_s
from fleet.sim.behaviours import Behaviour, TeamBehaviours
from fleet.sim.faults import Fault
from fleet.sim.health import TeamHealth
from fleet.sim.params import SimParams
from fleet.sim.physics import StartPose, TeamPhysics
from fleet.sim.sampling import TelemetrySampler
from fleet.sim.scout import ScoutBody, fly_scout, scout_landing, survey_flight, together
from fleet.sim.world import PAYLOAD_RADIUS_M, ROVER_RADIUS_M, Hit, SimWorld
from fleet.telemetry import EventKind, FleetEvent, TeamTelemetry
from planner.fence import Fence
from planner.geo import GeoOrigin
from planner.route import Route
from planner.terrain import TerrainMap

__all__ = ["SimTeam", "StartPose", "start_pose_for_route"]


def start_pose_for_route(route: Route) -> StartPose:
    """The assembled start pose for executing ``route``: its first point, facing along its first move."""
    if not route.segments:
        raise ValueError("route has no segments to start from")
    first = route.segments[0]
    p = np.asarray(first.points, dtype=np.float64)
    heading = 0.0
    if first.mode == "ground":
        steps = np.diff(p[:, :2], axis=0)
        moving = steps[np.hypot(*steps.T) > 1e-9] if steps.size else steps
        if moving.size:
            heading = math.degrees(math.atan2(moving[0, 1], moving[0, 0]))
    elif route.transitions:
        heading = float(route.transitions[0].heading_deg)
    return StartPose(float(p[0, 0]), float(p[0, 1]), float(p[0, 2]), heading)


@dataclass
class _Run(CommandRun):
    """A command the simulated team executes: a behaviour (generator) stepped once per time step."""

    behaviour: Behaviour | None = None


Listener = Callable[[Any], None]


class SimTeam:
    """The simulated team. Drive it with :meth:`start` / :meth:`step`, or :meth:`execute` for one command.

    ``terrain`` (optional) gives ground heights, roughness, grades and safe landing cells; without it the
    ground is the height the commands give (route points). ``geo_origin`` adds WGS84 positions to telemetry.
    Callbacks ``on_event``, ``on_telemetry``, ``on_progress`` (``(id, CommandProgress)``), ``on_finish``
    (``CommandResult``) and ``on_phase`` (``(phase, fraction)`` of the running command, every step) are called
    synchronously from :meth:`step` and :meth:`start`. The state is in :attr:`physics` and :attr:`health`.
    ``world`` (optional) is what stands there (:mod:`fleet.sim.world`): a module whose body meets it is a
    ``collision`` event, that module is lost (:attr:`lost`), the running command fails with
    :class:`~fleet.errors.Collision` and the rest of the team holds where it is.
    """

    def __init__(
        self,
        params: SimParams | None = None,
        *,
        seed: int = 0,
        start: StartPose | None = None,
        faults: Sequence[Fault] = (),
        terrain: TerrainMap | None = None,
        geo_origin: GeoOrigin | None = None,
        battery_soc: Mapping[str, float] | None = None,
        start_t_s: float = 0.0,
        world: SimWorld | None = None,
        fence: Fence | None = None,
    ) -> None:
        self.params = params or SimParams()
        self.world = world
        self._fence_watch = FenceWatch(fence) if fence else None
        self.lost: list[str] = []
        """Modules that hit the world (in order); they take no further part."""
        self.seed = int(seed)
        self.terrain = terrain
        self.geo_origin = geo_origin if geo_origin is not None else (terrain.geo_origin if terrain else None)
        self.physics = TeamPhysics(self.params, seed=self.seed, start=start, terrain=terrain, start_t_s=start_t_s)
        if battery_soc:
            self.physics.set_charge(battery_soc)  # a resumed mission: the charge its modules had, not a full one
        self.health = TeamHealth(self.physics, faults)
        self.behaviours = TeamBehaviours(self.physics, self.health, self._report_phase, self._report_attempt)
        self.scout = ScoutBody(self.physics.scout_pos, self.physics.scout_yaw)
        """The scout: parked beside the team until a survey command flies it."""
        self._scout_rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(3)[2])
        self._sampler = TelemetrySampler(self.physics, self.health, self.geo_origin)
        self._command_starts: dict[str, float] = {}
        self._life: CommandLifecycle[_Run] = CommandLifecycle(self._emit, lambda: self.t, self.energy_by_module)
        self._ending: tuple[_Run, CommandFailure | None, dict[str, Any]] | None = None
        self._ids = 0
        self._seq = 0
        self.events: list[FleetEvent] = []
        self.results: dict[int, CommandResult] = {}
        self.on_event: Listener | None = None
        self.on_telemetry: Listener | None = None
        self.on_progress: Callable[[int, CommandProgress], None] | None = None
        self.on_finish: Listener | None = None
        self.on_phase: Callable[[str, float], None] | None = None
        self._telemetry_every = max(1, round(1.0 / (self.params.telemetry_hz * self.params.dt_s)))
        self._latest: TeamTelemetry | None = None
        self._sample()

    # ======================================================================================================
    # public API
    # ======================================================================================================
    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self.physics.t

    @property
    def steps(self) -> int:
        return self.physics.steps

    @property
    def _run(self) -> _Run | None:
        return self._life.run

    @property
    def active(self) -> int | None:
        """Id of the running command (a segment command or an abort), if any."""
        return None if self._run is None else self._run.id

    @property
    def active_command(self) -> Command | None:
        return None if self._run is None else self._run.command

    @property
    def held(self) -> bool:
        return self._run is not None and self._run.held

    def telemetry(self) -> TeamTelemetry:
        """The latest telemetry frame (sampled at ``telemetry_hz``; built when first asked for)."""
        if self._latest is None:
            self._latest = self._sampler.frame()
        return self._latest

    def progress(self) -> CommandProgress | None:
        return self._life.progress()

    def start(self, command: Command, *, command_id: int | None = None) -> int:
        """Start ``command`` and return its id (``command_id`` if given, else the next free one). Hold and
        resume finish at once (see :attr:`results`). Raises :class:`CommandRejected` when it cannot start now.
        """
        if command_id is not None and (command_id in self.results or command_id <= 0):
            raise ValueError(f"command id {command_id} is not a fresh positive id")
        cid = command_id if command_id is not None else max(self._ids, max(self.results, default=0)) + 1
        if isinstance(command, Hold):
            return self._start_hold(command, cid)
        if isinstance(command, Resume):
            return self._start_resume(command, cid)
        if isinstance(command, Abort):
            return self._start_abort(command, cid)
        self._life.check_idle(command)
        behaviour = self._behaviour_for(command)
        return self._life.open(self._open_run(cid, command, behaviour)).id

    def cancel(self, message: str = "adapter closed") -> None:
        """End the running command with :class:`CommandAborted` without a safe-stop manoeuvre."""
        if self._run is not None:
            self._finish(self._run, CommandAborted(message, t_s=self.t))

    def step(self) -> None:
        """Advance the simulation by one time step."""
        ph, health = self.physics, self.health
        health.update_faults(self._command_starts)
        if health.appeared:
            self._place_objects()
        ph.sense()
        health.heartbeats(commanding=self._run is not None)
        self._control()
        health.hold_failed()
        ph.dynamics()
        fly_scout(self.scout, ph, self._scout_rng)
        ph.account_energy()
        ph.tick()
        if self._ending is not None:
            ending, failure, data = self._ending
            self._ending = None
            if failure is not None:
                failure.t_s = self.t
            self._finish(ending, failure, data)
        run = self._run
        if run is not None and not run.held:
            overdue = run.overdue(ph.dt, self.t)
            if overdue is not None:
                self._finish(run, overdue)
        if ph.steps % self._telemetry_every == 0:
            self._check_world()
            self._check_fence()
            self._watchdogs()
            self._sample()
            if self.on_telemetry is not None:
                self.on_telemetry(self.telemetry())
            self._report_progress()

    def advance(self, seconds: float) -> None:
        """Step for ``seconds`` of simulated time."""
        for _ in range(max(0, round(seconds / self.physics.dt))):
            self.step()

    def execute(self, command: Command) -> CommandResult:
        """Start ``command``, step until it ends, return its result (the time bound guarantees an end)."""
        cid = self.start(command)
        while cid not in self.results:
            self.step()
        return self.results[cid]

    def energy_by_module(self) -> dict[str, float]:
        """Energy drawn so far by every module (Wh)."""
        return self.physics.energy_by_module()

    def time_bound_s(self, command: Command) -> float:
        """The longest ``command`` may run before it fails as overdue (s)."""
        p = self.params
        return time_bound_s(command, p.energy, p.failsafe, max_attempts=p.docking.max_attempts)

    # ======================================================================================================
    # commands
    # ======================================================================================================
    def _open_run(self, cid: int, command: Command, behaviour: Behaviour) -> _Run:
        self._ids = max(self._ids, cid)
        modules = ("scout",) if isinstance(command, FlySurvey) else TEAM
        run = _Run(
            cid, command, self.t, self.time_bound_s(command), self.energy_by_module(), modules, behaviour=behaviour
        )
        self.health.acknowledge_all()
        self._command_starts.setdefault(command.kind, self.t)
        return run

    def _instant(self, cid: int, command: Command, data: dict[str, Any]) -> int:
        self._ids = max(self._ids, cid)
        result = self._life.instant(cid, command, data)
        self.results[cid] = result
        if self.on_finish is not None:
            self.on_finish(result)
        return cid

    def _start_hold(self, command: Hold, cid: int) -> int:
        held = self._life.hold()
        if held is not None:
            self.physics.capture_hold()
            self._report_progress(force=True)
        run = self._run
        return self._instant(cid, command, {"held": None if run is None else run.id})

    def _start_resume(self, command: Resume, cid: int) -> int:
        run = self._life.resume()
        self._report_progress(force=True)
        return self._instant(cid, command, {"resumed": run.id})

    def _start_abort(self, command: Abort, cid: int) -> int:
        stop = self.behaviours.safe_stop()
        if self.scout.flying:  # a survey aborted: the scout lands where it is, beside the team's safe stop
            stop = together(stop, scout_landing(self.scout, self.physics))
        safe_stop = self._open_run(cid, command, stop)
        return self._life.abort(safe_stop, self._finish).id

    def _behaviour_for(self, command: Command) -> Behaviour:
        if isinstance(command, FlySurvey):
            if self.scout.flying:
                raise CommandRejected("fly_survey rejected: the scout is already flying")
            return survey_flight(self.scout, self.physics, command, self._report_phase)
        assembled = [m == "assembled" for m in self.physics.mode]
        check_mode(command, all_assembled=all(assembled), any_assembled=any(assembled))
        b = self.behaviours
        if isinstance(command, DriveAssembled):
            return b.drive(command)
        if isinstance(command, Undock):
            return b.undock(command)
        if isinstance(command, FlyFormation):
            return b.fly(command)
        if isinstance(command, Dock):
            return b.dock(command)
        raise CommandRejected(f"unknown command {type(command).__name__}")

    def _control(self) -> None:
        """The running behaviour sets this step's control outputs; without one the team holds."""
        run = self._run
        if run is None or run.held or run.behaviour is None or self._ending is not None:
            self.physics.hold_control()
            return
        try:
            next(run.behaviour)
        except StopIteration as stop:
            self._ending = (run, None, stop.value or {})
            self.physics.hold_control()
        except CommandFailure as failure:
            self._ending = (run, failure, {})
            self.physics.hold_control()

    def _finish(self, run: _Run, failure: CommandFailure | None, data: dict[str, Any] | None = None) -> None:
        if run.behaviour is not None:
            run.behaviour.close()
        self.physics.twist[:] = 0.0
        self.physics.capture_hold()
        self._sample()  # the frame of the end comes before the events that end the command
        if self.on_telemetry is not None:
            self.on_telemetry(self.telemetry())
        result = self._life.finish(run, failure, data)
        self.results[run.id] = result
        if self.on_progress is not None:
            status: CommandStatus = "succeeded" if failure is None else "failed"
            fraction = 1.0 if failure is None else run.fraction
            self.on_progress(run.id, CommandProgress(run.id, self.t, fraction, run.phase, status))
        if self.on_finish is not None:
            self.on_finish(result)

    def _watchdogs(self) -> None:
        """Raise each new finding once; a finding about a module of the running command (not an abort) ends it."""
        for finding in self.health.watchdogs(self.params.failsafe, commanding=self._run is not None):
            if finding.new:
                self._emit("fault_raised", self.active, finding.module, finding.failure.to_dict())
            run = self._run
            if run is not None and not isinstance(run.command, Abort) and finding.module in run.modules:
                self._finish(run, finding.failure)

    def _check_world(self) -> None:
        """Judge every moving body against the world (at the telemetry rate: a 0.1 m margin at 1 m/s)."""
        if self.world is None or self.lost:
            return
        hit = self._first_hit(self.world)
        if hit is None:
            return
        self.lost.append(hit.module)
        if hit.module == "scout":
            self.scout.vel[:] = 0.0
            self.scout.flying = False  # down where it hit: it takes no further part
        else:
            self.physics.vel[TEAM.index(hit.module)] = 0.0
        self._emit("collision", self.active, hit.module, hit.to_dict())
        run = self._run
        message = f"{hit.module} hit something standing at {hit.return_xyz[0]:.2f}, {hit.return_xyz[1]:.2f} m"
        if run is not None:
            self._finish(run, Collision(message, module=hit.module, t_s=self.t, detail=hit.to_dict()))

    def _place_objects(self) -> None:
        """Put the objects that appeared (``new_object`` faults) into the world: the map never saw them."""
        ph = self.physics
        for fault in self.health.appeared:
            assert fault.box is not None
            x0, y0, x1, y1 = fault.box
            ground = ph.ground_z((x0 + x1) / 2, (y0 + y1) / 2)
            if self.world is None:
                self.world = SimWorld(np.empty((0, 3)))
            self.world.add_box(x0, y0, x1, y1, ground + fault.height_m, bottom_m=ground)
        self.health.appeared.clear()

    def _check_fence(self) -> None:
        """Watch every body against the site's fence, as an autopilot's geofence does (:mod:`fleet.geofence`):
        a breach ends the running command, so the team holds and asks for an operator."""
        if self._fence_watch is None:
            return
        ph = self.physics
        bodies = [(name, ph.pos[k]) for k, name in enumerate(TEAM) if name not in self.lost]
        if self.scout.flying:
            bodies.append(("scout", self.scout.pos))
        judged = [(n, float(p[0]), float(p[1]), float(p[2]), ph.ground_z(float(p[0]), float(p[1]))) for n, p in bodies]
        breach = self._fence_watch.check(self.t, judged)
        if breach is None:
            return
        self._emit("fence_breach", self.active, breach.module, breach.to_dict())
        run = self._run
        if run is not None and not isinstance(run.command, Abort):
            self._finish(run, breach.failure(self.t))

    def _first_hit(self, world: SimWorld) -> Hit | None:
        ph = self.physics
        for k, name in enumerate(TEAM):
            if ph.mode[k] != "flying":
                continue
            radius = PAYLOAD_RADIUS_M if name == "payload" else ROVER_RADIUS_M
            ground = ph.ground_z(float(ph.pos[k, 0]), float(ph.pos[k, 1]))
            if name == "payload" and self._rovers_under_payload():
                # coming down to dock: it lands on the rovers' supports, and what lies under a rover is under it
                ground += self.params.geometry.payload_support_height_m
            hit = world.flying_hit(name, ph.pos[k], radius, ground)
            if hit is not None:
                return hit
        if self.scout.flying:
            p = self.scout.pos
            hit = world.flying_hit("scout", p, ROVER_RADIUS_M, ph.ground_z(float(p[0]), float(p[1])))
            if hit is not None:
                return hit
        driving = all(m == "assembled" for m in ph.mode) and bool(np.any(ph.last_twist != 0.0))
        if driving:
            return world.driving_hit(float(ph.pose[0]), float(ph.pose[1]), float(ph.pose[2]), ph.drive_z)
        return None

    def _rovers_under_payload(self) -> bool:
        """A landed rover stands under the payload's body: the payload is docking (or hovering over the team)."""
        ph, reach = self.physics, PAYLOAD_RADIUS_M + ROVER_RADIUS_M
        p = ph.pos[TEAM.index("payload"), :2]
        return any(
            ph.mode[k] == "landed" and float(np.hypot(*(ph.pos[k, :2] - p))) <= reach
            for k, name in enumerate(TEAM)
            if name != "payload"
        )

    def _report_phase(self, phase: str, fraction: float) -> None:
        run = self._run
        if run is not None:
            run.set_phase(phase, fraction)
        if self.on_phase is not None:
            self.on_phase(phase, fraction)

    def _report_attempt(self, attempt: DockingAttempt) -> None:
        self._emit("docking_attempt", self.active, "payload", attempt.to_dict())

    def _report_progress(self, force: bool = False) -> None:
        progress = self._life.progress_if_changed(force)
        if progress is not None and self.on_progress is not None:
            self.on_progress(progress.command_id, progress)

    def _emit(self, kind: EventKind, command_id: int | None, module: str | None, data: dict[str, Any]) -> None:
        self._seq += 1
        event = FleetEvent(self._seq, self.t, kind, command_id, module, data)
        self.events.append(event)
        if self.on_event is not None:
            self.on_event(event)

    def _sample(self) -> None:
        self._sampler.sample()
        self._latest = None
