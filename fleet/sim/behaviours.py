"""The simulated team's behaviours: what the team does for each command, one control step at a time.

Each behaviour is a generator that sets the physics' control outputs (:class:`~fleet.sim.physics.
TeamPhysics` ``u``, ``yaw_ref``, ``twist``, ``floor``, ``landing``) and yields once per step; it returns its
result data on success and raises a typed :class:`~fleet.errors.CommandFailure` when the command fails. They
are the paper's controllers: the path follower and track allocation on the ground, the consensus formation
law in flight with the payload as leader, the staged undock, and docking (rover alignment behind rover 1,
formation landing, payload alignment over the rovers' centre, a controlled descent, locks, retries).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleet.commands import Dock, DriveAssembled, FlyFormation, Undock
from fleet.docking import (
    DockingAttempt,
    docking_failure,
    docking_formation,
    docking_positions,
    formation_centre,
    judge_attempt,
    touchdown_error,
)
from fleet.formation import FormationController, ring_graph
from fleet.geometry import TEAM, rotation, wrap_angle
from fleet.ground import path_follower
from fleet.sim.health import TeamHealth
from fleet.sim.physics import N_TEAM, PAYLOAD, ROVER_IDX, TeamPhysics
from planner.manoeuvres import BELOW_FLOOR_M, gathers

FloatArray = NDArray[np.float64]
Behaviour = Generator[None, None, dict[str, Any]]
PhaseReport = Callable[[str, float], None]
"""Told the running command's phase name and the fraction of the command done (0..1)."""


