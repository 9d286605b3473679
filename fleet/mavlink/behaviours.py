"""The segment commands as the MAVLink adapter flies them: the paper's team controllers over per-module setpoints.

Each behaviour is a coroutine on the adapter's event loop. It reads the modules' estimates (telemetry, map
frame), writes one target per module (a :class:`~fleet.mavlink.client.FlightTarget` or
:class:`~fleet.mavlink.client.DriveTarget`), which the adapter streams to the modules at its setpoint rate,
and waits for the next control tick with ``await ctl.tick()`` (which also holds it while the team is held and
raises when the command overruns its time bound). Arming, mode changes, landing and the locks are
COMMAND_LONGs acknowledged by the modules.

- **Formation flight** (paper, "Formation Flight"): the payload tracks the path; each rover gets the consensus
  setpoint :func:`consensus_setpoints`, the point its neighbours and the leader agree it should be at.
- **Docking** (paper, "Vertical Docking"): rover 1 leads to its docking point; rovers 2..4 hold their offsets to
  it by consensus; the rovers land (NAV_LAND); the payload aligns over the rover formation's centre and
  descends by setpoints onto the supports; the four locks are engaged and the attempt is judged by
  :func:`fleet.docking.judge_attempt` (touchdown error from the modules' own estimates, locks from the acks).
- **Ground motion** (paper, "Coordinated Ground Motion"): the path follower's twist goes through the
  rigid-body allocation :func:`fleet.ground.allocate_tracks`; each rover gets its own forward speed and the
  common yaw rate.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleet.commands import Dock, DriveAssembled, FlyFormation, Undock
from fleet.docking import (
    DockingAttempt,
    docking_failure,
    docking_formation,
    docking_positions,
    judge_attempt,
    touchdown_error,
)
from fleet.formation import FormationController, ring_graph
from fleet.geometry import ROVERS, TEAM, rotation, wrap_angle
from fleet.ground import allocate_tracks, path_follower
from fleet.mavlink.client import DriveTarget, FlightTarget
from fleet.mavlink.control import TeamControl, TeamControlParams
from fleet.mavlink.protocol import MAV
from planner.manoeuvres import BELOW_FLOOR_M, DriveParams, FlightParams

FloatArray = NDArray[np.float64]
_FLIGHT = FlightParams()
_DRIVE = DriveParams()


def consensus_setpoints(
    ctrl: FormationController,
    p_followers: FloatArray,
    v_followers: FloatArray,
    p_leader: FloatArray,
    v_leader: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """The paper's consensus law as position and velocity setpoints for the followers: ``(N, d)`` each.

    Follower ``i``'s setpoint is ``s_i = p_i - e_i / (d_i + b_i)`` with ``e_i`` the consensus error and
    ``d_i = sum_j a_ij``: the weighted mean of where its neighbours (``p_j - r_j + r_i``) and the leader
    (``p_0 + r_i``) place it. An autopilot tracking ``s_i`` with its own position loop applies the PD law's
    ``-Kp e_i`` (scaled by its gain and ``1 / (d_i + b_i)``); the velocity setpoint does the same for ``de_i``.
    """
    a, b, r = ctrl.adjacency, ctrl.pinning, ctrl.offsets
    weight = (a.sum(axis=1) + b)[:, None]
    positions = r + (a @ (p_followers - r) + b[:, None] * p_leader) / weight
    velocities = (a @ v_followers + b[:, None] * v_leader) / weight
    return positions, velocities


def flight_formation(psi_rad: float, params: TeamControlParams) -> FormationController:
    """The flight formation around the payload, turned to ``psi_rad``: an undirected ring, every rover pinned."""
    from fleet.geometry import AssemblyGeometry

    offsets2 = params.formation_spread * (AssemblyGeometry().attachment_m @ rotation(psi_rad).T)
    offsets = np.column_stack([offsets2, np.zeros(len(offsets2))])
    a, b = ring_graph(len(offsets))
    return FormationController(a, b, offsets, np.asarray(_FLIGHT.formation_kp), np.asarray(_FLIGHT.formation_kd))


def ramp(current: float, target: float, rate: float, dt: float) -> tuple[float, float]:
    """Move ``current`` toward ``target`` at ``rate`` (units/s) over ``dt`` s: (new value, its rate)."""
    step = rate * dt
    if abs(target - current) <= step:
        return target, 0.0
    direction = 1.0 if target > current else -1.0
    return current + direction * step, direction * rate


class Settle:
    """How long (s) a condition has held; reset when it fails."""

    def __init__(self, needed_s: float) -> None:
        self.needed_s = needed_s
        self.held_s = 0.0

    def update(self, ok: bool, dt: float) -> bool:
        """Whether the condition has now held for ``needed_s`` (with 0: whether it holds now)."""
        self.held_s = self.held_s + dt if ok else 0.0
        return ok and self.held_s >= self.needed_s


# ==========================================================================================================
# the behaviours
# ==========================================================================================================
async def drive_assembled(ctl: TeamControl, cmd: DriveAssembled) -> dict[str, Any]:
    """Follow ``cmd.path`` with the assembled vehicle: pure pursuit, rigid-body allocation, one setpoint per rover."""
    geom = ctl.geometry
    follower = path_follower(cmd, _DRIVE, ctl.energy)
    for rover in ROVERS:
        ctl.set_target(rover, DriveTarget(0.0, 0.0))
    ctl.set_phase("arming", 0.0)
    await ctl.engage_offboard(ROVERS)
    ctl.set_phase("driving", 0.0)
    c, s = np.cos(geom.mount_yaw_rad), np.sin(geom.mount_yaw_rad)
    while True:
        await ctl.tick()
        p, _, yaw = ctl.estimate("payload")
        x, y = float(p[0]), float(p[1])
        twist = follower.command(x, y, yaw)
        if follower.done(x, y):
            break
        alloc = allocate_tracks(twist, geom)
        forward = c * alloc.rover_velocities[:, 0] + s * alloc.rover_velocities[:, 1]
        for k, rover in enumerate(ROVERS):
            ctl.set_target(rover, DriveTarget(float(forward[k]), float(alloc.twist[2])))
        ctl.set_phase("driving", follower.fraction)
    for rover in ROVERS:
        ctl.set_target(rover, DriveTarget(0.0, 0.0))
    p, _, _ = ctl.estimate("payload")
    return {
        "length_m": round(follower.length_m, 3),
        "final_error_m": round(follower.distance_to_end(float(p[0]), float(p[1])), 4),
    }


async def undock(ctl: TeamControl, cmd: Undock) -> dict[str, Any]:
    """Release the locks, lift the payload, lift the rovers, spread into the flight formation and climb."""
    cp, e, geom = ctl.control, ctl.energy, ctl.geometry
    p0, _, _ = ctl.estimate("payload")
    site = p0[:2].copy()
    zg = float(p0[2]) - geom.payload_support_height_m
    ctl.ground_ref_m = zg
    psi = math.radians(cmd.heading_deg)
    altitude = cmd.altitude_m if cmd.altitude_m is not None else zg + e.flight_clearance_m
    altitude = max(altitude, zg + cp.rover_hover_agl_m + 0.2)

    ctl.set_phase("unlocking", 0.0)
    for rover in ROVERS:
        ctl.set_target(rover, DriveTarget(0.0, 0.0))
    await ctl.set_all_locks(False)
    await ctl.wait_s(e.undock_release_s)

    ctl.set_phase("payload_takeoff", 0.2)
    payload_z = zg + geom.payload_support_height_m + cp.payload_clearance_m
    await lift(ctl, ["payload"], {"payload": payload_z}, psi)

    ctl.set_phase("rover_takeoff", 0.45)
    rover_z = zg + cp.rover_hover_agl_m
    ctl.hold_target("payload", np.array([site[0], site[1], payload_z]), psi)
    await lift(ctl, list(ROVERS), dict.fromkeys(ROVERS, rover_z), psi)

    # next to something tall (the flight altitude's rise over the plain cruise height) the team climbs to it
    # gathered, straight up over the site, before it spreads: low, the spread rovers would meet it
    if _gathers(cp, altitude - (zg + e.flight_clearance_m)):
        ctl.set_phase("gathered_climb", 0.6)
        lift_m = payload_z - rover_z
        await move_gathered(
            ctl, {"payload": altitude + lift_m, **dict.fromkeys(ROVERS, altitude)}, psi, e.climb_rate_m_s
        )

    ctl.set_phase("formation", 0.7)
    ctrl = flight_formation(psi, cp)
    target = np.array([site[0], site[1], altitude])
    z_ref = float(ctl.estimate("payload")[0][2])
    settle = Settle(cp.settle_s)
    while True:
        dt = await ctl.tick()
        z_ref, vz = ramp(z_ref, altitude, e.climb_rate_m_s, dt)
        ctl.set_target("payload", FlightTarget(np.array([site[0], site[1], z_ref]), np.array([0, 0, vz]), psi))
        err = formation_flight_targets(ctl, ctrl, psi)
        p = ctl.estimate("payload")[0]
        ok = (
            err < 3 * cp.converge_position_m
            and float(np.linalg.norm(p - target)) < 3 * cp.converge_position_m
            and ctl.max_speed(TEAM) < 2 * cp.converge_speed_mps
        )
        if settle.update(ok, dt):
            return {"altitude_m": round(float(altitude), 3)}


async def fly_formation(ctl: TeamControl, cmd: FlyFormation) -> dict[str, Any]:
    """The payload flies the path (trapezoidal speed profile); the rovers hold the formation by consensus."""
    cp, e = ctl.control, ctl.energy
    psi = math.radians(cmd.heading_deg)
    landed = [m for m in TEAM if not ctl.client(m).flying]
    if landed:
        ctl.set_phase("takeoff", 0.0)
        await lift(ctl, landed, {m: float(ctl.estimate(m)[0][2]) + cp.rover_hover_agl_m for m in landed}, psi)
    await take_over(ctl, [m for m in TEAM if m not in landed])
    ctrl = flight_formation(psi, cp)
    path = cmd.path
    seg = np.diff(path, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    keep = seg_len > 1e-9
    seg, seg_len, starts = seg[keep], seg_len[keep], path[:-1][keep]
    s_cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    length = float(s_cum[-1])
    v_max = cmd.speed_mps or e.air_speed_m_s
    s_ref = v_ref = 0.0
    end = path[-1]
    ctl.set_phase("flying", 0.0)
    while True:
        dt = await ctl.tick()
        if length > 0:
            # along a climb or a descent the path speed is capped by the vertical rate, as the plan prices it
            k = min(int(np.searchsorted(s_cum, s_ref, side="right")) - 1, len(seg_len) - 1)
            rise = seg[k][2] / seg_len[k]
            rate = e.climb_rate_m_s if rise > 0 else e.descent_rate_m_s
            v_cap = v_max if abs(rise) < 1e-9 else min(v_max, rate / abs(rise))
            v_ref = min(v_cap, v_ref + cp.path_accel_mps2 * dt)
            v_ref = min(v_ref, math.sqrt(max(0.0, 2.0 * cp.path_accel_mps2 * (length - s_ref))))
            s_ref = min(length, s_ref + v_ref * dt)
            k = min(int(np.searchsorted(s_cum, s_ref, side="right")) - 1, len(seg_len) - 1)
            tangent = seg[k] / seg_len[k]
            p_ref, v_vec = starts[k] + tangent * (s_ref - s_cum[k]), tangent * v_ref
        else:
            p_ref, v_vec = end, np.zeros(3)
        ctl.set_target("payload", FlightTarget(p_ref, v_vec, psi))
        formation_flight_targets(ctl, ctrl, psi)
        ctl.set_phase("flying", 1.0 if length <= 0 else s_ref / length)
        p, v, _ = ctl.estimate("payload")
        if (
            s_ref >= length - 1e-9
            and float(np.linalg.norm(p - end)) < cp.arrive_position_m
            and float(np.linalg.norm(v)) < 3 * cp.converge_speed_mps
        ):
            return {"length_m": round(length, 3)}


async def dock(ctl: TeamControl, cmd: Dock) -> dict[str, Any]:
    """Align and land the rovers in the docking geometry, then land the payload on them, lock, retry."""
    cp, geom = ctl.control, ctl.geometry
    psi = math.radians(cmd.heading_deg)
    site = np.array([cmd.x, cmd.y])
    zg = cmd.ground_z_m if cmd.ground_z_m is not None else ctl.ground_z(cmd.x, cmd.y)
    ctl.ground_ref_m = float(zg)
    targets = docking_positions(site, psi, geom)
    rover_z = zg + cp.rover_hover_agl_m
    payload_wait_z = rover_z + cp.payload_clearance_m + geom.payload_support_height_m
    rovers_xy = np.array([ctl.estimate(r)[0][:2] for r in ROVERS])
    in_place = all(ctl.client(r).on_ground for r in ROVERS) and float(np.hypot(*(rovers_xy - targets).T).max()) < 0.3
    if not in_place:
        landed = [m for m in TEAM if not ctl.client(m).flying]
        if landed:
            await lift(ctl, landed, {m: float(ctl.estimate(m)[0][2]) + cp.rover_hover_agl_m for m in landed}, psi)
        await take_over(ctl, [m for m in TEAM if m not in landed])
        high = float(ctl.estimate("payload")[0][2]) - (payload_wait_z - rover_z)  # the rovers' height up there
        if _gathers(cp, high - (zg + ctl.energy.flight_clearance_m)):
            # next to something tall: gather over the site at the flight altitude, then come down gathered
            await align_rovers(ctl, site, targets, psi, high, high + (payload_wait_z - rover_z))
            ctl.set_phase("gathered_descent", 0.3)
            heights = {"payload": payload_wait_z, **dict.fromkeys(ROVERS, rover_z)}
            await move_gathered(ctl, heights, psi, ctl.energy.descent_rate_m_s)
        await align_rovers(ctl, site, targets, psi, rover_z, payload_wait_z)
        await land_rovers(ctl, site, psi, payload_wait_z)
    # the rovers are the supports: where they stand says where the payload touches, whatever the map said
    zg = float(np.mean([ctl.estimate(r)[0][2] for r in ROVERS]))
    ctl.ground_ref_m = zg
    z_touch = zg + geom.payload_support_height_m
    max_attempts = cmd.max_attempts or ctl.docking.max_attempts
    attempts: list[DockingAttempt] = []
    for attempt in range(1, max_attempts + 1):
        if not ctl.client("payload").flying:
            ctl.set_phase("retry", 0.5)
            await lift(ctl, ["payload"], {"payload": z_touch + cp.payload_clearance_m}, psi)
        result = await land_payload(ctl, attempt, psi, z_touch)
        attempts.append(result)
        ctl.emit("docking_attempt", "payload", result.to_dict())
        if result.success:
            ctl.assembled = True
            return {
                "attempts": [a.to_dict() for a in attempts],
                "touchdown_error_m": round(result.touchdown_error_m, 4),
            }
        await ctl.set_all_locks(False)
    raise docking_failure(attempts, ctl.docking.max_touchdown_error_m)


async def align_rovers(
    ctl: TeamControl, site: FloatArray, targets: FloatArray, psi: float, rover_z: float, payload_wait_z: float
) -> None:
    """Rover 1 leads to its docking point and yaw; rovers 2..4 hold their offsets to it by consensus."""
    cp = ctl.control
    ctrl = docking_formation(psi, ctl.geometry, kp=_FLIGHT.formation_kp, kd=_FLIGHT.formation_kd)
    ctl.set_phase("rover_alignment", 0.0)
    ctl.hold_target("payload", np.array([site[0], site[1], payload_wait_z]), psi)
    leader = np.array([targets[0, 0], targets[0, 1], rover_z])
    settle = Settle(cp.settle_s)
    while True:
        dt = await ctl.tick()
        ctl.set_target("rover1", FlightTarget(leader, None, psi))
        p1, v1, _ = ctl.estimate("rover1")
        followers = ROVERS[1:]
        pf = np.array([ctl.estimate(r)[0][:2] for r in followers])
        vf = np.array([ctl.estimate(r)[1][:2] for r in followers])
        positions, velocities = consensus_setpoints(ctrl, pf, vf, p1[:2], v1[:2])
        for k, rover in enumerate(followers):
            ctl.set_target(
                rover,
                FlightTarget(np.array([*positions[k], rover_z]), np.array([*velocities[k], 0.0]), psi),
            )
        lead_err = float(np.hypot(*(p1[:2] - targets[0])))
        q = pf - ctrl.offsets - p1[:2]
        err = max(lead_err, float(np.hypot(*q.T).max()))
        heights = max(abs(float(ctl.estimate(r)[0][2]) - rover_z) for r in ROVERS)
        yaw_err = max(abs(wrap_angle(ctl.estimate(r)[2] - psi)) for r in ROVERS)
        ok = (
            err < cp.converge_position_m
            and heights < cp.converge_height_m
            and ctl.max_speed(ROVERS) < cp.converge_speed_mps
            and yaw_err < math.radians(cp.converge_yaw_deg)
        )
        ctl.set_phase("rover_alignment", 0.3 * min(1.0, 0.05 / max(err, 1e-3)))
        if settle.update(ok, dt):
            return


async def land_rovers(ctl: TeamControl, site: FloatArray, psi: float, payload_wait_z: float) -> None:
    """The converged rovers land where they are (NAV_LAND); the payload waits above the site."""
    ctl.set_phase("rover_landing", 0.35)
    ctl.hold_target("payload", np.array([site[0], site[1], payload_wait_z]), psi)
    for rover in ROVERS:
        ctl.clear_target(rover)
    await ctl.command_all(ROVERS, MAV.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan))
    while not all(ctl.client(r).on_ground for r in ROVERS):
        await ctl.tick()


async def land_payload(ctl: TeamControl, attempt: int, psi: float, z_touch: float) -> DockingAttempt:
    """One landing of the payload on the rover formation's centre, the locks, and the verdict."""
    cp, e = ctl.control, ctl.energy
    align_z = z_touch + cp.payload_clearance_m
    ctl.set_phase("payload_alignment", 0.55)
    centre = ctl.rover_centre()
    z_ref = float(ctl.estimate("payload")[0][2])
    settle = Settle(cp.settle_s)
    while True:
        dt = await ctl.tick()
        centre += (ctl.rover_centre() - centre) * min(1.0, dt / 1.0)
        z_ref, vz = ramp(z_ref, align_z, e.descent_rate_m_s, dt)
        ctl.set_target("payload", FlightTarget(np.array([centre[0], centre[1], z_ref]), np.array([0, 0, vz]), psi))
        p, v, yaw = ctl.estimate("payload")
        ok = (
            float(np.hypot(*(p[:2] - centre))) < cp.converge_position_m
            and abs(float(p[2]) - align_z) < cp.converge_height_m
            and float(np.linalg.norm(v)) < cp.converge_speed_mps
            and abs(wrap_angle(yaw - psi)) < math.radians(cp.converge_yaw_deg)
        )
        if settle.update(ok, dt):
            break
    ctl.set_phase("payload_descent", 0.7)
    while not ctl.client("payload").on_ground:
        dt = await ctl.tick()
        centre += (ctl.rover_centre() - centre) * min(1.0, dt / 1.0)
        rate = cp.final_descent_mps if z_ref - z_touch < cp.final_height_m else e.descent_rate_m_s
        z_ref, vz = ramp(z_ref, z_touch - BELOW_FLOOR_M, rate, dt)
        ctl.set_target("payload", FlightTarget(np.array([centre[0], centre[1], z_ref]), np.array([0, 0, vz]), psi))
    ctl.clear_target("payload")
    await ctl.wait_s(0.5)  # the estimate settles on where the pads came to rest
    error = touchdown_error(ctl.estimate("payload")[0][:2], np.array([ctl.estimate(r)[0][:2] for r in ROVERS]))
    ctl.set_phase("locking", 0.9)
    engaged = await ctl.set_all_locks(True)
    await ctl.wait_s(e.dock_lock_s)
    return judge_attempt(attempt, error, engaged, ctl.docking, t_s=ctl.t_s)


