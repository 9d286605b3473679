"""Flight clearance over tall things, judged on the raw cloud, and what the height profile costs the planner.

For the wall and conifer scenes: the worst margin between every air point of HARP's route (and points
between them) and the highest return within the formation's reach; the same for heights over the ground
model alone (what the planner flew before). Then the plan time on a 1000 x 1000 map with tall blobs, with
the climbs priced against the same plan with the climbs term off (the baseline, in this process).

    .venv/bin/python benchmarks/bench_flight_clearance.py
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from scipy.spatial import cKDTree

from planner.plan import Planner, plan
from planner.synthetic import conifer_band, scene_map, wall_field
from planner.terrain import TerrainMap


def worst_margin(route, points, reach_m):
    tree = cKDTree(points[:, :2])
    worst = np.inf
    for segment in route.segments:
        if segment.mode != "air":
            continue
        a, b = segment.points[:-1], segment.points[1:]
        for f in np.linspace(0.0, 1.0, 5):
            for q in a + (b - a) * f:
                near = tree.query_ball_point(q[:2], reach_m)
                if near:
                    worst = min(worst, q[2] - points[near, 2].max())
    return worst


def big_map(n=1000, res=0.1, seed=0):
    rng = np.random.default_rng(seed)
    z = np.cumsum(rng.normal(0, 0.002, (n, n)), axis=1)
    surface = z.copy()
    for _ in range(60):  # trees and sheds: 3-12 m
        i, j, r = rng.integers(0, n), rng.integers(0, n), rng.integers(5, 30)
        surface[max(0, i - r) : i + r, max(0, j - r) : j + r] += rng.uniform(3, 12)
    obstacle = surface - z > 0.2
    return TerrainMap(
        elevation=z, roughness=np.full((n, n), 0.01), count=np.full((n, n), 5, np.int32),
        observed=np.ones((n, n), bool), obstacle=obstacle, unsafe_landing=obstacle, slope=np.zeros((n, n)),
        resolution=res, origin=(0.0, 0.0), surface=surface,
    )  # fmt: skip


def main() -> None:
    for make in (wall_field, conifer_band):
        scene = make()
        terrain = scene_map(scene)
        result = plan(terrain, scene.goal, scene.starts)
        reach = result.planner.model.flight_reach_m
        margin = worst_margin(result.routes[0], scene.points, reach)
        ground_only = dataclasses.replace(terrain, surface=np.zeros((0, 0)))
        before = worst_margin(plan(ground_only, scene.goal, scene.starts).routes[0], scene.points, reach)
        print(
            f"{scene.name:7s} worst margin over the raw cloud: {margin:6.2f} m (ground-only heights: {before:6.2f} m)"
        )
    terrain = big_map()
    goal = (95.0, 50.0)
    medians = {}
    for label, overrides in (("level (baseline)", {"terms": {"climbs": False}}), ("height profile", None)):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            Planner(terrain, goal, overrides=overrides)
            times.append(time.perf_counter() - t0)
        medians[label] = float(np.median(times))
        print(f"1000 x 1000 plan, {label:16s}: median {medians[label]:.2f} s")
    print(f"  ratio against the baseline: {medians['height profile'] / medians['level (baseline)']:.2f}x")


if __name__ == "__main__":
    main()
