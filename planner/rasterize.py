"""Rasterize a point cloud into the planner's :class:`~planner.terrain.TerrainMap` (layers defined there).

Ground returns are the cloud's class 2 where it has one, else those the SMRF filter (:mod:`planner.ground`)
picks; every return still counts in the vehicle's body band. The per-cell statistics come from one sort of
packed keys (:class:`SortedReturns`); classification, hole filling and the quality report follow.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import QhullError

from planner.cloud_bounds import point_bounds
from planner.errors import InputError
from planner.grid import Grid, grid_for_points
from planner.ground import ground_mask, surface_cell_m
from planner.landing import fit_windows, vouched_landing
from planner.map_quality import auto_resolution, datum_warnings, quality_report
from planner.terrain import (
    ROUGHNESS_MIN_RETURNS,
    BoolArray,
    FloatArray,
    Progress,
    TerrainMap,
    TerrainParams,
)


@dataclass
class CellStats:
    """Per-cell statistics of the returns, before smoothing and classification (``(rows, cols)`` arrays).

    Quantiles are NaN where a cell has fewer than the ``min_returns`` they were computed with.
    """

    grid: Grid
    count: NDArray[np.int32]
    q10: FloatArray
    q25: FloatArray
    q75: FloatArray
    sum_z: FloatArray
    """Per cell, the sum of the returns' heights above the lowest return of the grid (m)."""
    sum_zz: FloatArray
    """Per cell, the sum of their squares (m²): with ``sum_z``, a plane fits a window's returns."""


@numba.njit(cache=True, nogil=True)
def _pack_keys(
    points: FloatArray, grid_geometry: FloatArray, z_min: float, quantum: float, z_bits: int
) -> NDArray[np.int64]:
    """``(cell << z_bits) | quantized height`` of every point ``(N, 3)``, in one pass (cells as
    :meth:`Grid.cell_of`)."""
    ox, oy, res, rows, cols = grid_geometry
    z_max_q = (1 << z_bits) - 1
    keys = np.empty(points.shape[0], dtype=np.int64)
    for k in range(points.shape[0]):
        j = min(max(int(np.floor((points[k, 0] - ox) / res)), 0), int(cols) - 1)  # far-edge points: last cell
        i = min(max(int(np.floor((points[k, 1] - oy) / res)), 0), int(rows) - 1)
        zq = min(int(np.rint((points[k, 2] - z_min) / quantum)), z_max_q)
        keys[k] = ((i * int(cols) + j) << z_bits) | zq
    return keys


