"""Re-planning in flight: the route on from the team's state, read from the plan's cost-to-go, against the
search a re-plan would cost without it, on the planner benchmark's N x N map (0.1 m cells, a ravine the
team must fly over).

For N (default 1000): the plan's own search once (lattice and reverse Dijkstra: what a re-plan without the
stored cost-to-go would cost), then re-plans from 200 team states drawn on the map, half assembled on the
ground at a random heading and half in formation flight anywhere (``Planner.route_from``: median, 95th
percentile and worst, in ms, and the ratio to the search); then one re-plan that leaves a failed docking
site out (``Planner.without_dock_sites``: a new search, which the executor runs while the team holds).

Run: ``.venv/bin/python benchmarks/bench_replan.py [--size 1000] [--states 200]``. Not part of the tests.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_planner import bench_map  # noqa: E402

from backend.missions.replan import site_exclusion_radius_m  # noqa: E402
from planner.plan import Planner  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=1000)
    parser.add_argument("--states", type=int, default=200)
    args = parser.parse_args()
    terrain, goal, starts = bench_map(args.size)
    Planner(bench_map(100)[0], bench_map(100)[1])  # compile (numba caches) outside the timings
    t0 = time.perf_counter()
    planner = Planner(terrain, goal)
    search_ms = 1000 * (time.perf_counter() - t0)
    rng = np.random.default_rng(1)
    valid = planner.lattice.ground_valid.any(axis=2)
    ground_cells = np.argwhere(valid)
    x0, x1, y0, y1 = terrain.grid.extent
    times = {"ground": [], "air": []}
    feasible = {"ground": 0, "air": 0}
    for k in range(args.states):
        if k % 2 == 0:
            i, j = ground_cells[rng.integers(len(ground_cells))]
            xy = terrain.grid.cell_centers(int(i), int(j))
            mode, heading = "ground", float(rng.uniform(0, 360))
        else:
            xy = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
            mode, heading = "air", 0.0
        t = time.perf_counter()
        route = planner.route_from((float(xy[0]), float(xy[1])), mode, heading)
        times[mode].append(1000 * (time.perf_counter() - t))
        feasible[mode] += route.feasible
    print(f"map {args.size} x {args.size} at 0.1 m; the plan's search: {search_ms:.0f} ms")
    for mode, ms in times.items():
        a = np.asarray(ms)
        print(
            f"re-plan from {mode:6s} ({len(a)} states, {feasible[mode]} feasible): median {np.median(a):.2f} ms, "
            f"p95 {np.percentile(a, 95):.2f} ms, worst {a.max():.2f} ms; search / median re-plan: "
            f"{search_ms / np.median(a):.0f}x"
        )
    route = planner.route(starts[0])
    dock = next(t for t in route.transitions if t.kind == "dock")
    radius = site_exclusion_radius_m(planner.model.footprint_m, planner.model.lattice.landing_tolerance_m)
    t = time.perf_counter()
    other = planner.without_dock_sites([(dock.x, dock.y)], radius)
    again = other.route_from((dock.x, dock.y), "air")
    exclusion_ms = 1000 * (time.perf_counter() - t)
    new_dock = next((t for t in again.transitions if t.kind == "dock"), None)
    where = f"({new_dock.x:.2f}, {new_dock.y:.2f}) m" if new_dock else "none"
    print(
        f"docking site ({dock.x:.2f}, {dock.y:.2f}) m left out ({radius:.2f} m): new search and route "
        f"{exclusion_ms:.0f} ms ({exclusion_ms / search_ms:.2f}x the plan's search); next site {where}, "
        f"{again.team_energy_wh:.2f} Wh to go"
    )


if __name__ == "__main__":
    main()
