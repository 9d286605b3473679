"""How the team flies its manoeuvres and how long they take: one source for the plan's prices and the flight.

:class:`FlightParams` are the dynamics and position controllers of every flying module. The simulated team
and the MAVLink behaviours fly by them; this module times undock, dock and flight legs with them, so that
a plan prices what the team will do (paper, Appendix: "transition energies added for takeoff, landing,
docking, and undocking").

A vertical move is timed by :func:`vertical_move`: the autopilot's vertical loop as the simulated team
flies it, in one dimension, without noise or wind (a reference ramped at a rate, or a step; a PD law with
velocity feed-forward; the acceleration limit; the actuator lag; linear drag and the autopilot's estimate
of it). A convergence (the formation spreading after undock, the rovers aligning before they land) is
timed as a step of the longest distance a rover moves, with the sim's convergence test and the hold
``settle_s``. :func:`undock_timeline` and :func:`dock_timeline` list the phases in the order the team
flies them, and what each kind of module does meanwhile; :func:`timeline_energy` prices a timeline with
the phase powers of :mod:`planner.energy`.

Heights are metres above the ground at the transition site, times in s, rates in m/s, energies in Wh.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

from planner import energy as en
from planner.energy import EnergyParams
from planner.errors import InputError, check_numbers, overridden

ModuleState = Literal["ground", "climb", "hover", "descend"]
"""What a module does in a phase: on the ground (electronics only), or flying in one of its power phases."""
_FLIGHT_PHASE = {"climb": "takeoff", "hover": "cruise", "descend": "landing"}

CONTROL_STEP_S = 0.02
"""Step of :func:`vertical_move`: the simulated team's 50 Hz control step."""
BELOW_FLOOR_M = 0.3
"""A landing reference aims this far below the floor, so that the module presses down until it touches."""
MAX_MOVE_S = 600.0


@dataclass(frozen=True)
class FlightParams:
    """Multirotor dynamics and position controllers of every flying module (units in the names)."""

    max_accel_xy_mps2: float = 3.0
    """Horizontal acceleration limit of a module's autopilot (about 17 degrees of tilt)."""
    max_accel_z_mps2: float = 2.0
    """Vertical acceleration limit (thrust margin of a loaded multirotor)."""
    actuator_tau_s: float = 0.12
    """First-order lag from commanded to achieved acceleration (attitude loop and motors)."""
    disturbance_tau_s: float = 0.4
    """Time constant of the autopilot's wind-disturbance estimate (the velocity loop's integrator)."""
    drag_per_s: float = 0.35
    """Linear drag: relative air velocity ``w - v`` accelerates a module by ``drag_per_s * (w - v)``."""
    kp: float = 2.0
    """Position gain (1/s^2) of the modules' own tracking (the payload on its path, rover 1 on its target)."""
    kd: float = 2.8
    """Velocity gain (1/s): with ``kp`` about critically damped."""
    formation_kp: float = 2.0
    """Consensus gain ``Kp`` of the formation PD law (1/s^2)."""
    formation_kd: float = 2.8
    """Consensus gain ``Kd`` of the formation PD law (1/s)."""
    max_yaw_rate_dps: float = 45.0
    """Yaw-rate limit (PX4's default for position modes is 60 degrees/s; the formation turns slower)."""
    yaw_gain: float = 1.5
    """Yaw-rate command per radian of yaw error (1/s)."""
    path_accel_mps2: float = 0.5
    """Acceleration of the path reference of a flight leg."""
    formation_spread: float = 2.0
    """Flight offsets are the docking geometry scaled by this: rovers 1.26 m from the payload, clear of it."""
    rover_hover_agl_m: float = 0.8
    """Height above ground at which rovers align in the docking geometry before landing."""
    payload_clearance_m: float = 1.0
    """Height of the payload above its touchdown point while rovers align and while it aligns."""
    payload_lift_m: float = 0.3
    """On undock the rovers take off once the payload is this high above its supports."""
    final_height_m: float = 0.4
    """Below this height above touchdown the payload descends at ``final_descent_mps``."""
    final_descent_mps: float = 0.25
    """Descent speed of the last part of docking (slower than the free descent, for the guides)."""
    converge_position_m: float = 0.05
    """The payload counts as aligned over the rover formation's centre within this (estimated, horizontal)."""
    rover_converge_m: float = 0.08
    """The rover formation counts as converged when every rover is this close to its docking place."""
    converge_speed_mps: float = 0.15
    """... and every module involved moves slower than this (estimated: 2 cm/s of noise per axis)."""
    converge_yaw_deg: float = 3.0
    """... and every module's heading is within this of the formation's."""
    settle_s: float = 0.5
    """Convergence must hold this long."""
    arrive_position_m: float = 0.3
    """A flight leg ends once the payload is this close to the path's end (the dock then converges)."""
    spread_clearance_m: float = 0.25
    """What stands within the spread must stay this far below the rovers' hover height for them to spread low."""

    def __post_init__(self) -> None:
        check_numbers(self, "flight", may_be_zero=frozenset({"settle_s", "drag_per_s"}))
        if self.payload_lift_m > self.payload_clearance_m:
            raise InputError("flight parameter payload_lift_m must not exceed payload_clearance_m")

    def with_overrides(self, data: dict[str, object]) -> FlightParams:
        """A copy with the values in ``data`` replaced; unknown keys raise :class:`InputError` naming them."""
        return overridden(self, data, "flight")