async def lift(ctl: TeamControl, modules: list[str], heights: dict[str, float], psi: float) -> None:
    """Take ``modules`` off vertically to their ``heights`` (map z, m): setpoints, OFFBOARD, arm, climb."""
    e = ctl.energy
    refs = {m: float(ctl.estimate(m)[0][2]) for m in modules}
    spots = {m: ctl.estimate(m)[0][:2].copy() for m in modules}
    for m in modules:
        ctl.set_target(m, FlightTarget(np.array([*spots[m], refs[m]]), None, psi))
    await ctl.engage_offboard(modules)
    while True:
        dt = await ctl.tick()
        done = True
        for m in modules:
            refs[m], vz = ramp(refs[m], heights[m], e.climb_rate_m_s, dt)
            ctl.set_target(m, FlightTarget(np.array([*spots[m], refs[m]]), np.array([0.0, 0.0, vz]), psi))
            done &= abs(float(ctl.estimate(m)[0][2]) - heights[m]) < ctl.control.converge_height_m
        if done:
            return


def _gathers(cp: TeamControlParams, rise_m: float) -> bool:
    """Whether a site whose flight altitude rises ``rise_m`` over the plain cruise height makes the team climb
    or come down gathered (:func:`planner.manoeuvres.gathers`, with this team's hover height)."""
    return rise_m > cp.rover_hover_agl_m - _FLIGHT.spread_clearance_m


