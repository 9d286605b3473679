"""Vertical docking and reconfiguration (paper, "Vertical Docking and Reconfiguration", "Autonomous Docking").

Docking at a transition site ``(x, y)`` with the next ground heading ``psi``:

1. ``rover_alignment``: rover 1 is the local leader; it flies to ``site + R(psi) rho_1`` and turns its yaw
   to ``psi``. Rovers 2..4 regulate their offsets ``R(psi)(rho_i - rho_1)`` to rover 1 with the consensus
   law of :mod:`fleet.formation`; the payload is not in this graph.
2. ``rover_landing``: the converged rovers descend and land in the docking geometry.
3. ``payload_alignment``: the rover formation's horizontal centre becomes the payload's landing setpoint.
4. ``payload_descent``: the payload tracks that centre and descends vertically onto the supports.
5. ``locking``: the four electromagnetic locks engage. The attempt succeeds when the horizontal touchdown
   error to the formation centre is below 0.15 m and all four locks engaged (paper: 0.11 +- 0.04 m,
   9 of 11 trials). A failed attempt releases the locks, climbs back and retries; after the last attempt
   the command fails and asks for a person.

Undocking is the reverse: ``unlocking``, ``payload_takeoff``, ``rover_takeoff``, ``formation``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fleet.errors import DockingMiss, LockFailure
from fleet.formation import FormationController, ring_graph
from fleet.geometry import AssemblyGeometry, rotation
from planner.energy import EnergyParams

_ENERGY = EnergyParams()

FloatArray = NDArray[np.float64]

DOCKING_PHASES: tuple[str, ...] = (
    "rover_alignment",
    "rover_landing",
    "payload_alignment",
    "payload_descent",
    "locking",
)
UNDOCKING_PHASES: tuple[str, ...] = ("unlocking", "payload_takeoff", "rover_takeoff", "formation")

AttemptOutcome = Literal["docked", "miss", "locks"]


def docking_positions(site_xy: ArrayLike, heading_rad: float, geometry: AssemblyGeometry) -> FloatArray:
    """Where the rovers stand when docked at ``site_xy`` with heading ``heading_rad``: ``(4, 2)`` m."""
    site = np.asarray(site_xy, dtype=np.float64).reshape(2)
    return site + geometry.attachment_m @ rotation(heading_rad).T


def docking_formation(
    heading_rad: float,
    geometry: AssemblyGeometry,
    *,
    kp: ArrayLike,
    kd: ArrayLike,
    adjacency: ArrayLike | None = None,
    pinning: ArrayLike | None = None,
) -> FormationController:
    """Consensus controller of rovers 2..4 (followers) on rover 1 (leader) for the docking geometry.

    Offsets are horizontal, ``R(psi)(rho_i - rho_1)`` (m), so ``d = 2``; the default graph pins every
    follower to rover 1 and links them in an undirected ring.
    """
    rho = geometry.attachment_m
    offsets = (rho[1:] - rho[0]) @ rotation(heading_rad).T
    n = offsets.shape[0]
    default_a, default_b = ring_graph(n)
    a = default_a if adjacency is None else np.asarray(adjacency, dtype=np.float64)
    b = default_b if pinning is None else np.asarray(pinning, dtype=np.float64)
    return FormationController(a, b, offsets, np.asarray(kp), np.asarray(kd))


def formation_centre(rover_xy: ArrayLike) -> FloatArray:
    """Horizontal geometric centre of the rover formation, the payload's landing setpoint: ``(2,)`` m."""
    return np.asarray(rover_xy, dtype=np.float64)[:, :2].mean(axis=0)


def touchdown_error(payload_xy: ArrayLike, rover_xy: ArrayLike) -> float:
    """Horizontal distance (m) from the payload's touchdown point to the rover formation's centre."""
    p = np.asarray(payload_xy, dtype=np.float64).reshape(-1)[:2]
    c = formation_centre(rover_xy)
    return float(np.hypot(p[0] - c[0], p[1] - c[1]))