@dataclass(frozen=True)
class DriveParams:
    """The assembled vehicle's path follower (``fleet.ground.PathFollower``), as the plan prices it."""

    speed_fraction: float = 0.95
    """Share of the rated track speed driven: headroom for steering, which would else slow the whole twist."""
    lookahead_m: float = 0.4
    """Pure-pursuit lookahead distance."""
    goal_tolerance_m: float = 0.05
    """A drive ends within this of the path's end."""
    slow_radius_m: float = 0.3
    """Within this of the end the follower slows in proportion to the distance left."""

    def __post_init__(self) -> None:
        check_numbers(self, "drive")
        if self.speed_fraction > 1:
            raise InputError(f"drive parameter speed_fraction must be at most 1, got {self.speed_fraction!r}")

    def with_overrides(self, data: dict[str, object]) -> DriveParams:
        """A copy with the values in ``data`` replaced; unknown keys raise :class:`InputError` naming them."""
        return overridden(self, data, "drive")

    def speed_m_s(self, energy: EnergyParams) -> float:
        """v (m/s): the speed the follower drives at, ``speed_fraction`` of the rated track speed."""
        return self.speed_fraction * energy.ground_speed_m_s

    def stop_s(self, energy: EnergyParams) -> float:
        """Seconds a drive takes beyond ``length / v``: the follower slows as ``v d / slow_radius`` over the
        last ``slow_radius_m`` and stops at ``goal_tolerance_m``, which takes ``(R / v) ln(R / tol)`` for the
        ``(R - tol) / v`` plus the ``tol / v`` not driven: ``(R / v)(ln(R / tol) - 1)``."""
        r, tol = self.slow_radius_m, self.goal_tolerance_m
        return (r / self.speed_m_s(energy)) * (math.log(r / tol) - 1.0) if r > tol * math.e else 0.0


@dataclass(frozen=True)
class Move:
    """A timed vertical move: its duration and the seconds spent climbing or descending (s)."""

    duration_s: float
    climb_s: float = 0.0
    descend_s: float = 0.0


Stop = Callable[[float, float], bool]
"""``stop(height_m, speed_mps)``: the move is over."""


