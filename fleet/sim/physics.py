"""The physics of the simulated team: truth, RTK estimates, wind, dynamics, energy. No commands, no faults.

:class:`TeamPhysics` is what both simulated teams fly on: :class:`~fleet.sim.team.SimTeam` (team behaviours
decide the control outputs) and :class:`~fleet.mavlink.autopilot.AutopilotTeam` (one autopilot per module
decides them). Whoever drives it sets the control outputs every step (``u``, ``yaw_ref``, ``twist``,
``floor``, ``landing``) and then calls, in this order, :meth:`sense` (before deciding), :meth:`dynamics`,
:meth:`account_energy` and :meth:`tick`.

Model (one step of ``dt_s``, 50 Hz by default):

- *Flying modules* are point masses with a first-order lag from commanded to achieved acceleration,
  saturated horizontally and vertically, pushed by wind (mean + Ornstein-Uhlenbeck gusts common to the team
  + local turbulence, through linear drag). Yaw follows a rate-limited proportional law. A module that
  meets its ``floor`` while ``landing`` lands.
- *Estimates*: controllers see RTK-grade estimates (wandering bias plus white noise), never the truth;
  touchdown error and lock capture are judged on the truth.
- *Assembled*: the commanded ``twist`` goes through the rigid-body track allocation of :mod:`fleet.ground`
  (saturated by a common scale); the realised twist carries multiplicative slip noise.
- *Energy*: the planner's model (:mod:`planner.energy`): flight power of the phase (takeoff when climbing,
  landing when descending, cruise otherwise) at the module's mass; on the ground the electronics power plus
  the traction energy of ``ground_energy_wh`` for each rover's forward travel and ``turn_energy_wh`` for
  turning; a carried payload draws its electronics power only.

Team arrays follow the paper: index 0 is the payload, 1..4 are rovers 1..4. Per-module battery arrays are in
telemetry (:data:`~fleet.geometry.MODULES`) order and include the scout.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fleet.docking import lock_misalignment
from fleet.geometry import MODULES, TEAM, rotation, wrap_angle
from fleet.ground import allocate_tracks
from fleet.sim.kernels import (
    NORMALS_PER_STEP_PER_MODULE,
    NORMALS_PER_STEP_SHARED,
    flight_energy_step,
    flight_step,
    sense_step,
)
from fleet.sim.params import SimParams
from fleet.telemetry import ModuleMode
from planner.energy import PHASE_SPEED_FRACTION, flight_power_w, ground_energy_wh, turn_energy_wh
from planner.terrain import TerrainMap

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

N_TEAM = len(TEAM)
PAYLOAD = 0
ROVER_IDX = np.arange(1, N_TEAM)
TEAM_INDEX = {name: k for k, name in enumerate(TEAM)}
TEAM_TO_MODULE = np.array([MODULES.index(name) for name in TEAM])
"""Telemetry (MODULES) index of each team index; the scout is not in the team arrays."""
IN_TEAM = np.array([name in TEAM for name in MODULES])


SCOUT_PARKED_M = 2.5
"""Where the scout parks: this far behind the assembled team (m, against its heading)."""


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


class TeamPhysics:
    """The team's physical state and one step of its dynamics; see the module docstring."""

    def __init__(
        self,
        params: SimParams,
        *,
        seed: int = 0,
        start: StartPose | None = None,
        terrain: TerrainMap | None = None,
        start_t_s: float = 0.0,
    ) -> None:
        self.params = p = params
        self.terrain = terrain
        start = start or StartPose(0.0, 0.0)
        if not (math.isfinite(start_t_s) and start_t_s >= 0):
            raise ValueError(f"start_t_s must be a finite number of seconds >= 0, got {start_t_s}")
        self.start_t_s = float(start_t_s)
        """Where the clock starts (s): 0, or the mission time a resumed mission goes on from."""
        self.t = self.start_t_s
        """Simulated time (s)."""
        self.steps = 0
        self.dt = p.dt_s
        self.geom = p.geometry
        self.ground_ref = float(start.z)
        """The last known ground height (m): where the map has none, the ground is taken to be here."""

        # --- truth -------------------------------------------------------------------------------------------
        self.pos = np.zeros((N_TEAM, 3))
        self.vel = np.zeros((N_TEAM, 3))
        self.acc = np.zeros((N_TEAM, 3))
        self.yaw = np.full(N_TEAM, math.radians(start.heading_deg))
        self.mode: list[ModuleMode] = ["assembled"] * N_TEAM
        self.flying = np.zeros(N_TEAM, dtype=bool)
        self.locks = np.ones(self.geom.rovers, dtype=bool)
        self.pose = np.array([start.x, start.y, math.radians(start.heading_deg)])
        """Assembled pose ``(x, y, yaw)`` of the payload centre."""
        self.drive_z = float(start.z)
        """Ground height (m) under the assembled vehicle."""
        self.drive_grade = 0.0
        """Grade (rad) along the assembled vehicle's motion this step."""
        self.last_twist = np.zeros(3)
        self.place_assembled(np.zeros(3))
        c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
        self.scout_pos = np.array([start.x - SCOUT_PARKED_M * c, start.y - SCOUT_PARKED_M * s, start.z])
        self.scout_yaw = float(self.pose[2])
        self.scout_vel = np.zeros(3)
        self.scout_flying = False
        """The scout as telemetry shows it (its estimate); whoever flies it (:mod:`fleet.sim.scout`) sets these."""
        self.slip_noise = np.zeros(3)
        self.last_tracks = np.zeros((self.geom.rovers, 2))
        if start.flying_altitude_m is not None:
            self._start_flying(start)

        # --- control outputs (set by whoever drives the team, every step) -------------------------------------
        self.u = np.zeros((N_TEAM, 3))
        """Commanded acceleration of each flying module (m/s^2)."""
        self.yaw_ref = self.yaw.copy()
        self.twist = np.zeros(3)
        """Commanded body twist of the assembled vehicle (vx m/s, vy m/s, yaw rate rad/s)."""
        self.dist_hat = np.zeros((N_TEAM, 3))
        self.floor = np.full(N_TEAM, self.ground_ref)
        """Height (m) each module lands at when it meets it while ``landing``."""
        self.landing = np.zeros(N_TEAM, dtype=bool)
        self.hold_p = self.pos.copy()
        self.hold_yaw = self.yaw.copy()

        # --- estimation and disturbances (own random streams: noise, and discrete events) --------------------
        noise_seq, event_seq = np.random.SeedSequence(int(seed)).spawn(2)
        self._noise_rng = np.random.default_rng(noise_seq)
        self.rng = np.random.default_rng(event_seq)
        """The stream of discrete random events (touchdown slides, lock chances)."""
        self._normals = np.empty((256, NORMALS_PER_STEP_PER_MODULE * N_TEAM + NORMALS_PER_STEP_SHARED))
        self._normal_row = self._normals.shape[0]
        nz = p.noise
        self.bias_sigma = np.array([nz.bias_xy_m, nz.bias_xy_m, nz.bias_z_m])
        self.white_sigma = np.array([nz.white_xy_m, nz.white_xy_m, nz.white_z_m])
        self.bias = self._noise_rng.standard_normal((N_TEAM, 3)) * self.bias_sigma
        self.bias_decay = math.exp(-self.dt / nz.bias_tau_s)
        self.bias_kick = self.bias_sigma * math.sqrt(1.0 - self.bias_decay**2)
        w = p.wind
        axis = np.array([1.0, 1.0, w.vertical_ratio])
        self.gust = self._noise_rng.standard_normal(3) * w.gust_sigma_mps * axis
        self.gust_decay = math.exp(-self.dt / w.gust_tau_s)
        self.gust_kick = w.gust_sigma_mps * axis * math.sqrt(1.0 - self.gust_decay**2)
        self.local = self._noise_rng.standard_normal((N_TEAM, 3)) * w.local_sigma_mps * axis
        self.local_decay = math.exp(-self.dt / w.local_tau_s)
        self.local_kick = w.local_sigma_mps * axis * math.sqrt(1.0 - self.local_decay**2)
        self.wind_mean = np.array([w.mean_mps[0], w.mean_mps[1], 0.0])
        self.touched = np.zeros(N_TEAM, dtype=bool)
        self.est_pos = self.pos.copy()
        self.est_vel = self.vel.copy()
        self.est_yaw = self.yaw.copy()
        self.sense()

        # --- energy ------------------------------------------------------------------------------------------
        e = p.energy
        kinds = ["payload"] + ["rover"] * (N_TEAM - 1)
        self._power = np.array(
            [[float(flight_power_w(e, k, ph)) for ph in ("takeoff", "cruise", "landing")] for k in kinds]
        )
        self._electronics = np.array([e.module(k).electronics_w for k in kinds])
        self.capacity_wh = to_module_order(
            np.array([e.module(k).battery_wh for k in kinds]), e.module("scout").battery_wh
        )
        """Battery energy (Wh) per module, in telemetry (:data:`MODULES`) order, like every per-module array."""
        self.remaining_wh = self.capacity_wh * p.initial_soc
        self.energy_used_wh = np.zeros(len(MODULES))
        self._used = np.zeros(N_TEAM)
        self._climb_threshold = PHASE_SPEED_FRACTION * e.climb_rate_m_s
        self._descent_threshold = PHASE_SPEED_FRACTION * e.descent_rate_m_s

    def set_charge(self, soc: Mapping[str, float]) -> None:
        """Set named modules' state of charge (0..1, of :data:`MODULES`): a resumed mission's team goes on with
        the charge it had. ``ValueError`` for an unknown module or a charge outside 0..1."""
        for module, value in soc.items():
            if module not in MODULES:
                raise ValueError(f"unknown module {module!r} in a state of charge; modules are {', '.join(MODULES)}")
            if not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"{module}'s state of charge must be in [0, 1], got {value}")
            k = MODULES.index(module)
            self.remaining_wh[k] = float(value) * self.capacity_wh[k]

    # ======================================================================================================
    # one step
    # ======================================================================================================
    def sense(self) -> None:
        """Wind and RTK estimates for this step."""
        if self._normal_row >= self._normals.shape[0]:
            self._normals = self._noise_rng.standard_normal(self._normals.shape)
            self._normal_row = 0
        z = self._normals[self._normal_row]
        self._normal_row += 1
        nz = self.params.noise
        sense_step(
            self.pos, self.vel, self.yaw, self.bias, self.local, self.gust, z,
            self.bias_decay, self.bias_kick, self.white_sigma, nz.velocity_mps, math.radians(nz.yaw_deg),
            self.local_decay, self.local_kick, self.gust_decay, self.gust_kick,
            self.est_pos, self.est_vel, self.est_yaw,
        )  # fmt: skip
        self.slip_noise = z[-3:]

    def dynamics(self) -> None:
        """Move every module by its control outputs for one step; modules that met their floor land."""
        if self.mode[PAYLOAD] == "assembled":
            self._drive_step()
        if not self.flying.any():
            return
        fp = self.params.flight
        flight_step(
            self.pos, self.vel, self.acc, self.yaw, self.dist_hat, self.u, self.yaw_ref,
            self.wind_mean, self.gust, self.local, self.flying, self.landing, self.floor, self.dt,
            fp.actuator_tau_s, fp.disturbance_tau_s, fp.drag_per_s, fp.max_accel_xy_mps2, fp.max_accel_z_mps2,
            fp.yaw_gain, math.radians(fp.max_yaw_rate_dps), self.touched,
        )  # fmt: skip
        for k in np.flatnonzero(self.touched):
            self.set_mode(int(k), "landed")
            self.pos[k, 2] = self.floor[k]
            self.vel[k] = 0.0
            self.acc[k] = 0.0
            self.landing[k] = False

    def account_energy(self) -> None:
        """Draw this step's energy of every team module from its battery."""
        used = self._used
        flight_energy_step(
            self.vel, self.flying, self._power, self._electronics,
            self._climb_threshold, self._descent_threshold, self.dt / 3600.0, used,
        )  # fmt: skip
        if self.mode[PAYLOAD] == "assembled":
            used[1:] += self._traction_wh()
        self.energy_used_wh[TEAM_TO_MODULE] += used
        self.remaining_wh[TEAM_TO_MODULE] -= used

    def tick(self) -> None:
        """The step is done: advance the clock."""
        self.t = self.start_t_s + (self.steps + 1) * self.dt
        self.steps += 1

    def _drive_step(self) -> None:
        """Assembled motion: allocation, saturation, slip, rigid-body integration."""
        alloc = allocate_tracks(self.twist, self.geom)
        self.last_tracks = alloc.track_speeds
        twist = alloc.twist
        if twist[0] != 0.0 or twist[2] != 0.0:
            slip = self.params.ground.slip_sigma
            twist = twist * (1.0 + slip * self.slip_noise)
            twist[1] = 0.0
        self.place_assembled(twist)

    def _traction_wh(self) -> FloatArray:
        """Traction energy (Wh) of each rover over the last step, from the planner's ground model."""
        twist = self.last_twist
        if twist[0] == 0.0 and twist[2] == 0.0:
            return np.zeros(N_TEAM - 1)
        e = self.params.energy
        dt = self.dt
        c, s = np.cos(self.geom.mount_yaw_rad), np.sin(self.geom.mount_yaw_rad)
        rho = self.geom.attachment_m
        forward = c * (twist[0] - twist[2] * rho[:, 1]) + s * (twist[1] + twist[2] * rho[:, 0])
        roughness = 0.0 if self.terrain is None else self.terrain.roughness_m(float(self.pose[0]), float(self.pose[1]))
        straight = ground_energy_wh(np.abs(forward) * dt, roughness, self.drive_grade, e, electronics_w=0.0)
        turning = turn_energy_wh(twist[2] * dt, e, electronics_w=0.0)
        return np.asarray(straight, dtype=np.float64) + float(turning)

    # ======================================================================================================
    # changes of mode and pose
    # ======================================================================================================
    def set_mode(self, k: int | None, mode: ModuleMode) -> None:
        """Set module ``k``'s mode (every team module's when ``k`` is None)."""
        if k is None:
            self.mode = [mode] * N_TEAM
        else:
            self.mode[k] = mode
        self.flying = np.array([m == "flying" for m in self.mode])

    def take_off(self, k: int) -> None:
        """Module ``k`` leaves the ground (its motion starts from rest)."""
        if self.mode[k] != "flying":
            self.set_mode(k, "flying")
            self.vel[k] = 0.0
            self.acc[k] = 0.0
            self.dist_hat[k] = 0.0
            self.landing[k] = False

    def place_assembled(self, twist: FloatArray) -> None:
        """Integrate the assembled pose by ``twist`` over one step and put every module on the rigid body."""
        x, y, yaw = self.pose
        dt = self.dt
        mid = yaw + 0.5 * twist[2] * dt
        c, s = math.cos(mid), math.sin(mid)
        vx = c * twist[0] - s * twist[1]
        vy = s * twist[0] + c * twist[1]
        self.pose = np.array([x + vx * dt, y + vy * dt, wrap_angle(yaw + twist[2] * dt)])
        rho = self.geom.attachment_m @ rotation(self.pose[2]).T
        zg = self.drive_z
        self.pos[PAYLOAD] = (self.pose[0], self.pose[1], zg + self.geom.payload_support_height_m)
        self.pos[1:, 0] = self.pose[0] + rho[:, 0]
        self.pos[1:, 1] = self.pose[1] + rho[:, 1]
        self.pos[1:, 2] = zg
        self.vel[PAYLOAD] = (vx, vy, 0.0)
        self.vel[1:, 0] = vx - twist[2] * rho[:, 1]
        self.vel[1:, 1] = vy + twist[2] * rho[:, 0]
        self.vel[1:, 2] = 0.0
        self.yaw[:] = self.pose[2]
        self.last_twist = twist

    def assemble(self) -> None:
        """Locks engaged: the guides pull the modules onto the rigid assembled geometry."""
        centre = self.pos[1:, :2].mean(axis=0)
        yaw = float(np.angle(np.exp(1j * self.yaw[1:]).mean()))
        self.pose = np.array([centre[0], centre[1], yaw])
        self.drive_z = self.ground_ref
        self.set_mode(None, "assembled")
        self.vel[:] = 0.0
        self.acc[:] = 0.0
        self.landing[:] = False
        self.place_assembled(np.zeros(3))

    def touchdown_slide(self, miss_m: float | None = None) -> None:
        """The payload's pads meet the supports: it slides by the contact dispersion, and by ``miss_m`` more
        in a random direction when a docking miss is injected."""
        td = self.params.touchdown
        magnitude = max(0.0, self.rng.normal(td.slide_mean_m, td.slide_sigma_m))
        angle = self.rng.uniform(0.0, 2.0 * math.pi)
        self.pos[PAYLOAD, :2] += magnitude * np.array([math.cos(angle), math.sin(angle)])
        if miss_m is not None:
            angle = self.rng.uniform(0.0, 2.0 * math.pi)
            self.pos[PAYLOAD, :2] += miss_m * np.array([math.cos(angle), math.sin(angle)])

    def lock_misalignment_m(self) -> FloatArray:
        """Distance (m, truth) of each payload arm from its rover's lock."""
        return lock_misalignment(self.pos[PAYLOAD, :2], float(self.yaw[PAYLOAD]), self.pos[1:, :2], self.geom)

    def _start_flying(self, start: StartPose) -> None:
        assert start.flying_altitude_m is not None
        psi = math.radians(start.heading_deg)
        offsets = self.params.flight.formation_spread * (self.geom.attachment_m @ rotation(psi).T)
        self.set_mode(None, "flying")
        self.locks[:] = False
        self.pos[PAYLOAD] = (start.x, start.y, start.flying_altitude_m)
        self.pos[1:, :2] = np.array([start.x, start.y]) + offsets
        self.pos[1:, 2] = start.flying_altitude_m
        self.vel[:] = 0.0

    # ======================================================================================================
    # the world and the controllers' shared laws
    # ======================================================================================================
    def ground_z(self, x: float, y: float) -> float:
        """Ground height (m) at ``(x, y)``: the map's where known, else the last known ground."""
        return self.ground_ref if self.terrain is None else self.terrain.ground_height_m(x, y, self.ground_ref)

    def safe_to_land(self, x: float, y: float) -> bool:
        return self.terrain is not None and self.terrain.safe_to_land(x, y)

    def pd(self, p_ref: FloatArray, v_ref: FloatArray | float = 0.0, a_ff: FloatArray | float = 0.0) -> FloatArray:
        """The position controller of every module: ``a_ff + kp (p_ref - p) + kd (v_ref - v)`` (estimates)."""
        fp = self.params.flight
        return a_ff + fp.kp * (p_ref - self.est_pos) + fp.kd * (v_ref - self.est_vel)

    def pd_one(
        self, k: int, p_ref: FloatArray, v_ref: FloatArray | float = 0.0, a_ff: FloatArray | float = 0.0
    ) -> FloatArray:
        """:meth:`pd` for module ``k`` alone."""
        fp = self.params.flight
        return a_ff + fp.kp * (p_ref - self.est_pos[k]) + fp.kd * (v_ref - self.est_vel[k])

    def capture_hold(self) -> None:
        """Hold every module where it is now (estimated)."""
        self.hold_p = self.est_pos.copy()
        self.hold_yaw = self.est_yaw.copy()

    def hold_control(self) -> None:
        """Flying modules hover at their hold points; the assembled vehicle stands still."""
        self.u = self.pd(self.hold_p)
        self.yaw_ref = self.hold_yaw.copy()
        self.twist[:] = 0.0

    def energy_by_module(self) -> dict[str, float]:
        """Energy drawn so far by every module (Wh)."""
        return {name: float(self.energy_used_wh[k]) for k, name in enumerate(MODULES)}


def to_module_order(team_values: FloatArray, scout_value: float) -> FloatArray:
    """A per-module array in telemetry (MODULES) order from team-order values and the scout's."""
    out = np.empty(len(MODULES))
    out[MODULES.index("scout")] = scout_value
    out[TEAM_TO_MODULE] = team_values
    return out
