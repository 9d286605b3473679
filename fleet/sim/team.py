"""The simulated HARP team: time-stepped dynamics of every module, the paper's controllers, faults.

:class:`SimTeam` is synchronous and deterministic: the same seed, parameters, faults and commands issued
at the same simulated times give the same trajectory, events and energies. :class:`~fleet.sim.adapter.
SimFleetAdapter` wraps it in the asyncio contract of :class:`~fleet.adapter.FleetAdapter`.

Model (one step of ``dt_s``, 50 Hz by default):

- *Flying modules* are point masses with a first-order lag from commanded to achieved acceleration,
  saturated horizontally and vertically, pushed by wind (mean + Ornstein-Uhlenbeck gusts common to the team
  + local turbulence, through linear drag) and, near touchdown on the rovers, by the ground-effect push.
  Yaw follows a rate-limited proportional law.
- *Estimates*: every controller and every telemetry frame sees RTK-grade estimates (wandering bias plus
  white noise), never the truth; touchdown error and lock capture are judged on the truth.
- *Assembled*: the path follower's twist goes through the rigid-body track allocation of
  :mod:`fleet.ground` (saturated by a common scale); the realised twist carries multiplicative slip noise.
- *Energy*: the planner's model (:mod:`planner.energy`): flight power of the phase (takeoff when climbing,
  landing when descending, cruise otherwise) at the module's mass; on the ground the electronics power plus
  the traction energy of ``ground_energy_wh`` for each rover's forward travel and ``turn_energy_wh`` for
  turning; a carried payload draws its electronics power only.
- *Watchdogs*: heartbeats (link loss), setpoint acknowledgements (unresponsive module), battery reserve
  and a time bound per command. Any of them ends the running command in its typed failure; afterwards
  the team holds position.

Module indices inside the team arrays follow the paper: 0 is the payload, 1..4 are rovers 1..4.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleet.adapter import CommandProgress, CommandResult, CommandStatus
from fleet.commands import Abort, Command, Dock, DriveAssembled, FlyFormation, Hold, Resume, Undock
from fleet.docking import (
    DockingAttempt,
    docking_formation,
    docking_positions,
    formation_centre,
    judge_attempt,
    lock_misalignment,
    touchdown_error,
)
from fleet.errors import (
    CommandAborted,
    CommandFailure,
    CommandRejected,
    DockingMiss,
    LockFailure,
)
from fleet.formation import FormationController, ring_graph
from fleet.geometry import MODULES, TEAM, rotation, wrap_angle
from fleet.ground import allocate_tracks, path_follower
from fleet.runs import (
    CommandLifecycle,
    CommandRun,
    check_mode,
    link_lost,
    low_battery,
    time_bound_s,
    unresponsive,
)
from fleet.sim.faults import Fault
from fleet.sim.kernels import (
    NORMALS_PER_STEP_PER_MODULE,
    NORMALS_PER_STEP_SHARED,
    flight_energy_step,
    flight_step,
    sense_step,
)
from fleet.sim.params import SimParams
from fleet.telemetry import EventKind, FleetEvent, ModuleMode, ModuleTelemetry, TeamTelemetry
from planner.energy import flight_power_w, ground_energy_wh, turn_energy_wh
from planner.geo import GeoOrigin, local_to_geodetic
from planner.manoeuvres import BELOW_FLOOR_M
from planner.route import Route
from planner.terrain import TerrainMap

FloatArray = NDArray[np.float64]
Behaviour = Generator[None, None, dict[str, Any]]

N_TEAM = len(TEAM)
ROWS = np.arange(N_TEAM)
PAYLOAD = 0
ROVER_IDX = np.arange(1, N_TEAM)
# Telemetry order (MODULES) -> team index; the scout is not in the team arrays.

_TEAM_INDEX = {name: k for k, name in enumerate(TEAM)}


@dataclass(frozen=True)
class StartPose:
    """Where the assembled team stands at the start: ``(x, y)`` and ground height ``z`` (m), heading (deg)."""

    x: float
    y: float
    z: float = 0.0
    heading_deg: float = 0.0
    flying_altitude_m: float | None = None
    """When set, the team starts disassembled, hovering in its flight formation around the payload at this
    map-frame height (m) over ``(x, y)``, instead of assembled on the ground."""

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.x, self.y, self.z, self.heading_deg)):
            raise ValueError("start pose x, y, z and heading_deg must be finite")
        if self.flying_altitude_m is not None and not (
            math.isfinite(self.flying_altitude_m) and self.flying_altitude_m > self.z
        ):
            raise ValueError(f"flying_altitude_m must be above the ground z={self.z}, got {self.flying_altitude_m}")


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


@dataclass
class _FaultState:
    fault: Fault
    start_s: float | None = None
    """Simulated time the fault became active (None: not yet)."""
    ended: bool = False
    attempts_spoiled: int = 0


Listener = Callable[[Any], None]


class SimTeam:
    """The simulated team. Drive it with :meth:`start` / :meth:`step`, or :meth:`execute` for one command.

    ``terrain`` (optional) gives ground heights, roughness, grades and safe landing cells; without it the
    ground is the height the commands give (route points). ``geo_origin`` adds WGS84 positions to telemetry.
    Callbacks ``on_event``, ``on_telemetry``, ``on_progress`` (``(id, CommandProgress)``) and ``on_finish``
    (``CommandResult``) are called synchronously from :meth:`step` and :meth:`start`.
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
    ) -> None:
        self.params = p = params or SimParams()
        self.seed = int(seed)
        self.terrain = terrain
        self.geo_origin = geo_origin if geo_origin is not None else (terrain.geo_origin if terrain else None)
        start = start or StartPose(0.0, 0.0)
        self.t = 0.0
        self.steps = 0
        self._dt = p.dt_s
        self._geom = p.geometry
        self._ground_ref = float(start.z)

        # --- physical state (truth) -----------------------------------------------------------------------
        self.pos = np.zeros((N_TEAM, 3))
        self.vel = np.zeros((N_TEAM, 3))
        self.acc = np.zeros((N_TEAM, 3))
        self.yaw = np.full(N_TEAM, math.radians(start.heading_deg))
        self.mode: list[ModuleMode] = ["assembled"] * N_TEAM
        self._flying = np.zeros(N_TEAM, dtype=bool)
        self.locks = np.ones(self._geom.rovers, dtype=bool)
        self.pose = np.array([start.x, start.y, math.radians(start.heading_deg)])
        """Assembled pose ``(x, y, yaw)`` of the payload centre."""
        self._drive_z = float(start.z)
        self._place_assembled(np.zeros(3))
        c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
        self.scout_pos = np.array([start.x - 2.5 * c, start.y - 2.5 * s, start.z])
        self.scout_yaw = float(self.pose[2])
        self._drive_grade = 0.0
        self._slip_noise = np.zeros(3)
        self.last_tracks = np.zeros((self._geom.rovers, 2))

        if start.flying_altitude_m is not None:
            self._start_flying(start)

        # --- control outputs (set by behaviours every step) -------------------------------------------------
        self._u = np.zeros((N_TEAM, 3))
        self._yaw_ref = self.yaw.copy()
        self._twist = np.zeros(3)
        self._dist_hat = np.zeros((N_TEAM, 3))
        self._floor = np.full(N_TEAM, self._ground_ref)
        self._landing = np.zeros(N_TEAM, dtype=bool)
        self._hold_p = self.pos.copy()
        self._hold_yaw = self.yaw.copy()

        # --- estimation and disturbances (own random streams: noise, and discrete events) --------------------
        noise_seq, event_seq = np.random.SeedSequence(self.seed).spawn(2)
        self._noise_rng = np.random.default_rng(noise_seq)
        self.rng = np.random.default_rng(event_seq)
        self._normals = np.empty((256, NORMALS_PER_STEP_PER_MODULE * N_TEAM + NORMALS_PER_STEP_SHARED))
        self._normal_row = self._normals.shape[0]
        nz = p.noise
        self._bias_sigma = np.array([nz.bias_xy_m, nz.bias_xy_m, nz.bias_z_m])
        self._white_sigma = np.array([nz.white_xy_m, nz.white_xy_m, nz.white_z_m])
        self._bias = self._noise_rng.standard_normal((N_TEAM, 3)) * self._bias_sigma
        self._bias_decay = math.exp(-self._dt / nz.bias_tau_s)
        self._bias_kick = self._bias_sigma * math.sqrt(1.0 - self._bias_decay**2)
        w = p.wind
        axis = np.array([1.0, 1.0, w.vertical_ratio])
        self._gust = self._noise_rng.standard_normal(3) * w.gust_sigma_mps * axis
        self._gust_decay = math.exp(-self._dt / w.gust_tau_s)
        self._gust_kick = w.gust_sigma_mps * axis * math.sqrt(1.0 - self._gust_decay**2)
        self._local = self._noise_rng.standard_normal((N_TEAM, 3)) * w.local_sigma_mps * axis
        self._local_decay = math.exp(-self._dt / w.local_tau_s)
        self._local_kick = w.local_sigma_mps * axis * math.sqrt(1.0 - self._local_decay**2)
        self._wind_mean = np.array([w.mean_mps[0], w.mean_mps[1], 0.0])
        self._touched = np.zeros(N_TEAM, dtype=bool)
        self.est_pos = self.pos.copy()
        self.est_vel = self.vel.copy()
        self.est_yaw = self.yaw.copy()
        self._sense()

        # --- energy ------------------------------------------------------------------------------------------
        e = p.energy
        kinds = ["payload"] + ["rover"] * (N_TEAM - 1)
        self._power = np.array(
            [[float(flight_power_w(e, k, ph)) for ph in ("takeoff", "cruise", "landing")] for k in kinds]
        )
        self._electronics = np.array([e.module(k).electronics_w for k in kinds])
        self.capacity_wh = self._to_module_order(
            np.array([e.module(k).battery_wh for k in kinds]), e.module("scout").battery_wh
        )
        """Battery energy (Wh) per module, in telemetry (:data:`MODULES`) order, like every per-module array."""
        self.remaining_wh = self.capacity_wh * p.initial_soc
        self.energy_used_wh = np.zeros(len(MODULES))
        self._used = np.zeros(N_TEAM)
        self._climb_threshold = 0.25 * e.climb_rate_m_s
        self._descent_threshold = 0.25 * e.descent_rate_m_s

        # --- health -------------------------------------------------------------------------------------------
        self.link_up = np.ones(len(MODULES), dtype=bool)
        self.responsive = np.ones(len(MODULES), dtype=bool)
        self.last_heartbeat = np.zeros(len(MODULES))
        self.last_ack = np.zeros(len(MODULES))
        self._freeze_p = self.pos.copy()
        self._raised: set[tuple[str, str]] = set()
        self._faults = [_FaultState(f) for f in faults]
        self._command_starts: dict[str, float] = {}

        # --- commands and output ------------------------------------------------------------------------------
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
        self._telemetry_every = max(1, round(1.0 / (p.telemetry_hz * self._dt)))
        self._latest: TeamTelemetry | None = None
        self._sample: dict[str, Any] = {}
        self._snapshot()

    # ======================================================================================================
    # public API
    # ======================================================================================================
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
            self._latest = self._frame()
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
        return self._life.open(self._open_run(cid, command, behaviour, self._time_bound(command))).id

    def cancel(self, message: str = "adapter closed") -> None:
        """End the running command with :class:`CommandAborted` without a safe-stop manoeuvre."""
        if self._run is not None:
            self._finish(self._run, CommandAborted(message, t_s=self.t))

    def step(self) -> None:
        """Advance the simulation by one time step."""
        self._update_faults()
        self._sense()
        self._heartbeats()
        self._control()
        self._failsafe_overrides()
        self._dynamics()
        self._account_energy()
        self.t = (self.steps + 1) * self._dt
        self.steps += 1
        if self._ending is not None:
            ending, failure, data = self._ending
            self._ending = None
            if failure is not None:
                failure.t_s = self.t
            self._finish(ending, failure, data)
        run = self._run
        if run is not None and not run.held:
            overdue = run.overdue(self._dt, self.t)
            if overdue is not None:
                self._finish(run, overdue)
        if self.steps % self._telemetry_every == 0:
            self._watchdogs()
            self._snapshot()
            if self.on_telemetry is not None:
                self.on_telemetry(self.telemetry())
            self._report_progress()

    def advance(self, seconds: float) -> None:
        """Step for ``seconds`` of simulated time."""
        for _ in range(max(0, round(seconds / self._dt))):
            self.step()

    def execute(self, command: Command) -> CommandResult:
        """Start ``command``, step until it ends, return its result (the time bound guarantees an end)."""
        cid = self.start(command)
        while cid not in self.results:
            self.step()
        return self.results[cid]

    def energy_by_module(self) -> dict[str, float]:
        """Energy drawn so far by every module (Wh)."""
        return {name: float(self.energy_used_wh[k]) for k, name in enumerate(MODULES)}

    # ======================================================================================================
    # commands
    # ======================================================================================================
    def _open_run(self, cid: int, command: Command, behaviour: Behaviour | None, bound_s: float) -> _Run:
        self._ids = max(self._ids, cid)
        run = _Run(cid, command, self.t, bound_s, self.energy_by_module(), behaviour=behaviour)
        self.last_ack[:] = self.t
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
            self._capture_hold()
            self._report_progress(force=True)
        run = self._run
        return self._instant(cid, command, {"held": None if run is None else run.id})

    def _start_resume(self, command: Resume, cid: int) -> int:
        run = self._life.resume()
        self._report_progress(force=True)
        return self._instant(cid, command, {"resumed": run.id})

    def _start_abort(self, command: Abort, cid: int) -> int:
        safe_stop = self._open_run(cid, command, self._abort(), self._time_bound(command))
        return self._life.abort(safe_stop, self._finish).id

    def _behaviour_for(self, command: Command) -> Behaviour:
        assembled = [m == "assembled" for m in self.mode]
        check_mode(command, all_assembled=all(assembled), any_assembled=any(assembled))
        if isinstance(command, DriveAssembled):
            return self._drive(command)
        if isinstance(command, Undock):
            return self._undock(command)
        if isinstance(command, FlyFormation):
            return self._fly(command)
        if isinstance(command, Dock):
            return self._dock(command)
        raise CommandRejected(f"unknown command {type(command).__name__}")

    def _time_bound(self, command: Command) -> float:
        p = self.params
        return time_bound_s(command, p.energy, p.failsafe, max_attempts=p.docking.max_attempts)

    def _finish(self, run: _Run, failure: CommandFailure | None, data: dict[str, Any] | None = None) -> None:
        if run.behaviour is not None:
            run.behaviour.close()
        self._twist[:] = 0.0
        self._capture_hold()
        self._snapshot()  # the frame of the end comes before the events that end the command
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

    # ======================================================================================================
    # one step
    # ======================================================================================================
    def _sense(self) -> None:
        """Wind and RTK estimates for this step."""
        if self._normal_row >= self._normals.shape[0]:
            self._normals = self._noise_rng.standard_normal(self._normals.shape)
            self._normal_row = 0
        z = self._normals[self._normal_row]
        self._normal_row += 1
        nz = self.params.noise
        sense_step(
            self.pos,
            self.vel,
            self.yaw,
            self._bias,
            self._local,
            self._gust,
            z,
            self._bias_decay,
            self._bias_kick,
            self._white_sigma,
            nz.velocity_mps,
            math.radians(nz.yaw_deg),
            self._local_decay,
            self._local_kick,
            self._gust_decay,
            self._gust_kick,
            self.est_pos,
            self.est_vel,
            self.est_yaw,
        )
        self._slip_noise = z[-3:]

    def _heartbeats(self) -> None:
        self.last_heartbeat[self.link_up] = self.t
        if self._run is not None:
            ok = self.link_up & self.responsive
            self.last_ack[ok] = self.t

    def _control(self) -> None:
        run = self._run
        if run is None or run.held or run.behaviour is None or self._ending is not None:
            self._hold_control()
            return
        try:
            next(run.behaviour)
        except StopIteration as stop:
            self._ending = (run, None, stop.value or {})
            self._hold_control()
        except CommandFailure as failure:
            self._ending = (run, failure, {})
            self._hold_control()

    def _hold_control(self) -> None:
        """Flying modules hover at their hold points; the assembled vehicle stands still."""
        self._u = self._pd(self._hold_p)
        self._yaw_ref = self._hold_yaw.copy()
        self._twist[:] = 0.0

    def _capture_hold(self) -> None:
        self._hold_p = self.est_pos.copy()
        self._hold_yaw = self.est_yaw.copy()

    def _failsafe_overrides(self) -> None:
        """Modules without a link, or that ignore setpoints, hold where their fault began."""
        if self.link_up.all() and self.responsive.all():
            return
        for k in range(N_TEAM):
            mi = self._mi(k)
            if self.link_up[mi] and self.responsive[mi]:
                continue
            if self.mode[k] == "flying":
                self._u[k] = self._pd_one(k, self._freeze_p[k])
            elif self.mode[k] == "assembled":
                self._twist[:] = 0.0

    def _dynamics(self) -> None:
        if self.mode[PAYLOAD] == "assembled":
            self._drive_step()
        flying = self._flying
        if not flying.any():
            return
        fp = self.params.flight
        flight_step(
            self.pos,
            self.vel,
            self.acc,
            self.yaw,
            self._dist_hat,
            self._u,
            self._yaw_ref,
            self._wind_mean,
            self._gust,
            self._local,
            flying,
            self._landing,
            self._floor,
            self._dt,
            fp.actuator_tau_s,
            fp.disturbance_tau_s,
            self.params.flight.drag_per_s,
            fp.max_accel_xy_mps2,
            fp.max_accel_z_mps2,
            fp.yaw_gain,
            math.radians(fp.max_yaw_rate_dps),
            self._touched,
        )
        if self._touched.any():
            for k in np.flatnonzero(self._touched):
                self._set_mode(int(k), "landed")
                self.pos[k, 2] = self._floor[k]
                self.vel[k] = 0.0
                self.acc[k] = 0.0
                self._landing[k] = False

    def _drive_step(self) -> None:
        """Assembled motion: allocation, saturation, slip, rigid-body integration."""
        alloc = allocate_tracks(self._twist, self._geom)
        self.last_tracks = alloc.track_speeds
        twist = alloc.twist
        if twist[0] != 0.0 or twist[2] != 0.0:
            slip = self.params.ground.slip_sigma
            twist = twist * (1.0 + slip * self._slip_noise)
            twist[1] = 0.0
        self._place_assembled(twist)

    def _set_mode(self, k: int | None, mode: ModuleMode) -> None:
        """Set module ``k``'s mode (every team module's when ``k`` is None)."""
        if k is None:
            self.mode = [mode] * N_TEAM
        else:
            self.mode[k] = mode
        self._flying = np.array([m == "flying" for m in self.mode])

    def _start_flying(self, start: StartPose) -> None:
        psi = math.radians(start.heading_deg)
        offsets = self.params.flight.formation_spread * (self._geom.attachment_m @ rotation(psi).T)
        self._set_mode(None, "flying")
        self.locks[:] = False
        self.pos[PAYLOAD] = (start.x, start.y, start.flying_altitude_m)
        self.pos[1:, :2] = np.array([start.x, start.y]) + offsets
        self.pos[1:, 2] = start.flying_altitude_m
        self.vel[:] = 0.0

    def _place_assembled(self, twist: FloatArray) -> None:
        """Integrate the assembled pose by ``twist`` over one step and put every module on the rigid body."""
        x, y, yaw = self.pose
        dt = self._dt
        mid = yaw + 0.5 * twist[2] * dt
        c, s = math.cos(mid), math.sin(mid)
        vx = c * twist[0] - s * twist[1]
        vy = s * twist[0] + c * twist[1]
        self.pose = np.array([x + vx * dt, y + vy * dt, wrap_angle(yaw + twist[2] * dt)])
        rho = self._geom.attachment_m @ rotation(self.pose[2]).T
        zg = self._drive_z
        self.pos[PAYLOAD] = (self.pose[0], self.pose[1], zg + self._geom.payload_support_height_m)
        self.pos[1:, 0] = self.pose[0] + rho[:, 0]
        self.pos[1:, 1] = self.pose[1] + rho[:, 1]
        self.pos[1:, 2] = zg
        self.vel[PAYLOAD] = (vx, vy, 0.0)
        self.vel[1:, 0] = vx - twist[2] * rho[:, 1]
        self.vel[1:, 1] = vy + twist[2] * rho[:, 0]
        self.vel[1:, 2] = 0.0
        self.yaw[:] = self.pose[2]
        self._last_twist = twist

    def _account_energy(self) -> None:
        used = self._used
        flight_energy_step(
            self.vel,
            self._flying,
            self._power,
            self._electronics,
            self._climb_threshold,
            self._descent_threshold,
            self._dt / 3600.0,
            used,
        )
        if self.mode[PAYLOAD] == "assembled":
            used[1:] += self._traction_wh()
        idx = _TEAM_TO_MODULE
        self.energy_used_wh[idx] += used
        self.remaining_wh[idx] -= used

    def _traction_wh(self) -> FloatArray:
        """Traction energy (Wh) of each rover over the last step, from the planner's ground model."""
        twist = getattr(self, "_last_twist", np.zeros(3))
        if twist[0] == 0.0 and twist[2] == 0.0:
            return np.zeros(N_TEAM - 1)
        e = self.params.energy
        dt = self._dt
        c, s = np.cos(self._geom.mount_yaw_rad), np.sin(self._geom.mount_yaw_rad)
        rho = self._geom.attachment_m
        forward = c * (twist[0] - twist[2] * rho[:, 1]) + s * (twist[1] + twist[2] * rho[:, 0])
        roughness, grade = self._ground_conditions()
        straight = ground_energy_wh(np.abs(forward) * dt, roughness, grade, e, electronics_w=0.0)
        turning = turn_energy_wh(twist[2] * dt, e, electronics_w=0.0)
        return np.asarray(straight, dtype=np.float64) + float(turning)

    def _ground_conditions(self) -> tuple[float, float]:
        """Roughness (m) and grade along the motion (rad) under the assembled vehicle."""
        grade = float(getattr(self, "_drive_grade", 0.0))
        if self.terrain is None:
            return 0.0, grade
        return self.terrain.roughness_m(float(self.pose[0]), float(self.pose[1])), grade

    # ======================================================================================================
    # faults and watchdogs
    # ======================================================================================================
    def _update_faults(self) -> None:
        for st in self._faults:
            f = st.fault
            if st.ended:
                continue
            if st.start_s is None:
                origin = 0.0 if f.during is None else self._command_starts.get(f.during)
                if origin is None or self.t + 1e-9 < origin + f.after_s:
                    continue
                st.start_s = self.t
                self._activate(st)
            elif f.duration_s is not None and self.t + 1e-9 >= st.start_s + f.duration_s:
                st.ended = True
                self._deactivate(st)

    def _activate(self, st: _FaultState) -> None:
        f = st.fault
        mi = MODULES.index(f.module)
        if f.kind == "link_loss":
            self.link_up[mi] = False
        elif f.kind == "unresponsive":
            self.responsive[mi] = False
        elif f.kind == "low_battery":
            self.remaining_wh[mi] = min(self.remaining_wh[mi], f.soc * self.capacity_wh[mi])
        if f.kind in ("link_loss", "unresponsive") and f.module in _TEAM_INDEX:
            k = _TEAM_INDEX[f.module]
            self._freeze_p[k] = self.est_pos[k]

    def _deactivate(self, st: _FaultState) -> None:
        f = st.fault
        mi = MODULES.index(f.module)
        if f.kind == "link_loss":
            self.link_up[mi] = True
        elif f.kind == "unresponsive":
            self.responsive[mi] = True

    def _watchdogs(self) -> None:
        fs = self.params.failsafe
        silent = self.t - self.last_heartbeat > fs.link_timeout_s
        deaf = (self.t - self.last_ack > fs.ack_timeout_s) & self.link_up & _IN_TEAM & (self._run is not None)
        low = self.remaining_wh < fs.battery_reserve_soc * self.capacity_wh
        bad = silent | deaf | low
        if self._raised and not bad.all():
            self._raised = {key for key in self._raised if bad[MODULES.index(key[1])]}
        for mi in np.flatnonzero(bad):
            failure = self._module_failure(int(mi), bool(silent[mi]), bool(deaf[mi]))
            name = MODULES[mi]
            key = (failure.code, name)
            if key not in self._raised:
                self._raised.add(key)
                self._emit("fault_raised", None if self._run is None else self._run.id, name, failure.to_dict())
            run = self._run
            if run is not None and not isinstance(run.command, Abort) and name in run.modules:
                self._finish(run, failure)

    def _module_failure(self, mi: int, silent: bool, deaf: bool) -> CommandFailure:
        """The typed failure for module ``mi``'s watchdog: link first, then acknowledgements, then battery."""
        name, fs = MODULES[mi], self.params.failsafe
        if silent:
            return link_lost(name, self.t - self.last_heartbeat[mi], self.t, fs.link_timeout_s)
        if deaf:
            return unresponsive(name, self.t - self.last_ack[mi], self.t)
        return low_battery(name, float(self.remaining_wh[mi] / self.capacity_wh[mi]), fs.battery_reserve_soc, self.t)

    # ======================================================================================================
    # controllers shared by behaviours
    # ======================================================================================================
    def _pd(self, p_ref: FloatArray, v_ref: FloatArray | float = 0.0, a_ff: FloatArray | float = 0.0) -> FloatArray:
        fp = self.params.flight
        return a_ff + fp.kp * (p_ref - self.est_pos) + fp.kd * (v_ref - self.est_vel)

    def _pd_one(
        self, k: int, p_ref: FloatArray, v_ref: FloatArray | float = 0.0, a_ff: FloatArray | float = 0.0
    ) -> FloatArray:
        fp = self.params.flight
        return a_ff + fp.kp * (p_ref - self.est_pos[k]) + fp.kd * (v_ref - self.est_vel[k])

    def _take_off(self, k: int) -> None:
        if self.mode[k] != "flying":
            self._set_mode(k, "flying")
            self.vel[k] = 0.0
            self.acc[k] = 0.0
            self._dist_hat[k] = 0.0
            self._landing[k] = False

    def _ramp(self, current: float, target: float, rate: float) -> tuple[float, float]:
        """Move a reference ``current`` toward ``target`` at ``rate`` (m/s); returns (new value, its rate)."""
        step = rate * self._dt
        if abs(target - current) <= step:
            return target, 0.0
        direction = 1.0 if target > current else -1.0
        return current + direction * step, direction * rate

    def _settled(self, ok: bool, timer: float) -> float:
        """Time (s) a condition has held, reset when it fails."""
        return timer + self._dt if ok else 0.0

    def ground_z(self, x: float, y: float) -> float:
        """Ground height (m) at ``(x, y)``: the map's where known, else the last known ground."""
        return self._ground_ref if self.terrain is None else self.terrain.ground_height_m(x, y, self._ground_ref)

    def _safe_to_land(self, x: float, y: float) -> bool:
        return self.terrain is not None and self.terrain.safe_to_land(x, y)

    def _takeoff_landed(self, clearance_m: float, only: Sequence[int] | None = None) -> Behaviour:
        """Sub-behaviour: lift the landed modules (of ``only``) vertically by ``clearance_m``; others hover."""
        candidates = range(N_TEAM) if only is None else only
        landed = [k for k in candidates if self.mode[k] == "landed"]
        if not landed:
            return {}
        self._run_phase("takeoff", 0.0)
        hold = self.est_pos.copy()
        targets = {k: float(self.pos[k, 2]) + clearance_m for k in landed}
        z_ref = {k: float(self.est_pos[k, 2]) for k in landed}
        for k in landed:
            self._take_off(k)
        rate = self.params.energy.climb_rate_m_s
        while True:
            u = self._pd(hold)
            done = True
            for k in landed:
                z_ref[k], vz = self._ramp(z_ref[k], targets[k], rate)
                ref = np.array([hold[k, 0], hold[k, 1], z_ref[k]])
                u[k] = self._pd_one(k, ref, np.array([0.0, 0.0, vz]))
                done &= abs(self.est_pos[k, 2] - targets[k]) < 0.1
            self._u = u
            if done:
                return {}
            yield

    def _run_phase(self, phase: str, fraction: float) -> None:
        run = self._run
        if run is not None:
            run.set_phase(phase, fraction)

    # ======================================================================================================
    # behaviours (generators: one ``yield`` per step; ``return`` data on success, raise a failure)
    # ======================================================================================================
    def _drive(self, cmd: DriveAssembled) -> Behaviour:
        follower = path_follower(cmd, self.params.drive, self.params.energy)
        s_path = follower._s
        z_path = _path_heights(cmd.path, follower.path_xy)
        self._run_phase("driving", 0.0)
        while True:
            x, y, yaw = self.est_pos[PAYLOAD, 0], self.est_pos[PAYLOAD, 1], self.est_yaw[PAYLOAD]
            twist = follower.command(float(x), float(y), float(yaw))
            if follower.done(float(x), float(y)):
                break
            z_new = float(np.interp(follower.progress_m, s_path, z_path))
            dl = abs(twist[0]) * self._dt
            self._drive_grade = math.atan2(z_new - self._drive_z, dl) if dl > 1e-9 else 0.0
            self._drive_z = z_new
            self._twist = twist
            self._run_phase("driving", follower.fraction)
            yield
        self._twist = np.zeros(3)
        self._drive_grade = 0.0
        self._ground_ref = self._drive_z
        return {
            "length_m": round(follower.length_m, 3),
            "final_error_m": round(follower.distance_to_end(float(self.pose[0]), float(self.pose[1])), 4),
        }

    def _undock(self, cmd: Undock) -> Behaviour:
        e, fp, geom = self.params.energy, self.params.flight, self._geom
        zg = self._drive_z
        self._ground_ref = zg
        psi = math.radians(cmd.heading_deg)
        altitude = cmd.altitude_m if cmd.altitude_m is not None else zg + e.flight_clearance_m
        altitude = max(altitude, zg + fp.rover_hover_agl_m + 0.2)
        site = self.pose[:2].copy()

        self._run_phase("unlocking", 0.0)
        for _ in range(max(1, round(e.undock_release_s / self._dt))):
            self._u[:] = 0.0
            yield
        self.locks[:] = False
        self._set_mode(None, "landed")
        self.vel[:] = 0.0

        # the payload lifts off the supports; once it is clear of them the rovers take off under it
        self._run_phase("payload_takeoff", 0.2)
        self._take_off(PAYLOAD)
        hold = self.est_pos.copy()
        payload_z = zg + geom.payload_support_height_m + fp.payload_clearance_m
        clear_z = zg + geom.payload_support_height_m + fp.payload_lift_m
        z_ref = float(self.est_pos[PAYLOAD, 2])
        while self.est_pos[PAYLOAD, 2] < clear_z:
            z_ref, vz = self._ramp(z_ref, payload_z, e.climb_rate_m_s)
            self._u = self._pd(hold)
            self._u[PAYLOAD] = self._pd_one(PAYLOAD, np.array([site[0], site[1], z_ref]), np.array([0, 0, vz]))
            self._yaw_ref[:] = psi
            yield

        # rovers climb clear of the ground while the payload goes on climbing
        self._run_phase("rover_takeoff", 0.45)
        rover_z = zg + fp.rover_hover_agl_m
        refs = {k: float(self.est_pos[k, 2]) for k in ROVER_IDX}
        for k in ROVER_IDX:
            self._take_off(int(k))
        while True:
            z_ref, vz = self._ramp(z_ref, payload_z, e.climb_rate_m_s)
            self._u = self._pd(hold)
            self._u[PAYLOAD] = self._pd_one(PAYLOAD, np.array([site[0], site[1], z_ref]), np.array([0, 0, vz]))
            done = True
            for k in ROVER_IDX:
                refs[k], vz = self._ramp(refs[k], rover_z, e.climb_rate_m_s)
                self._u[k] = self._pd_one(int(k), np.array([hold[k, 0], hold[k, 1], refs[k]]), np.array([0, 0, vz]))
                done &= abs(self.est_pos[k, 2] - rover_z) < 0.1
            if done:
                break
            yield

        # spread into the flight formation and climb to the flight altitude
        self._run_phase("formation", 0.7)
        ctrl = self._flight_formation(psi)
        target = np.array([site[0], site[1], altitude])
        timer = 0.0
        while timer < fp.settle_s:
            z_ref, vz = self._ramp(z_ref, altitude, e.climb_rate_m_s)
            ref = np.array([site[0], site[1], z_ref])
            u0 = self._pd_one(PAYLOAD, ref, np.array([0.0, 0.0, vz]))
            self._set_formation(ctrl, u0, psi)
            err = self._formation_position_error(ctrl)
            ok = (
                err < 3 * fp.converge_position_m
                and float(np.linalg.norm(self.est_pos[PAYLOAD] - target)) < 3 * fp.converge_position_m
                and float(np.abs(self.est_vel).max()) < 2 * fp.converge_speed_mps
            )
            timer = self._settled(ok, timer)
            yield
        return {"altitude_m": round(float(altitude), 3)}

    def _flight_formation(self, psi: float) -> FormationController:
        fp = self.params.flight
        offsets2 = fp.formation_spread * (self._geom.attachment_m @ rotation(psi).T)
        offsets = np.column_stack([offsets2, np.zeros(len(offsets2))])
        a, b = ring_graph(len(offsets))
        return FormationController(a, b, offsets, np.asarray(fp.formation_kp), np.asarray(fp.formation_kd))

    def _set_formation(self, ctrl: FormationController, u0: FloatArray, psi: float) -> None:
        """Payload command ``u0``; rovers by the consensus PD law with the payload as leader."""
        self._u[PAYLOAD] = u0
        self._u[1:] = ctrl.control(self.est_pos[1:], self.est_vel[1:], self.est_pos[PAYLOAD], self.est_vel[PAYLOAD], u0)
        self._yaw_ref[:] = psi

    def _formation_position_error(self, ctrl: FormationController) -> float:
        """Largest distance of a rover from its desired place ``p_0 + r_i`` (m, estimated)."""
        q = self.est_pos[1:] - ctrl.offsets - self.est_pos[PAYLOAD]
        return float(np.linalg.norm(q, axis=1).max())

    def _fly(self, cmd: FlyFormation) -> Behaviour:
        e, fp = self.params.energy, self.params.flight
        yield from self._takeoff_landed(fp.rover_hover_agl_m)
        psi = math.radians(cmd.heading_deg)
        ctrl = self._flight_formation(psi)
        path = cmd.path
        seg = np.diff(path, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        keep = seg_len > 1e-9
        seg, seg_len = seg[keep], seg_len[keep]
        starts = path[:-1][keep]
        s_cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        length = float(s_cum[-1])
        v_max = cmd.speed_mps or e.air_speed_m_s
        s_ref, v_ref = 0.0, 0.0
        end = path[-1]
        self._run_phase("flying", 0.0)
        while True:
            if length > 0:
                v_ref = min(v_max, v_ref + fp.path_accel_mps2 * self._dt)
                v_ref = min(v_ref, math.sqrt(max(0.0, 2.0 * fp.path_accel_mps2 * (length - s_ref))))
                s_ref = min(length, s_ref + v_ref * self._dt)
                k = min(int(np.searchsorted(s_cum, s_ref, side="right")) - 1, len(seg_len) - 1)
                tangent = seg[k] / seg_len[k]
                p_ref = starts[k] + tangent * (s_ref - s_cum[k])
                v_vec = tangent * v_ref
            else:
                p_ref, v_vec = end, np.zeros(3)
            u0 = self._pd_one(PAYLOAD, p_ref, v_vec)
            self._set_formation(ctrl, u0, psi)
            self._run_phase("flying", 1.0 if length <= 0 else s_ref / length)
            arrived = (
                s_ref >= length - 1e-9
                and float(np.linalg.norm(self.est_pos[PAYLOAD] - end)) < fp.arrive_position_m
                and float(np.linalg.norm(self.est_vel[PAYLOAD])) < 3 * fp.converge_speed_mps
            )
            if arrived:
                break
            yield
        return {"length_m": round(length, 3)}

    def _dock(self, cmd: Dock) -> Behaviour:
        e, fp, geom = self.params.energy, self.params.flight, self._geom
        psi = math.radians(cmd.heading_deg)
        site = np.array([cmd.x, cmd.y])
        zg = cmd.ground_z_m if cmd.ground_z_m is not None else self.ground_z(cmd.x, cmd.y)
        self._ground_ref = float(zg)
        targets = docking_positions(site, psi, geom)
        max_attempts = cmd.max_attempts or self.params.docking.max_attempts
        rover_z = zg + fp.rover_hover_agl_m
        z_touch = zg + geom.payload_support_height_m
        payload_wait_z = rover_z + fp.payload_clearance_m + geom.payload_support_height_m
        payload_align_z = z_touch + fp.payload_clearance_m

        rovers_in_place = all(self.mode[k] == "landed" for k in ROVER_IDX) and bool(
            np.hypot(*(self.est_pos[1:, :2] - targets).T).max() < 0.3
        )
        if not rovers_in_place:
            yield from self._takeoff_landed(fp.rover_hover_agl_m)
            yield from self._rover_alignment(site, targets, psi, rover_z, payload_wait_z)
            yield from self._rover_landing(targets, psi, zg, payload_wait_z, site)
        elif self.mode[PAYLOAD] == "landed":
            yield from self._takeoff_landed(fp.payload_clearance_m, only=[PAYLOAD])

        attempts: list[DockingAttempt] = []
        centre = formation_centre(self.est_pos[1:, :2])
        for attempt in range(1, max_attempts + 1):
            # align over the rover formation's centre (a running mean of the rovers' RTK fixes)
            self._run_phase("payload_alignment", 0.55)
            timer = 0.0
            z_ref = float(self.est_pos[PAYLOAD, 2])
            while timer < fp.settle_s:
                centre += (formation_centre(self.est_pos[1:, :2]) - centre) * (self._dt / 1.0)
                z_ref, vz = self._ramp(z_ref, payload_align_z, e.descent_rate_m_s)
                self._u[1:] = 0.0
                ref = np.array([centre[0], centre[1], z_ref])
                self._u[PAYLOAD] = self._pd_one(PAYLOAD, ref, np.array([0.0, 0.0, vz]))
                self._yaw_ref[PAYLOAD] = psi
                err = math.hypot(*(self.est_pos[PAYLOAD, :2] - centre))
                ok = (
                    err < fp.converge_position_m
                    and abs(self.est_pos[PAYLOAD, 2] - payload_align_z) < 0.1
                    and float(np.linalg.norm(self.est_vel[PAYLOAD])) < fp.converge_speed_mps
                    and abs(wrap_angle(float(self.est_yaw[PAYLOAD]) - psi)) < math.radians(fp.converge_yaw_deg)
                )
                timer = self._settled(ok, timer)
                yield

            # controlled vertical descent onto the supports
            self._run_phase("payload_descent", 0.7)
            self._floor[PAYLOAD] = z_touch
            self._landing[PAYLOAD] = True
            z_ref = float(self.est_pos[PAYLOAD, 2])
            while self.mode[PAYLOAD] == "flying":
                centre += (formation_centre(self.est_pos[1:, :2]) - centre) * (self._dt / 1.0)
                rate = fp.final_descent_mps if z_ref - z_touch < fp.final_height_m else e.descent_rate_m_s
                z_ref, vz = self._ramp(z_ref, z_touch - BELOW_FLOOR_M, rate)
                ref = np.array([centre[0], centre[1], z_ref])
                self._u[1:] = 0.0
                self._u[PAYLOAD] = self._pd_one(PAYLOAD, ref, np.array([0.0, 0.0, vz]))
                self._yaw_ref[PAYLOAD] = psi
                yield
            self.pos[PAYLOAD, :2] += self._touchdown_slide()
            miss = self._fault_spoils("docking_miss")
            if miss is not None:
                angle = self.rng.uniform(0.0, 2.0 * math.pi)
                self.pos[PAYLOAD, :2] += miss.miss_m * np.array([math.cos(angle), math.sin(angle)])
            error = touchdown_error(self.pos[PAYLOAD, :2], self.pos[1:, :2])

            # locking
            self._run_phase("locking", 0.9)
            for _ in range(max(1, round(e.dock_lock_s / self._dt))):
                self._u[:] = 0.0
                yield
            engaged = self._engage_locks()
            result = judge_attempt(attempt, error, engaged, self.params.docking, t_s=self.t)
            attempts.append(result)
            self._emit("docking_attempt", self._run.id if self._run else None, "payload", result.to_dict())
            if result.success:
                self.locks[:] = True
                self._assemble()
                return {"attempts": [a.to_dict() for a in attempts], "touchdown_error_m": round(error, 4)}
            self.locks[:] = False
            if attempt < max_attempts:
                self._run_phase("retry", 0.5)
                yield from self._takeoff_landed(fp.payload_clearance_m, only=[PAYLOAD])
        last = attempts[-1]
        detail = {"attempts": [a.to_dict() for a in attempts]}
        if last.outcome == "miss":
            raise DockingMiss(
                f"docking failed after {len(attempts)} attempt(s): touchdown {last.touchdown_error_m:.3f} m from "
                f"the formation centre (tolerance {self.params.docking.max_touchdown_error_m} m)",
                module="payload",
                detail=detail,
            )
        missing = [f"rover{k + 1}" for k, ok in enumerate(last.locks_engaged) if not ok]
        raise LockFailure(
            f"docking failed after {len(attempts)} attempt(s): lock(s) of {', '.join(missing)} did not engage",
            module=missing[0],
            detail=detail,
        )

    def _rover_alignment(
        self, site: FloatArray, targets: FloatArray, psi: float, rover_z: float, payload_wait_z: float
    ) -> Behaviour:
        """Rover 1 leads to its docking point and yaw; rovers 2..4 hold their offsets to it (consensus)."""
        fp = self.params.flight
        ctrl = docking_formation(psi, self._geom, kp=np.asarray(fp.formation_kp), kd=np.asarray(fp.formation_kd))
        self._run_phase("rover_alignment", 0.0)
        timer = 0.0
        leader_target = np.array([targets[0, 0], targets[0, 1], rover_z])
        payload_target = np.array([site[0], site[1], payload_wait_z])
        while timer < fp.settle_s:
            self._rover_docking_control(ctrl, leader_target, rover_z, psi)
            self._u[PAYLOAD] = self._pd_one(PAYLOAD, payload_target)
            self._yaw_ref[PAYLOAD] = psi
            lead_err = math.hypot(*(self.est_pos[1, :2] - targets[0]))
            q = self.est_pos[2:, :2] - ctrl.offsets - self.est_pos[1, :2]
            err = max(lead_err, float(np.hypot(*q.T).max()))
            yaw_err = float(np.abs((self.est_yaw[1:] - psi + math.pi) % (2.0 * math.pi) - math.pi).max())
            ok = (
                err < fp.rover_converge_m
                and float(np.abs(self.est_pos[1:, 2] - rover_z).max()) < 0.1
                and float(np.linalg.norm(self.est_vel[1:], axis=1).max()) < fp.converge_speed_mps
                and yaw_err < math.radians(fp.converge_yaw_deg)
            )
            timer = self._settled(ok, timer)
            self._run_phase("rover_alignment", 0.3 * min(1.0, fp.rover_converge_m / max(err, 1e-3)))
            yield
        return {}

    def _rover_docking_control(
        self, ctrl: FormationController, leader_target: FloatArray, z_ref: float, psi: float
    ) -> None:
        """Rover 1 tracks ``leader_target``; rovers 2..4 follow it horizontally by consensus and hold ``z_ref``."""
        lead_h = self._pd_one(1, leader_target)
        self._u[1] = lead_h
        follow = ctrl.control(
            self.est_pos[2:, :2], self.est_vel[2:, :2], self.est_pos[1, :2], self.est_vel[1, :2], lead_h[:2]
        )
        fp = self.params.flight
        self._u[2:, :2] = follow
        self._u[2:, 2] = fp.kp * (z_ref - self.est_pos[2:, 2]) - fp.kd * self.est_vel[2:, 2]
        self._yaw_ref[1:] = psi

    def _rover_landing(
        self, targets: FloatArray, psi: float, zg: float, payload_wait_z: float, site: FloatArray
    ) -> Behaviour:
        """The converged rovers descend in formation and land."""
        e, fp = self.params.energy, self.params.flight
        ctrl = docking_formation(psi, self._geom, kp=np.asarray(fp.formation_kp), kd=np.asarray(fp.formation_kd))
        self._run_phase("rover_landing", 0.35)
        z_ref = float(self.est_pos[1:, 2].mean())
        self._floor[1:] = zg
        self._landing[1:] = True
        payload_target = np.array([site[0], site[1], payload_wait_z])
        while any(self.mode[k] == "flying" for k in ROVER_IDX):
            z_ref, vz = self._ramp(z_ref, zg - BELOW_FLOOR_M, e.descent_rate_m_s)
            self._rover_docking_control(ctrl, np.array([targets[0, 0], targets[0, 1], z_ref]), z_ref, psi)
            self._u[1:, 2] += fp.kd * vz
            self._u[PAYLOAD] = self._pd_one(PAYLOAD, payload_target)
            yield
        return {}

    def _touchdown_slide(self) -> FloatArray:
        """Horizontal slide (m) of the payload as its pads meet the rovers' supports (contact dispersion)."""
        td = self.params.touchdown
        magnitude = max(0.0, self.rng.normal(td.slide_mean_m, td.slide_sigma_m))
        angle = self.rng.uniform(0.0, 2.0 * math.pi)
        return magnitude * np.array([math.cos(angle), math.sin(angle)])

    def _fault_spoils(self, kind: str, module: str | None = None) -> Fault | None:
        """The active fault of ``kind`` (for ``module``) that spoils this docking attempt, if any."""
        for st in self._faults:
            f = st.fault
            if f.kind != kind or st.start_s is None or st.ended or (module is not None and f.module != module):
                continue
            if f.attempts is None or st.attempts_spoiled < f.attempts:
                st.attempts_spoiled += 1
                return f
        return None

    def _engage_locks(self) -> NDArray[np.bool_]:
        """Each lock engages when its arm is within the capture radius, unless it is faulty."""
        misalign = lock_misalignment(self.pos[PAYLOAD, :2], float(self.yaw[PAYLOAD]), self.pos[1:, :2], self._geom)
        chance = self.rng.random(len(misalign)) >= self.params.lock_fault_probability
        engaged = (misalign < self._geom.lock_capture_radius_m) & chance
        for k in range(len(engaged)):
            if self._fault_spoils("lock_failure", f"rover{k + 1}") is not None:
                engaged[k] = False
        return engaged

    def _assemble(self) -> None:
        """Locks engaged: the guides pull the modules onto the rigid assembled geometry."""
        centre = self.pos[1:, :2].mean(axis=0)
        yaw = float(np.angle(np.exp(1j * self.yaw[1:]).mean()))
        self.pose = np.array([centre[0], centre[1], yaw])
        self._drive_z = self._ground_ref
        self._set_mode(None, "assembled")
        self.vel[:] = 0.0
        self.acc[:] = 0.0
        self._landing[:] = False
        self._place_assembled(np.zeros(3))

    def _abort(self) -> Behaviour:
        """Safe stop: the assembled vehicle stops; flying modules land where the map says it is safe (and no
        other module is within 1 m), else hover where they are. A module without link or response keeps its
        own failsafe hover and is reported as hovering."""
        self._run_phase("safe_stop", 0.0)
        flying = [k for k in range(N_TEAM) if self.mode[k] == "flying"]
        hold = self.est_pos.copy()
        landing, hovering = [], []
        for k in flying:
            x, y = float(hold[k, 0]), float(hold[k, 1])
            others = [j for j in range(N_TEAM) if j != k and math.hypot(*(hold[j, :2] - hold[k, :2])) < 1.0]
            healthy = bool(self.link_up[self._mi(k)] and self.responsive[self._mi(k)])
            if healthy and self._safe_to_land(x, y) and not others:
                landing.append(k)
                self._floor[k] = self.ground_z(x, y)
                self._landing[k] = True
            else:
                hovering.append(k)
        z_ref = {k: float(hold[k, 2]) for k in landing}
        timer = 0.0
        fp = self.params.flight
        while True:
            self._u = self._pd(hold)
            self._twist[:] = 0.0
            for k in landing:
                if self.mode[k] == "flying":
                    z_ref[k], vz = self._ramp(
                        z_ref[k], self._floor[k] - BELOW_FLOOR_M, self.params.energy.descent_rate_m_s
                    )
                    ref = np.array([hold[k, 0], hold[k, 1], z_ref[k]])
                    self._u[k] = self._pd_one(k, ref, np.array([0.0, 0.0, vz]))
            still = all(self.mode[k] != "flying" for k in landing) and all(
                float(np.linalg.norm(self.est_vel[k])) < 2 * fp.converge_speed_mps for k in hovering
            )
            timer = self._settled(still, timer)
            if timer >= fp.settle_s:
                break
            self._run_phase("safe_stop", 0.5)
            yield
        return {"landed": [TEAM[k] for k in landing], "hovering": [TEAM[k] for k in hovering]}

    # ======================================================================================================
    # telemetry
    # ======================================================================================================
    @property
    def _team_to_module(self) -> NDArray[np.int64]:
        return _TEAM_TO_MODULE

    def _mi(self, k: int) -> int:
        """Telemetry (MODULES) index of team index ``k``."""
        return int(_TEAM_TO_MODULE[k])

    def _to_module_order(self, team_values: FloatArray, scout_value: float) -> FloatArray:
        out = np.empty(len(MODULES))
        out[MODULES.index("scout")] = scout_value
        out[_TEAM_TO_MODULE] = team_values
        return out

    def _snapshot(self) -> None:
        """Sample what every module reports now; a module without a link keeps its last sample."""
        n = len(MODULES)
        if not self._sample:
            self._sample = {
                "t": np.zeros(n),
                "pos": np.zeros((n, 3)),
                "vel": np.zeros((n, 3)),
                "yaw": np.zeros(n),
                "mode": ["landed"] * n,
                "locks": [()] * n,
                "soc": np.ones(n),
                "energy": np.zeros(n),
            }
        sm = self._sample
        up = self.link_up
        scout = MODULES.index("scout")
        pos = np.empty((n, 3))
        pos[_TEAM_TO_MODULE] = self.est_pos
        pos[scout] = self.scout_pos
        vel = np.zeros((n, 3))
        vel[_TEAM_TO_MODULE] = self.est_vel
        yaw = np.empty(n)
        yaw[_TEAM_TO_MODULE] = self.est_yaw
        yaw[scout] = self.scout_yaw
        sm["t"][up] = self.t
        sm["pos"][up] = pos[up]
        sm["vel"][up] = vel[up]
        sm["yaw"][up] = yaw[up]
        sm["soc"][up] = np.maximum(0.0, self.remaining_wh[up] / self.capacity_wh[up])
        sm["energy"][up] = self.energy_used_wh[up]
        for mi, name in enumerate(MODULES):
            if not up[mi]:
                continue
            if name == "scout":
                sm["mode"][mi], sm["locks"][mi] = "landed", ()
            else:
                k = _TEAM_INDEX[name]
                sm["mode"][mi] = self.mode[k]
                sm["locks"][mi] = tuple(bool(v) for v in self.locks) if k == PAYLOAD else (bool(self.locks[k - 1]),)
        self._sample_t = self.t
        self._latest = None

    def _frame(self) -> TeamTelemetry:
        sm = self._sample
        geo = None
        if self.geo_origin is not None:
            p = sm["pos"]
            lat, lon, alt = local_to_geodetic(p[:, 0], p[:, 1], p[:, 2], self.geo_origin)
            geo = np.column_stack([lat, lon, alt])
        frames = []
        for mi, name in enumerate(MODULES):
            pos, vel = sm["pos"][mi], sm["vel"][mi]
            frames.append(
                ModuleTelemetry(
                    module=name,
                    t_s=float(sm["t"][mi]),
                    position_m=(float(pos[0]), float(pos[1]), float(pos[2])),
                    yaw_deg=math.degrees(float(sm["yaw"][mi])),
                    velocity_mps=(float(vel[0]), float(vel[1]), float(vel[2])),
                    mode=sm["mode"][mi],
                    locks=sm["locks"][mi],
                    battery_soc=float(sm["soc"][mi]),
                    energy_used_wh=float(sm["energy"][mi]),
                    link="ok" if self.link_up[mi] else "lost",
                    geo=None if geo is None else (float(geo[mi, 0]), float(geo[mi, 1]), float(geo[mi, 2])),
                )
            )
        return TeamTelemetry(self._sample_t, tuple(frames))


_TEAM_TO_MODULE = np.array([MODULES.index(name) for name in TEAM])
_IN_TEAM = np.array([name in TEAM for name in MODULES])


def _path_heights(path: FloatArray, kept_xy: FloatArray) -> FloatArray:
    """Heights of ``path`` at the points the follower kept (consecutive duplicates dropped)."""
    xy = path[:, :2]
    keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-9])
    z = path[keep, 2]
    if z.shape[0] != kept_xy.shape[0]:
        z = np.concatenate([z, z[-1:]])
    return z


def _rounded(values: dict[str, float]) -> dict[str, float]:
    return {k: round(v, 5) for k, v in values.items()}