def vertical_move(
    start_m: float,
    target_m: float,
    rate_mps: float | None,
    stop: Stop,
    flight: FlightParams,
    *,
    power_threshold_mps: tuple[float, float] = (math.inf, math.inf),
    final: tuple[float, float] | None = None,
    gains: tuple[float, float] | None = None,
) -> Move:
    """Time one module's vertical move from rest at ``start_m`` (m) until ``stop`` holds.

    The reference ramps toward ``target_m`` at ``rate_mps`` (``None``: it jumps there), slowing to
    ``final = (height_m, rate_mps)`` once within ``height_m`` of 0. ``power_threshold_mps`` is
    ``(climb, descent)``: faster than these the module draws its takeoff or landing power (the sim's test).
    ``gains`` are ``(kp, kd)``, default the modules' own.
    """
    kp, kd = gains or (flight.kp, flight.kd)
    dt = CONTROL_STEP_S
    x = v = a = drag_hat = 0.0
    x, ref = start_m, start_m
    t = climb = descend = 0.0
    while t < MAX_MOVE_S:
        if rate_mps is None:
            ref, v_ref = target_m, 0.0
        else:
            rate = final[1] if final is not None and ref < final[0] else rate_mps
            if abs(target_m - ref) <= rate * dt:
                ref, v_ref = target_m, 0.0
            else:
                v_ref = math.copysign(rate, target_m - ref)
                ref += v_ref * dt
        u = kp * (ref - x) + kd * (v_ref - v)
        drag = -flight.drag_per_s * v
        drag_hat += (drag - drag_hat) * dt / flight.disturbance_tau_s
        command = max(-flight.max_accel_z_mps2, min(flight.max_accel_z_mps2, u - drag_hat))
        a += (command - a) * dt / flight.actuator_tau_s
        v += (a + drag) * dt
        x += v * dt
        t += dt
        climb += dt if v > power_threshold_mps[0] else 0.0
        descend += dt if v < -power_threshold_mps[1] else 0.0
        if stop(x, v):
            return Move(t, climb, descend)
    raise InputError(f"flight parameters give a vertical move that does not end within {MAX_MOVE_S:.0f} s")


@dataclass(frozen=True)
class PhaseTime:
    """One phase of a manoeuvre: its duration (s) and each module kind's seconds per :data:`ModuleState`."""

    name: str
    duration_s: float
    rover: dict[str, float]
    payload: dict[str, float]


def _split(duration_s: float, move: Move) -> dict[str, float]:
    """Seconds per state of a module that makes ``move`` within a phase of ``duration_s`` and hovers else."""
    climb, descend = min(move.climb_s, duration_s), min(move.descend_s, duration_s)
    return {"climb": climb, "descend": descend, "hover": max(0.0, duration_s - climb - descend)}


def _thresholds(energy: EnergyParams) -> tuple[float, float]:
    return (en.PHASE_SPEED_FRACTION * energy.climb_rate_m_s, en.PHASE_SPEED_FRACTION * energy.descent_rate_m_s)


def _convergence_distance_m(energy: EnergyParams, flight: FlightParams, *, across: bool) -> float:
    """Longest move of a rover between the flight formation at cruise height and the docking geometry at
    ``rover_hover_agl_m`` (m): the height between, and the formation's spread measured from the payload at
    the centre (undock), or ``across`` the formation from rover 1, whom the others follow when they dock."""
    radius = (2.0 if across else 1.0) * energy.turn_radius_m
    return math.hypot((flight.formation_spread - 1.0) * radius, energy.flight_clearance_m - flight.rover_hover_agl_m)


