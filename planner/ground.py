"""Ground returns of an unclassified cloud: a simple morphological filter (SMRF, Pingel et al. 2013).

A drone's LiDAR (the scout's Livox Mid-360) classifies nothing: canopy, shrubs and walls come in with the
ground. Without a filter the 10th percentile of a cell under a tree is a branch, not the soil. SMRF, as
PDAL's ``filters.smrf`` implements it:

1. ``ZImin``: the lowest return of each ``cell_m`` cell; empty cells filled from their neighbours.
2. A progressive opening (erosion, then dilation) of ``ZImin`` with windows growing from 1 cell to
   ``window_m``: a cell that drops by more than ``slope * radius * cell_m`` at a step stands on an object
   (a tree, a car, a building) narrower than that window.
3. The provisional ground ``ZIpro``: ``ZImin`` without the object cells, filled again.
4. A return is ground where it lies within ``threshold_m + scalar * grade`` of ``ZIpro`` (bilinear), the
   grade being ``ZIpro``'s own gradient: on steep ground the band widens, so hillsides are not eaten.

Square windows (separable minimum and maximum filters, cost independent of the window) stand in for
PDAL's disks: an opening leaves a plane unchanged for either, and a square is many times faster. As in
PDAL, ground that rises to the cloud's edge looks like a plateau's rim within one window of that edge, and a
hilltop narrower than the window and higher than ``slope`` allows looks like an object: on steep hills,
raise ``slope`` (0.3-0.5) or scan past the area of interest.
Arrays are ``(rows, cols)``, row ``i`` along y, column ``j`` along x, as in :mod:`planner.grid`.
"""

from __future__ import annotations

from dataclasses import replace

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from planner.cloud_bounds import point_bounds
from planner.errors import InputError
from planner.grid import grid_for_points
from planner.terrain import GroundFilterParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@numba.njit(cache=True, nogil=True)
def _cell_minimum(points: FloatArray, geometry: FloatArray, floor: FloatArray) -> FloatArray:
    """Lowest z of ``points`` ``(N, 3)`` not below ``floor`` (per cell) in each cell of the grid
    ``(ox, oy, cell, rows, cols)``; +inf where none (flat arrays)."""
    ox, oy, cell, rows, cols = geometry
    nr, nc = int(rows), int(cols)
    out = np.full(nr * nc, np.inf)
    for k in range(points.shape[0]):
        j = min(max(int(np.floor((points[k, 0] - ox) / cell)), 0), nc - 1)
        i = min(max(int(np.floor((points[k, 1] - oy) / cell)), 0), nr - 1)
        c = i * nc + j
        if floor[c] <= points[k, 2] < out[c]:
            out[c] = points[k, 2]
    return out


@numba.njit(cache=True, nogil=True)
def _near_surface(points: FloatArray, surface: FloatArray, band: FloatArray, geometry: FloatArray) -> BoolArray:
    """Points ``(N, 3)`` within ``band`` (bilinear) of ``surface`` (bilinear between cell centres)."""
    ox, oy, cell, rows, cols = geometry
    nr, nc = int(rows), int(cols)
    keep = np.zeros(points.shape[0], dtype=np.bool_)
    for k in range(points.shape[0]):
        # continuous cell coordinates, centres at integers
        u = min(max((points[k, 0] - ox) / cell - 0.5, 0.0), nc - 1.0)
        v = min(max((points[k, 1] - oy) / cell - 0.5, 0.0), nr - 1.0)
        j0, i0 = min(int(u), nc - 2) if nc > 1 else 0, min(int(v), nr - 2) if nr > 1 else 0
        j1, i1 = min(j0 + 1, nc - 1), min(i0 + 1, nr - 1)
        fu, fv = u - j0, v - i0
        a, b = surface[i0 * nc + j0], surface[i0 * nc + j1]
        c, d = surface[i1 * nc + j0], surface[i1 * nc + j1]
        h = (a * (1 - fu) + b * fu) * (1 - fv) + (c * (1 - fu) + d * fu) * fv
        g = (band[i0 * nc + j0] * (1 - fu) + band[i0 * nc + j1] * fu) * (1 - fv)
        g += (band[i1 * nc + j0] * (1 - fu) + band[i1 * nc + j1] * fu) * fv
        keep[k] = abs(points[k, 2] - h) <= g
    return keep


def fill_from_neighbours(values: FloatArray, known: BoolArray) -> FloatArray:
    """``values`` with the cells outside ``known`` filled smoothly from the known ones (push-pull pyramid).

    Each level halves the grid with a weighted mean of the known cells; the coarsest level fills every
    cell, and on the way back a cell takes its coarser level's bilinear value. Linear in the cell count.
    """
    if known.all():
        return values.copy()
    if not known.any():
        raise InputError("no cell to fill from")
    return _pull(np.where(known, values, 0.0), known.astype(np.float64))


