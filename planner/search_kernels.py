"""The compiled core of :mod:`planner.search`: the reverse Dijkstra and the route follower, in numba.

These functions are the search; :mod:`planner.search` prepares their arguments. They run either as numba's
JIT-compiled functions (releasing the GIL, so a server's plans share the cores with its event loop) or, in a
CLI process, as the same functions compiled ahead of time by :mod:`planner.compiled`.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# The priority queue is a two-level bucket queue, exact: keys are binned by floor(key / width) into a ring
# of ``buckets`` buckets (unsorted linked lists in a node pool); the current bucket's entries sit in a binary
# heap that pops them in exact key order. No edge costs more than (buckets - 2) * width, so every live key
# falls within the buckets ahead of the current one. A state is queued again whenever its value drops
# (lazy deletion: stale entries are skipped). Takeoff states are offered far ahead of the search front (a
# transition costs as much as a long ground stretch); parking them in buckets instead of one big heap
# keeps the search fast.
#
# The loop calls no function with array arguments: numba would wrap each such call in atomic reference
# counting, which measured at more than half of the run time. Each edge kind writes its candidates into a
# small buffer that one inlined block relaxes.


@numba.njit(cache=True, nogil=True)
def reverse_dijkstra(
    rows: int, cols: int, headings: int, layers: int, capped: bool,
    move_cost: FloatArray, turn_ok: NDArray[np.bool_], turn_cost: float,
    undock_ok: NDArray[np.bool_], dock_ok: NDArray[np.bool_],
    flies: bool, air_in: FloatArray, undock_cost: float, dock_cost: float,
    dep_di: IntArray, dep_dj: IntArray, dep_cost: FloatArray, goal_states: IntArray, dirs: IntArray,
    inv_width: float, buckets: int, shift: int,
    dock_extra: FloatArray, climb_in: FloatArray,
) -> FloatArray:  # fmt: skip
    """Allocate, seed the goal states, and run :func:`_expand` until the queue is empty.

    ``buckets`` (a power of two) and ``inv_width`` (1 / Wh) set the queue's ring; ``shift`` is log2 of the
    lattice's state slots per cell. ``air_in`` ``(rows, cols, 8)`` prices each air step *arriving* at a cell
    (inf: no flight), its climb or descent included; ``climb_in`` ``(rows, cols, M)`` what each climb-out
    arriving at a cell costs beyond its level cruise (inf: its takeoff cell cannot undock); ``dock_extra``
    ``(rows, cols)`` what a dock costs next to something tall. Arrivals, because the reverse search reads the
    edges into a state: the eight steps into a cell share one cache line instead of eight.
    """
    n = layers * rows * cols * (1 << shift)
    value = np.full(n, np.inf)
    # meta: heap size, current bucket, free-list head, pool nodes used, entries in buckets
    meta = np.array([0, 0, -1, 0, 0], dtype=np.int64)
    hkeys = np.empty(max(1 << 12, 2 * goal_states.shape[0]), dtype=np.float64)
    hitems = np.empty(hkeys.shape[0], dtype=np.int64)
    pkeys = np.empty(1 << 16, dtype=np.float64)
    pitems = np.empty(1 << 16, dtype=np.int64)
    pnext = np.empty(1 << 16, dtype=np.int64)
    heads = np.full(buckets, -1, dtype=np.int64)
    for g in goal_states:  # all keys 0: the heap order is trivial
        value[g] = 0.0
        hkeys[meta[0]] = 0.0
        hitems[meta[0]] = g
        meta[0] += 1
    while _expand(
        rows, cols, headings, layers, capped, move_cost, turn_ok, turn_cost, undock_ok, dock_ok,
        flies, air_in, undock_cost, dock_cost, dep_di, dep_dj, dep_cost, dirs, inv_width, shift,
        value, meta, hkeys, hitems, pkeys, pitems, pnext, heads,
        dock_extra, climb_in,
    ):  # fmt: skip
        # out of room in the heap or the node pool: double them and go on
        hkeys, hitems = _doubled(hkeys), _doubled(hitems)
        pkeys, pitems, pnext = _doubled(pkeys), _doubled(pitems), _doubled(pnext)
    return value


@numba.njit(cache=True, nogil=True)
def _doubled(a: NDArray[Any]) -> NDArray[Any]:
    out = np.empty(2 * a.shape[0], dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@numba.njit(cache=True, nogil=True)
def _expand(
    rows: int, cols: int, headings: int, layers: int, capped: bool,
    move_cost: FloatArray, turn_ok: NDArray[np.bool_], turn_cost: float,
    undock_ok: NDArray[np.bool_], dock_ok: NDArray[np.bool_],
    flies: bool, air_in: FloatArray, undock_cost: float, dock_cost: float,
    dep_di: IntArray, dep_dj: IntArray, dep_cost: FloatArray, dirs: IntArray, inv_width: float, shift: int,
    value: FloatArray, meta: IntArray, hkeys: FloatArray, hitems: IntArray,
    pkeys: FloatArray, pitems: IntArray, pnext: IntArray, heads: IntArray,
    dock_extra: FloatArray, climb_in: FloatArray,
) -> bool:  # fmt: skip
    """Settle states in key order and relax their reversed edges; True if the queue needs more room."""
    cells = rows * cols
    slots = 1 << shift
    air = headings
    takeoff = headings + 1
    mask = heads.shape[0] - 1
    fanout = 8 + dep_di.shape[0] + headings + 2
    cand_t = np.empty(fanout, dtype=np.int64)
    cand_v = np.empty(fanout, dtype=np.float64)
    hsize, cur, free, used, listed = meta[0], meta[1], meta[2], meta[3], meta[4]
    grow = False
    while True:
        if hsize + fanout > hkeys.shape[0] or used + fanout > pkeys.shape[0]:
            grow = True
            break
        # --- next bucket when the heap is empty: heap its live entries
        while hsize == 0 and listed > 0:
            cur += 1
            node = heads[cur & mask]
            heads[cur & mask] = -1
            while node >= 0:
                nxt = pnext[node]
                key = pkeys[node]
                item = pitems[node]
                if key <= value[item]:
                    k = hsize
                    hsize += 1
                    while k > 0 and hkeys[(k - 1) >> 1] > key:
                        hkeys[k] = hkeys[(k - 1) >> 1]
                        hitems[k] = hitems[(k - 1) >> 1]
                        k = (k - 1) >> 1
                    hkeys[k] = key
                    hitems[k] = item
                pnext[node] = free
                free = node
                listed -= 1
                node = nxt
        if hsize == 0:
            break
        # --- pop the least key
        s = hitems[0]
        v = hkeys[0]
        hsize -= 1
        key = hkeys[hsize]
        item = hitems[hsize]
        k = 0
        while True:
            child = 2 * k + 1
            if child >= hsize:
                break
            if child + 1 < hsize and hkeys[child + 1] < hkeys[child]:
                child += 1
            if hkeys[child] >= key:
                break
            hkeys[k] = hkeys[child]
            hitems[k] = hitems[child]
            k = child
        hkeys[k] = key
        hitems[k] = item
        if v > value[s]:
            continue  # stale entry
        # --- reversed edges into s: candidates (t, V(s) + c(t, s))
        kind = s & (slots - 1)
        c = s >> shift
        layer = 0
        if layers > 1:
            layer = c // cells
            c -= layer * cells
        i = c // cols
        j = c - i * cols
        base = layer * cells
        nc = 0
        if kind < headings:
            h = kind
            # ground moves arriving at (i, j) along the heading axis
            for m in range(2 if headings == 4 else 8):
                d = h + 4 * m if headings == 4 else m
                pi = i - dirs[d, 0]
                pj = j - dirs[d, 1]
                if 0 <= pi < rows and 0 <= pj < cols and move_cost[pi, pj, d] < np.inf:
                    cand_t[nc] = ((base + pi * cols + pj) << shift) + h
                    cand_v[nc] = v + move_cost[pi, pj, d]
                    nc += 1
            if headings == 4:
                if turn_ok[i, j, h]:
                    cand_t[nc] = s - h + (h + 1) % 4
                    cand_v[nc] = v + turn_cost
                    nc += 1
                if turn_ok[i, j, (h + 3) % 4]:
                    cand_t[nc] = s - h + (h + 3) % 4
                    cand_v[nc] = v + turn_cost
                    nc += 1
            if flies and dock_ok[i, j, h]:
                cand_t[nc] = s - h + air
                cand_v[nc] = v + dock_cost + dock_extra[i, j]
                nc += 1
        elif kind == air:
            # air steps arriving at (i, j)
            for d in range(8):
                pi = i - dirs[d, 0]
                pj = j - dirs[d, 1]
                if 0 <= pi < rows and 0 <= pj < cols and air_in[i, j, d] < np.inf:
                    cand_t[nc] = ((base + pi * cols + pj) << shift) + air
                    cand_v[nc] = v + air_in[i, j, d]
                    nc += 1
            # climb-outs: takeoff(x) -> air(x + K e_d) arrives here
            tl = layer + 1 if capped else layer
            if tl < layers:
                for m in range(dep_di.shape[0]):
                    xi = i - dep_di[m]
                    xj = j - dep_dj[m]
                    if 0 <= xi < rows and 0 <= xj < cols and climb_in[i, j, m] < np.inf:
                        cand_t[nc] = ((tl * cells + xi * cols + xj) << shift) + takeoff
                        cand_v[nc] = v + undock_cost + dep_cost[m] + climb_in[i, j, m]
                        nc += 1
        else:
            # takeoff(i, j) is entered from the ground states that may undock there, at no cost
            for h in range(headings):
                if undock_ok[i, j, h]:
                    cand_t[nc] = s - takeoff + h
                    cand_v[nc] = v
                    nc += 1
        # --- relax the candidates
        for m in range(nc):
            t = cand_t[m]
            nv = cand_v[m]
            if nv >= value[t]:
                continue
            value[t] = nv
            b = np.int64(nv * inv_width)
            if b <= cur:
                k = hsize
                hsize += 1
                while k > 0 and hkeys[(k - 1) >> 1] > nv:
                    hkeys[k] = hkeys[(k - 1) >> 1]
                    hitems[k] = hitems[(k - 1) >> 1]
                    k = (k - 1) >> 1
                hkeys[k] = nv
                hitems[k] = t
            else:
                node = free
                if node >= 0:
                    free = pnext[node]
                else:
                    node = used
                    used += 1
                pkeys[node] = nv
                pitems[node] = t
                pnext[node] = heads[b & mask]
                heads[b & mask] = node
                listed += 1
    meta[0], meta[1], meta[2], meta[3], meta[4] = hsize, cur, free, used, listed
    return grow


@numba.njit(cache=True, nogil=True)
def follow(
    state: np.int64, value: FloatArray, rows: int, cols: int, headings: int, layers: int, capped: bool,
    move_cost: FloatArray, turn_ok: NDArray[np.bool_], turn_cost: float, undock_ok: NDArray[np.bool_],
    dock_ok: NDArray[np.bool_], flies: bool, air_in: FloatArray, undock_cost: float,
    dock_cost: float, dep_di: IntArray, dep_dj: IntArray, dep_cost: FloatArray, dirs: IntArray, shift: int,
    dock_extra: FloatArray, climb_in: FloatArray,
) -> IntArray:  # fmt: skip
    """States from ``state`` to a goal state (V = 0), each the minimizing successor of the one before.

    Forward edges, as :func:`_expand` relaxes them in reverse: ground moves along the heading axis, 45 degree
    turns, undock into takeoff; takeoff climb-outs; air steps and dock.
    """
    cells = rows * cols
    slots = 1 << shift
    air = headings
    takeoff = headings + 1
    out = np.empty(64, dtype=np.int64)
    n = 0
    s: int | np.int64 = state
    while True:
        if n == out.shape[0]:
            grown = np.empty(2 * n, dtype=np.int64)
            grown[:n] = out
            out = grown
        out[n] = s
        n += 1
        if value[s] == 0.0 or n > value.shape[0]:
            break
        kind = s & (slots - 1)
        c = s >> shift
        layer = c // cells
        c -= layer * cells
        i = c // cols
        j = c - i * cols
        base = layer * cells
        best = np.inf
        nxt: int | np.int64 = -1
        if kind < headings:
            h = kind
            for m in range(2 if headings == 4 else 8):
                d = h + 4 * m if headings == 4 else m
                ti = i + dirs[d, 0]
                tj = j + dirs[d, 1]
                if 0 <= ti < rows and 0 <= tj < cols and move_cost[i, j, d] < np.inf:
                    t = ((base + ti * cols + tj) << shift) + h
                    if move_cost[i, j, d] + value[t] < best:
                        best = move_cost[i, j, d] + value[t]
                        nxt = t
            if headings == 4:
                for h2, ok in (((h + 1) % 4, turn_ok[i, j, h]), ((h + 3) % 4, turn_ok[i, j, (h + 3) % 4])):
                    t = s - h + h2
                    if ok and turn_cost + value[t] < best:
                        best = turn_cost + value[t]
                        nxt = t
            if flies and undock_ok[i, j, h] and value[s - h + takeoff] < best:
                best = value[s - h + takeoff]
                nxt = s - h + takeoff
        elif kind == air:
            for d in range(8):
                ti = i + dirs[d, 0]
                tj = j + dirs[d, 1]
                if 0 <= ti < rows and 0 <= tj < cols and air_in[ti, tj, d] < np.inf:
                    t = ((base + ti * cols + tj) << shift) + air
                    step = air_in[ti, tj, d]
                    if step + value[t] < best:
                        best = step + value[t]
                        nxt = t
            for h in range(headings):
                t = s - air + h
                if dock_ok[i, j, h] and dock_cost + dock_extra[i, j] + value[t] < best:
                    best = dock_cost + dock_extra[i, j] + value[t]
                    nxt = t
        else:
            tl = layer - 1 if capped else layer
            for m in range(dep_di.shape[0]):
                ti = i + dep_di[m]
                tj = j + dep_dj[m]
                if tl >= 0 and 0 <= ti < rows and 0 <= tj < cols and climb_in[ti, tj, m] < np.inf:
                    t = ((tl * cells + ti * cols + tj) << shift) + air
                    price = undock_cost + dep_cost[m] + climb_in[ti, tj, m]
                    if price + value[t] < best:
                        best = price + value[t]
                        nxt = t
        if nxt < 0:
            break
        s = nxt
    return out[:n].copy()
