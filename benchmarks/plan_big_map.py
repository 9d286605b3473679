"""One plan on the 1000 x 1000 map of ``bench_flight_clearance.py`` (tall blobs on a wandering ground), as a
whole process: the command to time with ``farm-bench`` against an older checkout of the planner (it runs on
checkouts from before the surface layer too, whose maps have none).

    farm-bench -n 7 --vs "env PYTHONPATH=/path/to/old/checkout .venv/bin/python benchmarks/plan_big_map.py" \\
        -- env PYTHONPATH=. .venv/bin/python benchmarks/plan_big_map.py
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from planner.plan import Planner
from planner.terrain import TerrainMap


def big_map(n: int = 1000, res: float = 0.1) -> TerrainMap:
    """``n x n`` cells of ``res`` m: a wandering ground with 60 blobs 3 to 12 m tall (trees, sheds) on it."""
    rng = np.random.default_rng(0)
    z = np.cumsum(rng.normal(0, 0.002, (n, n)), axis=1)
    surface = z.copy()
    for _ in range(60):  # trees and sheds: 3-12 m
        i, j, r = rng.integers(0, n), rng.integers(0, n), rng.integers(5, 30)
        surface[max(0, i - r) : i + r, max(0, j - r) : j + r] += rng.uniform(3, 12)
    obstacle = surface - z > 0.2
    layers = {
        "elevation": z, "roughness": np.full((n, n), 0.01), "count": np.full((n, n), 5, np.int32),
        "observed": np.ones((n, n), bool), "obstacle": obstacle, "unsafe_landing": obstacle,
        "slope": np.zeros((n, n)), "resolution": res, "origin": (0.0, 0.0),
    }  # fmt: skip
    if "surface" in {f.name for f in dataclasses.fields(TerrainMap)}:
        layers["surface"] = surface
    return TerrainMap(**layers)  # type: ignore[arg-type]


def main() -> None:
    terrain = big_map()
    t0 = time.perf_counter()
    Planner(terrain, (95.0, 50.0))
    print(f"1000 x 1000 plan: {time.perf_counter() - t0:.2f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