async def move_gathered(ctl: TeamControl, heights: dict[str, float], psi: float, rate_mps: float) -> None:
    """Flying modules straight up or down to their ``heights`` (map z, m) where they are, at ``rate_mps``:
    the team in the docking geometry, its rovers tucked under the payload, nothing spread to meet."""
    refs = {m: float(ctl.estimate(m)[0][2]) for m in heights}
    spots = {m: ctl.estimate(m)[0][:2].copy() for m in heights}
    while True:
        dt = await ctl.tick()
        done = True
        for m, z in heights.items():
            refs[m], vz = ramp(refs[m], z, rate_mps, dt)
            ctl.set_target(m, FlightTarget(np.array([*spots[m], refs[m]]), np.array([0.0, 0.0, vz]), psi))
            done &= abs(float(ctl.estimate(m)[0][2]) - z) < ctl.control.converge_height_m
        if done:
            return


async def take_over(ctl: TeamControl, modules: list[str]) -> None:
    """Flying ``modules`` that are not in OFFBOARD (loitering after a failsafe or a landing) hover where they
    are and switch to OFFBOARD, so the team controller flies them again."""
    drifting = [m for m in modules if ctl.client(m).flying and ctl.client(m).mode != "OFFBOARD"]
    for m in drifting:
        p, _, yaw = ctl.estimate(m)
        ctl.hold_target(m, p, yaw)
    if drifting:
        await ctl.engage_offboard(drifting)


