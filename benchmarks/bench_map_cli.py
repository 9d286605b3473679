"""``harp map`` and ``harp plan`` end to end, as processes, against floors measured in the same run.

- ``harp map`` on 10 million unclassified points (a forest on hills, binary PLY) at 0.1 m, file in to ``.npz``
  out, against a floor process: ``import open3d``, read the file, one ``numpy.argsort`` of the cell keys.
  Also with ``--no-ground-filter``: what SMRF adds. Peak memory of each process, and the budget of three
  times the cloud plus the map's layers plus the same process's imports.
- ``harp plan`` on a 500 x 500 map against ``benchmarks/scipy_plan_floor.py`` (one scipy dijkstra on the
  two-mode graph, build included), both as processes. It runs the search compiled ahead of time when
  ``harp compile`` has built it for the current source (the set-up does), else numba's JIT: the script says which.

Each figure is the median of ``--repeat`` runs, taken in turn so drift hits both sides alike.

    .venv/bin/python benchmarks/bench_map_cli.py [--points 10000000] [--repeat 3] [--keep DIR] [--plan-only]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from planner import compiled

HERE = Path(__file__).resolve().parent
FLOOR = """
import sys, numpy as np, open3d
xyz = np.asarray(open3d.io.read_point_cloud(sys.argv[1]).points)
ij = np.floor((xyz[:, :2] - xyz[:, :2].min(axis=0)) / 0.1).astype(np.int64)
order = np.argsort(ij[:, 1] * (ij[:, 0].max() + 1) + ij[:, 0])
"""
IMPORTS = "import open3d, numba, scipy.ndimage, planner.rasterize, planner.ingest, backend.cli"
"""What ``harp map`` imports: the part of its peak memory that is not the cloud or the map."""


def run(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds and peak resident MiB of one process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=HERE.parent)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr.read().decode()[-2000:]}")
    proc.stderr.close()
    return seconds, usage.ru_maxrss / 1024


def paired(commands: dict[str, list[str]], repeat: int) -> dict[str, tuple[float, float]]:
    """Median wall seconds and peak MiB of each command, the commands taken in turn ``repeat`` times."""
    results: dict[str, list[tuple[float, float]]] = {name: [] for name in commands}
    for _ in range(repeat):
        for name, cmd in commands.items():
            results[name].append(run(cmd))
    return {n: (statistics.median(s for s, _ in r), max(m for _, m in r)) for n, r in results.items()}


def make_inputs(folder: Path, points: int) -> tuple[Path, Path]:
    """The forest cloud (skipped for ``points = 0``) and the 500 x 500 flat map, made once per folder."""
    from planner.ingest import write_point_cloud
    from planner.rasterize import build_terrain_map
    from planner.synthetic import flat_field, forest_plot
    from planner.terrain import TerrainParams

    cloud, terrain = folder / f"forest-{points}.ply", folder / "flat-500.npz"
    if points and not cloud.is_file():
        side = float(np.sqrt(points / 592.0))  # a scout-like 592 returns/m² over the plot
        write_point_cloud(forest_plot(side, returns_per_m2=points / side**2, seed=3), cloud)
    if not terrain.is_file():
        build_terrain_map(flat_field(400.0, 50.0, seed=2), TerrainParams(resolution_m=0.1)).save(terrain)
    return cloud, terrain


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=10_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--keep", type=Path, help="folder to keep (and reuse) the generated inputs in")
    parser.add_argument("--plan-only", action="store_true", help="measure harp plan only (the map part takes minutes)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.keep or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        # made in a child: a process's peak memory counts its parent's at the fork, so this one stays small
        with multiprocessing.get_context("spawn").Pool(1) as pool:
            cloud, terrain = pool.apply(make_inputs, (folder, 0 if args.plan_only else args.points))
        py, harp = sys.executable, [sys.executable, "-m", "backend.cli"]
        out = str(Path(scratch) / "out.npz")
        maps = (
            {}
            if args.plan_only
            else paired(
                {
                    "floor": [py, "-c", FLOOR, str(cloud)],
                    "harp map": [*harp, "map", str(cloud), "-o", out],
                    "harp map --no-ground-filter": [*harp, "map", str(cloud), "-o", out, "--no-ground-filter"],
                    "imports only": [py, "-c", IMPORTS],
                },
                args.repeat,
            )
        )
        plans = paired(
            {
                "scipy floor": [py, str(HERE / "scipy_plan_floor.py"), str(terrain), "45,45"],
                "harp plan": [*harp, "plan", str(terrain), "--goal", "45,45", "--start", "5,5"],
            },
            args.repeat,
        )
    if maps:
        print_maps(maps, args.points, args.repeat)
    plan_floor = plans["scipy floor"][0]
    kernels = "compiled ahead of time" if compiled.load() is not None else "numba's JIT (run harp compile)"
    print(f"harp plan, 500 x 500 map, one start (median of {args.repeat}); search: {kernels}")
    for name, (seconds, mib) in plans.items():
        print(f"  {name:<30} {seconds:6.2f} s  {seconds / plan_floor:5.2f}x floor  peak {mib:7.0f} MiB")


def print_maps(maps: dict[str, tuple[float, float]], n: int, repeat: int) -> None:
    floor_s = maps["floor"][0]
    print(f"harp map, {n:,} unclassified points at 0.1 m, file in to .npz out (median of {repeat})")
    for name, (seconds, mib) in maps.items():
        print(f"  {name:<30} {seconds:6.2f} s  {seconds / floor_s:5.2f}x floor  peak {mib:7.0f} MiB")
    filter_share = maps["harp map"][0] / maps["harp map --no-ground-filter"][0] - 1
    print(f"  the ground filter adds {filter_share:.1%} to harp map")
    side_cells = int(np.ceil(np.sqrt(n / 592.0) / 0.1)) + 1
    budget = 3 * n * 24 / 2**20 + side_cells**2 * 40 / 2**20 + maps["imports only"][1]
    print(f"  memory budget (3x cloud + layers + imports): {budget:.0f} MiB; harp map peak {maps['harp map'][1]:.0f}")


if __name__ == "__main__":
    main()
