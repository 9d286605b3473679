"""Re-planning a mission in flight, from the plan's cost-to-go.

A route on from where the team is now is read from the cost-to-go in milliseconds (no new search,
:meth:`planner.plan.Planner.route_from`); a docking site that failed after its retries is left out for the
rest of the mission, which does need a new search (:meth:`~planner.plan.Planner.without_dock_sites`, seconds
on a large map, in a worker thread while the team holds).

A re-plan is stored as a ``replanned`` event whose data says why, from which command on it applies, the
team's state it started from, the old and new remaining team energy (Wh) and the new route: enough for the
metrics to price the commands that follow (:func:`apply_replans`) and for a resumed mission to go on with
the same commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from fleet.commands import REPLANNED
from fleet.telemetry import TeamTelemetry
from planner.route import Route

__all__ = ["REPLANNED", "REPLAN_FAILED", "TeamState", "replan_event", "site_exclusion_radius_m"]
REPLAN_FAILED = "replan_failed"


@dataclass(frozen=True)
class TeamState:
    """Where the team is and how it moves there: assembled on the ground, or the modules in the air."""

    x_m: float
    y_m: float
    mode: str
    """``ground`` (assembled: the payload is locked on its rovers) or ``air`` (anything else: a team whose
    docking failed stands unlocked and flies on from there)."""
    heading_deg: float

    @classmethod
    def of(cls, frame: TeamTelemetry) -> TeamState:
        payload = frame.module("payload")
        mode = "ground" if payload.mode == "assembled" else "air"
        return cls(float(payload.position_m[0]), float(payload.position_m[1]), mode, float(payload.yaw_deg))

    def to_dict(self) -> dict[str, Any]:
        return {
            "x_m": round(self.x_m, 3),
            "y_m": round(self.y_m, 3),
            "mode": self.mode,
            "heading_deg": self.heading_deg,
        }


def replan_event(
    reason: str, from_command: int, state: TeamState, route: Route, old_remaining_wh: float, compute_ms: float,
    excluded_sites: list[tuple[float, float]],
) -> dict[str, Any]:  # fmt: skip
    """The data of a ``replanned`` event (see the module docstring)."""
    return {
        "reason": reason,
        "from_command": from_command,
        "from_state": state.to_dict(),
        "old_remaining_team_wh": round(old_remaining_wh, 4),
        "new_remaining_team_wh": round(route.team_energy_wh, 4),
        "compute_ms": round(compute_ms, 2),
        "excluded_sites": [[round(x, 3), round(y, 3)] for x, y in excluded_sites],
        "route": route.to_dict(),
    }


def site_exclusion_radius_m(footprint_m: tuple[float, float], landing_tolerance_m: float) -> float:
    """How far from a failed docking site another may be chosen: the assembled footprint's diagonal plus the
    landing tolerance, so the next site is ground the failed footprint did not cover."""
    return math.hypot(*footprint_m) + landing_tolerance_m
