"""How high the team flies over every cell: clearance above what stands there, not above the ground.

The paper's aerial edges "maintain prescribed terrain clearance". Over a wall or a canopy that means the
clearance above its top, under the whole formation: the payload leads and the rovers fly around it, so every
module's body must clear what stands below it. Per cell ``(i, j)``:

- ``altitude`` (m, map frame): the highest :attr:`~planner.terrain.TerrainMap.surface` within the formation's
  reach of the cell, plus ``clearance_m``, raised so that no step between neighbours climbs or descends
  more than ``slope`` metres per metre flown (the climb and descent rates over the cruise speed): the team
  starts its climb before a wall, at the rate it can climb while it cruises, and comes down beyond it at
  its descent rate, whichever way it flies. The reach is grown by one diagonal step, so that the straight line
  between two neighbouring cells' altitudes clears everything within the reach of any point on it (the
  lower end already clears it). Cells with no return at all borrow their neighbours' surface through the
  same window; where the whole window is unknown, the map's highest surface stands in (fly high over what
  was never seen). ``inf`` where the altitude stands more than ``ceiling_m`` above the ground: no flight.
- ``rise`` (m): ``altitude`` above the plain cruise height ``ground + clearance_m`` where the cell's ground is
  known (0 on open ground); what a landing there descends and a takeoff climbs beyond the usual.

The window is a square (a disc's bounding square: conservative), so that the maximum is separable and costs
a few whole-array operations whatever the reach; the slope limit is two raster passes (the 8-neighbour
path metric, exact). A leg's height profile is the altitude of the cells it crosses: its climbs and
descents are priced at takeoff and landing power (:meth:`~planner.platforms.PlatformModel.air_profile`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.fence import FenceRaster
from planner.route import Route
from planner.terrain import TerrainMap

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def max_filter_square(values: FloatArray, half_width: int) -> FloatArray:
    """Max of ``values`` over the ``(2k+1) x (2k+1)`` window around each cell (``k = half_width``).

    Off-grid cells count as ``-inf``; NaN counts as ``-inf`` too. Separable, by doubling: ``O(log k)``
    whole-array maxima per axis.
    """
    if half_width < 0:
        raise ValueError(f"half_width must be >= 0, got {half_width}")
    out = np.where(np.isnan(values), -np.inf, values).astype(np.float64)
    for axis in (0, 1):
        out = _max_run(out, half_width, axis)
    return out


def _max_run(values: FloatArray, k: int, axis: int) -> FloatArray:
    """Max over ``[n - k, n + k]`` along ``axis`` (runs of ``2k + 1`` cells), by doubling the run's span."""
    rows_first = values if axis == 0 else values.T
    n, length = rows_first.shape[0], 2 * k + 1
    run = np.pad(rows_first, ((k, k), (0, 0)), constant_values=-np.inf)
    span = 1  # run[m] is the max over rows [m, m + span) of the padded array
    while 2 * span <= length:
        run = np.maximum(run[:-span], run[span:])
        span *= 2
    if span < length:  # cover the rest with a second, overlapping run
        rest = length - span
        run = np.maximum(run[: run.shape[0] - rest], run[rest:])
    out = run[:n]
    return out if axis == 0 else out.T


def slope_envelope(values: FloatArray, drop_per_cell: float) -> FloatArray:
    """The least ``out >= values`` that falls by at most ``drop_per_cell`` per axial step (``sqrt(2)`` times it
    per diagonal step) between 8-neighbours: ``out[x] = max_y values[y] - drop * octile(x, y)``.

    Two raster passes, top-down then bottom-up; each row takes the row before it, then sweeps along
    itself both ways (a running maximum). Exact: a shortest octile path is monotone in rows.
    """
    out = np.array(values, dtype=np.float64)
    if out.size == 0:
        return out
    diagonal = drop_per_cell * math.sqrt(2.0)
    ramp = drop_per_cell * np.arange(out.shape[1], dtype=np.float64)
    for rows in (range(out.shape[0]), range(out.shape[0] - 1, -1, -1)):
        previous = None
        for i in rows:
            row = out[i]
            if previous is not None:
                row = np.maximum(row, previous - drop_per_cell)
                row[1:] = np.maximum(row[1:], previous[:-1] - diagonal)
                row[:-1] = np.maximum(row[:-1], previous[1:] - diagonal)
            # along the row: max over j' of row[j'] - drop |j - j'|, by running maxima both ways
            row = np.maximum(
                np.maximum.accumulate(row + ramp) - ramp, (np.maximum.accumulate((row - ramp)[::-1]))[::-1] + ramp
            )
            out[i] = row
            previous = row
    return out


