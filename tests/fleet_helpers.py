"""Hand-made paths and routes for the fleet tests (map frame, metres)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from planner.route import Route, Segment, Transition


def line(a: tuple[float, float], b: tuple[float, float], z: float, n: int = 12) -> NDArray[np.float64]:
    """``n`` points from ``a`` to ``b`` at height ``z``."""
    return np.column_stack([np.linspace(a[0], b[0], n), np.linspace(a[1], b[1], n), np.full(n, float(z))])


def hand_route() -> Route:
    """A small field-course-like route: 2 m ground, 10 m flight, 2 m ground (map frame, flat ground at 0)."""

    def seg(mode, pts):
        return Segment(mode, pts, float(np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1).sum()), 0.0, 0.0)

    return Route(
        start=(0.0, 0.0),
        feasible=True,
        segments=[
            seg("ground", line((0, 0), (2, 0.5), 0.0)),
            seg("air", line((2, 0.5), (11, 4.5), 1.5)),
            seg("ground", line((11, 4.5), (13, 5.0), 0.0)),
        ],
        transitions=[Transition("undock", 2, 0.5, 14.0), Transition("dock", 11, 4.5, 14.0)],
    )
