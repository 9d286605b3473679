"""How much a terrain map can be trusted, in figures and plain warnings; and the resolution a cloud supports.

A scan that is too sparse for its cell size, all canopy, or with no ground at all still gives a map: the
report says why most of it is unobserved or unsafe, and what to change.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from planner.cloud_bounds import point_bounds

RESOLUTION_LADDER_M = (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 2.5, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0)
"""Cell sides an automatic resolution picks from: round numbers that tile a metre or a kilometre."""
SPARSE_RETURNS_PER_CELL = 1.0
"""Median ground returns per cell below which most cells have none and the map asks for coarser cells."""
SCAN_GAP_M = 1.0
"""Gaps between returns up to twice this (m, at least two cells) are inside the scanned area: the spacing of
a sparse scan, not an area the sensor never saw (a lake, the grid's corners)."""
MOSTLY_INTERPOLATED = 0.25
"""Share of the scanned area whose ground is interpolated (sparse ground, a TIN) above which the report
says so: coverage alone would read as ground the scan saw."""
LOW_COVERAGE = 0.8
"""Share of the scanned area with known ground below which the map warns."""


def ground_density_per_m2(ground: NDArray[np.float64], bounds: NDArray[np.float64] | None = None) -> float:
    """Median ground returns per square metre over the blocks of the scanned area that hold any.

    ``ground`` ``(N, 3)`` (m). Blocks are a tenth of the cloud's extent, between 0.5 and 5 m: wide enough that
    a sparse scan's blocks are not mostly empty, narrow enough that the scout's dense near field does not
    stand for the whole.
    """
    if ground.shape[0] == 0:
        return 0.0
    bounds = point_bounds(ground) if bounds is None else bounds
    span = bounds[3:5] - bounds[:2]
    block = float(np.clip(np.sqrt(max(float(np.prod(span)), 1e-6)) / 10.0, 0.5, 5.0))
    cols, rows = (np.floor(span / block).astype(np.int64) + 1).tolist()
    counts = _block_counts(ground, bounds[0], bounds[1], block, int(rows), int(cols))
    return float(np.median(counts[counts > 0])) / block**2


@numba.njit(cache=True, nogil=True)
def _block_counts(
    points: NDArray[np.float64], x0: float, y0: float, block: float, rows: int, cols: int
) -> NDArray[np.int64]:
    counts = np.zeros(rows * cols, dtype=np.int64)
    for k in range(points.shape[0]):
        j = min(int((points[k, 0] - x0) / block), cols - 1)
        i = min(int((points[k, 1] - y0) / block), rows - 1)
        counts[i * cols + j] += 1
    return counts


def auto_resolution(ground: NDArray[np.float64], target_returns_per_cell: float, max_cells: int | None = None) -> float:
    """Finest cell side of :data:`RESOLUTION_LADDER_M` (m) that holds ``target_returns_per_cell`` ground
    returns at the median density of ``ground`` ``(N, 3)``, and keeps the grid within ``max_cells``."""
    if ground.shape[0] == 0:
        return RESOLUTION_LADDER_M[-1]
    bounds = point_bounds(ground)
    density = ground_density_per_m2(ground, bounds)
    wanted = np.sqrt(target_returns_per_cell / density) if density > 0 else RESOLUTION_LADDER_M[-1]
    if max_cells is not None:
        wanted = max(wanted, float(np.sqrt(np.prod(bounds[3:5] - bounds[:2] + 1e-9) / max_cells)) * 1.01)
    return next((r for r in RESOLUTION_LADDER_M if r >= wanted * (1 - 1e-9)), RESOLUTION_LADDER_M[-1])


def scanned_area(scanned: NDArray[np.bool_], resolution_m: float) -> NDArray[np.bool_]:
    """``scanned`` closed (dilated, then eroded) by a square of half-width :data:`SCAN_GAP_M` (m)."""
    size = 2 * max(1, int(np.ceil(SCAN_GAP_M / resolution_m - 1e-9))) + 1
    grown = ndimage.maximum_filter(scanned, size=size, mode="constant", cval=False)
    return ndimage.minimum_filter(grown, size=size, mode="constant", cval=True)


def quality_report(
    count: NDArray[np.int32],
    observed: NDArray[np.bool_],
    inferred: NDArray[np.bool_],
    obstacle: NDArray[np.bool_],
    unsafe_landing: NDArray[np.bool_],
    scanned: NDArray[np.bool_],
    *,
    resolution_m: float,
    ground: dict[str, Any],
    points_used: int,
    suggested_resolution_m: float,
    auto: bool = False,
    interpolated: NDArray[np.bool_] | None = None,
) -> dict[str, Any]:
    """Figures and warnings for a terrain map's layers, all ``(rows, cols)`` (see ``harp map --json``).

    ``scanned``: cells that hold any return; closed over :data:`SCAN_GAP_M`, the area that shares are taken
    over: the grid's empty corners and a lake that returned nothing are not the map's fault. ``ground``: how
    ground was found (``source``, ``ground_points``). ``suggested_resolution_m``: :func:`auto_resolution` of
    the ground returns; ``auto``: the map was built at it. ``interpolated``: the inferred cells whose ground
    comes from the TIN of sparse ground (none if not given).
    """
    area = scanned_area(scanned | observed, resolution_m)
    cells = max(int(area.sum()), 1)
    in_area = count[area]
    median, p5 = (float(np.percentile(in_area, q)) for q in (50, 5)) if in_area.size else (0.0, 0.0)
    report = {
        "returns_per_cell": {"median": median, "p5": p5},
        "coverage": float((observed & area).sum() / cells),
        "measured_fraction": float((observed & ~inferred & area).sum() / cells),
        "inferred_fraction": float((inferred & area).sum() / cells),
        "interpolated_fraction": float((interpolated & area).sum() / cells) if interpolated is not None else 0.0,
        "drivable_fraction": float((observed & ~obstacle & area).sum() / cells),
        "landing_fraction": float((~unsafe_landing & area).sum() / cells),
        "scanned_cells": int(area.sum()),
        "ground_source": ground.get("source", "none"),
        "ground_points": int(ground.get("ground_points", 0)),
        "resolution_auto": auto,
        "suggested_resolution_m": suggested_resolution_m,
    }
    known = int(observed.sum())
    obstacle_share = float(obstacle.sum() / known) if known else 0.0
    report["warnings"] = _warnings(report, resolution_m, points_used, obstacle_share)
    return report


def _warnings(report: dict[str, Any], resolution_m: float, points_used: int, obstacle_share: float) -> list[str]:
    out: list[str] = []
    median = report["returns_per_cell"]["median"]
    suggest = report["suggested_resolution_m"]
    if median < SPARSE_RETURNS_PER_CELL and suggest > resolution_m:
        out.append(
            f"{median:.1f} ground returns per cell at {resolution_m:g} m: use --resolution {suggest:g} or "
            "coarser (or --resolution auto)"
        )
    if report["ground_source"] == "none":
        out.append("no ground class and no ground filter: canopy and walls will lift the ground")
    if points_used and report["ground_points"] < 0.1 * points_used:
        share = report["ground_points"] / points_used
        out.append(
            f"only {share:.1%} of the returns are ground: the cloud is mostly canopy, walls or roofs, so most "
            "of the scanned area has no known ground"
        )
    if report["coverage"] < LOW_COVERAGE:
        out.append(
            f"ground is known on {report['coverage']:.1%} of the scanned area: the rest is unobserved, "
            "no ground travel and no landing there"
        )
    if report["interpolated_fraction"] > MOSTLY_INTERPOLATED:
        out.append(
            f"ground is measured on {report['measured_fraction']:.1%} of the scanned area and interpolated between "
            f"sparse ground returns on {report['interpolated_fraction']:.1%}: drivable with care, no landing or "
            "docking there"
        )
    if obstacle_share > 0.5:
        out.append(f"{obstacle_share:.0%} of the known ground is an obstacle to the assembled vehicle")
    if report["landing_fraction"] == 0.0:
        out.append("no cell is a safe landing or docking site: the team cannot switch between flying and driving")
    return out


def datum_warnings(datum: dict[str, Any] | None) -> list[str]:
    """What the quality report says of a georeferenced file's heights (none for a file without a CRS)."""
    if datum is None:
        return []
    if datum["kind"] == "unknown":
        return [
            "the file's CRS names no vertical datum: heights are taken as they come, and altitudes sent to "
            "vehicles (AMSL) are only as right as they are"
        ]
    if datum["kind"] == "ellipsoidal":
        return [
            f"heights are above the {datum['name']} ellipsoid, not mean sea level: AMSL altitudes sent to "
            "vehicles differ from them by the geoid's height here, tens of metres in most places"
        ]
    if datum["to_ellipsoid"]:
        return [
            f"heights are {datum['name']}; the datum grid that ties them to the ellipsoid is not installed "
            f"({datum['to_ellipsoid']}), so they are kept as mean-sea-level heights, within a metre or so"
        ]
    return []
