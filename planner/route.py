"""What a plan hands to the rest of the product: routes made of ground and air segments.

Shared by the planner (which makes them), the fleet (which executes them) and the server (which stores
and shows them). Coordinates are metres in the map frame (see :mod:`planner.grid`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

Mode = Literal["ground", "air"]
TransitionKind = Literal["undock", "dock"]


@dataclass(frozen=True)
class Segment:
    """A stretch of a route in one mobility mode; ``points`` is ``(K, 3)`` ``(x, y, z)`` in metres."""

    mode: Mode
    points: NDArray[np.float64]
    length_m: float
    team_energy_wh: float
    payload_energy_wh: float
    below: NDArray[np.float64] | None = None
    """An air segment's height profile: ``(K, 2)`` per point, the ground under it and the top of what stands
    within the formation's reach (m, map frame; NaN where unknown), which its altitude clears."""

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Segment:
        below = data.get("below")
        return cls(
            mode=data["mode"],
            points=np.asarray(data["points"], dtype=np.float64).reshape(-1, 3),
            length_m=float(data["length_m"]),
            team_energy_wh=float(data["team_energy_wh"]),
            payload_energy_wh=float(data["payload_energy_wh"]),
            below=None if below is None else np.asarray(below, dtype=np.float64).reshape(-1, 2),
        )

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "mode": self.mode,
            "length_m": float(self.length_m),
            "team_energy_wh": float(self.team_energy_wh),
            "payload_energy_wh": float(self.payload_energy_wh),
            "points": np.asarray(self.points, dtype=np.float64).round(4).tolist(),
        }
        if self.below is not None:
            b = np.asarray(self.below, dtype=np.float64).round(4)
            out["below"] = [[None if not np.isfinite(v) else float(v) for v in row] for row in b]
        return out


@dataclass(frozen=True)
class Transition:
    """A change of mode: ``undock`` (ground to air) or ``dock`` (air to ground) at ``(x, y)`` (m).

    ``heading_deg`` is the assembled vehicle's heading there, counter-clockwise from +x. For platforms that
    do not dock (monolithic, aerial-only) ``undock`` and ``dock`` are a plain takeoff and landing.
    ``team_energy_wh`` and ``payload_energy_wh`` are the transition's own energy (undock + takeoff, or
    landing + dock); a HARP dock's includes ``expected_retries`` retries, each of which costs
    ``retry_team_energy_wh`` and ``retry_payload_energy_wh`` (0 for an undock and for platforms that do not
    dock), so a dock that took ``n`` attempts was planned at :meth:`energy_at_attempts`.
    """

    kind: TransitionKind
    x: float
    y: float
    heading_deg: float
    team_energy_wh: float = 0.0
    payload_energy_wh: float = 0.0
    expected_retries: float = 0.0
    retry_team_energy_wh: float = 0.0
    retry_payload_energy_wh: float = 0.0

    def energy_at_attempts(self, attempts: int) -> tuple[float, float]:
        """``(team, payload)`` Wh this transition is priced at once it took ``attempts`` docking attempts
        instead of the expected number: the price an analyst compares a dock with a retry against."""
        extra = max(0, attempts - 1) - self.expected_retries
        return (
            self.team_energy_wh + extra * self.retry_team_energy_wh,
            self.payload_energy_wh + extra * self.retry_payload_energy_wh,
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Transition:
        return cls(
            data["kind"],
            float(data["x"]),
            float(data["y"]),
            float(data["heading_deg"]),
            float(data.get("team_energy_wh", 0.0)),
            float(data.get("payload_energy_wh", 0.0)),
            float(data.get("expected_retries", 0.0)),
            float(data.get("retry_team_energy_wh", 0.0)),
            float(data.get("retry_payload_energy_wh", 0.0)),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "x": float(self.x),
            "y": float(self.y),
            "heading_deg": float(self.heading_deg),
            "team_energy_wh": float(self.team_energy_wh),
            "payload_energy_wh": float(self.payload_energy_wh),
            "expected_retries": float(self.expected_retries),
            "retry_team_energy_wh": float(self.retry_team_energy_wh),
            "retry_payload_energy_wh": float(self.retry_payload_energy_wh),
        }


@dataclass(frozen=True)
class Route:
    """The minimum-energy route from one start, or why there is none (``feasible`` False, ``reason``).

    Energies in Wh: ``team_energy_wh`` sums the segments' and transitions' team energy;
    ``module_energy_wh`` gives one module of each kind (``rover``: each rover); ``battery_warnings`` lists
    the modules this route would take into their battery reserve (``module``, ``energy_wh``,
    ``budget_wh``, ``deficit_wh``).
    """

    start: tuple[float, float]
    feasible: bool
    reason: str | None = None
    segments: list[Segment] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)
    team_energy_wh: float = 0.0
    payload_energy_wh: float = 0.0
    ground_length_m: float = 0.0
    air_length_m: float = 0.0
    module_energy_wh: dict[str, float] = field(default_factory=dict)
    battery_warnings: list[dict[str, Any]] = field(default_factory=list)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Route:
        """The inverse of :meth:`to_dict` (as stored with a plan)."""
        return cls(
            start=(float(data["start"][0]), float(data["start"][1])),
            feasible=bool(data["feasible"]),
            reason=data.get("reason"),
            segments=[Segment.from_dict(s) for s in data.get("segments", [])],
            transitions=[Transition.from_dict(t) for t in data.get("transitions", [])],
            team_energy_wh=float(data.get("team_energy_wh", 0.0)),
            payload_energy_wh=float(data.get("payload_energy_wh", 0.0)),
            ground_length_m=float(data.get("ground_length_m", 0.0)),
            air_length_m=float(data.get("air_length_m", 0.0)),
            module_energy_wh={k: float(v) for k, v in data.get("module_energy_wh", {}).items()},
            battery_warnings=[dict(w) for w in data.get("battery_warnings", [])],
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "start": [float(self.start[0]), float(self.start[1])],
            "feasible": self.feasible,
            "reason": self.reason,
            "team_energy_wh": float(self.team_energy_wh),
            "payload_energy_wh": float(self.payload_energy_wh),
            "ground_length_m": float(self.ground_length_m),
            "air_length_m": float(self.air_length_m),
            "segments": [s.to_dict() for s in self.segments],
            "transitions": [t.to_dict() for t in self.transitions],
            "module_energy_wh": {k: float(v) for k, v in self.module_energy_wh.items()},
            "battery_warnings": [dict(w) for w in self.battery_warnings],
        }
