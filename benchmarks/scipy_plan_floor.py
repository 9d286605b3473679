"""The floor ``harp plan`` is measured against: a plain scipy script that loads a map and runs one
``scipy.sparse.csgraph.dijkstra`` from the goal on the two-mode graph (8-connected ground moves between free
cells, 8-connected air moves everywhere, a take-off and a landing edge per free cell), build included.

    .venv/bin/python benchmarks/scipy_plan_floor.py MAP.npz GOAL_X,GOAL_Y
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra


def two_mode_graph(free: np.ndarray, resolution_m: float) -> coo_matrix:
    rows, cols = free.shape
    n = rows * cols
    index = np.arange(n).reshape(rows, cols)
    src, dst, cost = [], [], []
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = index[max(0, -di) : rows - max(0, di), max(0, -dj) : cols - max(0, dj)]
        b = index[max(0, di) : rows + min(0, di) or None, max(0, dj) : cols + min(0, dj) or None]
        length = resolution_m * np.hypot(di, dj)
        both = free.ravel()[a.ravel()] & free.ravel()[b.ravel()]
        for s, d in ((a.ravel(), b.ravel()), (b.ravel(), a.ravel())):
            src += [s[both], s + n]  # ground where both cells are free; air everywhere
            dst += [d[both], d + n]
            cost += [np.full(both.sum(), 1.0 * length), np.full(s.size, 8.0 * length)]
    cells = np.flatnonzero(free)
    src += [cells, cells + n]  # take-off and landing
    dst += [cells + n, cells]
    cost += [np.full(cells.size, 5.0), np.full(cells.size, 5.0)]
    return coo_matrix((np.concatenate(cost), (np.concatenate(src), np.concatenate(dst))), shape=(2 * n, 2 * n))


def main() -> None:
    path, goal = sys.argv[1], [float(v) for v in sys.argv[2].split(",")]
    with np.load(path) as npz:
        free = npz["observed"] & ~npz["obstacle"]
        resolution = float(npz["resolution"])
        origin = npz["origin"]
    graph = two_mode_graph(free, resolution).tocsr()
    i, j = (int((goal[1] - origin[1]) / resolution), int((goal[0] - origin[0]) / resolution))
    cost = dijkstra(graph.T, indices=i * free.shape[1] + j)  # reverse search: cost-to-go to the goal
    print(f"{np.isfinite(cost).sum()} states reach the goal")


if __name__ == "__main__":
    main()