def _pull(total: FloatArray, weight: FloatArray) -> FloatArray:
    """Weighted mean ``total / weight`` where ``weight > 0``, the coarser level's value elsewhere."""
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / weight
    if (weight > 0).all():  # the coarsest level always ends here: the caller checked some cell is known
        return mean
    rows, cols = total.shape
    pad = ((0, rows % 2), (0, cols % 2))
    t2, w2 = np.pad(total, pad), np.pad(weight, pad)
    coarse_t = t2.reshape(t2.shape[0] // 2, 2, t2.shape[1] // 2, 2).sum(axis=(1, 3))
    coarse_w = w2.reshape(w2.shape[0] // 2, 2, w2.shape[1] // 2, 2).sum(axis=(1, 3))
    coarse = _pull(coarse_t, coarse_w)
    # bilinear upsampling: fine cell centre (i + 0.5) / 2 - 0.5 in coarse cell units
    ci = np.clip((np.arange(rows) + 0.5) / 2.0 - 0.5, 0, coarse.shape[0] - 1)
    cj = np.clip((np.arange(cols) + 0.5) / 2.0 - 0.5, 0, coarse.shape[1] - 1)
    up = ndimage.map_coordinates(coarse, np.meshgrid(ci, cj, indexing="ij"), order=1, mode="nearest")
    return np.where(weight > 0, mean, up)


def _opening_objects(surface: FloatArray, params: GroundFilterParams) -> BoolArray:
    """Cells that a progressive opening lowers by more than ``slope * radius * cell`` at some step."""
    objects = np.zeros(surface.shape, dtype=bool)
    last = surface
    max_radius = max(1, round(params.window_m / params.cell_m))
    for radius in range(1, max_radius + 1):
        size = 2 * radius + 1
        opened = ndimage.maximum_filter(ndimage.minimum_filter(last, size=size, mode="nearest"), size=size)
        objects |= (last - opened) > params.slope * radius * params.cell_m
        last = opened
    return objects


def _minimum_surface(
    points: FloatArray, geometry: FloatArray, shape: tuple[int, int], low_noise_m: float
) -> FloatArray:
    """``ZImin`` (+inf where empty), with low-noise returns (see ``low_noise_m``) left out."""
    zmin = _cell_minimum(points, geometry, np.full(shape[0] * shape[1], -np.inf)).reshape(shape)
    occupied = np.isfinite(zmin)
    ring = np.ones((3, 3), dtype=bool)
    ring[1, 1] = False  # the neighbours alone: a lone noisy cell must not vote for itself
    reference = ndimage.median_filter(fill_from_neighbours(zmin, occupied), footprint=ring, mode="mirror")
    low = occupied & (zmin < reference - low_noise_m)
    if not low.any():
        return zmin
    floor = np.where(low, reference - low_noise_m, -np.inf)
    return _cell_minimum(points, geometry, floor.ravel()).reshape(shape)


def _grade(surface: FloatArray, cell_m: float) -> FloatArray:
    """Gradient magnitude (m/m) of ``surface``; an axis one cell long has no gradient along it."""
    parts = [np.gradient(surface, cell_m, axis=a) for a in (0, 1) if surface.shape[a] > 1]
    return np.hypot(*parts) if len(parts) == 2 else (np.abs(parts[0]) if parts else np.zeros_like(surface))


MAX_SURFACE_CELLS = 4_000_000
"""Largest minimum surface: a wider cloud gets coarser SMRF cells (2 km square at 1 m), so the filter's
cost stays bounded; the points are still classified one by one against it."""


def surface_cell_m(bounds: FloatArray, params: GroundFilterParams) -> float:
    """SMRF cell side (m) for points within ``bounds`` (:func:`~planner.cloud_bounds.point_bounds`): ``params.cell_m``,
    coarser where the cloud is so wide that the minimum surface would exceed :data:`MAX_SURFACE_CELLS`."""
    area = float((bounds[3] - bounds[0] + params.cell_m) * (bounds[4] - bounds[1] + params.cell_m))
    return max(params.cell_m, float(np.sqrt(area / MAX_SURFACE_CELLS)) * 1.01)


def ground_mask(
    points: FloatArray, params: GroundFilterParams | None = None, *, bounds: FloatArray | None = None
) -> BoolArray:
    """Which of ``points`` ``(N, 3)`` (m) are ground returns, ``(N,)``, by SMRF (see the module docstring).

    ``bounds``: the points' :func:`~planner.cloud_bounds.point_bounds`, when the caller has them already.
    """
    params = params or GroundFilterParams()
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise InputError(f"points must be a non-empty (N, 3) array, got shape {points.shape}")
    bounds = point_bounds(points) if bounds is None else bounds
    cell = surface_cell_m(bounds, params)
    if cell > params.cell_m:
        params = replace(params, cell_m=cell, window_m=max(params.window_m, cell))
    grid = grid_for_points(points, params.cell_m, 2 * MAX_SURFACE_CELLS, bounds=bounds)
    geometry = np.array([grid.origin_x, grid.origin_y, grid.resolution, grid.rows, grid.cols], dtype=np.float64)
    zmin = _minimum_surface(points, geometry, grid.shape, params.low_noise_m)
    occupied = np.isfinite(zmin)
    surface = fill_from_neighbours(zmin, occupied)
    objects = _opening_objects(surface, params)
    provisional = fill_from_neighbours(surface, occupied & ~objects) if (occupied & ~objects).any() else surface
    band = params.threshold_m + params.scalar * _grade(provisional, params.cell_m)
    return _near_surface(points, provisional.ravel(), band.ravel(), geometry)
