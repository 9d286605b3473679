"""Reverse Dijkstra over the hybrid lattice: the cost-to-go ``V`` of every state, computed once per goal.

``V(q) = 0`` on the ground-mode goal states and ``V(q) = min over edges (q, q') of c(q, q') + V(q')``
(paper, Appendix, Bellman equation). The search runs backwards from the goal states over the reversed
edges of :mod:`planner.lattice`, in compiled code with an exact bucket queue (:mod:`planner.search_kernels`).
Any number of starts then read their route from ``V`` by following the minimizing successor: from each
state, the edge ``(q, q')`` with least ``c(q, q') + V(q')``, until a goal state.
"""

from __future__ import annotations

from contextvars import ContextVar
from dataclasses import dataclass
from types import ModuleType

import numpy as np
from numpy.typing import NDArray

from planner.errors import InputError
from planner.lattice import DIRECTIONS, Lattice

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

BUCKETS = 16384  # the queue's ring of buckets (a power of two): see planner.search_kernels
# The module whose kernels run instead of numba's JIT: planner.compiled.compiled_kernels() sets it for a CLI
# command. A context variable, not a global: a thread (a server's plan) never inherits it, so it keeps the
# JIT's kernels, which release the GIL.
compiled_module: ContextVar[ModuleType | None] = ContextVar("harp_compiled_search", default=None)


def _kernels() -> ModuleType:
    """The module whose ``reverse_dijkstra`` and ``follow`` run: the compiled one, else numba's JIT."""
    module = compiled_module.get()
    if module is not None:
        return module
    from planner import search_kernels  # numba starts here, only when a search runs

    return search_kernels


@dataclass
class CostToGo:
    """``V`` (Wh) of every lattice state: ``value`` is ``(n_states,)``, indexed as :meth:`Lattice.state`.

    ``inf`` marks states the goal cannot be reached from (and the spare slots). ``dock_ok`` is the landing
    mask the search used (the aerial platform lands only at the goal).
    """

    lattice: Lattice
    goal: tuple[int, int]
    value: FloatArray
    dock_ok: NDArray[np.bool_]

    def _kind_values(self, kinds: slice) -> FloatArray:
        lat = self.lattice
        v = self.value.reshape(lat.layers, lat.grid.rows, lat.grid.cols, lat.slots)
        return v[..., kinds].min(axis=(0, 3))

    def ground_layer(self) -> FloatArray:
        """``(rows, cols)`` min of ``V`` over heading and bookkeeping states in ground mode (Wh); inf: infeasible."""
        return self._kind_values(slice(0, self.lattice.headings))

    def air_layer(self) -> FloatArray:
        """``(rows, cols)`` min of ``V`` over the air states (Wh); inf where flight cannot reach the goal."""
        h = self.lattice.headings
        return self._kind_values(slice(h, h + 1))

    def start_state(self, i: int, j: int) -> int:
        """The ground state at cell ``(i, j)`` with least ``V`` in the top flight-leg layer (any heading)."""
        lat = self.lattice
        states = np.array([lat.state(h, i, j, lat.layers - 1) for h in range(lat.headings)])
        return int(states[np.argmin(self.value[states])])

    def states_from(self, state: int) -> IntArray:
        """The states of the route from ``state`` to a goal state, following the minimizing successor.

        Empty if ``V(state)`` is infinite.
        """
        if not np.isfinite(self.value[state]):
            return np.zeros(0, dtype=np.int64)
        lat = self.lattice
        return _kernels().follow(
            np.int64(state), self.value, lat.grid.rows, lat.grid.cols, lat.headings, lat.layers, lat.capped,
            lat.move_cost, lat.turn_ok, lat.turn_cost, lat.undock_ok, self.dock_ok, lat.flies,
            lat.air_in, lat.undock_cost, lat.dock_cost,
            np.ascontiguousarray(lat.departure[:, 0]), np.ascontiguousarray(lat.departure[:, 1]),
            lat.departure_cost, DIRECTIONS, lat.slots.bit_length() - 1, lat.dock_extra, lat.climb_in,
        )  # fmt: skip


def cost_to_go(lattice: Lattice, goal: tuple[int, int]) -> CostToGo:
    """Run the reverse Dijkstra from the ground-mode states at cell ``goal = (i, j)`` (every heading, layer)."""
    gi, gj = goal
    if not lattice.grid.contains(gi, gj):
        raise InputError(f"goal cell {goal} is outside the {lattice.grid.rows} x {lattice.grid.cols} grid")
    lat = lattice
    goal_states = np.array(
        [lat.state(h, gi, gj, layer) for layer in range(lat.layers) for h in range(lat.headings)
         if lat.ground_valid[gi, gj, h]],
        dtype=np.int64,
    )  # fmt: skip
    dock_ok = lat.dock_ok
    if lat.model.lands_only_at_goal:
        dock_ok = np.zeros_like(lat.dock_ok)
        dock_ok[gi, gj] = lat.dock_ok[gi, gj]
    value = _kernels().reverse_dijkstra(
        lat.grid.rows,
        lat.grid.cols,
        lat.headings,
        lat.layers,
        lat.capped,
        lat.move_cost,
        lat.turn_ok,
        lat.turn_cost,
        lat.undock_ok,
        dock_ok,
        lat.flies,
        lat.air_in,
        lat.undock_cost,
        lat.dock_cost,
        np.ascontiguousarray(lat.departure[:, 0]),
        np.ascontiguousarray(lat.departure[:, 1]),
        lat.departure_cost,
        goal_states,
        DIRECTIONS,
        (BUCKETS - 2) / _max_edge_cost(lat),
        BUCKETS,
        lat.slots.bit_length() - 1,
        lat.dock_extra,
        lat.climb_in,
    )
    return CostToGo(lattice, (int(gi), int(gj)), value, dock_ok)


def _max_edge_cost(lat: Lattice) -> float:
    """The dearest single edge of the lattice (Wh): sets the bucket width of the queue."""

    def finite_max(a: FloatArray) -> float:  # without copying the finite values out of a large array
        return float(np.max(a, where=np.isfinite(a), initial=0.0))

    costs = [
        lat.turn_cost,
        finite_max(lat.move_cost),
        finite_max(lat.air_in),
        lat.dock_cost + finite_max(lat.dock_extra),
        lat.undock_cost + float(lat.departure_cost.max()) + finite_max(lat.climb_in),
    ]
    return max(max(costs), 1e-12)
