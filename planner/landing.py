"""The ground under a landing footprint, fitted from all its returns: a plane, the spread about it, coverage.

A scan samples the ground at random (Poisson): a flat field at 400 returns/m² mapped at 0.1 m leaves about one
cell in fifty without a return, at 200 returns/m² one in seven. One cell alone cannot say whether a module may
come down on it, but the returns around it can: where a window the size of a footprint is well covered and its
returns lie close to one gentle plane, a few empty cells in it hide nothing a module would notice. A real hazard
shows in the window: a stone or a ditch as returns off the plane (and as steps, which the caller judges per
cell), a slope as the plane's tilt, water or a large shadow as cells without returns.

Each window is a ``k x k`` square of cells centred on a cell (``k`` odd). Returns count at their cell's centre;
on a plane of slope ``s`` that adds ``s * resolution / sqrt(12)`` to the spread (5 mm at 10° and 0.1 m).
The least-squares plane and its residual come from the returns' moments summed over the window (running box
sums: the same few passes over the grid whatever the window's size).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

FloatArray = NDArray[np.float64]

IQR_PER_SIGMA = 1.3490
"""Interquartile range of a normal spread per standard deviation: a window's RMS residual is judged against
the same roughness limit (an IQR) as a cell's own returns."""


@dataclass(frozen=True)
class WindowFit:
    """Per cell, the plane fitted to the ground returns of the window centred on it (``(rows, cols)`` arrays).

    ``coverage``: share (0..1) of the window's cells on the map that hold a return.
    ``rms_m``: root-mean-square residual (m) of the window's returns about the plane; NaN where the plane is
    not determined (fewer than three cells with returns, or all of them on one line).
    ``slope_deg``: the plane's tilt (deg); NaN where ``rms_m`` is.
    ``step_m``: how far the cell's own returns (their mean) lie from the plane, up or down (m): a stone or a
    ditch's floor under a foot, which a 1 m window's spread hardly shows; NaN where the cell has no return or
    no plane fits.
    """

    coverage: FloatArray
    rms_m: FloatArray
    slope_deg: FloatArray
    step_m: FloatArray
    window_cells: int


def window_cells(window_m: float, resolution_m: float) -> int:
    """Side (cells) of the window: ``window_m`` in cells, rounded, made odd by one more (the window is centred
    on a cell), and at least 3 so a plane can be fitted."""
    cells = round(window_m / resolution_m)
    return max(3, cells if cells % 2 else cells + 1)


TILE_CELLS = 512
"""Tiles the fit works in: coordinates and heights taken from each tile's corner keep the moments' sums small
(running sums over a whole site in its own coordinates would cancel away the spread of a 1 m window)."""


def fit_windows(
    count: NDArray[np.integer], sum_z: FloatArray, sum_zz: FloatArray, resolution_m: float, window_m: float
) -> WindowFit:
    """The plane through the returns of the window of side ``window_m`` (m, :func:`window_cells`) centred on
    each cell.

    ``count``: returns per cell; ``sum_z``, ``sum_zz`` (m, m²): per cell, the sum of the returns' heights and of
    their squares, each height taken from one reference common to the whole grid (a cell without returns
    holds 0). Window sums are running box sums: a few passes over the grid, whatever the window's size.
    """
    k = window_cells(window_m, resolution_m)
    h = k // 2
    rows, cols = count.shape
    nan = np.full(count.shape, np.nan)
    out = WindowFit(coverage=nan.copy(), rms_m=nan.copy(), slope_deg=nan.copy(), step_m=nan, window_cells=k)
    for i0 in range(0, rows, TILE_CELLS):
        for j0 in range(0, cols, TILE_CELLS):
            i1, j1 = min(i0 + TILE_CELLS, rows), min(j0 + TILE_CELLS, cols)
            a, b = max(i0 - h, 0), max(j0 - h, 0)  # the tile with the halo its windows reach
            c, d = min(i1 + h, rows), min(j1 + h, cols)
            fit = _fit_tile(count[a:c, b:d], sum_z[a:c, b:d], sum_zz[a:c, b:d], resolution_m, k)
            inner = (slice(i0 - a, i1 - a), slice(j0 - b, j1 - b))
            for name in ("coverage", "rms_m", "slope_deg", "step_m"):
                getattr(out, name)[i0:i1, j0:j1] = getattr(fit, name)[inner]
    return out


