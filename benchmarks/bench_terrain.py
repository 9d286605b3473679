"""Rasterization speed and memory: 10 million synthetic points at 0.1 m.

Prints points per second end to end (file reading excluded), peak traced memory, and the ratio to a floor
measured in the same run: one ``numpy.argsort`` (default kind) of the points' cell keys.
Goals (issue 2): >= 5 M points/s, <= 2x the floor's time, peak memory <= 3x cloud size plus the grid.

    .venv/bin/python benchmarks/bench_terrain.py [--points 10000000] [--resolution 0.1] [--repeat 3]
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from planner.terrain import TerrainParams, build_terrain_map, grid_for_points


def synthetic_cloud(n: int, side_m: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, side_m, size=(n, 2))
    z = 0.5 * np.sin(xy[:, 0] / 7.0) * np.cos(xy[:, 1] / 5.0) + rng.normal(0.0, 0.02, n)
    return np.column_stack([xy, z])


def best_of(repeat: int, fn) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=10_000_000)
    parser.add_argument("--resolution", type=float, default=0.1)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    # About ten returns per cell, as a dense scout scan gives.
    side = float(np.sqrt(args.points / 10.0) * args.resolution)
    points = synthetic_cloud(args.points, side)
    params = TerrainParams(resolution_m=args.resolution)
    grid = grid_for_points(points[:, :2], args.resolution, params.max_cells)
    i, j = grid.cell_of(points[:, 0], points[:, 1])
    keys = i * grid.cols + j
    del i, j

    floor_s = best_of(args.repeat, lambda: np.argsort(keys))
    keys = None
    build_s = best_of(args.repeat, lambda: build_terrain_map(points, params))

    tracemalloc.start()
    terrain = build_terrain_map(points, params)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    grid_bytes = sum(
        getattr(terrain, n).nbytes
        for n in ("elevation", "roughness", "count", "observed", "obstacle", "unsafe_landing", "slope")
    )
    cloud_bytes = points.nbytes
    mpts = args.points / build_s / 1e6
    print(
        f"points              {args.points:,} over {side:.0f} x {side:.0f} m at {args.resolution} m "
        f"({grid.rows} x {grid.cols} cells)"
    )
    print(f"build_terrain_map   {build_s:.3f} s  = {mpts:.2f} M points/s   (goal >= 5)")
    print(f"argsort floor       {floor_s:.3f} s  ratio build/floor = {build_s / floor_s:.2f}   (goal <= 2)")
    print(
        f"peak traced memory  {peak / 2**20:.0f} MiB  = {peak / (3 * cloud_bytes + grid_bytes):.2f} x "
        f"(3 x cloud {cloud_bytes / 2**20:.0f} MiB + grid {grid_bytes / 2**20:.0f} MiB)   (goal <= 1)"
    )


if __name__ == "__main__":
    main()