class TeamBehaviours:
    """The behaviours of one simulated team, over its physics and health."""

    def __init__(
        self,
        physics: TeamPhysics,
        health: TeamHealth,
        report_phase: PhaseReport,
        report_attempt: Callable[[DockingAttempt], None],
    ) -> None:
        self.ph = physics
        self.health = health
        self.params = physics.params
        self._phase = report_phase
        self._attempt = report_attempt

    def _ramp(self, current: float, target: float, rate: float) -> tuple[float, float]:
        """Move a reference ``current`` toward ``target`` at ``rate`` (m/s); returns (new value, its rate)."""
        step = rate * self.ph.dt
        if abs(target - current) <= step:
            return target, 0.0
        direction = 1.0 if target > current else -1.0
        return current + direction * step, direction * rate

    def _settled(self, ok: bool, timer: float) -> float:
        """Time (s) a condition has held, reset when it fails."""
        return timer + self.ph.dt if ok else 0.0

    def _takeoff_landed(self, clearance_m: float, only: Sequence[int] | None = None) -> Behaviour:
        """Sub-behaviour: lift the landed modules (of ``only``) vertically by ``clearance_m``; others hover."""
        candidates = range(N_TEAM) if only is None else only
        landed = [k for k in candidates if self.ph.mode[k] == "landed"]
        if not landed:
            return {}
        self._phase("takeoff", 0.0)
        hold = self.ph.est_pos.copy()
        targets = {k: float(self.ph.pos[k, 2]) + clearance_m for k in landed}
        z_ref = {k: float(self.ph.est_pos[k, 2]) for k in landed}
        for k in landed:
            self.ph.take_off(k)
        rate = self.params.energy.climb_rate_m_s
        while True:
            u = self.ph.pd(hold)
            done = True
            for k in landed:
                z_ref[k], vz = self._ramp(z_ref[k], targets[k], rate)
                ref = np.array([hold[k, 0], hold[k, 1], z_ref[k]])
                u[k] = self.ph.pd_one(k, ref, np.array([0.0, 0.0, vz]))
                done &= abs(self.ph.est_pos[k, 2] - targets[k]) < 0.1
            self.ph.u = u
            if done:
                return {}
            yield

    def drive(self, cmd: DriveAssembled) -> Behaviour:
        follower = path_follower(cmd, self.params.drive, self.params.energy)
        s_path = follower._s
        z_path = _path_heights(cmd.path, follower.path_xy)
        self._phase("driving", 0.0)
        while True:
            x, y, yaw = self.ph.est_pos[PAYLOAD, 0], self.ph.est_pos[PAYLOAD, 1], self.ph.est_yaw[PAYLOAD]
            twist = follower.command(float(x), float(y), float(yaw))
            if follower.done(float(x), float(y)):
                break
            z_new = float(np.interp(follower.progress_m, s_path, z_path))
            dl = abs(twist[0]) * self.ph.dt
            self.ph.drive_grade = math.atan2(z_new - self.ph.drive_z, dl) if dl > 1e-9 else 0.0
            self.ph.drive_z = z_new
            self.ph.twist = twist
            self._phase("driving", follower.fraction)
            yield
        self.ph.twist = np.zeros(3)
        self.ph.drive_grade = 0.0
        self.ph.ground_ref = self.ph.drive_z
        return {
            "length_m": round(follower.length_m, 3),
            "final_error_m": round(follower.distance_to_end(float(self.ph.pose[0]), float(self.ph.pose[1])), 4),
        }

    def undock(self, cmd: Undock) -> Behaviour:
        e, fp, geom = self.params.energy, self.params.flight, self.ph.geom
        zg = self.ph.drive_z
        self.ph.ground_ref = zg
        psi = math.radians(cmd.heading_deg)
        altitude = cmd.altitude_m if cmd.altitude_m is not None else zg + e.flight_clearance_m
        altitude = max(altitude, zg + fp.rover_hover_agl_m + 0.2)
        site = self.ph.pose[:2].copy()

        self._phase("unlocking", 0.0)
        for _ in range(max(1, round(e.undock_release_s / self.ph.dt))):
            self.ph.u[:] = 0.0
            yield
        self.ph.locks[:] = False
        self.ph.set_mode(None, "landed")
        self.ph.vel[:] = 0.0

        # the payload lifts off the supports; once it is clear of them the rovers take off under it
        self._phase("payload_takeoff", 0.2)
        self.ph.take_off(PAYLOAD)
        hold = self.ph.est_pos.copy()
        payload_z = zg + geom.payload_support_height_m + fp.payload_clearance_m
        clear_z = zg + geom.payload_support_height_m + fp.payload_lift_m
        z_ref = float(self.ph.est_pos[PAYLOAD, 2])
        while self.ph.est_pos[PAYLOAD, 2] < clear_z:
            z_ref, vz = self._ramp(z_ref, payload_z, e.climb_rate_m_s)
            self.ph.u = self.ph.pd(hold)
            self.ph.u[PAYLOAD] = self.ph.pd_one(PAYLOAD, np.array([site[0], site[1], z_ref]), np.array([0, 0, vz]))
            self.ph.yaw_ref[:] = psi
            yield

        # rovers climb clear of the ground while the payload goes on climbing
        self._phase("rover_takeoff", 0.45)
        rover_z = zg + fp.rover_hover_agl_m
        refs = {int(k): float(self.ph.est_pos[k, 2]) for k in ROVER_IDX}
        for k in ROVER_IDX:
            self.ph.take_off(int(k))
        z_ref = yield from self._climb_gathered(site, hold, z_ref, refs, payload_z, rover_z, psi)

        # next to something tall (the flight altitude above the plain cruise height) the team climbs to it
        # gathered, straight up over the site, before it spreads: low, the spread rovers would meet it
        if self._tall_near(altitude, zg):
            self._phase("gathered_climb", 0.6)
            lift = payload_z - rover_z
            z_ref = yield from self._climb_gathered(
                site, hold, z_ref, refs, altitude + lift, altitude, psi, payload_arrives=True
            )

        # spread into the flight formation and climb to the flight altitude
        self._phase("formation", 0.7)
        ctrl = self._flight_formation(psi)
        target = np.array([site[0], site[1], altitude])
        timer = 0.0
        while timer < fp.settle_s:
            z_ref, vz = self._ramp(z_ref, altitude, e.climb_rate_m_s)
            ref = np.array([site[0], site[1], z_ref])
            u0 = self.ph.pd_one(PAYLOAD, ref, np.array([0.0, 0.0, vz]))
            self._set_formation(ctrl, u0, psi)
            err = self._formation_position_error(ctrl)
            ok = (
                err < 3 * fp.converge_position_m
                and float(np.linalg.norm(self.ph.est_pos[PAYLOAD] - target)) < 3 * fp.converge_position_m
                and float(np.abs(self.ph.est_vel).max()) < 2 * fp.converge_speed_mps
            )
            timer = self._settled(ok, timer)
            yield
        return {"altitude_m": round(float(altitude), 3)}

    def _tall_near(self, altitude: float, ground_z: float) -> bool:
        """Whether a flight altitude over a site says something within the spread stands too high for rovers
        spreading from (or gathering down to) their hover height: the altitude's rise over the plain cruise
        height is the tallest thing within the formation's reach (:mod:`planner.flight`). The plan prices the
        same test (:func:`planner.manoeuvres.gathers`)."""
        return gathers(self.params.flight, altitude - (ground_z + self.params.energy.flight_clearance_m))

    def _climb_gathered(
        self,
        site: FloatArray,
        hold: FloatArray,
        z_ref: float,
        refs: dict[int, float],
        payload_z: float,
        rover_z: float,
        psi: float,
        *,
        payload_arrives: bool = False,
    ) -> Generator[None, None, float]:
        """Climb straight up in the docking geometry: the payload over ``site`` to ``payload_z``, each rover over
        its ``hold`` place to ``rover_z`` (references ``z_ref`` and ``refs`` ramp at the climb rate). Ends when
        the rovers are there (and the payload too, with ``payload_arrives``); returns the payload's reference."""
        rate = self.params.energy.climb_rate_m_s
        while True:
            z_ref, vz = self._ramp(z_ref, payload_z, rate)
            self.ph.u = self.ph.pd(hold)
            self.ph.u[PAYLOAD] = self.ph.pd_one(PAYLOAD, np.array([site[0], site[1], z_ref]), np.array([0, 0, vz]))
            done = not payload_arrives or abs(self.ph.est_pos[PAYLOAD, 2] - payload_z) < 0.1
            for k in refs:
                refs[k], vz = self._ramp(refs[k], rover_z, rate)
                self.ph.u[k] = self.ph.pd_one(k, np.array([hold[k, 0], hold[k, 1], refs[k]]), np.array([0, 0, vz]))
                done &= abs(self.ph.est_pos[k, 2] - rover_z) < 0.1
            self.ph.yaw_ref[:] = psi
            if done:
                return z_ref
            yield

    def _flight_formation(self, psi: float) -> FormationController:
        fp = self.params.flight
        offsets2 = fp.formation_spread * (self.ph.geom.attachment_m @ rotation(psi).T)
        offsets = np.column_stack([offsets2, np.zeros(len(offsets2))])
        a, b = ring_graph(len(offsets))
        return FormationController(a, b, offsets, np.asarray(fp.formation_kp), np.asarray(fp.formation_kd))

    def _set_formation(self, ctrl: FormationController, u0: FloatArray, psi: float) -> None:
        """Payload command ``u0``; rovers by the consensus PD law with the payload as leader."""
        self.ph.u[PAYLOAD] = u0
        self.ph.u[1:] = ctrl.control(
            self.ph.est_pos[1:], self.ph.est_vel[1:], self.ph.est_pos[PAYLOAD], self.ph.est_vel[PAYLOAD], u0
        )
        self.ph.yaw_ref[:] = psi

    def _formation_position_error(self, ctrl: FormationController) -> float:
        """Largest distance of a rover from its desired place ``p_0 + r_i`` (m, estimated)."""
        q = self.ph.est_pos[1:] - ctrl.offsets - self.ph.est_pos[PAYLOAD]
        return float(np.linalg.norm(q, axis=1).max())

    def fly(self, cmd: FlyFormation) -> Behaviour:
        e, fp = self.params.energy, self.params.flight
        yield from self._takeoff_landed(fp.rover_hover_agl_m)
        psi = math.radians(cmd.heading_deg)
        ctrl = self._flight_formation(psi)
        path = cmd.path
        seg = np.diff(path, axis=0)
        v_max = cmd.speed_mps or e.air_speed_m_s
        # the reference cruises at v_max and climbs or descends meanwhile, no faster than the climb or descent
        # rate: a segment takes the longer of the two, as the plan times it (PlatformModel.air_profile); the
        # reference's progress is in metres of that cruise
        rise = seg[:, 2]
        vertical_s = np.where(rise > 0, rise / e.climb_rate_m_s, -rise / e.descent_rate_m_s)
        seg_len = np.maximum(np.hypot(seg[:, 0], seg[:, 1]), v_max * vertical_s)
        keep = seg_len > 1e-9
        seg, seg_len = seg[keep], seg_len[keep]
        starts = path[:-1][keep]
        s_cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        length = float(s_cum[-1])
        flown_m = float(np.linalg.norm(seg, axis=1).sum())
        s_ref, v_ref = 0.0, 0.0
        end = path[-1]
        self._phase("flying", 0.0)
        while True:
            if length > 0:
                v_ref = min(v_max, v_ref + fp.path_accel_mps2 * self.ph.dt)
                v_ref = min(v_ref, math.sqrt(max(0.0, 2.0 * fp.path_accel_mps2 * (length - s_ref))))
                s_ref = min(length, s_ref + v_ref * self.ph.dt)
                k = min(int(np.searchsorted(s_cum, s_ref, side="right")) - 1, len(seg_len) - 1)
                tangent = seg[k] / seg_len[k]
                p_ref = starts[k] + tangent * (s_ref - s_cum[k])
                v_vec = tangent * v_ref
            else:
                p_ref, v_vec = end, np.zeros(3)
            u0 = self.ph.pd_one(PAYLOAD, p_ref, v_vec)
            self._set_formation(ctrl, u0, psi)
            self._phase("flying", 1.0 if length <= 0 else s_ref / length)
            arrived = (
                s_ref >= length - 1e-9
                and float(np.linalg.norm(self.ph.est_pos[PAYLOAD] - end)) < fp.arrive_position_m
                and float(np.linalg.norm(self.ph.est_vel[PAYLOAD])) < 3 * fp.converge_speed_mps
            )
            if arrived:
                break
            yield
        return {"length_m": round(flown_m, 3)}

    def dock(self, cmd: Dock) -> Behaviour:
        e, fp, geom = self.params.energy, self.params.flight, self.ph.geom
        psi = math.radians(cmd.heading_deg)
        site = np.array([cmd.x, cmd.y])
        zg = cmd.ground_z_m if cmd.ground_z_m is not None else self.ph.ground_z(cmd.x, cmd.y)
        self.ph.ground_ref = float(zg)
        targets = docking_positions(site, psi, geom)
        max_attempts = cmd.max_attempts or self.params.docking.max_attempts
        rover_z = zg + fp.rover_hover_agl_m
        z_touch = zg + geom.payload_support_height_m
        payload_wait_z = rover_z + fp.payload_clearance_m + geom.payload_support_height_m
        payload_align_z = z_touch + fp.payload_clearance_m

        rovers_in_place = all(self.ph.mode[k] == "landed" for k in ROVER_IDX) and bool(
            np.hypot(*(self.ph.est_pos[1:, :2] - targets).T).max() < 0.3
        )
        if not rovers_in_place:
            yield from self._takeoff_landed(fp.rover_hover_agl_m)
            flying_z = float(self.ph.est_pos[1:, 2].min())
            if self._tall_near(flying_z, zg):
                # next to something tall: gather over the site at the flight altitude, then come down gathered
                yield from self._rover_alignment(site, targets, psi, flying_z, flying_z + payload_wait_z - rover_z)
            yield from self._rover_alignment(site, targets, psi, rover_z, payload_wait_z)
            yield from self._rover_landing(targets, psi, zg, payload_wait_z, site)
        elif self.ph.mode[PAYLOAD] == "landed":
            yield from self._takeoff_landed(fp.payload_clearance_m, only=[PAYLOAD])

        attempts: list[DockingAttempt] = []
        centre = formation_centre(self.ph.est_pos[1:, :2])
        for attempt in range(1, max_attempts + 1):
            # align over the rover formation's centre (a running mean of the rovers' RTK fixes)
            self._phase("payload_alignment", 0.55)
            timer = 0.0
            z_ref = float(self.ph.est_pos[PAYLOAD, 2])
            while timer < fp.settle_s:
                centre += (formation_centre(self.ph.est_pos[1:, :2]) - centre) * (self.ph.dt / 1.0)
                z_ref, vz = self._ramp(z_ref, payload_align_z, e.descent_rate_m_s)
                self.ph.u[1:] = 0.0
                ref = np.array([centre[0], centre[1], z_ref])
                self.ph.u[PAYLOAD] = self.ph.pd_one(PAYLOAD, ref, np.array([0.0, 0.0, vz]))
                self.ph.yaw_ref[PAYLOAD] = psi
                err = math.hypot(*(self.ph.est_pos[PAYLOAD, :2] - centre))
                ok = (
                    err < fp.converge_position_m
                    and abs(self.ph.est_pos[PAYLOAD, 2] - payload_align_z) < 0.1
                    and float(np.linalg.norm(self.ph.est_vel[PAYLOAD])) < fp.converge_speed_mps
                    and abs(wrap_angle(float(self.ph.est_yaw[PAYLOAD]) - psi)) < math.radians(fp.converge_yaw_deg)
                )
                timer = self._settled(ok, timer)
                yield

            # controlled vertical descent onto the supports
            self._phase("payload_descent", 0.7)
            self.ph.floor[PAYLOAD] = z_touch
            self.ph.landing[PAYLOAD] = True
            z_ref = float(self.ph.est_pos[PAYLOAD, 2])
            while self.ph.mode[PAYLOAD] == "flying":
                centre += (formation_centre(self.ph.est_pos[1:, :2]) - centre) * (self.ph.dt / 1.0)
                rate = fp.final_descent_mps if z_ref - z_touch < fp.final_height_m else e.descent_rate_m_s
                z_ref, vz = self._ramp(z_ref, z_touch - BELOW_FLOOR_M, rate)
                ref = np.array([centre[0], centre[1], z_ref])
                self.ph.u[1:] = 0.0
                self.ph.u[PAYLOAD] = self.ph.pd_one(PAYLOAD, ref, np.array([0.0, 0.0, vz]))
                self.ph.yaw_ref[PAYLOAD] = psi
                yield
            miss = self.health.spoils("docking_miss")
            self.ph.touchdown_slide(None if miss is None else miss.miss_m)
            error = touchdown_error(self.ph.pos[PAYLOAD, :2], self.ph.pos[1:, :2])

            # locking
            self._phase("locking", 0.9)
            for _ in range(max(1, round(e.dock_lock_s / self.ph.dt))):
                self.ph.u[:] = 0.0
                yield
            engaged = self._engage_locks()
            result = judge_attempt(attempt, error, engaged, self.params.docking, t_s=self.ph.t)
            attempts.append(result)
            self._attempt(result)
            if result.success:
                self.ph.locks[:] = True
                self.ph.assemble()
                return {"attempts": [a.to_dict() for a in attempts], "touchdown_error_m": round(error, 4)}
            self.ph.locks[:] = False
            if attempt < max_attempts:
                self._phase("retry", 0.5)
                yield from self._takeoff_landed(fp.payload_clearance_m, only=[PAYLOAD])
        raise docking_failure(attempts, self.params.docking.max_touchdown_error_m)

    def _rover_alignment(
        self, site: FloatArray, targets: FloatArray, psi: float, rover_z: float, payload_wait_z: float
    ) -> Behaviour:
        """Rover 1 leads to its docking point and yaw; rovers 2..4 hold their offsets to it (consensus)."""
        fp = self.params.flight
        ctrl = docking_formation(psi, self.ph.geom, kp=np.asarray(fp.formation_kp), kd=np.asarray(fp.formation_kd))
        self._phase("rover_alignment", 0.0)
        timer = 0.0
        leader_target = np.array([targets[0, 0], targets[0, 1], rover_z])
        payload_target = np.array([site[0], site[1], payload_wait_z])
        while timer < fp.settle_s:
            self._rover_docking_control(ctrl, leader_target, rover_z, psi)
            self.ph.u[PAYLOAD] = self.ph.pd_one(PAYLOAD, payload_target)
            self.ph.yaw_ref[PAYLOAD] = psi
            lead_err = math.hypot(*(self.ph.est_pos[1, :2] - targets[0]))
            q = self.ph.est_pos[2:, :2] - ctrl.offsets - self.ph.est_pos[1, :2]
            err = max(lead_err, float(np.hypot(*q.T).max()))
            yaw_err = float(np.abs((self.ph.est_yaw[1:] - psi + math.pi) % (2.0 * math.pi) - math.pi).max())
            ok = (
                err < fp.rover_converge_m
                and float(np.abs(self.ph.est_pos[1:, 2] - rover_z).max()) < 0.1
                and float(np.linalg.norm(self.ph.est_vel[1:], axis=1).max()) < fp.converge_speed_mps
                and yaw_err < math.radians(fp.converge_yaw_deg)
            )
            timer = self._settled(ok, timer)
            self._phase("rover_alignment", 0.3 * min(1.0, fp.rover_converge_m / max(err, 1e-3)))
            yield
        return {}

    def _rover_docking_control(
        self, ctrl: FormationController, leader_target: FloatArray, z_ref: float, psi: float
    ) -> None:
        """Rover 1 tracks ``leader_target``; rovers 2..4 follow it horizontally by consensus and hold ``z_ref``."""
        lead_h = self.ph.pd_one(1, leader_target)
        self.ph.u[1] = lead_h
        follow = ctrl.control(
            self.ph.est_pos[2:, :2], self.ph.est_vel[2:, :2], self.ph.est_pos[1, :2], self.ph.est_vel[1, :2], lead_h[:2]
        )
        fp = self.params.flight
        self.ph.u[2:, :2] = follow
        self.ph.u[2:, 2] = fp.kp * (z_ref - self.ph.est_pos[2:, 2]) - fp.kd * self.ph.est_vel[2:, 2]
        self.ph.yaw_ref[1:] = psi

    def _rover_landing(
        self, targets: FloatArray, psi: float, zg: float, payload_wait_z: float, site: FloatArray
    ) -> Behaviour:
        """The converged rovers descend in formation and land."""
        e, fp = self.params.energy, self.params.flight
        ctrl = docking_formation(psi, self.ph.geom, kp=np.asarray(fp.formation_kp), kd=np.asarray(fp.formation_kd))
        self._phase("rover_landing", 0.35)
        z_ref = float(self.ph.est_pos[1:, 2].mean())
        self.ph.floor[1:] = zg
        self.ph.landing[1:] = True
        payload_target = np.array([site[0], site[1], payload_wait_z])
        while any(self.ph.mode[k] == "flying" for k in ROVER_IDX):
            z_ref, vz = self._ramp(z_ref, zg - BELOW_FLOOR_M, e.descent_rate_m_s)
            self._rover_docking_control(ctrl, np.array([targets[0, 0], targets[0, 1], z_ref]), z_ref, psi)
            self.ph.u[1:, 2] += fp.kd * vz
            self.ph.u[PAYLOAD] = self.ph.pd_one(PAYLOAD, payload_target)
            yield
        return {}

    def _engage_locks(self) -> NDArray[np.bool_]:
        """Each lock engages when its arm is within the capture radius, unless it is faulty."""
        misalign = self.ph.lock_misalignment_m()
        chance = self.ph.rng.random(len(misalign)) >= self.params.lock_fault_probability
        engaged = (misalign < self.ph.geom.lock_capture_radius_m) & chance
        for k in range(len(engaged)):
            if self.health.spoils("lock_failure", f"rover{k + 1}") is not None:
                engaged[k] = False
        return engaged

    def safe_stop(self) -> Behaviour:
        """Safe stop: the assembled vehicle stops; flying modules land where the map says it is safe (and no
        other module is within 1 m), else hover where they are. A module without link or response keeps its
        own failsafe hover and is reported as hovering."""
        self._phase("safe_stop", 0.0)
        flying = [k for k in range(N_TEAM) if self.ph.mode[k] == "flying"]
        hold = self.ph.est_pos.copy()
        landing, hovering = [], []
        for k in flying:
            x, y = float(hold[k, 0]), float(hold[k, 1])
            others = [j for j in range(N_TEAM) if j != k and math.hypot(*(hold[j, :2] - hold[k, :2])) < 1.0]
            healthy = self.health.healthy(k)
            if healthy and self.ph.safe_to_land(x, y) and not others:
                landing.append(k)
                self.ph.floor[k] = self.ph.ground_z(x, y)
                self.ph.landing[k] = True
            else:
                hovering.append(k)
        z_ref = {k: float(hold[k, 2]) for k in landing}
        timer = 0.0
        fp = self.params.flight
        while True:
            self.ph.u = self.ph.pd(hold)
            self.ph.twist[:] = 0.0
            for k in landing:
                if self.ph.mode[k] == "flying":
                    z_ref[k], vz = self._ramp(
                        z_ref[k], self.ph.floor[k] - BELOW_FLOOR_M, self.params.energy.descent_rate_m_s
                    )
                    ref = np.array([hold[k, 0], hold[k, 1], z_ref[k]])
                    self.ph.u[k] = self.ph.pd_one(k, ref, np.array([0.0, 0.0, vz]))
            still = all(self.ph.mode[k] != "flying" for k in landing) and all(
                float(np.linalg.norm(self.ph.est_vel[k])) < 2 * fp.converge_speed_mps for k in hovering
            )
            timer = self._settled(still, timer)
            if timer >= fp.settle_s:
                break
            self._phase("safe_stop", 0.5)
            yield
        return {"landed": [TEAM[k] for k in landing], "hovering": [TEAM[k] for k in hovering]}


def _path_heights(path: FloatArray, kept_xy: FloatArray) -> FloatArray:
    """Heights of ``path`` at the points the follower kept (consecutive duplicates dropped)."""
    xy = path[:, :2]
    keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-9])
    z = path[keep, 2]
    if z.shape[0] != kept_xy.shape[0]:
        z = np.concatenate([z, z[-1:]])
    return z
