"""Where a module can land on a flat field as a scout's LiDAR samples it.

A flat 20 x 20 m field at 400 returns/m² (Poisson: positions uniform, 1 cm of noise), mapped at 0.1 m, has
about one cell in fifty without a return (at 200 returns/m², one in eight). For each cloud (and at 100
returns/m² mapped at 0.2 m): the share of the 1 x 1 m footprints on the map that lie wholly on landable
ground with today's rules (gaps a well-covered window of returns vouches for are landable:
:mod:`planner.landing`) against measured cells only (``max_landing_hole_m2 = 0``, the baseline, in the same
process); and whether the aerial-only platform, which must land at the goal, reaches a goal in the middle.

    .venv/bin/python benchmarks/bench_landing_on_sparse_ground.py
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from planner.errors import InputError
from planner.plan import Planner
from planner.rasterize import build_terrain_map
from planner.terrain import TerrainParams


def flat_field(density_per_m2: float = 400.0, side_m: float = 20.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = rng.poisson(density_per_m2 * side_m * side_m)
    xy = rng.uniform(0.0, side_m, (n, 2))
    return np.column_stack([xy, rng.normal(0.0, 0.01, n)])


def landable_share(terrain, footprint_m: float = 1.0) -> float:
    """Share of the footprints wholly on the map (a ``footprint_m`` square centred on a cell, off no edge)
    that lie all on landable ground. A footprint over the map's edge is off the field: counting it, as this
    benchmark did first, charged the scan's border (a tenth of a 20 m field) to the landing rules."""
    k = max(1, round(footprint_m / terrain.resolution))
    ok = (terrain.observed & ~terrain.unsafe_landing).astype(np.float64)
    whole = ndimage.uniform_filter(ok, size=k, mode="constant") > 1 - 1e-9
    h = k // 2
    rows, cols = terrain.shape
    return float(whole[h : rows - (k - 1 - h), h : cols - (k - 1 - h)].mean())


def aerial_reaches(terrain) -> str:
    rows, cols = terrain.shape
    ox, oy = terrain.origin
    goal = (ox + cols * terrain.resolution / 2, oy + rows * terrain.resolution / 2)
    try:
        planner = Planner(terrain, goal, platform="aerial")
    except InputError as exc:
        return f"refused ({exc})"
    start = (ox + 0.1 * cols * terrain.resolution, oy + 0.1 * rows * terrain.resolution)  # in from a corner
    try:
        route = planner.route(start)
    except InputError as exc:
        return f"refused ({exc})"
    return f"{route.team_energy_wh:.2f} Wh" if route.feasible else f"infeasible ({route.reason})"


def compare(name: str, xyz: np.ndarray, params: TerrainParams, classes: np.ndarray | None = None) -> None:
    baseline = dataclasses.replace(params, max_landing_hole_m2=0.0)
    now, before = build_terrain_map(xyz, params, classes=classes), build_terrain_map(xyz, baseline, classes=classes)
    empty = float((now.count == 0).mean())
    print(
        f"{name}: {now.shape[0]} x {now.shape[1]} cells of {now.resolution:g} m, {100 * empty:.1f} % without a "
        f"ground return; 1 m footprints landable {100 * landable_share(now):.1f} % (measured cells only: "
        f"{100 * landable_share(before):.1f} %); aerial-only to the middle: {aerial_reaches(now)} "
        f"(measured only: {aerial_reaches(before)})"
    )


def main() -> None:
    compare("flat field, 400 returns/m²", flat_field(), TerrainParams(resolution_m=0.1, ground_filter=False))
    compare("flat field, 200 returns/m²", flat_field(200.0), TerrainParams(resolution_m=0.1, ground_filter=False))
    compare("flat field, 100 returns/m²", flat_field(100.0), TerrainParams(resolution_m=0.2, ground_filter=False))


if __name__ == "__main__":
    main()
