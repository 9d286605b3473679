"""Rasterization speed and memory: 10 million synthetic points at 0.1 m.

Prints points per second end to end (file reading excluded), peak resident memory (in a fresh process),
and the ratio to a floor measured in the same run: one ``numpy.argsort`` (default kind) of the points' cell keys.
Goals: >= 5 M points/s, <= 2x the floor's time, peak memory <= 3x cloud size plus the grid.

    .venv/bin/python benchmarks/bench_terrain.py [--points 10000000] [--resolution 0.1] [--repeat 3]
"""

from __future__ import annotations

import argparse
import multiprocessing
import tempfile
import time

import numpy as np

from planner.grid import grid_for_points
from planner.rasterize import build_terrain_map
from planner.terrain import TerrainParams


def synthetic_cloud(n: int, side_m: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, side_m, size=(n, 2))
    z = 0.5 * np.sin(xy[:, 0] / 7.0) * np.cos(xy[:, 1] / 5.0) + rng.normal(0.0, 0.02, n)
    return np.column_stack([xy, z])


def _measure_peak(cloud_path: str, params: TerrainParams, out: multiprocessing.Queue) -> None:
    build_terrain_map(synthetic_cloud(2000, 1.0), params)  # load the compiled kernels before the baseline
    points = np.load(cloud_path)  # exactly the cloud: no generation temporaries raise the high-water mark
    before = _peak_rss_bytes()
    build_terrain_map(points, params)
    out.put(_peak_rss_bytes() - before)


def _peak_rss_bytes() -> int:
    """This process's resident high-water mark (VmHWM; unlike ru_maxrss it does not inherit the parent's)."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def peak_extra_bytes(points: np.ndarray, params: TerrainParams) -> int:
    """Resident memory the rasterization adds above the cloud itself, in a fresh process (bytes).

    Peak RSS, not tracemalloc: the compiled kernels allocate outside Python's tracer.
    """
    context = multiprocessing.get_context("spawn")  # a fork of a process with running thread pools can hang
    queue = context.Queue()
    with tempfile.TemporaryDirectory() as folder:
        path = f"{folder}/cloud.npy"
        np.save(path, points)
        child = context.Process(target=_measure_peak, args=(path, params, queue))
        child.start()
        child.join()
    if child.exitcode != 0:
        raise SystemExit("the memory measurement failed (see above)")
    return int(queue.get())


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

    peak = peak_extra_bytes(points, params)
    terrain = build_terrain_map(points, params)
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
    total = cloud_bytes + peak
    print(
        f"peak memory         cloud {cloud_bytes / 2**20:.0f} MiB + {peak / 2**20:.0f} MiB while rasterizing = "
        f"{total / (3 * cloud_bytes + grid_bytes):.2f} x (3 x cloud + grid {grid_bytes / 2**20:.0f} MiB)   (goal <= 1)"
    )


if __name__ == "__main__":
    main()