def formation_flight_targets(ctl: TeamControl, ctrl: FormationController, psi: float) -> float:
    """Set every rover's consensus setpoint around the payload; returns the largest formation error (m)."""
    p0, v0, _ = ctl.estimate("payload")
    pf = np.array([ctl.estimate(r)[0] for r in ROVERS])
    vf = np.array([ctl.estimate(r)[1] for r in ROVERS])
    positions, velocities = consensus_setpoints(ctrl, pf, vf, p0, v0)
    for k, rover in enumerate(ROVERS):
        ctl.set_target(rover, FlightTarget(positions[k], velocities[k], psi))
    return float(np.linalg.norm(pf - ctrl.offsets - p0, axis=1).max())


async def safe_stop(ctl: TeamControl) -> dict[str, Any]:
    """Abort: the assembled vehicle stops; flying modules land where the map says it is safe (and no other module
    is within 1 m), the others hover where they are."""
    ctl.set_phase("safe_stop", 0.0)
    flying = [m for m in TEAM if ctl.client(m).flying]
    here = {m: ctl.estimate(m)[0].copy() for m in TEAM}
    landing, hovering = [], []
    for m in flying:
        near = [o for o in TEAM if o != m and float(np.hypot(*(here[o][:2] - here[m][:2]))) < 1.0]
        if ctl.link_ok(m) and ctl.safe_to_land(float(here[m][0]), float(here[m][1])) and not near:
            landing.append(m)
        else:
            hovering.append(m)
            ctl.hold_target(m, here[m], ctl.estimate(m)[2])
    if ctl.assembled:
        for rover in ROVERS:
            ctl.set_target(rover, DriveTarget(0.0, 0.0))
    for m in landing:
        ctl.clear_target(m)
    await ctl.command_all(landing, MAV.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan))
    settle = Settle(ctl.control.settle_s)
    while True:
        dt = await ctl.tick()
        still = all(ctl.client(m).on_ground for m in landing) and ctl.max_speed(hovering) < 0.2
        ctl.set_phase("safe_stop", 0.5)
        if settle.update(still, dt):
            return {"landed": landing, "hovering": hovering}