@lru_cache(maxsize=64)
def undock_timeline(energy: EnergyParams, flight: FlightParams) -> tuple[PhaseTime, ...]:
    """Undocking as the team flies it: the locks release, the payload lifts, the rovers climb, the formation
    spreads and climbs to cruise height (``flight_clearance_m``)."""
    up = _thresholds(energy)
    rate = energy.climb_rate_m_s
    lift = vertical_move(0.0, flight.payload_clearance_m, rate, lambda x, v: x >= flight.payload_lift_m, flight)
    payload_climb = vertical_move(
        0.0, flight.payload_clearance_m, rate, lambda x, v: abs(x - flight.payload_clearance_m) < 0.1, flight,
        power_threshold_mps=up,
    )  # fmt: skip
    hover = flight.rover_hover_agl_m
    rovers_up = vertical_move(0.0, hover, rate, lambda x, v: abs(x - hover) < 0.1, flight, power_threshold_mps=up)
    d = _convergence_distance_m(energy, flight, across=False)
    # the sim's test for the spread formation: within 3x the position and 2x the speed tolerance
    near, slow = 3 * flight.converge_position_m, 2 * flight.converge_speed_mps
    spread = vertical_move(
        0.0, d, None, lambda x, v: abs(x - d) < near and abs(v) < slow, flight,
        gains=(flight.formation_kp, flight.formation_kd),
    )  # fmt: skip
    rise = energy.flight_clearance_m - hover
    rovers_rise = vertical_move(
        0.0, rise, None, lambda x, v: abs(x - rise) < 0.1, flight, power_threshold_mps=up,
        gains=(flight.formation_kp, flight.formation_kd),
    )  # fmt: skip
    climb = max(0.0, energy.flight_clearance_m - energy.payload_support_height_m - flight.payload_clearance_m)
    payload_rise = vertical_move(0.0, climb, rate, lambda x, v: abs(x - climb) < 0.1, flight, power_threshold_mps=up)
    formation_s = spread.duration_s + flight.settle_s
    release = energy.undock_release_s
    payload_climbing = Move(0.0, climb_s=max(0.0, payload_climb.climb_s - lift.duration_s))
    return (
        PhaseTime("unlocking", release, {"ground": release}, {"ground": release}),
        PhaseTime("payload_takeoff", lift.duration_s, {"ground": lift.duration_s}, {"climb": lift.duration_s}),
        PhaseTime("rover_takeoff", rovers_up.duration_s, _split(rovers_up.duration_s, rovers_up),
                  _split(rovers_up.duration_s, payload_climbing)),
        PhaseTime("formation", formation_s, _split(formation_s, rovers_rise), _split(formation_s, payload_rise)),
    )  # fmt: skip


@lru_cache(maxsize=64)
def dock_timeline(energy: EnergyParams, flight: FlightParams) -> tuple[PhaseTime, ...]:
    """Docking as the team flies it, with retries at their expected number.

    The rovers leave the flight formation for their docking places at ``rover_hover_agl_m`` while the
    payload waits above, land; the payload aligns over them, descends and the locks engage. A failed attempt
    (probability ``1 - docking_success_probability``) lifts the payload by ``payload_clearance_m`` and tries
    again: the ``retry`` phases are those of one retry, weighted by the expected number of retries
    ``(1 - p) / p`` (an unbounded retry budget; the executor's budget only cuts off a rare tail).
    """
    up = down = _thresholds(energy)
    hover, clearance = flight.rover_hover_agl_m, flight.payload_clearance_m
    d = _convergence_distance_m(energy, flight, across=True)
    align = vertical_move(
        0.0, d, None, lambda x, v: abs(x - d) < flight.rover_converge_m and abs(v) < flight.converge_speed_mps,
        flight,
    )  # fmt: skip
    fall = energy.flight_clearance_m - hover
    rovers_fall = vertical_move(fall, 0.0, None, lambda x, v: abs(x) < 0.1, flight, power_threshold_mps=down)
    wait = hover + clearance + energy.payload_support_height_m - energy.flight_clearance_m
    payload_rise = vertical_move(0.0, wait, None, lambda x, v: abs(x - wait) < 0.1, flight, power_threshold_mps=up)
    rover_alignment_s = align.duration_s + flight.settle_s
    landing = vertical_move(
        hover, -BELOW_FLOOR_M, energy.descent_rate_m_s, lambda x, v: x <= 0.0, flight, power_threshold_mps=down
    )
    payload_align = _payload_alignment(energy, flight, hover)
    lock = energy.dock_lock_s
    first = (
        PhaseTime("rover_alignment", rover_alignment_s, _split(rover_alignment_s, rovers_fall),
                  _split(rover_alignment_s, payload_rise)),
        PhaseTime("rover_landing", landing.duration_s, _split(landing.duration_s, landing),
                  {"hover": landing.duration_s}),
        _payload_phase("payload_alignment", payload_align),
        _payload_phase("payload_descent", _payload_descent(energy, flight)),
        PhaseTime("locking", lock, {"ground": lock}, {"ground": lock}),
    )  # fmt: skip
    retries = expected_dock_retries(energy)
    return first + tuple(_scaled(p, retries) for p in dock_retry_timeline(energy, flight))


