"""The scout as a lone multirotor: the team's flight kernel for one body, its RTK-grade estimate, its battery,
and the poses its LiDAR sweeps from.

Both simulated fleets fly it: :class:`~fleet.sim.team.SimTeam` for a survey command
(:meth:`~fleet.sim.behaviours.TeamBehaviours.survey`) and :class:`~fleet.mavlink.autopilot.AutopilotTeam`
under its autopilot's flight modes. Positions are metres in the map frame (ENU), yaw in radians.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleet.commands import FlySurvey
from fleet.geometry import MODULES
from fleet.sim.kernels import flight_step
from fleet.sim.params import SimParams
from fleet.sim.physics import TeamPhysics
from planner.energy import flight_power_w
from planner.manoeuvres import BELOW_FLOOR_M
from planner.survey import TURN_DECEL_MPS2, TURN_SPEED_MPS

FloatArray = NDArray[np.float64]
SCOUT_INDEX = MODULES.index("scout")
ARRIVAL_M = 0.3
"""How close over home the scout must be before it descends (m)."""
CARROT_LEAD_M = 2.0
"""How far the survey's reference point may run ahead of the scout (m) before it waits (after a hold, a gust)."""


@dataclass
class ScanPose:
    """Where the scout was when its LiDAR took a sweep: truth, and where its trajectory puts it (m), yaw (rad).

    ``estimate_m`` is the trajectory a LiDAR map is registered with: truth plus the navigation solution's
    slowly wandering RTK bias. A smoothed (INS-aided or LiDAR-inertial) trajectory does not carry the per-fix
    white jitter of the estimate the controller flies by; registering each sweep with that jitter would
    step the ground by a centimetre between sweeps 0.2 s apart.
    """

    t_s: float
    true_m: FloatArray
    estimate_m: FloatArray
    yaw_rad: float

    def to_list(self) -> list[float]:
        """``[t, x, y, z, x_est, y_est, z_est, yaw]``: the compact row a command result carries."""
        return [round(self.t_s, 3), *np.round(self.true_m, 4), *np.round(self.estimate_m, 4), round(self.yaw_rad, 4)]

    @classmethod
    def from_list(cls, row: list[float]) -> ScanPose:
        return cls(float(row[0]), np.asarray(row[1:4], dtype=np.float64), np.asarray(row[4:7], dtype=np.float64),
                   float(row[7]))  # fmt: skip


