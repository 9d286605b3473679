"""The world the simulated team can hit: what stands there, not what the planner's map says stands there.

The world is a point cloud in the map frame (m): a synthetic scene's surface sampled densely, or the cloud
a stored map was made from. A wrong map then shows up as a collision, as it would in the field.

How a module hits it (the bodies are the paper's: 50 cm rovers, a 90 cm payload, the 1.41 x 1.37 x 0.49 m
assembled vehicle):

- a flying module is a disc of its body's half-side plus ``margin_m`` (0.1 m brings a rover's disc out to
  its square's corners) around its position; every return within that radius is a column down to the
  ground, as the planner's surface model takes it: the module hits one reaching higher than its underside
  (its position less ``underside_m``) and standing more than ``ground_band_m`` over the ground under the
  module (returns within that band are the ground itself). A module within ``near_ground_m`` of the ground
  it lands on (the map's: where the team believes the ground is) is touching down or lifting off and is not
  judged: its legs
  meet the ground. What it hits is still the world's: an object the map missed stands higher than that, so
  a module coming down onto it is judged, and hits it;
- the assembled vehicle, driving, hits any return inside its footprint between ``ground_gap_m`` and its
  0.49 m height above the ground its body rides on (the simulated body follows the map's ground): the belly
  and the sides meet what the map missed; canopy above passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

ROVER_RADIUS_M = 0.25
PAYLOAD_RADIUS_M = 0.45
VEHICLE_LENGTH_M, VEHICLE_WIDTH_M, VEHICLE_HEIGHT_M = 1.41, 1.37, 0.49
UNDERSIDE_M = 0.15
"""A flying module's underside below its position (m)."""
MARGIN_M = 0.1
"""How close (m) a body may come to a return before it counts as a hit."""


@dataclass(frozen=True)
class Hit:
    """A module's body met the world: where (m, map frame) the return it met is, and its height."""

    module: str
    x: float
    y: float
    z: float
    return_xyz: tuple[float, float, float]

    def to_dict(self) -> dict[str, object]:
        return {
            "position": [round(self.x, 3), round(self.y, 3), round(self.z, 3)],
            "obstacle": [round(v, 3) for v in self.return_xyz],
        }


@dataclass
class SimWorld:
    """Points ``(N, 3)`` (m, map frame) the team can hit; see the module docstring for the rules."""

    points: FloatArray
    margin_m: float = MARGIN_M
    underside_m: float = UNDERSIDE_M
    near_ground_m: float = 0.3
    ground_band_m: float = 0.1
    """Returns this close over the ground under a flying module are the ground (a scan's texture and noise,
    not something standing): a module lifting off or coming down passes over them."""
    ground_gap_m: float = 0.25
    _tree: object = field(init=False, repr=False)

    def __post_init__(self) -> None:
        from scipy.spatial import cKDTree  # only a simulation with a world needs it

        pts = np.asarray(self.points, dtype=np.float64).reshape(-1, 3)
        self.points = pts[np.isfinite(pts).all(axis=1)]
        self._tree = cKDTree(self.points[:, :2])

    def add_box(
        self,
        x0: float,
        y0: float,
        x1: float,
        y1: float,
        top_m: float,
        spacing_m: float = 0.1,
        bottom_m: float | None = None,
    ) -> None:
        """Put a box (a parked vehicle, a fallen tree) into the world after the map was made: from ``(x0, y0)``
        to ``(x1, y1)``, up to ``top_m`` (m, map frame), sampled every ``spacing_m``: its top surface, and with
        ``bottom_m`` its whole volume down to there (so that a driving body meets its sides)."""
        xs = np.arange(min(x0, x1), max(x0, x1) + 1e-9, spacing_m)
        ys = np.arange(min(y0, y1), max(y0, y1) + 1e-9, spacing_m)
        levels = [float(top_m)]
        if bottom_m is not None:
            levels = list(np.arange(float(top_m), float(bottom_m), -spacing_m))
        gx, gy, gz = np.meshgrid(xs, ys, levels)
        box = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
        self.points = np.concatenate([self.points, box])
        self.__post_init__()

    def flying_hit(self, module: str, xyz: FloatArray, radius_m: float, ground_m: float) -> Hit | None:
        """The highest return a flying module's body meets, if any (see the module docstring)."""
        x, y, z = (float(v) for v in xyz)
        if z - ground_m < self.near_ground_m:
            return None
        idx = self._tree.query_ball_point((x, y), radius_m + self.margin_m)  # type: ignore[attr-defined]
        if not idx:
            return None
        heights = self.points[idx, 2]
        k = int(np.argmax(heights))
        if heights[k] < z - self.underside_m - self.margin_m or heights[k] <= ground_m + self.ground_band_m:
            return None
        return Hit(module, x, y, z, tuple(float(v) for v in self.points[idx[k]]))  # type: ignore[arg-type]

    def driving_hit(self, x: float, y: float, yaw_rad: float, ground_m: float) -> Hit | None:
        """The first return inside the driving vehicle's body, if any."""
        reach = math.hypot(VEHICLE_LENGTH_M, VEHICLE_WIDTH_M) / 2
        idx = np.asarray(self._tree.query_ball_point((x, y), reach), dtype=np.int64)  # type: ignore[attr-defined]
        if idx.size == 0:
            return None
        p = self.points[idx]
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        dx, dy = p[:, 0] - x, p[:, 1] - y
        along, across = dx * c + dy * s, -dx * s + dy * c
        inside = (np.abs(along) <= VEHICLE_LENGTH_M / 2) & (np.abs(across) <= VEHICLE_WIDTH_M / 2)
        band = (p[:, 2] > ground_m + self.ground_gap_m) & (p[:, 2] <= ground_m + VEHICLE_HEIGHT_M)
        hit = np.flatnonzero(inside & band)
        if hit.size == 0:
            return None
        q = p[hit[0]]
        return Hit("payload", x, y, ground_m, (float(q[0]), float(q[1]), float(q[2])))