def lock_misalignment(
    payload_xy: ArrayLike, payload_yaw_rad: float, rover_xy: ArrayLike, geometry: AssemblyGeometry
) -> FloatArray:
    """Horizontal distance (m) between each payload arm's lock and its rover: ``(4,)``."""
    p = np.asarray(payload_xy, dtype=np.float64).reshape(-1)[:2]
    arms = p + geometry.attachment_m @ rotation(payload_yaw_rad).T
    r = np.asarray(rover_xy, dtype=np.float64)[:, :2]
    return np.hypot(*(arms - r).T)


@dataclass(frozen=True)
class DockingCriteria:
    """When a docking attempt counts as a success (paper, "Autonomous Docking Performance")."""

    max_touchdown_error_m: float = _ENERGY.docking_tolerance_m
    """Horizontal touchdown error must be strictly below this (default from the energy model: the paper's
    0.15 m)."""
    max_attempts: int = 2
    """Attempts before the command fails and asks for a person (the first try and one retry)."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.max_touchdown_error_m) and self.max_touchdown_error_m > 0):
            raise ValueError(f"max_touchdown_error_m must be positive, got {self.max_touchdown_error_m}")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be at least 1, got {self.max_attempts}")


@dataclass(frozen=True)
class DockingAttempt:
    """One landing of the payload on the rovers and what came of it."""

    attempt: int
    """1-based attempt number within the dock command."""
    touchdown_error_m: float
    locks_engaged: tuple[bool, ...]
    outcome: AttemptOutcome
    """``docked``, ``miss`` (touchdown error at or above the tolerance) or ``locks`` (a lock did not engage)."""
    t_s: float = 0.0

    @property
    def success(self) -> bool:
        return self.outcome == "docked"

    def to_dict(self) -> dict[str, Any]:
        return {
            "attempt": self.attempt,
            "touchdown_error_m": round(float(self.touchdown_error_m), 4),
            "locks_engaged": list(self.locks_engaged),
            "outcome": self.outcome,
            "success": self.success,
            "t_s": round(float(self.t_s), 3),
        }


def judge_attempt(
    attempt: int,
    touchdown_error_m: float,
    locks_engaged: ArrayLike,
    criteria: DockingCriteria,
    *,
    t_s: float = 0.0,
) -> DockingAttempt:
    """Classify an attempt: a miss when the error is at or above the tolerance, else ``locks`` unless all
    four locks engaged."""
    locks = tuple(bool(v) for v in np.asarray(locks_engaged, dtype=bool))
    if not touchdown_error_m < criteria.max_touchdown_error_m:
        outcome: AttemptOutcome = "miss"
    elif not all(locks):
        outcome = "locks"
    else:
        outcome = "docked"
    return DockingAttempt(attempt, float(touchdown_error_m), locks, outcome, float(t_s))


def docking_failure(attempts: list[DockingAttempt], tolerance_m: float) -> DockingMiss | LockFailure:
    """The typed failure after the last of ``attempts``: a miss beyond ``tolerance_m`` (m), or the locks that
    did not engage. Both teams end a failed dock with it, so the message is the same for every backend."""
    last = attempts[-1]
    detail = {"attempts": [a.to_dict() for a in attempts]}
    if last.outcome == "miss":
        return DockingMiss(
            f"docking failed after {len(attempts)} attempt(s): touchdown {last.touchdown_error_m:.3f} m from "
            f"the formation centre (tolerance {tolerance_m} m)",
            module="payload",
            detail=detail,
        )
    missing = [f"rover{k + 1}" for k, ok in enumerate(last.locks_engaged) if not ok]
    return LockFailure(
        f"docking failed after {len(attempts)} attempt(s): lock(s) of {', '.join(missing)} did not engage",
        module=missing[0],
        detail=detail,
    )