@dataclass(frozen=True)
class FlightHeights:
    """Per-cell flight altitude of one platform on one map (see the module docstring); ``(rows, cols)``."""

    altitude: FloatArray
    """Flight altitude (m, map frame); ``inf`` where above the ceiling."""
    rise: FloatArray
    """Altitude above ``ground + clearance`` (m) where the ground is known, else NaN."""
    reach_cells: int
    """Half-width of the square window the surface's maximum is taken over."""
    top: FloatArray | None = None
    """The highest surface within that window (m, map frame): what the altitude clears by the clearance."""

    @property
    def flyable(self) -> BoolArray:
        return np.isfinite(self.altitude)


def flight_heights(
    terrain: TerrainMap,
    *,
    clearance_m: float,
    reach_m: float,
    ceiling_m: float,
    slope: float = np.inf,
    fence: FenceRaster | None = None,
) -> FlightHeights:
    """Flight altitude over every cell of ``terrain`` for a formation reaching ``reach_m`` (m) from its centre.

    ``clearance_m``: height above the surface; ``ceiling_m``: the highest flight above the ground (m);
    ``slope``: the steepest climb or descent between neighbouring cells (m per m flown; inf: no limit).
    ``fence`` (:func:`planner.fence.rasterize`): a keep-out's ceiling is cleared as a roof is, the keep-in's
    ceiling lowers ``ceiling_m``, and no cell within the reach of a cell closed to flight is flown over.
    """
    if not slope > 0:
        raise ValueError(f"slope must be > 0, got {slope}")
    for name, value in (("clearance_m", clearance_m), ("reach_m", reach_m), ("ceiling_m", ceiling_m)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value}")
    res = terrain.resolution
    known_ground = np.where(terrain.observed, terrain.elevation, np.nan)
    surface = np.fmax(terrain.surface, known_ground)
    k = math.ceil((reach_m + res * math.sqrt(2.0)) / res - 1e-9)
    ground = _ground_for_ceiling(known_ground, surface, k)
    if fence is not None:
        surface = np.fmax(surface, np.where(np.isfinite(ground), ground + fence.top_agl_m, np.nan))
    top = max_filter_square(surface, k)
    highest = float(np.nanmax(surface)) if np.isfinite(surface).any() else 0.0
    top = np.where(np.isfinite(top), top, highest)
    altitude = top + clearance_m
    if np.isfinite(slope):
        altitude = slope_envelope(altitude, slope * res)
    ceiling = ceiling_m if fence is None else np.minimum(ceiling_m, fence.ceiling_agl_m)
    with np.errstate(invalid="ignore"):
        altitude = np.where(altitude - ground > ceiling, np.inf, altitude)
    if fence is not None and fence.air_closed.any():  # the whole formation stays out of closed air
        altitude = np.where(max_filter_square(fence.air_closed.astype(np.float64), k) > 0, np.inf, altitude)
    with np.errstate(invalid="ignore"):
        rise = np.maximum(altitude - (known_ground + clearance_m), 0.0)
    return FlightHeights(altitude, np.where(terrain.observed, rise, np.nan), k, top)


def _ground_for_ceiling(known_ground: FloatArray, surface: FloatArray, k: int) -> FloatArray:
    """The ground the ceiling is measured from: the cell's own where known, else the lowest known ground of
    its window, else its lowest known surface (a legal ceiling is height above ground level)."""
    low = -max_filter_square(-known_ground, k)
    low = np.where(np.isfinite(low), low, -max_filter_square(-surface, k))
    return np.where(np.isfinite(known_ground), known_ground, low)


def air_clearance_m(route: Route, points: FloatArray, reach_m: float, samples_per_step: int = 4) -> float:
    """The least height (m) of ``route``'s air segments above the highest of ``points`` ``(N, 3)`` (m, map
    frame) within ``reach_m`` horizontally: at every route point and ``samples_per_step - 1`` points between
    neighbours. How a flight is judged against the world (the raw cloud, a scene), never against the map;
    inf when no air point has a return within reach.
    """
    from scipy.spatial import cKDTree  # a judge of flights, not part of planning: harp plan never loads it

    tree = cKDTree(points[:, :2])
    worst = math.inf
    for segment in route.segments:
        if segment.mode != "air":
            continue
        a, b = segment.points[:-1], segment.points[1:]
        fractions = np.linspace(0.0, 1.0, samples_per_step + 1)
        samples = (a[None, :, :] + (b - a)[None, :, :] * fractions[:, None, None]).reshape(-1, 3)
        if samples.size == 0:
            samples = segment.points
        for q, near in zip(samples, tree.query_ball_point(samples[:, :2], reach_m), strict=True):
            if near:
                worst = min(worst, float(q[2] - points[near, 2].max()))
    return worst