class ScoutBody:
    """A lone multirotor on the team's flight kernel; its estimate is truth plus RTK-grade noise as the team's
    (:class:`~fleet.sim.params.NoiseParams`: a slowly wandering bias and white noise)."""

    def __init__(self, position: FloatArray, yaw: float) -> None:
        self.pos = np.asarray(position, dtype=np.float64).copy()
        self.vel = np.zeros(3)
        self.acc = np.zeros(3)
        self.yaw = float(yaw)
        self.dist_hat = np.zeros(3)
        self.flying = False
        self.est_pos = self.pos.copy()
        self.est_vel = np.zeros(3)
        self.est_yaw = self.yaw
        self.freeze = self.pos.copy()
        """Where it holds when nothing commands it (its own failsafe hover)."""
        self.bias = np.zeros(3)
        """The RTK bias now (m): a Gauss-Markov process, drawn at the first :meth:`sense`."""
        self._bias_started = False
        self.command: tuple[FloatArray, float, bool] | None = None
        """This step's acceleration (m/s^2), yaw reference (rad) and whether it may land, set by whoever
        flies it; None: it holds :attr:`freeze`."""

    def step(self, physics: TeamPhysics, u: FloatArray, yaw_ref: float, floor: float, landing: bool) -> bool:
        """One flight step under commanded acceleration ``u`` (m/s^2); ``True`` when it touched ``floor``."""
        if not self.flying:
            return False
        fp = physics.params.flight
        pos, vel, acc = self.pos[None, :].copy(), self.vel[None, :].copy(), self.acc[None, :].copy()
        yaw, dist = np.array([self.yaw]), self.dist_hat[None, :].copy()
        touched = np.zeros(1, dtype=bool)
        flight_step(
            pos, vel, acc, yaw, dist, np.asarray(u, dtype=np.float64)[None, :], np.array([yaw_ref]),
            physics.wind_mean, physics.gust, np.zeros((1, 3)), np.ones(1, dtype=bool), np.array([landing]),
            np.array([floor]), physics.dt, fp.actuator_tau_s, fp.disturbance_tau_s, fp.drag_per_s,
            fp.max_accel_xy_mps2, fp.max_accel_z_mps2, fp.yaw_gain, math.radians(fp.max_yaw_rate_dps), touched,
        )  # fmt: skip
        self.pos, self.vel, self.acc, self.yaw, self.dist_hat = pos[0], vel[0], acc[0], float(yaw[0]), dist[0]
        if touched[0]:
            self.flying = False
            self.pos[2] = floor
            self.vel[:] = 0.0
            self.acc[:] = 0.0
        return bool(touched[0])

    def hold_acceleration(self, params: SimParams) -> FloatArray:
        """The position controller's command that holds :attr:`freeze`."""
        fp = params.flight
        return fp.kp * (self.freeze - self.est_pos) - fp.kd * self.est_vel

    def track(self, params: SimParams, p_ref: FloatArray, v_ref: FloatArray) -> FloatArray:
        """The position controller's command toward ``p_ref`` moving at ``v_ref``."""
        fp = params.flight
        return fp.kp * (p_ref - self.est_pos) + fp.kd * (v_ref - self.est_vel)

    def sense(self, rng: np.random.Generator, params: SimParams, dt_s: float) -> None:
        nz = params.noise
        bias_sigma = np.array([nz.bias_xy_m, nz.bias_xy_m, nz.bias_z_m])
        if not self._bias_started:
            self.bias, self._bias_started = rng.standard_normal(3) * bias_sigma, True
        else:
            decay = math.exp(-dt_s / nz.bias_tau_s)
            self.bias = decay * self.bias + math.sqrt(1.0 - decay**2) * bias_sigma * rng.standard_normal(3)
        sigma = np.array([nz.white_xy_m, nz.white_xy_m, nz.white_z_m])
        self.est_pos = self.pos + self.bias + rng.standard_normal(3) * sigma
        self.est_vel = self.vel + rng.standard_normal(3) * nz.velocity_mps
        self.est_yaw = self.yaw + float(rng.standard_normal()) * math.radians(nz.yaw_deg)

    def scan_pose(self, t_s: float) -> ScanPose:
        """The pose of a LiDAR sweep now: truth, and the trajectory's position (truth plus the RTK bias)."""
        return ScanPose(t_s, self.pos.copy(), self.pos + self.bias, self.yaw)

    def draw_energy(self, physics: TeamPhysics) -> None:
        """This step's energy from the scout's battery: flight power by phase (climb, cruise, descent) in the
        air, its electronics on the ground."""
        e = physics.params.energy
        if self.flying:
            vz = float(self.vel[2])
            phase = "cruise"
            if vz > 0.25 * e.climb_rate_m_s:
                phase = "takeoff"
            elif vz < -0.25 * e.descent_rate_m_s:
                phase = "landing"
            power = float(flight_power_w(e, "scout", phase))
        else:
            power = e.module("scout").electronics_w
        used = power * physics.dt / 3600.0
        physics.energy_used_wh[SCOUT_INDEX] += used
        physics.remaining_wh[SCOUT_INDEX] -= used

    def report(self, physics: TeamPhysics) -> None:
        """What the team's telemetry shows of the scout: its estimate, and whether it flies."""
        physics.scout_pos, physics.scout_yaw = self.est_pos.copy(), self.est_yaw
        physics.scout_vel, physics.scout_flying = self.est_vel.copy(), self.flying


SCAN_PERIOD_S = 0.2
"""How often the LiDAR's pose is kept (s): the Mid-360 sweeps at 10 Hz; every other sweep is plenty for a map."""