def expected_dock_retries(energy: EnergyParams) -> float:
    """Retries a dock takes on average, ``(1 - p) / p`` at success probability ``p`` per attempt."""
    return (1.0 - energy.docking_success_probability) / energy.docking_success_probability


@lru_cache(maxsize=64)
def dock_retry_timeline(energy: EnergyParams, flight: FlightParams) -> tuple[PhaseTime, ...]:
    """One docking retry: the payload rises by ``payload_clearance_m``, moves back over the centre and
    settles, descends and locks (the rovers wait on the ground)."""
    clearance, up = flight.payload_clearance_m, _thresholds(energy)
    lift = vertical_move(0.0, clearance, energy.climb_rate_m_s, lambda x, v: abs(x - clearance) < 0.1, flight,
                         power_threshold_mps=up)  # fmt: skip
    # a failed attempt touched down off-centre: once it has risen, the payload moves back over the centre
    off = energy.docking_tolerance_m
    recentre = vertical_move(
        0.0, off, None, lambda x, v: abs(x - off) < flight.converge_position_m and abs(v) < flight.converge_speed_mps,
        flight,
    )  # fmt: skip
    lock = energy.dock_lock_s
    return (
        _payload_phase("retry_takeoff", lift),
        _payload_phase("retry_alignment", Move(recentre.duration_s + flight.settle_s)),
        _payload_phase("retry_descent", _payload_descent(energy, flight)),
        PhaseTime("retry_locking", lock, {"ground": lock}, {"ground": lock}),
    )


def _payload_alignment(energy: EnergyParams, flight: FlightParams, height_m: float) -> Move:
    """The payload descends ``height_m`` to its alignment height and holds still there for ``settle_s``."""
    move = vertical_move(
        height_m, 0.0, energy.descent_rate_m_s, lambda x, v: abs(x) < 0.1 and abs(v) < flight.converge_speed_mps,
        flight, power_threshold_mps=_thresholds(energy),
    )  # fmt: skip
    return Move(move.duration_s + flight.settle_s, move.climb_s, move.descend_s)


def _payload_descent(energy: EnergyParams, flight: FlightParams) -> Move:
    """The payload's descent from ``payload_clearance_m`` onto the supports, slower for the last part."""
    return vertical_move(
        flight.payload_clearance_m, -BELOW_FLOOR_M, energy.descent_rate_m_s, lambda x, v: x <= 0.0, flight,
        power_threshold_mps=_thresholds(energy), final=(flight.final_height_m, flight.final_descent_mps),
    )  # fmt: skip


def _payload_phase(name: str, move: Move) -> PhaseTime:
    """A phase in which only the payload flies (the rovers wait on the ground)."""
    return PhaseTime(name, move.duration_s, {"ground": move.duration_s}, _split(move.duration_s, move))


def _scaled(phase: PhaseTime, factor: float) -> PhaseTime:
    """``phase`` weighted by ``factor`` (an expected number of occurrences)."""
    return PhaseTime(
        phase.name,
        phase.duration_s * factor,
        {k: v * factor for k, v in phase.rover.items()},
        {k: v * factor for k, v in phase.payload.items()},
    )


def leg_overhead_s(energy: EnergyParams, flight: FlightParams) -> float:
    """Seconds a flight leg takes beyond ``length / air_speed``: its reference accelerates and brakes at
    ``path_accel_mps2`` (a trapezoid adds ``v / a``; exact for legs of at least ``v^2 / a``, an upper bound
    below)."""
    return energy.air_speed_m_s / flight.path_accel_mps2


def state_power_w(energy: EnergyParams, module: str, state: str) -> float:
    """Power (W) of ``module`` in ``state``: its electronics on the ground, else its flight-phase power."""
    if state == "ground":
        return energy.module(module).electronics_w
    return float(en.flight_power_w(energy, module, _FLIGHT_PHASE[state]))