@numba.njit(cache=True, nogil=True)
def _unpack_keys(
    keys: NDArray[np.int64], z_bits: int, z_min: float, quantum: float, n_cells: int
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Heights of sorted keys and the number of returns per cell."""
    mask = (1 << z_bits) - 1
    z = np.empty(keys.size, dtype=np.float64)
    count = np.zeros(n_cells, dtype=np.int64)
    for k in range(keys.size):
        z[k] = (keys[k] & mask) * quantum + z_min
        count[keys[k] >> z_bits] += 1
    return z, count


@numba.njit(cache=True, nogil=True)
def _count_between(
    z: FloatArray, start: NDArray[np.int64], count: NDArray[np.int64], low: FloatArray, high: FloatArray
) -> NDArray[np.int32]:
    out = np.zeros(count.size, dtype=np.int32)
    for c in range(count.size):
        lo, hi = low[c], high[c]
        if not (lo <= hi):  # NaN bounds, or an empty band
            continue
        n = 0
        for k in range(start[c], start[c] + count[c]):
            if lo < z[k] <= hi:
                n += 1
        out[c] = n
    return out


@numba.njit(cache=True, nogil=True)
def _height_sums(
    z: FloatArray, start: NDArray[np.int64], count: NDArray[np.int64], z_ref: float
) -> tuple[FloatArray, FloatArray]:
    total = np.zeros(count.size, dtype=np.float64)
    squares = np.zeros(count.size, dtype=np.float64)
    for c in range(count.size):
        for k in range(start[c], start[c] + count[c]):
            dz = z[k] - z_ref
            total[c] += dz
            squares[c] += dz * dz
    return total, squares


class SortedReturns:
    """The returns grouped by cell: the heights of every cell's returns, sorted, cell after cell.

    Sorting uses a single ``np.sort`` of int64 keys that pack the cell index with the height quantized to
    ``z_range / 2**z_bits`` (sub-micrometre for any real cloud): several times faster than an argsort. The
    packing and unpacking are compiled loops (numba) so no full-size temporary array is made twice.
    """

    def __init__(self, points: FloatArray, grid: Grid, *, bounds: FloatArray | None = None) -> None:
        """``bounds``: the points' :func:`~planner.cloud_bounds.point_bounds`, when the caller has them already."""
        self.grid = grid
        n_cells = grid.rows * grid.cols
        z_bits = 63 - max(1, int(n_cells - 1).bit_length())
        if points.shape[0] == 0:
            points = np.zeros((0, 3))
            z_min = z_range = 0.0
        else:
            bounds = point_bounds(points) if bounds is None else bounds
            z_min, z_range = float(bounds[2]), float(bounds[5] - bounds[2])
        quantum = max(z_range / float(2**z_bits - 1), 1e-300) if z_range > 0 else 1.0
        geometry = np.array([grid.origin_x, grid.origin_y, grid.resolution, grid.rows, grid.cols], dtype=np.float64)
        key = _pack_keys(points, geometry, z_min, quantum, z_bits)
        key.sort()
        self.z, self.count = _unpack_keys(key, z_bits, z_min, quantum, n_cells)
        del key
        self.start = np.cumsum(self.count) - self.count

    def quantile(self, q: float, min_returns: int = 1) -> FloatArray:
        """Linear-interpolation quantile ``q`` of the heights of each cell, ``(rows, cols)``."""
        has = self.count >= max(1, min_returns)
        s, n = self.start[has], self.count[has]
        pos = q * (n - 1).astype(np.float64)
        lo = np.floor(pos).astype(np.int64)
        frac = pos - lo
        hi = np.minimum(lo + 1, n - 1)
        flat = np.full(self.count.size, np.nan)
        flat[has] = self.z[s + lo] * (1.0 - frac) + self.z[s + hi] * frac
        return flat.reshape(self.grid.shape)

    def count_between(self, low_m: FloatArray, high_m: FloatArray) -> NDArray[np.int32]:
        """Per cell, the returns with height in ``(low, high]`` of that cell (NaN bounds count none)."""
        low = np.ascontiguousarray(low_m, dtype=np.float64).ravel()
        high = np.ascontiguousarray(high_m, dtype=np.float64).ravel()
        return _count_between(self.z, self.start, self.count, low, high).reshape(self.grid.shape)

    def top_surface(self, spike_m: float) -> FloatArray:
        """``(rows, cols)`` top of each cell's returns (m), NaN where it has none.

        A cell's highest return counts only when another return of the cell or of its 8 neighbours lies
        within ``spike_m`` below it; else the cell's next highest does (a lone spike is noise: a bird,
        multipath). A cell of one return keeps it when a neighbour's top is that high.
        """
        has = self.count > 0
        last = self.start + self.count - 1
        top = np.full(self.count.size, np.nan)
        top[has] = self.z[last[has]]
        second = np.full(self.count.size, np.nan)
        two = self.count > 1
        second[two] = self.z[last[two] - 1]
        shape = self.grid.shape
        top2, second2 = top.reshape(shape), second.reshape(shape)
        # the highest other return around each cell: its own second, or a neighbour's top
        neighbours = _neighbour_max_excluding_self(np.nan_to_num(top2, nan=-np.inf))
        support = np.fmax(np.nan_to_num(second2, nan=-np.inf), neighbours)
        with np.errstate(invalid="ignore"):
            spike = top2 - support > spike_m
        return np.where(spike, second2, top2)

    def hide_the_ground(self, high_m: FloatArray, depth_m: float) -> BoolArray:
        """``(rows, cols)``: cells whose returns say their ground must not be guessed. Either a return lies at
        or below ``high_m`` (per cell, m: the top of the vehicle's body band over the guessed ground), an
        object, a ditch or ground the filter left out; or the returns above it all lie within ``depth_m`` of
        the cell's top, one thin layer as a roof or a wall's top gives from above, where a crown the pulses
        went through leaves returns down its depth. Cells without returns, or with NaN ``high_m``: False."""
        high = np.ascontiguousarray(high_m, dtype=np.float64).ravel()
        judged = np.isfinite(high) & (self.count > 0)
        out = np.zeros(self.count.size, dtype=bool)
        start, count = self.start[judged], self.count[judged]
        lowest, top = self.z[start], self.z[start + count - 1]
        out[judged] = (lowest <= high[judged]) | (top - lowest <= depth_m)
        return out.reshape(self.grid.shape)

    def height_sums(self, z_ref_m: float) -> tuple[FloatArray, FloatArray]:
        """``(rows, cols)`` sums of each cell's heights above ``z_ref_m`` (m) and of their squares (m²)."""
        total, squares = _height_sums(self.z, self.start, self.count, z_ref_m)
        return total.reshape(self.grid.shape), squares.reshape(self.grid.shape)

    def statistics(self, min_returns: int = 1) -> CellStats:
        """The 10th percentile where a cell has ``min_returns``; the quartiles where it has enough for an IQR."""
        quartile_returns = max(min_returns, ROUGHNESS_MIN_RETURNS)
        sum_z, sum_zz = self.height_sums(float(self.z.min()) if self.z.size else 0.0)
        return CellStats(
            grid=self.grid,
            count=self.count.astype(np.int32).reshape(self.grid.shape),
            q10=self.quantile(0.10, min_returns),
            q25=self.quantile(0.25, quartile_returns),
            q75=self.quantile(0.75, quartile_returns),
            sum_z=sum_z,
            sum_zz=sum_zz,
        )


def _neighbour_max_excluding_self(values: FloatArray) -> FloatArray:
    """Max of the 8 neighbours of each cell (``-inf`` off the grid), the cell itself left out."""
    footprint = np.ones((3, 3), dtype=bool)
    footprint[1, 1] = False
    return ndimage.maximum_filter(values, footprint=footprint, mode="constant", cval=-np.inf)


def cell_statistics(points: FloatArray, *, grid: Grid, min_returns: int = 1) -> CellStats:
    """Per-cell return count and 10th, 25th and 75th height percentiles of ``points`` ``(N, 3)`` (m)."""
    return SortedReturns(points, grid).statistics(min_returns)


def smooth_observed(values: FloatArray, observed: BoolArray, radius_cells: int) -> FloatArray:
    """Mean of ``values`` over the observed cells of each ``(2k+1)^2`` window; NaN where unobserved."""
    if radius_cells == 0:
        return np.where(observed, values, np.nan)
    size = 2 * radius_cells + 1
    filled = np.where(observed, values, 0.0)
    weight = observed.astype(np.float64)
    total = ndimage.uniform_filter(filled, size=size, mode="constant", cval=0.0)
    norm = ndimage.uniform_filter(weight, size=size, mode="constant", cval=0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = total / norm
    return np.where(observed, out, np.nan)


def slope_degrees(elevation: FloatArray, resolution_m: float) -> FloatArray:
    """Gradient magnitude (deg) of ``elevation`` (m, NaN = unobserved).

    Central differences where both neighbours along an axis are observed, one-sided where only one is,
    zero along an axis with neither.
    """
    obs = np.isfinite(elevation)

    def axis_gradient(axis: int) -> FloatArray:
        h = np.moveaxis(elevation, axis, 0)
        o = np.moveaxis(obs, axis, 0)
        fwd = np.full_like(h, np.nan)
        bwd = np.full_like(h, np.nan)
        fwd[:-1] = h[1:] - h[:-1]
        bwd[1:] = h[1:] - h[:-1]
        has_f = np.zeros_like(o)
        has_b = np.zeros_like(o)
        has_f[:-1] = o[1:]
        has_b[1:] = o[:-1]
        g = np.where(has_f & has_b, 0.5 * (fwd + bwd), np.where(has_f, fwd, np.where(has_b, bwd, 0.0)))
        return np.moveaxis(g / resolution_m, 0, axis)

    gy, gx = axis_gradient(0), axis_gradient(1)
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    return np.where(obs, slope, np.nan)


def step_obstacle(ground_m: FloatArray, resolution_m: float, max_step_m: float, max_slope_deg: float) -> BoolArray:
    """Cells with an undrivable rise to an observed 8-neighbour (``ground_m`` NaN = unobserved).

    A rise between neighbouring cell centres ``d`` apart is drivable if it is at most a climbable step plus a
    drivable grade over ``d``: ``|dh| <= max_step_m + d * tan(max_slope_deg)``. Both cells of a step are
    marked: the vehicle can neither climb nor descend it.
    """
    rows, cols = ground_m.shape
    padded = np.pad(ground_m, 1, constant_values=np.nan)
    grade = np.tan(np.radians(max_slope_deg))
    blocked = np.zeros(ground_m.shape, dtype=bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == 0 and dj == 0:
                continue
            neighbour = padded[1 + di : 1 + di + rows, 1 + dj : 1 + dj + cols]
            limit = max_step_m + np.hypot(di, dj) * resolution_m * grade
            with np.errstate(invalid="ignore"):
                blocked |= np.abs(ground_m - neighbour) > limit  # NaN compares False
    return blocked


@dataclass
class GroundSurface:
    """Observed and inferred masks, raw (10th-percentile, holes filled) and smoothed ground (m), slope (deg);
    ``interpolated``: the inferred cells whose ground comes from the TIN, not from a small hole's rim."""

    observed: BoolArray
    inferred: BoolArray
    ground: FloatArray
    elevation: FloatArray
    slope: FloatArray
    interpolated: BoolArray


def fill_small_holes(
    ground_m: FloatArray, measured: BoolArray, *, max_cells: int, planarity_m: float
) -> tuple[FloatArray, BoolArray]:
    """Fill the small holes of ``ground_m`` from the plane through their rims; return it and the filled mask.

    A hole is an 8-connected group of cells outside ``measured``, of at most ``max_cells`` cells, that does
    not touch the grid's edge (so observed ground encloses it). It is filled where its rim (the measured
    cells 8-adjacent to it) lies within ``planarity_m`` of the least-squares plane through the rim.
    """
    filled = ground_m.copy()
    inferred = np.zeros(measured.shape, dtype=bool)
    if max_cells < 1 or measured.all() or not measured.any():
        return filled, inferred
    labels, n = ndimage.label(~measured, structure=np.ones((3, 3)))
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    small = sizes <= max_cells
    small[0] = False
    small[np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))] = False
    if not small.any():
        return filled, inferred
    hole_label = np.where(small[labels], labels, 0)
    rim_label = np.where(measured, ndimage.maximum_filter(hole_label, size=3, mode="constant"), 0)
    rim = np.flatnonzero(rim_label)
    lab = rim_label.ravel()[rim]
    i, j = np.divmod(rim, measured.shape[1])
    z = ground_m.ravel()[rim]
    plane = _rim_planes(lab, i.astype(np.float64), j.astype(np.float64), z, n + 1)
    residual = np.nan_to_num(np.abs(z - (plane[lab, 0] + plane[lab, 1] * i + plane[lab, 2] * j)), nan=np.inf)
    worst = np.zeros(n + 1)
    np.maximum.at(worst, lab, residual)
    rim_cells = np.bincount(lab, minlength=n + 1)
    accept = small & (rim_cells >= 3) & (worst <= planarity_m) & np.isfinite(plane).all(axis=1)
    hole = accept[labels] & (labels > 0)
    hi, hj = np.nonzero(hole)
    hl = labels[hi, hj]
    filled[hi, hj] = plane[hl, 0] + plane[hl, 1] * hi + plane[hl, 2] * hj
    inferred[hi, hj] = True
    return filled, inferred


def _rim_planes(label: NDArray[np.int64], i: FloatArray, j: FloatArray, z: FloatArray, n: int) -> FloatArray:
    """Per label, ``(a, b, c)`` of the least-squares plane ``z = a + b i + c j`` through its cells ``(n, 3)``.

    Coordinates are taken relative to each label's centroid so the normal equations stay well conditioned;
    a rim on one line (degenerate) gets NaN.
    """
    w = np.bincount(label, minlength=n).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        ci, cj, cz = (np.bincount(label, v, minlength=n) / w for v in (i, j, z))
    di, dj, dz = i - ci[label], j - cj[label], z - cz[label]
    sii, sjj, sij = (np.bincount(label, v, minlength=n) for v in (di * di, dj * dj, di * dj))
    siz, sjz = (np.bincount(label, v, minlength=n) for v in (di * dz, dj * dz))
    det = sii * sjj - sij * sij
    with np.errstate(invalid="ignore", divide="ignore"):
        b = np.where(det > 1e-9, (siz * sjj - sjz * sij) / det, np.nan)
        c = np.where(det > 1e-9, (sjz * sii - siz * sij) / det, np.nan)
    return np.column_stack([cz - b * ci - c * cj, b, c])


GAP_SPACINGS = 3.0
"""The widest gap interpolated, in spacings of the ground returns around it (the cell side over the square
root of the measured share of cells nearby): ground under canopy, sampled a few metres apart, is filled up
to ``max_ground_gap_m``; on a dense scan only gaps a few cells wide are, never an object's shadow."""


def interpolate_sparse_ground(
    ground_m: FloatArray, known: BoolArray, measured: BoolArray, *, max_gap_cells: float
) -> tuple[FloatArray, BoolArray]:
    """Ground for the cells outside ``known`` that lie within ``max_gap_cells`` (centre to centre) of a
    ``measured`` cell, and within :data:`GAP_SPACINGS` of the local ground spacing: linear interpolation on
    the Delaunay triangulation (a TIN) of the measured cells next to them, ``ground_m`` at their centres.
    Returns the ground with them filled, and their mask. Cells outside the triangulation's hull stay as they
    were, and so does everything when fewer than three measured cells, or only collinear ones, surround
    them."""
    filled = ground_m.copy()
    interpolated = np.zeros(known.shape, dtype=bool)
    if max_gap_cells <= 0 or known.all() or not measured.any():
        return filled, interpolated
    # a gap much wider than the ground returns' own spacing around it is a shadow (behind a wall, under a
    # vehicle) on a dense scan, not the sparse sampling of ground under canopy: it is left unobserved
    window = int(2 * np.ceil(max_gap_cells) + 1)
    share = ndimage.uniform_filter(measured.astype(np.float64), size=window)
    spacing_cells = 1.0 / np.sqrt(np.maximum(share, 1e-12))
    reach = np.minimum(max_gap_cells, np.maximum(GAP_SPACINGS * spacing_cells, np.sqrt(2.0))) + 1e-9
    wanted = ~known & (ndimage.distance_transform_edt(~measured) <= reach)
    if not wanted.any():
        return filled, interpolated
    # the triangles over a gap stand on its rim: the measured cells next to the wanted ones (a dense map's
    # inner cells would only make the triangulation slow)
    sources = measured & ndimage.binary_dilation(wanted, np.ones((3, 3), dtype=bool))
    source_ij = np.argwhere(sources).astype(np.float64)
    wanted_ij = np.argwhere(wanted)
    if len(source_ij) < 3:
        return filled, interpolated
    try:
        tin = LinearNDInterpolator(source_ij, ground_m[sources])
    except QhullError:  # all on one line: no triangle to interpolate in
        return filled, interpolated
    z = tin(wanted_ij.astype(np.float64))
    hit = wanted_ij[np.isfinite(z)]
    filled[hit[:, 0], hit[:, 1]] = z[np.isfinite(z)]
    interpolated[hit[:, 0], hit[:, 1]] = True
    return filled, interpolated


def ground_surface(stats: CellStats, params: TerrainParams, solid: SortedReturns) -> GroundSurface:
    """The ground: measured cells, small holes filled, sparse ground interpolated, smoothed, its slope.

    ``solid``: every return that may stand on the ground, by cell. Ground is interpolated only under
    returns the vehicle passes beneath that a scan saw through, a crown's
    (:meth:`SortedReturns.hide_the_ground`): not under a wall's top or a roof, not where anything stands in
    the vehicle's way or lies below the guess.
    """
    measured = stats.count >= params.min_returns
    ground = np.where(measured, stats.q10, np.nan)
    res = stats.grid.resolution
    planarity = params.max_step_m + res * np.tan(np.radians(params.max_slope_deg))
    ground, holes = fill_small_holes(ground, measured, max_cells=int(params.max_hole_cells), planarity_m=planarity)
    guess, interpolated = interpolate_sparse_ground(
        ground, measured | holes, measured, max_gap_cells=params.ground_gap_cells(res)
    )
    if interpolated.any():
        high = np.where(interpolated, guess + params.overhead_clearance_m, np.nan)  # only the cells to judge
        interpolated &= ~solid.hide_the_ground(high, params.canopy_depth_m)
    ground = np.where(interpolated, guess, ground)
    inferred = holes | interpolated
    observed = measured | inferred
    radius = params.smoothing_radius_cells(stats.grid.resolution)
    elevation = smooth_observed(ground, observed, radius)
    slope = slope_degrees(elevation, stats.grid.resolution)
    return GroundSurface(observed, inferred, ground, elevation, slope, interpolated)


def holes_at_most(cells: BoolArray, max_cells: float) -> BoolArray:
    """The ``cells`` in 8-connected groups of at most ``max_cells`` cells."""
    if max_cells < 1 or not cells.any():
        return np.zeros_like(cells)
    labels, _ = ndimage.label(cells, structure=np.ones((3, 3)))
    sizes = np.bincount(labels.ravel())
    return cells & (sizes[labels] <= max_cells)


def cell_roughness(stats: CellStats, observed: BoolArray) -> FloatArray:
    """IQR (m) where a cell has its own quartiles, else the largest of its 8 neighbours'; NaN if neither."""
    own = stats.q75 - stats.q25
    known = np.isfinite(own)
    neighbours = ndimage.maximum_filter(np.where(known, own, -np.inf), size=3, mode="constant", cval=-np.inf)
    borrowed = np.where(np.isfinite(neighbours), neighbours, np.nan)
    return np.where(observed, np.where(known, own, borrowed), np.nan)


def classify(
    stats: CellStats,
    params: TerrainParams,
    s: GroundSurface,
    body_returns: NDArray[np.int32] | None = None,
) -> TerrainMap:
    """Classify obstacles and unsafe landing from per-cell statistics and the ground surface ``s``
    (:func:`ground_surface`, which needs the returns standing on the ground to know where not to guess it).

    ``body_returns`` (optional, ``(rows, cols)``) counts each cell's returns in the vehicle's body band.
    """
    observed = s.observed
    roughness = cell_roughness(stats, observed)  # an inferred cell has no quartiles: its rim's roughness
    # Steps use the unsmoothed ground: smoothing would spread a wall over several small steps.
    steps = step_obstacle(s.ground, stats.grid.resolution, params.max_step_m, params.max_slope_deg)
    obstacle = observed & (steps | (s.slope > params.max_slope_deg))
    if body_returns is not None:
        obstacle |= observed & (body_returns >= params.min_obstacle_returns)
    unsafe = obstacle | ~observed | landing_hazards(stats, params, s, roughness, obstacle)
    grid = stats.grid
    return TerrainMap(
        elevation=s.elevation,
        roughness=roughness,
        count=stats.count,
        observed=observed,
        obstacle=obstacle,
        unsafe_landing=unsafe,
        slope=s.slope,
        resolution=grid.resolution,
        origin=grid.origin,
        inferred=s.inferred,
    )


def landing_hazards(
    stats: CellStats, params: TerrainParams, s: GroundSurface, roughness: FloatArray, obstacle: BoolArray
) -> BoolArray:
    """Observed cells a module must not land or dock on, besides obstacles.

    The plane through the returns of the footprint-sized window around each cell (:mod:`planner.landing`)
    judges its tilt (``max_landing_slope_deg``; the cell's own slope where no plane fits) and how far the
    cell's own returns lie off it (``max_landing_step_m``: a stone, a ditch's floor). A cell is too rough by
    its own returns where it has enough for a roughness (its own or its neighbours'). Where it has not (no
    ground return, or too few and no neighbour with quartiles), the window judges: well covered, one gentle
    plane, no obstacle in it. A cell without ground returns must also lie in a gap of at
    most ``max_landing_hole_m2``: a wide gap in a well-covered window is a puddle or a shadow.
    """
    res = stats.grid.resolution
    # the plane of the ground around, obstacles left out: they are no landing site anyway, and a wall's top in
    # a window would tilt its plane and put the open ground beside the wall off it
    ground = ~obstacle
    fit = fit_windows(
        np.where(ground, stats.count, 0),
        np.where(ground, stats.sum_z, 0.0),
        np.where(ground, stats.sum_zz, 0.0),
        res,
        params.landing_window_m,
    )
    # the tilt of the footprint's plane, not of one cell (a cell's slope wanders by degrees with the noise)
    tilt = np.where(np.isfinite(fit.slope_deg), fit.slope_deg, s.slope)
    with np.errstate(invalid="ignore"):
        too_rough = roughness > params.max_landing_roughness_m
        too_steep = tilt > params.max_landing_slope_deg
        off_plane = fit.step_m > params.max_landing_step_m  # a stone, a ditch's floor: under a foot
    judged_by_window = s.inferred | ~np.isfinite(roughness)
    vouched = vouched_landing(
        fit,
        obstacle,
        min_coverage=params.min_landing_coverage,
        max_roughness_m=params.max_landing_roughness_m,
    )
    gap_cells = params.max_landing_hole_m2 / res**2 + 1e-9  # 0.16 m² at 0.1 m: 16 cells
    wide_gap = s.inferred & ~holes_at_most(s.inferred, gap_cells)
    return too_rough | too_steep | off_plane | wide_gap | (judged_by_window & ~vouched)


def body_band(
    ground_m: FloatArray, slope_deg: FloatArray, resolution_m: float, params: TerrainParams
) -> tuple[FloatArray, FloatArray]:
    """Heights ``(low, high]`` (m) per cell between which a return is an object the vehicle would hit.

    ``low`` is the ground clearance above the cell's ground plus the rise of the slope across the cell's
    diagonal, so that sloping ground inside a coarse cell is not taken for an object.
    """
    rise = resolution_m * np.sqrt(2.0) * np.tan(np.radians(np.nan_to_num(slope_deg)))
    return ground_m + params.obstacle_height_m + rise, ground_m + params.overhead_clearance_m


ASPRS_GROUND = 2
ASPRS_WATER = 9
ASPRS_NOISE = (7, 18)
"""Low and high noise."""


@dataclass
class ClassifiedPoints:
    """The returns a map is built from: ``ground`` gives ``h``, ``solid`` may be objects in the body band,
    ``water`` marks water cells (None when unclassified). ``summary["source"]`` says how ground was found:
    ``classes`` (the file's class 2), ``filter`` (SMRF) or ``none`` (every return taken for ground)."""

    ground: FloatArray
    solid: FloatArray
    water: FloatArray | None
    summary: dict[str, Any]


def uses_classes(classes: NDArray[np.integer] | None, params: TerrainParams) -> bool:
    """Whether the cloud's classes pick its ground (:attr:`TerrainParams.use_classes`, and a ground class)."""
    return classes is not None and params.use_classes and bool((classes == ASPRS_GROUND).any())


def split_by_class(
    points: FloatArray,
    classes: NDArray[np.integer] | None,
    params: TerrainParams,
    *,
    bounds: FloatArray | None = None,
) -> ClassifiedPoints:
    """Which returns play which part (see :attr:`TerrainParams.use_classes` and ``ground_filter``).

    ``bounds``: the points' :func:`~planner.cloud_bounds.point_bounds`, when the caller has them already."""
    if classes is not None and classes.shape != (points.shape[0],):
        raise InputError(f"classes must give one code per point: {classes.shape} for {points.shape[0]} points")
    if not uses_classes(classes, params):
        if not params.ground_filter:
            return ClassifiedPoints(points, points, None, {"source": "none", "ground_points": int(points.shape[0])})
        smrf = params.ground_filter_params()
        bounds = point_bounds(points) if bounds is None else bounds
        ground = points[ground_mask(points, smrf, bounds=bounds)]
        summary = {"source": "filter", "ground_points": int(ground.shape[0]), "cell_m": surface_cell_m(bounds, smrf)}
        return ClassifiedPoints(ground, points, None, summary)
    assert classes is not None  # uses_classes
    noise = np.isin(classes, ASPRS_NOISE)
    is_water = classes == ASPRS_WATER
    ground = points[classes == ASPRS_GROUND]
    summary = {
        "source": "classes",
        "ground_points": int(ground.shape[0]),
        "water_points": int(is_water.sum()),
        "noise_points_dropped": int(noise.sum()),
    }
    return ClassifiedPoints(ground, points[~noise & ~is_water], points[is_water], summary)


def water_cells(water: FloatArray | None, ground_count: NDArray[np.int32], grid: Grid, min_returns: int) -> BoolArray:
    """Cells with at least ``min_returns`` water returns and no more ground returns than water returns."""
    if water is None or water.shape[0] == 0:
        return np.zeros(grid.shape, dtype=bool)
    i, j = grid.cell_of(water[:, 0], water[:, 1])
    inside = grid.contains(i, j)
    count = np.bincount(i[inside] * grid.cols + j[inside], minlength=grid.rows * grid.cols).reshape(grid.shape)
    return (count >= min_returns) & (count >= ground_count)


def build_terrain_map(
    points: FloatArray,
    params: TerrainParams | None = None,
    *,
    classes: NDArray[np.integer] | None = None,
    metadata: dict[str, Any] | None = None,
    progress: Progress | None = None,
) -> TerrainMap:
    """Rasterize ``points`` ``(N, 3)`` (m, map frame, finite) into a :class:`TerrainMap`.

    ``classes`` ``(N,)``: the points' ASPRS classification codes, if the cloud has them. The grid is the
    smallest one aligned to multiples of the resolution that covers the points (noise excepted); with
    ``params.resolution_m`` None, the resolution is chosen from the ground returns' density. The map's
    ``metadata["quality"]`` is its quality report (:func:`planner.map_quality.quality_report`): a map too
    sparse, all canopy or without ground still comes out, with warnings that say so.
    ``progress`` is called with a stage name as each stage finishes.
    """
    params = params or TerrainParams()
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be an (N, 3) array, got shape {points.shape}")
    if points.shape[0] == 0:
        raise InputError("the cloud has no points to rasterize")
    if not np.isfinite(points).all():
        raise InputError("points must be finite; drop NaN and infinite returns first")
    bounds = point_bounds(points)
    if not uses_classes(classes, params) and params.resolution_m is not None:
        # every return counts in the extent: too large a grid is said before the ground filter runs (a damaged
        # file's wild coordinates made it allocate 430 MiB first)
        grid_for_points(points, params.resolution_m, params.max_cells, bounds=bounds)
    split = split_by_class(points, None if classes is None else np.asarray(classes), params, bounds=bounds)
    requested = params.resolution_m
    suggested = auto_resolution(split.ground, params.target_returns_per_cell, params.max_cells)
    resolution_m = suggested if requested is None else requested
    params = replace(params, resolution_m=resolution_m)
    extent = points if split.water is None else np.concatenate([split.solid, split.water])
    grid = grid_for_points(extent, resolution_m, params.max_cells, bounds=bounds if extent is points else None)
    del extent
    returns = SortedReturns(split.ground, grid)
    stats = returns.statistics(params.min_returns)
    if split.solid is not split.ground:
        del returns  # one sorted cloud at a time
        solid_bounds = bounds if split.solid is points else None
        returns = SortedReturns(split.solid, grid, bounds=solid_bounds)  # vegetation, buildings: objects
    if progress:
        progress("rasterize")
    surface = ground_surface(stats, params, returns)
    low, high = body_band(surface.ground, surface.slope, grid.resolution, params)
    body = returns.count_between(low, high)
    # below the body band but above a step: nothing the belly hits, but a stone under a foot or a guide (in a
    # classified file a stone is often not ground, and the gap it leaves in the ground looks like bare earth)
    underfoot = returns.count_between(low - params.obstacle_height_m + params.max_step_m, low)
    underfoot_objects = underfoot >= params.min_obstacle_returns
    top = returns.top_surface(params.surface_spike_m)
    overhead = returns.count_between(high, np.full(high.shape, np.inf)) >= params.min_obstacle_returns
    scanned = returns.count > 0
    del returns
    terrain = classify(stats, params, surface, body)
    # the ground model stands on the surface: a cell's top is never below its ground (the 10th percentile
    # of ground returns, smoothed, may lie above a lone low solid return)
    terrain.surface = np.fmax(top, np.where(terrain.observed, terrain.elevation, np.nan))
    # canopy or wires above: the payload cannot come down through them; the surface's top counts one return
    # too (the edge of a crown leaves few), a lone spike excepted
    with np.errstate(invalid="ignore"):
        overhead |= terrain.surface > terrain.elevation + params.overhead_clearance_m
    margin = round(params.overhead_margin_m / grid.resolution)
    if margin > 0 and overhead.any():
        overhead = ndimage.binary_dilation(overhead, np.ones((2 * margin + 1, 2 * margin + 1), bool))
    terrain.unsafe_landing |= overhead | underfoot_objects
    water = water_cells(split.water, stats.count, grid, params.min_returns)
    terrain.obstacle |= water & terrain.observed  # unobserved cells stay apart from obstacles
    terrain.unsafe_landing |= water
    if progress:
        progress("classify")
    ground_summary = {**split.summary, "water_cells": int(water.sum())} if split.water is not None else split.summary
    terrain.metadata = {
        **(metadata or {}),
        "params": params.to_dict(),
        "points_used": int(points.shape[0]),
        "ground": ground_summary,
    }
    terrain.metadata.setdefault("points_in", int(points.shape[0]))
    terrain.metadata["quality"] = quality_report(
        terrain.count,
        terrain.observed,
        terrain.inferred,
        terrain.obstacle,
        terrain.unsafe_landing,
        scanned.reshape(grid.shape),
        resolution_m=grid.resolution,
        ground=ground_summary,
        points_used=int(points.shape[0]),
        suggested_resolution_m=suggested,
        auto=requested is None,
        interpolated=surface.interpolated,
    )
    terrain.metadata["quality"]["warnings"] += datum_warnings(terrain.metadata.get("source_vertical_datum"))
    terrain.metadata["quality"]["tallest_objects"] = terrain.tallest_objects()
    return terrain