def survey_flight(
    scout: ScoutBody,
    physics: TeamPhysics,
    cmd: FlySurvey,
    report_phase: Callable[[str, float], None],
    scan_period_s: float = SCAN_PERIOD_S,
) -> Generator[None, None, dict[str, Any]]:
    """The scout flies ``cmd`` (a behaviour: sets :attr:`ScoutBody.command` and yields once per step).

    Climb at the climb rate above the take-off point, follow a reference point moving along home, the
    waypoints and home again at ``cmd.speed_mps`` (it waits when the scout falls more than
    :data:`CARROT_LEAD_M` behind), descend at the descent rate and land. The LiDAR's poses are kept every
    ``scan_period_s`` from the first waypoint to the last. Returns the result data: ``scan`` (rows of
    :meth:`ScanPose.to_list`), ``waypoints_reached``, ``length_m`` flown along the reference.
    """
    params = physics.params
    e = params.energy
    dt = physics.dt
    home = scout.est_pos.copy()
    z = float(home[2] + cmd.altitude_m)
    report_phase("takeoff", 0.0)
    scout.flying = True
    ref = home.copy()
    while abs(scout.est_pos[2] - z) > 0.1 or ref[2] < z:
        ref[2] = min(z, ref[2] + e.climb_rate_m_s * dt)
        vz = e.climb_rate_m_s if ref[2] < z else 0.0
        scout.command = (scout.track(params, ref, np.array([0.0, 0.0, vz])), scout.yaw, False)
        yield
    xy = np.vstack([home[:2], cmd.waypoints, home[:2]])
    legs = np.hypot(*np.diff(xy, axis=0).T)
    along = np.concatenate([[0.0], np.cumsum(legs)])
    total = float(along[-1])
    lines_from, lines_to = float(along[1]), float(along[-2])
    s, next_scan, speed = 0.0, 0.0, 0.0
    scan: list[ScanPose] = []
    heading = scout.yaw
    while s < total or np.hypot(*(scout.est_pos[:2] - xy[-1])) > ARRIVAL_M:
        k = min(int(np.searchsorted(along, s, side="right")) - 1, len(legs) - 1)
        direction = (xy[k + 1] - xy[k]) / max(float(legs[k]), 1e-9)
        p_ref = np.array([*(xy[k] + direction * (s - along[k])), z])
        lagging = np.hypot(*(scout.est_pos[:2] - p_ref[:2])) > CARROT_LEAD_M
        # slow into each waypoint and speed up out of it (PX4's mission mode does as much), so turns stay tight
        braking = math.sqrt(2.0 * TURN_DECEL_MPS2 * max(0.0, float(along[k + 1]) - s)) + TURN_SPEED_MPS
        speed = 0.0 if lagging or s >= total else min(cmd.speed_mps, braking, speed + TURN_DECEL_MPS2 * dt)
        if legs[k] > 1e-9:
            heading = math.atan2(direction[1], direction[0])
        scout.command = (scout.track(params, p_ref, np.array([*(direction * speed), 0.0])), heading, False)
        if lines_from <= s <= lines_to and physics.t >= next_scan:
            scan.append(scout.scan_pose(physics.t))
            next_scan = physics.t + scan_period_s
        s = min(total, s + speed * dt)
        report_phase("survey", 0.05 + 0.9 * s / max(total, 1e-9))
        yield
    report_phase("landing", 0.95)
    yield from scout_landing(scout, physics, (float(xy[-1, 0]), float(xy[-1, 1])), heading)
    reached = int(np.count_nonzero(along[1:-1] <= s + 1e-9))
    return {"scan": [p.to_list() for p in scan], "waypoints_reached": reached, "length_m": round(s, 3)}


def scout_landing(
    scout: ScoutBody, physics: TeamPhysics, xy: tuple[float, float] | None = None, heading: float | None = None
) -> Generator[None, None, dict[str, Any]]:
    """Descend at the descent rate over ``xy`` (default: where it is) and land (a survey's end, an abort)."""
    if not scout.flying:
        return {}
    x, y = xy if xy is not None else (float(scout.est_pos[0]), float(scout.est_pos[1]))
    heading = scout.yaw if heading is None else heading
    rate = physics.params.energy.descent_rate_m_s
    floor = physics.ground_z(x, y)
    ref = np.array([x, y, float(scout.est_pos[2])])
    while scout.flying:
        ref[2] = max(floor - BELOW_FLOOR_M, ref[2] - rate * physics.dt)
        scout.command = (scout.track(physics.params, ref, np.array([0.0, 0.0, -rate])), heading, True)
        yield
    return {"scout_landed": [round(x, 3), round(y, 3)]}


def together(*behaviours: Generator[None, None, dict[str, Any]]) -> Generator[None, None, dict[str, Any]]:
    """Step several behaviours side by side until every one has ended; their data merged."""
    running = list(behaviours)
    data: dict[str, Any] = {}
    while running:
        for b in list(running):
            try:
                next(b)
            except StopIteration as stop:
                data |= stop.value or {}
                running.remove(b)
        if running:
            yield
    return data


def fly_scout(scout: ScoutBody, physics: TeamPhysics, rng: np.random.Generator) -> None:
    """One step of the scout: its command (or a hold where it is), its estimate, what telemetry shows, its
    battery. A scout on the ground that nobody commands is parked and drawn nothing from."""
    command, scout.command = scout.command, None
    if not scout.flying and command is None:
        return
    floor = physics.ground_z(float(scout.pos[0]), float(scout.pos[1]))
    if command is None:
        u, yaw_ref, landing = scout.hold_acceleration(physics.params), scout.yaw, False
    else:
        (u, yaw_ref, landing), scout.freeze = command, scout.est_pos.copy()
    scout.step(physics, u, yaw_ref, floor, landing)
    scout.sense(rng, physics.params, physics.dt)
    scout.report(physics)
    scout.draw_energy(physics)
