"""The ground under a landing footprint, fitted from all its returns: a plane, the spread about it, coverage.

A scan samples the ground at random (Poisson): a flat field at 400 returns/m² mapped at 0.1 m leaves about one
cell in fifty without a return, at 200 returns/m² one in seven. One cell alone cannot say whether a module may
come down on it, but the returns around it can: where a window the size of a footprint is well covered and its
returns lie close to one gentle plane, a few empty cells in it hide nothing a module would notice. A real hazard
shows in the window: a stone or a ditch as returns off the plane (and as steps, which the caller judges per
cell), a slope as the plane's tilt, water or a large shadow as cells without returns.

Each window is a ``k x k`` square of cells centred on a cell (``k`` odd). Returns count at their cell's centre;
on a plane of slope ``s`` that adds ``s * resolution / sqrt(12)`` to the spread (5 mm at 10° and 0.1 m).
The least-squares plane and its residual come from the returns' moments summed over the window, only for
the cells that need it (those that cannot judge themselves): ``O(k²)`` each, a compiled loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

FloatArray = NDArray[np.float64]

IQR_PER_SIGMA = 1.3490
"""Interquartile range of a normal spread per standard deviation: a window's RMS residual is judged against
the same roughness limit (an IQR) as a cell's own returns."""


@dataclass(frozen=True)
class WindowFit:
    """Per cell, the plane fitted to the ground returns of the window centred on it (``(rows, cols)`` arrays,
    NaN where no fit was asked for).

    ``coverage``: share (0..1) of the window's cells on the map that hold a return.
    ``rms_m``: root-mean-square residual (m) of the window's returns about the plane; NaN where the plane is
    not determined (fewer than three cells with returns, or all of them on one line).
    ``slope_deg``: the plane's tilt (deg); NaN where ``rms_m`` is.
    """

    coverage: FloatArray
    rms_m: FloatArray
    slope_deg: FloatArray
    window_cells: int


def window_cells(window_m: float, resolution_m: float) -> int:
    """Side (cells) of the window: ``window_m`` in cells, rounded, made odd by one more (the window is centred
    on a cell), and at least 3 so a plane can be fitted."""
    cells = round(window_m / resolution_m)
    return max(3, cells if cells % 2 else cells + 1)


def fit_windows(
    count: NDArray[np.integer],
    sum_z: FloatArray,
    sum_zz: FloatArray,
    resolution_m: float,
    window_m: float,
    where: NDArray[np.bool_] | None = None,
) -> WindowFit:
    """The plane through the returns of the window of side ``window_m`` (m, :func:`window_cells`) centred on
    each cell of ``where`` (default: every cell); the other cells' fit is NaN.

    ``count``: returns per cell; ``sum_z``, ``sum_zz`` (m, m²): per cell, the sum of the returns' heights and of
    their squares, each height taken from one reference common to the whole grid (a cell without returns
    holds 0). Heights near the reference keep the sums exact: the caller subtracts e.g. the lowest return.
    """
    k = window_cells(window_m, resolution_m)
    wanted = np.ones(count.shape, dtype=bool) if where is None else where
    ci, cj = np.nonzero(wanted)
    coverage, rms, slope = (np.full(count.shape, np.nan) for _ in range(3))
    fitted = _fit_at(
        np.ascontiguousarray(count, dtype=np.int64),
        np.ascontiguousarray(sum_z, dtype=np.float64),
        np.ascontiguousarray(sum_zz, dtype=np.float64),
        ci.astype(np.int64),
        cj.astype(np.int64),
        k // 2,
        float(resolution_m),
    )
    coverage[ci, cj], rms[ci, cj], slope[ci, cj] = fitted
    return WindowFit(coverage=coverage, rms_m=rms, slope_deg=slope, window_cells=k)


@numba.njit(cache=True, nogil=True)
def _fit_at(
    count: NDArray[np.int64],
    sum_z: FloatArray,
    sum_zz: FloatArray,
    cells_i: NDArray[np.int64],
    cells_j: NDArray[np.int64],
    half: int,
    res: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Coverage, RMS residual (m) and tilt (deg) of the least-squares plane of each window centred on
    ``(cells_i[q], cells_j[q])``, offsets in metres from the centre (x along columns, y along rows)."""
    rows, cols = count.shape
    coverage = np.full(cells_i.size, np.nan)
    rms = np.full(cells_i.size, np.nan)
    slope = np.full(cells_i.size, np.nan)
    for q in range(cells_i.size):
        c_i, c_j = cells_i[q], cells_j[q]
        n = sx = sy = sxx = syy = sxy = sz = sxz = syz = szz = 0.0
        covered = on_map = 0
        for i in range(max(0, c_i - half), min(rows, c_i + half + 1)):
            y = (i - c_i) * res
            for j in range(max(0, c_j - half), min(cols, c_j + half + 1)):
                on_map += 1  # a window over the map's edge is judged on what it holds
                m = count[i, j]
                if m == 0:
                    continue
                covered += 1
                x = (j - c_j) * res
                z = sum_z[i, j]
                n += m
                sx += m * x
                sy += m * y
                sxx += m * x * x
                syy += m * y * y
                sxy += m * x * y
                sz += z
                sxz += x * z
                syz += y * z
                szz += sum_zz[i, j]
        coverage[q] = covered / on_map
        if n == 0:
            continue
        mx, my, mz = sx / n, sy / n, sz / n
        cxx, cyy, cxy = sxx / n - mx * mx, syy / n - my * my, sxy / n - mx * my
        cxz, cyz, czz = sxz / n - mx * mz, syz / n - my * mz, szz / n - mz * mz
        det = cxx * cyy - cxy * cxy
        if det <= 1e-6 * res**4:  # returns on one line (or one cell): no plane
            continue
        gx = (cxz * cyy - cyz * cxy) / det
        gy = (cyz * cxx - cxz * cxy) / det
        residual = czz - gx * cxz - gy * cyz
        rms[q] = np.sqrt(max(residual, 0.0))  # rounding may leave a perfect plane a hair below zero
        slope[q] = np.degrees(np.arctan(np.hypot(gx, gy)))
    return coverage, rms, slope


def vouched_landing(
    fit: WindowFit,
    obstacle: NDArray[np.bool_],
    *,
    min_coverage: float,
    max_roughness_m: float,
    max_slope_deg: float,
) -> NDArray[np.bool_]:
    """``(rows, cols)``: cells whose window says the ground there is fit to land on, though the cell itself
    cannot (no return, or too few for its own roughness): well covered, its returns within the roughness
    limit of one plane no steeper than ``max_slope_deg``, and no obstacle anywhere in it."""
    near_obstacle = ndimage.maximum_filter(obstacle, size=fit.window_cells, mode="constant", cval=False)
    with np.errstate(invalid="ignore"):
        return (
            (fit.coverage >= min_coverage)
            & (fit.rms_m * IQR_PER_SIGMA <= max_roughness_m)
            & (fit.slope_deg <= max_slope_deg)
            & ~near_obstacle
        )
