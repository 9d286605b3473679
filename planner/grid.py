"""The one place where grid indices and metres meet.

Grid convention (used by every room of the project):

- A grid has ``rows x cols`` square cells of side ``resolution`` metres.
- Row ``i`` grows with ``y``; column ``j`` grows with ``x``. Arrays are indexed ``[i, j]``.
- ``origin = (origin_x, origin_y)`` is the lower-left corner of cell ``[0, 0]`` in the map frame (m).
- The centre of cell ``(i, j)`` is ``(origin_x + (j + 0.5) * res, origin_y + (i + 0.5) * res)``.
- A point ``(x, y)`` lies in cell ``(floor((y - origin_y) / res), floor((x - origin_x) / res))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.errors import GridTooLargeError, InputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Grid:
    """Geometry of a raster: shape, cell size (m) and lower-left corner (m)."""

    rows: int
    cols: int
    resolution: float
    origin_x: float
    origin_y: float

    def __post_init__(self) -> None:
        if self.rows <= 0 or self.cols <= 0:
            raise ValueError(f"grid shape must be positive, got {self.rows} x {self.cols}")
        if not (np.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"resolution must be a positive number of metres, got {self.resolution}")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def origin(self) -> tuple[float, float]:
        return (self.origin_x, self.origin_y)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the whole grid in metres."""
        return (
            self.origin_x,
            self.origin_x + self.cols * self.resolution,
            self.origin_y,
            self.origin_y + self.rows * self.resolution,
        )

    def cell_centers(self, i: ArrayLike, j: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Metric ``(x, y)`` of the centres of cells ``(i, j)``."""
        x = self.origin_x + (np.asarray(j, dtype=np.float64) + 0.5) * self.resolution
        y = self.origin_y + (np.asarray(i, dtype=np.float64) + 0.5) * self.resolution
        return x, y

    def cell_of(self, x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Indices ``(i, j)`` of the cells holding points ``(x, y)``; may lie outside the grid.

        Non-finite or astronomically far coordinates give indices far outside any grid (never a wrap-around).
        """
        return self._index(y, self.origin_y), self._index(x, self.origin_x)

    def _index(self, v: ArrayLike, origin: float) -> NDArray[np.int64]:
        far = float(2**62)
        with np.errstate(over="ignore", invalid="ignore"):
            k = np.floor((np.asarray(v, dtype=np.float64) - origin) / self.resolution)
        return np.clip(np.nan_to_num(k, nan=-far, posinf=far, neginf=-far), -far, far).astype(np.int64)

    def cell(self, x: float, y: float) -> tuple[int, int] | None:
        """The ``(i, j)`` cell holding the point ``(x, y)``, or None off the grid."""
        i, j = (int(v) for v in self.cell_of(x, y))
        return (i, j) if 0 <= i < self.rows and 0 <= j < self.cols else None

    def value_at(self, layer: NDArray[np.floating], x: float, y: float, default: float) -> float:
        """``layer`` at the cell holding ``(x, y)`` where finite, else ``default`` (off the grid too)."""
        ij = self.cell(x, y)
        v = float(layer[ij]) if ij is not None else math.nan
        return v if math.isfinite(v) else default

    def contains(self, i: ArrayLike, j: ArrayLike) -> NDArray[np.bool_]:
        i = np.asarray(i)
        j = np.asarray(j)
        return (i >= 0) & (i < self.rows) & (j >= 0) & (j < self.cols)

    def axes(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Cell-centre coordinates along x (length ``cols``) and y (length ``rows``)."""
        xs, _ = self.cell_centers(0, np.arange(self.cols))
        _, ys = self.cell_centers(np.arange(self.rows), 0)
        return xs, ys


def grid_for_points(
    points: FloatArray, resolution_m: float, max_cells: int, *, bounds: FloatArray | None = None
) -> Grid:
    """Smallest grid aligned to multiples of the resolution that holds every point of ``points`` ``(N, 2+)``.

    ``bounds``: the points' :func:`~planner.cloud_bounds.point_bounds`, when the caller has them already.
    """
    if not (np.isfinite(resolution_m) and resolution_m > 0):
        raise InputError(f"resolution must be a positive number of metres, got {resolution_m}")
    if bounds is not None or points.shape[1] == 3:
        if bounds is None:
            from planner.cloud_bounds import point_bounds  # numba starts only where clouds are handled

            bounds = point_bounds(points)
        xy_min, xy_max = bounds[:2], bounds[3:5]
    else:
        xy_min, xy_max = points.min(axis=0), points.max(axis=0)
    lo = np.floor(xy_min / resolution_m) * resolution_m
    span = xy_max - lo
    cols, rows = (np.floor(span / resolution_m).astype(np.int64) + 1).tolist()
    cells = rows * cols
    if cells > max_cells:
        suggested = resolution_m * float(np.sqrt(cells / max_cells)) * 1.01
        raise GridTooLargeError(
            f"a {rows} x {cols} grid ({cells:,} cells) at {resolution_m} m exceeds the limit of "
            f"{max_cells:,} cells; use a coarser resolution (at least {suggested:.3g} m) or a crop box"
        )
    return Grid(rows, cols, float(resolution_m), float(lo[0]), float(lo[1]))
