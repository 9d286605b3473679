"""The paper's comparison on the paper's case 1 as a scout's LiDAR samples it densely.

The case-1 world (a plateau behind a 1.5 m cliff, :func:`planner.synthetic.planner_case`) is sampled the way a
dense scan samples ground: returns uniform at random (Poisson), 1.5 cm of height noise, at 400 returns/m²
mapped at 0.1 m and at 100 returns/m² mapped at 0.2 m. Each map is built twice in the same process: with
today's landing rules, and with landing on measured cells only (``max_landing_hole_m2 = 0``: every cell a
scan's random gaps left empty is no landing site, as before the footprint fit). For each it prints the share
of 1 m x 1 m footprints landable, then `harp compare`'s payload energy per platform over the paper's three
starts and goal (the ``paper`` preset, the appendix's terms, and ``default``, ours on top), and whether the
paper's order HARP < monolithic < aerial-only holds.

    .venv/bin/python benchmarks/bench_compare_dense.py
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from scipy import ndimage

from planner.plan import compare_platforms
from planner.rasterize import build_terrain_map
from planner.report import PAPER_CASE_1
from planner.synthetic import planner_case
from planner.terrain import TerrainParams


def dense_scan(density_per_m2: float, seed: int = 0) -> np.ndarray:
    scene = planner_case(1)
    x0, x1, y0, y1 = scene.extent
    rng = np.random.default_rng(seed)
    n = rng.poisson(density_per_m2 * (x1 - x0) * (y1 - y0))
    x, y = rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)
    assert scene.surface is not None
    return np.column_stack([x, y, scene.surface(x, y) + rng.normal(0.0, 0.015, n)])


def landable_share(terrain, side_m: float = 1.0) -> float:
    k = round(side_m / terrain.resolution)
    ok = (terrain.observed & ~terrain.unsafe_landing).astype(np.float64)
    whole = ndimage.uniform_filter(ok, size=k, mode="constant") > 1 - 1e-9
    h = k // 2
    return float(whole[h : -h or None, h : -h or None].mean())


def compare(terrain, preset: str) -> str:
    case = PAPER_CASE_1
    started = time.perf_counter()
    plans = compare_platforms(terrain, case.goal, list(case.starts), overrides={"preset": preset})
    means = {name: p.mean_energy("payload_energy_wh") for name, p in plans.items()}
    feasible = {name: sum(r.feasible for r in p.routes) for name, p in plans.items()}
    shown = ", ".join(
        f"{name} {means[name]:.2f} Wh ({feasible[name]}/3)" if means[name] is not None else f"{name} infeasible"
        for name in ("harp", "monolithic", "aerial", "ground")
    )
    h, m, a = means["harp"], means["monolithic"], means["aerial"]
    order = h is not None and m is not None and a is not None and h < m < a
    return f"{shown}; HARP < monolithic < aerial: {'yes' if order else 'no'} ({time.perf_counter() - started:.1f} s)"


def main() -> None:
    print(f"paper: harp {PAPER_CASE_1.payload_wh['harp']} < monolithic {PAPER_CASE_1.payload_wh['monolithic']} "
          f"< aerial {PAPER_CASE_1.payload_wh['aerial']} Wh; ground infeasible")  # fmt: skip
    for density, res in ((400.0, 0.1), (100.0, 0.2)):
        points = dense_scan(density)
        params = TerrainParams(resolution_m=res, ground_filter=False)
        for label, p in (("footprint fit", params), ("measured cells only", replace(params, max_landing_hole_m2=0.0))):
            terrain = build_terrain_map(points, p)
            empty = float((terrain.count == 0).mean())
            print(
                f"{density:.0f} returns/m² at {res} m, {label}: {empty:.1%} of cells without a return, "
                f"1 m footprints landable {landable_share(terrain):.1%}"
            )
            for preset in ("paper", "default"):
                print(f"  preset {preset}: {compare(terrain, preset)}")


if __name__ == "__main__":
    main()
