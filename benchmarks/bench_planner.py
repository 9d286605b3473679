"""Planner benchmark: the full cost-to-go against scipy's Dijkstra on the plain two-mode graph.

For each N x N map (0.1 m cells; default N = 250, 500, 1000, 2000), in a fresh process each:

- ``harp``: lattice construction plus reverse Dijkstra over every state (4 heading classes, air, takeoff
  bookkeeping; the assembled vehicle's 1.41 x 1.37 m footprint, attitude limits, 1.5 m minimum flight
  leg): wall time, states per second, peak resident memory; then the route of 50 new starts read from
  that cost-to-go (median and worst latency).
- ``scipy``: ``scipy.sparse.csgraph.dijkstra`` from the goal on the transposed two-mode graph (one ground
  and one air node per cell, no headings: 8-connected ground edges where the axis-aligned footprint fits,
  air edges everywhere, undock/dock edges at safe cells, priced by the same energy model), graph
  construction included.

Then, on the 500 x 500 map, four searches on two threads against the same four one after the other: the
search kernels release the GIL, so a server's concurrent plans (and its event loop) share the cores.

Run: ``.venv/bin/python benchmarks/bench_planner.py [--sizes 250 500 1000 2000]``. Not part of the tests.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.lattice import DIRECTIONS, footprint_fits, footprint_offsets  # noqa: E402
from planner.platforms import platform_model  # noqa: E402
from planner.terrain import TerrainMap  # noqa: E402

RES = 0.1


def bench_map(n: int, seed: int = 0) -> tuple[TerrainMap, tuple[float, float], list[tuple[float, float]]]:
    """Rolling hills, rocks, scan holes, rough patches and a ravine across the map at 60 % of its width.

    Returns the map, a goal beyond the ravine and 50 starts before it (m).
    """
    rng = np.random.default_rng(seed)
    x = (np.arange(n) + 0.5) * RES
    y = x[:, None]
    z = (
        0.5 * np.sin(2 * np.pi * x / 23.0)
        + 0.4 * np.sin(2 * np.pi * y / 17.0)
        + 0.2 * np.sin(2 * np.pi * (x + y) / 7.0)
    )
    blobs = _blobs(rng, n, 0.0015, 3)
    holes = _blobs(rng, n, 0.001, 2) & ~blobs
    rough = _blobs(rng, n, 0.002, 6)
    ravine = np.zeros((n, n), bool)
    c = int(0.6 * n)
    ravine[:, c : c + max(3, n // 100)] = True
    observed = ~holes
    obstacle = (blobs | ravine) & observed
    terrain = TerrainMap(
        elevation=np.where(observed, z, np.nan),
        roughness=np.where(observed, np.where(rough, 0.08, 0.01), np.nan),
        count=np.where(observed, 20, 0).astype(np.int32),
        observed=observed,
        obstacle=obstacle,
        unsafe_landing=obstacle | ~observed | rough,
        slope=np.zeros((n, n)),
        resolution=RES,
        origin=(0.0, 0.0),
    )
    free = observed & ~obstacle
    goal = _free_point(rng, free, (int(0.8 * n), int(0.9 * n)))
    starts = [_free_point(rng, free, (int(0.05 * n), int(0.5 * n))) for _ in range(50)]
    return terrain, goal, starts


def _blobs(rng: np.random.Generator, n: int, density: float, radius: int) -> np.ndarray:
    from scipy import ndimage

    seeds = rng.random((n, n)) < density
    return ndimage.binary_dilation(seeds, iterations=radius)


def _free_point(rng: np.random.Generator, free: np.ndarray, cols: tuple[int, int]) -> tuple[float, float]:
    n = free.shape[0]
    # the assembled footprint must fit: look for a 17 x 17 free window
    while True:
        i, j = int(rng.integers(10, n - 10)), int(rng.integers(*cols))
        if free[i - 8 : i + 9, j - 8 : j + 9].all():
            return ((j + 0.5) * RES, (i + 0.5) * RES)


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# --- one measurement per process -------------------------------------------------------------------------


def run_harp(n: int) -> dict[str, float]:
    from planner.plan import Planner
    from planner.search import cost_to_go

    compile_seconds()  # load the numba kernels first: reported on their own
    terrain, goal, starts = bench_map(n)
    base = peak_rss_mb()
    t0 = time.perf_counter()
    planner = Planner(terrain, goal)
    total = time.perf_counter() - t0
    lattice = planner.lattice
    t1 = time.perf_counter()
    cost_to_go(lattice, planner.goal_cell)  # the search alone, on the built lattice
    search = time.perf_counter() - t1
    reachable = int(np.isfinite(planner.cost_to_go.value).sum())
    planner.route(starts[0])  # first call warms the small helpers
    latencies = []
    feasible = 0
    for start in starts[1:]:
        t = time.perf_counter()
        route = planner.route(start)
        latencies.append(time.perf_counter() - t)
        feasible += route.feasible
    return {
        "seconds": total,
        "search_seconds": search,
        "states": lattice.state_count,
        "reachable_states": reachable,
        "states_per_second": reachable / total,
        "peak_rss_mb": peak_rss_mb(),
        "input_rss_mb": base,
        "route_ms_median": 1e3 * float(np.median(latencies)),
        "route_ms_max": 1e3 * float(np.max(latencies)),
        "feasible_routes": feasible,
    }


def run_scipy(n: int) -> dict[str, float]:
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    terrain, goal, _ = bench_map(n)
    base = peak_rss_mb()
    t0 = time.perf_counter()
    model = platform_model("harp")
    rows, cols = terrain.shape
    cells = rows * cols
    length, width = model.footprint_m
    free = terrain.observed & ~terrain.obstacle
    safe = terrain.observed & ~terrain.unsafe_landing
    ground_ok = footprint_fits(free, footprint_offsets(length, width, 0.0, RES)).ravel()
    grown = footprint_offsets(length + 0.2, width + 0.2, 0.0, RES)
    transition_ok = ground_ok & footprint_fits(safe, grown).ravel()
    src, dst, cost = [], [], []
    z = np.where(terrain.observed, terrain.elevation, 0.0).ravel()
    r = np.nan_to_num(terrain.roughness).ravel()
    index = np.arange(cells).reshape(rows, cols)
    for di, dj in DIRECTIONS.tolist():
        a = index[max(0, -di) : rows - max(0, di), max(0, -dj) : cols - max(0, dj)].ravel()
        b = a + di * cols + dj
        run = RES * math.hypot(di, dj)
        ok = ground_ok[a] & ground_ok[b]
        ga, gb = a[ok], b[ok]
        rise = z[gb] - z[ga]
        energy = model.ground_move(np.sqrt(run * run + rise * rise), 0.5 * (r[ga] + r[gb]), np.arctan(rise / run))
        src += [ga, a + cells]
        dst += [gb, b + cells]
        cost += [energy.team_wh, np.full(a.size, float(model.air(run).team_wh))]
    t_ok = np.flatnonzero(transition_ok)
    src += [t_ok, t_ok + cells]
    dst += [t_ok + cells, t_ok]
    cost += [np.full(t_ok.size, float(model.undock().team_wh)), np.full(t_ok.size, float(model.dock().team_wh))]
    # reversed edges: the distance from the goal on the transpose is the cost-to-go to it
    graph = csr_matrix((np.concatenate(cost), (np.concatenate(dst), np.concatenate(src))), shape=(2 * cells, 2 * cells))
    del src, dst, cost
    (gi,), (gj,) = terrain.grid.cell_of([goal[0]], [goal[1]])
    value = dijkstra(graph, directed=True, indices=int(gi * cols + gj))
    total = time.perf_counter() - t0
    reachable = int(np.isfinite(value).sum())
    return {
        "seconds": total,
        "states": 2 * cells,
        "edges": int(graph.nnz),
        "reachable_states": reachable,
        "states_per_second": reachable / total,
        "peak_rss_mb": peak_rss_mb(),
        "input_rss_mb": base,
    }


def compile_seconds() -> float:
    """Time to load (or compile, the first time) the numba kernels, on a tiny map."""
    from planner.plan import Planner

    terrain, goal, starts = bench_map(60)
    t0 = time.perf_counter()
    Planner(terrain, goal).route(starts[0])
    return time.perf_counter() - t0


def child(what: str, n: int) -> dict[str, float]:
    result = subprocess.run(
        [sys.executable, __file__, "--child", what, str(n)], capture_output=True, text=True, check=False, cwd=ROOT
    )
    if result.returncode != 0:
        raise RuntimeError(f"{what} at {n}: {result.stderr.strip()}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[250, 500, 1000, 2000])
    parser.add_argument("--child", nargs=2, metavar=("WHAT", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        what, n = args.child[0], int(args.child[1])
        runners = {"harp": run_harp, "scipy": run_scipy, "threads": run_threads}
        runner = {**runners, "compile": lambda _: {"seconds": compile_seconds()}}[what]
        print(json.dumps(runner(n)))
        return
    print(f"numba kernels load/compile on a tiny map: {child('compile', 0)['seconds']:.2f} s")
    header = (
        f"{'map':>11} {'states':>11} {'harp s':>8} {'search s':>8} {'states/s':>10} {'peak MB':>8} "
        f"{'route ms':>13} | {'scipy s':>8} {'states/s':>10} {'peak MB':>8} {'scipy/harp':>10}"
    )
    print(header)
    print("-" * len(header))
    for n in args.sizes:
        ours, peer = child("harp", n), child("scipy", n)
        print(
            f"{f'{n} x {n}':>11} {ours['states']:>11,} {ours['seconds']:>8.2f} {ours['search_seconds']:>8.2f} "
            f"{ours['states_per_second']:>10.3g} {ours['peak_rss_mb']:>8.0f} "
            f"{ours['route_ms_median']:>6.2f}/{ours['route_ms_max']:>6.2f} | {peer['seconds']:>8.2f} "
            f"{peer['states_per_second']:>10.3g} {peer['peak_rss_mb']:>8.0f} "
            f"{peer['seconds'] / ours['seconds']:>10.2f}",
            flush=True,
        )
    print(
        "harp s: lattice + reverse Dijkstra over every state (search s: the Dijkstra alone); states/s: reachable "
        "states per second of harp s; peak MB: the process's peak RSS, map included; route ms: median/max "
        "latency of a new start's route from the cost-to-go; scipy s: two-mode graph construction + "
        "csgraph.dijkstra."
    )
    print(child("threads", 500)["line"])


def run_threads(n: int) -> dict[str, str]:
    """Four searches of one lattice, one after the other and then on two threads (same process)."""
    from concurrent.futures import ThreadPoolExecutor

    from planner.plan import Planner
    from planner.search import cost_to_go

    terrain, goal, _ = bench_map(n)
    planner = Planner(terrain, goal)  # compiles the kernels and builds the lattice once
    search = lambda _: cost_to_go(planner.lattice, planner.goal_cell)  # noqa: E731
    t0 = time.perf_counter()
    list(map(search, range(4)))
    serial_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(search, range(4)))
    threads_s = time.perf_counter() - t0
    line = (
        f"4 searches on {n} x {n}: one after another {serial_s:.2f} s, on 2 threads {threads_s:.2f} s "
        f"(speed-up {serial_s / threads_s:.2f}; the kernels release the GIL)"
    )
    return {"line": line}


if __name__ == "__main__":
    main()