def _fit_tile(count: NDArray[np.integer], sum_z: FloatArray, sum_zz: FloatArray, res: float, k: int) -> WindowFit:
    n = count.astype(np.float64)
    has = count > 0
    z_ref = float((sum_z[has] / n[has]).min()) if has.any() else 0.0
    z = sum_z - n * z_ref  # heights from the tile's lowest cell mean
    zz = sum_zz - 2.0 * z_ref * sum_z + n * z_ref * z_ref
    x = np.broadcast_to((np.arange(n.shape[1], dtype=np.float64) * res)[None, :], n.shape)
    y = np.broadcast_to((np.arange(n.shape[0], dtype=np.float64) * res)[:, None], n.shape)
    window = _window_sums(k)
    total = window(n)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx, my, mz = window(n * x) / total, window(n * y) / total, window(z) / total
        cxx = window(n * x * x) / total - mx * mx
        cyy = window(n * y * y) / total - my * my
        cxy = window(n * x * y) / total - mx * my
        cxz = window(z * x) / total - mx * mz
        cyz = window(z * y) / total - my * mz
        czz = window(zz) / total - mz * mz
        det = cxx * cyy - cxy * cxy
        # a plane needs returns spread over both axes: returns on one line (or in one cell) determine none
        determined = det > 1e-6 * res**4
        gx = np.where(determined, (cxz * cyy - cyz * cxy) / det, np.nan)
        gy = np.where(determined, (cyz * cxx - cxz * cxy) / det, np.nan)
        residual = czz - gx * cxz - gy * cyz
        plane = mz + gx * (x - mx) + gy * (y - my)  # the plane's height at the cell's own centre
        step = np.abs(np.where(has, z / n, np.nan) - plane)
    rms = np.sqrt(np.clip(residual, 0.0, None))  # rounding may leave a perfect plane a hair below zero
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    on_map = window(np.ones(n.shape))  # a window over the map's edge is judged on what it holds
    coverage = window(has.astype(np.float64)) / on_map
    return WindowFit(coverage=coverage, rms_m=rms, slope_deg=slope, step_m=step, window_cells=k)


def _window_sums(k: int) -> Callable[[FloatArray], FloatArray]:
    """A function summing an array over the ``k x k`` window centred on each cell (cells off the grid: 0):
    scipy's running box filter, whatever ``k``."""

    def window(values: FloatArray) -> FloatArray:
        return ndimage.uniform_filter(values, size=k, mode="constant", cval=0.0) * float(k * k)

    return window


def vouched_landing(
    fit: WindowFit,
    obstacle: NDArray[np.bool_],
    *,
    min_coverage: float,
    max_roughness_m: float,
) -> NDArray[np.bool_]:
    """``(rows, cols)``: cells whose window says the ground there is fit to land on, though the cell itself
    cannot (no return, or too few for its own roughness): well covered, its returns within the roughness
    limit of one plane (whose tilt every cell is judged by, :func:`planner.rasterize.landing_hazards`), and no
    obstacle anywhere in it."""
    near_obstacle = ndimage.maximum_filter(obstacle, size=fit.window_cells, mode="constant", cval=False)
    with np.errstate(invalid="ignore"):
        return (
            (fit.coverage >= min_coverage)
            & (fit.rms_m * IQR_PER_SIGMA <= max_roughness_m)  # NaN where no plane fits: no
            & ~near_obstacle
        )