def phase_energy_wh(energy: EnergyParams, phase: PhaseTime) -> tuple[float, float]:
    """``(one rover, the payload)`` energy (Wh) of one phase."""
    rover = sum(s * state_power_w(energy, "rover", k) for k, s in phase.rover.items())
    payload = sum(s * state_power_w(energy, "payload", k) for k, s in phase.payload.items())
    return rover / en.SECONDS_PER_HOUR, payload / en.SECONDS_PER_HOUR


def timeline_energy(energy: EnergyParams, timeline: tuple[PhaseTime, ...]) -> en.TransitionEnergy:
    """Energy (Wh) of a manoeuvre: per rover, for the payload, and for the team."""
    rover = payload = 0.0
    for phase in timeline:
        r, p = phase_energy_wh(energy, phase)
        rover, payload = rover + r, payload + p
    return en.TransitionEnergy(rover, payload, energy.n_rovers * rover + payload)


@lru_cache(maxsize=64)
def undock_energy(energy: EnergyParams, flight: FlightParams) -> en.TransitionEnergy:
    """Undocking plus takeoff of the HARP team (Wh), as :func:`undock_timeline` flies it."""
    return timeline_energy(energy, undock_timeline(energy, flight))


@lru_cache(maxsize=64)
def dock_energy(energy: EnergyParams, flight: FlightParams) -> en.TransitionEnergy:
    """Landing plus docking of the HARP team (Wh) at the expected number of attempts (:func:`dock_timeline`)."""
    return timeline_energy(energy, dock_timeline(energy, flight))


def gather_above_m(flight: FlightParams) -> float:
    """The rise (m) of a site's flight altitude above the plain cruise height beyond which the team climbs or
    descends gathered: something within the spread stands higher than ``spread_clearance_m`` (a body's
    underside and margin) below the rovers' hover height, so rovers spreading low would meet it."""
    return flight.rover_hover_agl_m - flight.spread_clearance_m


def gathers(flight: FlightParams, rise_m: float) -> bool:
    """Whether a site whose flight altitude stands ``rise_m`` (m) above the plain cruise height makes the team
    climb or descend gathered (:func:`gather_above_m`)."""
    return rise_m > gather_above_m(flight)


@lru_cache(maxsize=256)
def gathered_timeline(energy: EnergyParams, flight: FlightParams, rise_m: float, kind: str) -> tuple[PhaseTime, ...]:
    """The straight climb (``undock``) or descent (``dock``) of the whole team, gathered in the docking geometry
    over its site, by ``rise_m`` (m) between the plain cruise height and the site's flight altitude, as the sim
    flies it: climbing, every module's reference ramps at the climb rate; descending, the rovers' alignment
    drops them to their hover height and settles. None (an empty timeline) where the team need not gather."""
    if not gathers(flight, rise_m):
        return ()
    thresholds = _thresholds(energy)
    if kind == "undock":
        move = vertical_move(
            0.0, rise_m, energy.climb_rate_m_s, lambda x, v: abs(x - rise_m) < 0.1, flight,
            power_threshold_mps=thresholds,
        )  # fmt: skip
        return (
            PhaseTime("gathered_climb", move.duration_s, _split(move.duration_s, move), _split(move.duration_s, move)),
        )
    move = vertical_move(
        rise_m, 0.0, None, lambda x, v: abs(x) < 0.1 and abs(v) < flight.converge_speed_mps, flight,
        power_threshold_mps=thresholds, gains=(flight.formation_kp, flight.formation_kd),
    )  # fmt: skip
    seconds = move.duration_s + flight.settle_s
    split = _split(seconds, move)
    return (PhaseTime("gathered_descent", seconds, split, split),)


@lru_cache(maxsize=64)
def dock_retry_energy(energy: EnergyParams, flight: FlightParams) -> en.TransitionEnergy:
    """One docking retry of the HARP team (Wh), as :func:`dock_retry_timeline` flies it: what a dock costs
    beyond its price for each retry it takes above :func:`expected_dock_retries`."""
    return timeline_energy(energy, dock_retry_timeline(energy, flight))
