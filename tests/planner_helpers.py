"""Test helpers for the planner: hand-made terrain maps and an independent reference search.

The reference builds the hybrid lattice as explicit states and edges in plain Python (its own footprint
rasterization, attitude check and climb-out bookkeeping states ``(cell, direction, steps flown)``) and runs
``heapq`` Dijkstra backwards from the goal. It shares only the definitions of the rules (see
``planner.lattice``'s docstring) and the platform's edge prices (``PlatformModel``), which
``tests/test_energy.py`` checks by hand.
"""

from __future__ import annotations

import functools
import heapq
import math
from collections import defaultdict

import numpy as np
from scipy import ndimage

from planner.platforms import PlatformModel
from planner.terrain import TerrainMap

DIRS = [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)]


def make_map(
    elevation, *, res=1.0, obstacle=None, unobserved=None, unsafe=None, roughness=0.01, surface=None
) -> TerrainMap:
    """A terrain map from an elevation grid (m) and masks; ``unsafe_landing`` includes obstacles and holes.
    ``surface`` (m): the top of what stands on each cell (default: the ground itself)."""
    z = np.asarray(elevation, dtype=np.float64)
    shape = z.shape
    obstacle = np.zeros(shape, bool) if obstacle is None else np.asarray(obstacle, bool)
    unobserved = np.zeros(shape, bool) if unobserved is None else np.asarray(unobserved, bool)
    unsafe = np.zeros(shape, bool) if unsafe is None else np.asarray(unsafe, bool)
    observed = ~unobserved
    obstacle = obstacle & observed
    rough = np.broadcast_to(np.asarray(roughness, np.float64), shape).copy()
    return TerrainMap(
        elevation=np.where(observed, z, np.nan),
        roughness=np.where(observed, rough, np.nan),
        count=np.where(observed, 10, 0).astype(np.int32),
        observed=observed,
        obstacle=obstacle,
        unsafe_landing=obstacle | unobserved | unsafe,
        slope=np.zeros(shape),
        resolution=float(res),
        origin=(0.0, 0.0),
        surface=np.zeros((0, 0)) if surface is None else np.asarray(surface, np.float64),
    )


def random_map(seed: int, rows: int = 18, cols: int = 22, res: float = 0.25) -> TerrainMap:
    """Small random terrain: gentle hills, obstacle blobs, unobserved holes, rough patches."""
    rng = np.random.default_rng(seed)
    z = ndimage.gaussian_filter(rng.normal(size=(rows, cols)), 3) * 3.0
    obstacle = ndimage.binary_dilation(rng.random((rows, cols)) < 0.006)
    unobserved = rng.random((rows, cols)) < 0.008
    unsafe = ndimage.binary_dilation(rng.random((rows, cols)) < 0.006)
    roughness = rng.uniform(0.0, 0.03, (rows, cols))
    # a few tall things (trees, a mast) the team must fly over: 2-8 m above the ground
    tall = ndimage.binary_dilation(rng.random((rows, cols)) < 0.004)
    surface = np.where(tall, z + rng.uniform(2.0, 8.0, (rows, cols)), z)
    surface = np.where(unobserved, np.nan, surface)
    return make_map(
        z, res=res, obstacle=obstacle | tall, unobserved=unobserved, unsafe=unsafe, roughness=roughness, surface=surface
    )


# --- the reference ---------------------------------------------------------------------------------------


def _octile(di, dj):
    di, dj = abs(di), abs(dj)
    return max(di, dj) + (math.sqrt(2) - 1) * min(di, dj)


@functools.cache
def _rect_cells(length, width, theta, res, grow=0.0):
    reach = math.ceil(math.hypot(length + grow, width + grow) / 2 / res) + 1
    out = []
    for di in range(-reach, reach + 1):
        for dj in range(-reach, reach + 1):
            if _in_rect(dj * res, di * res, length + grow, width + grow, theta):
                out.append((di, dj))
    return out


def _in_rect(x, y, length, width, theta):
    along = x * math.cos(theta) + y * math.sin(theta)
    across = -x * math.sin(theta) + y * math.cos(theta)
    return abs(along) <= length / 2 + 1e-9 and abs(across) <= width / 2 + 1e-9


@functools.cache
def _sweep_cells(length, width, theta0, theta1, res):
    reach = math.ceil(math.hypot(length, width) / 2 / res) + 1
    steps = max(2, math.ceil(abs(math.degrees(theta1 - theta0)) / 0.25) + 1)
    angles = np.linspace(theta0, theta1, steps)
    out = []
    for di in range(-reach, reach + 1):
        for dj in range(-reach, reach + 1):
            if any(_in_rect(dj * res, di * res, length, width, float(a)) for a in angles):
                out.append((di, dj))
    return out


class Reference:
    """Explicit-state lattice and reverse Dijkstra (see the module docstring)."""

    def __init__(self, terrain: TerrainMap, model: PlatformModel, goal: tuple[int, int]) -> None:
        self.t = terrain
        self.m = model
        self.rows, self.cols = terrain.shape
        self.res = terrain.resolution
        lat = model.lattice
        self.H = 4 if model.drives else 1
        self.layers = lat.max_flight_legs + 1 if lat.max_flight_legs is not None else 1
        self.K = math.ceil(lat.min_flight_leg_m / self.res - 1e-9) if lat.min_flight_leg_m > 0 else 0
        self.free = terrain.observed & ~terrain.obstacle
        self.safe = terrain.observed & ~terrain.unsafe_landing
        self.goal = goal
        self._flight_heights()
        self.valid = {}
        self.transition = {}
        for h in range(self.H):
            for i in range(self.rows):
                for j in range(self.cols):
                    self.valid[h, i, j] = self._fits(h, i, j, self.free) and self._attitude_ok(h, i, j)
                    grow = 2 * lat.landing_tolerance_m
                    self.transition[h, i, j] = (
                        self.valid[h, i, j] and self._fits(h, i, j, self.safe, grow) and self._clear_site(i, j)
                    )
        self.edges = defaultdict(list)  # state -> [(successor, cost)]
        self._build()
        self.value = self._dijkstra()

    def _flight_heights(self):
        """Altitude per cell: clearance over the highest surface (or known ground) in the square window that
        holds the formation's reach plus a diagonal step; the map's top where the window knows nothing;
        None above the ceiling. ``rise``: altitude over ground + clearance where the ground is known."""
        t, m = self.t, self.m
        clearance = m.energy.flight_clearance_m
        k = math.ceil((m.flight_reach_m + self.res * math.sqrt(2)) / self.res - 1e-9)
        top = {}
        for i in range(self.rows):
            for j in range(self.cols):
                values = [self._top(a, b) for a in range(i - k, i + k + 1) for b in range(j - k, j + k + 1)]
                top[i, j] = max((v for v in values if v is not None), default=None)
        highest = max(v for v in (self._top(i, j) for i in range(self.rows) for j in range(self.cols)) if v is not None)
        raw = {ij: (highest if v is None else v) + clearance for ij, v in top.items()}
        e = m.energy
        slope = min(e.climb_rate_m_s, e.descent_rate_m_s) / e.air_speed_m_s
        self.altitude, self.rise = {}, {}
        for i, j in top:
            # no climb or descent steeper than the slope: the highest of every cell's raw altitude less the
            # slope over the octile distance to it
            altitude = max(
                value
                - slope * self.res * (max(abs(i - a), abs(j - b)) + (math.sqrt(2) - 1) * min(abs(i - a), abs(j - b)))
                for (a, b), value in raw.items()
            )
            ground = t.elevation[i, j] if t.observed[i, j] else None
            if ground is None:  # the lowest known ground of the window
                near = [t.elevation[a, b] for a in range(i - k, i + k + 1) for b in range(j - k, j + k + 1)
                        if self._inside(a, b) and t.observed[a, b]]  # fmt: skip
                ground = min(near) if near else altitude - clearance
            self.altitude[i, j] = None if altitude - ground > m.lattice.ceiling_m else altitude
            if t.observed[i, j]:
                self.rise[i, j] = max(0.0, altitude - (t.elevation[i, j] + clearance))

    def _top(self, i, j):
        if not self._inside(i, j):
            return None
        values = [v for v in (self.t.surface[i, j], self.t.elevation[i, j] if self.t.observed[i, j] else np.nan)
                  if np.isfinite(v)]  # fmt: skip
        return max(values) if values else None

    def _clear_site(self, i, j):
        return self.altitude[i, j] is not None

    def _inside(self, i, j):
        return 0 <= i < self.rows and 0 <= j < self.cols

    def _fits(self, h, i, j, mask, grow=0.0):
        length, width = self.m.footprint_m
        theta = h * math.pi / 4 if self.H == 4 else 0.0
        for di, dj in _rect_cells(length, width, theta, self.res, grow):
            a, b = i + di, j + dj
            if not (self._inside(a, b) and mask[a, b]):
                return False
        return True

    def _attitude_ok(self, h, i, j):
        if not self.m.drives:
            return True
        lat = self.m.lattice
        length, width = self.m.footprint_m
        ea, ec = DIRS[h], DIRS[(h + 2) % 8]
        step_a = self.res * (math.sqrt(2) if h % 2 else 1.0)
        step_c = self.res * (math.sqrt(2) if (h + 2) % 2 else 1.0)
        na = round((length - lat.rover_size_m) / 2 / step_a)
        nc = round((width - lat.rover_size_m) / 2 / step_c)
        z = {}
        for sa in (1, -1):
            for sc in (1, -1):
                a = i + sa * na * ea[0] + sc * nc * ec[0]
                b = j + sa * na * ea[1] + sc * nc * ec[1]
                if not (self._inside(a, b) and self.t.observed[a, b]):
                    return False
                z[sa, sc] = self.t.elevation[a, b]
        along = (z[1, 1] + z[1, -1] - z[-1, 1] - z[-1, -1]) / 2
        across = (z[1, 1] + z[-1, 1] - z[1, -1] - z[-1, -1]) / 2
        return abs(along) <= 2 * na * step_a * math.tan(math.radians(lat.max_pitch_deg)) and abs(
            across
        ) <= 2 * nc * step_c * math.tan(math.radians(lat.max_roll_deg))

    def _step_cost(self, i, j, d):
        di, dj = DIRS[d]
        run = self.res * (math.sqrt(2) if d % 2 else 1.0)
        rise = self.t.elevation[i + di, j + dj] - self.t.elevation[i, j]
        rough = 0.5 * (self.t.roughness[i, j] + self.t.roughness[i + di, j + dj])
        length = math.sqrt(run * run + rise * rise)
        return float(self.m.ground_move(length, rough, math.atan(rise / run)).team_wh)

    def _air_step(self, i, j, d):
        """Cruise plus the climb or descent from cell (i, j) to its neighbour in direction d (None: no flight)."""
        a, b = i + DIRS[d][0], j + DIRS[d][1]
        if self.altitude[i, j] is None or self.altitude[a, b] is None:
            return None
        length = self.res * (math.sqrt(2) if d % 2 else 1.0)
        return float(self.m.air_profile(length, self.altitude[a, b] - self.altitude[i, j]).team_wh)

    def _build(self):
        m, H = self.m, self.H
        # an undock is priced with the stop of the drive before it and its leg's acceleration and braking
        leg = float(m.departure(0.0).team_wh - m.air(0.0).team_wh)
        undock, dock = float(m.undock().team_wh + m.stop().team_wh) + leg, float(m.dock().team_wh)
        turn = float(m.turn(math.pi / 4).team_wh)
        for layer in range(self.layers):
            for i in range(self.rows):
                for j in range(self.cols):
                    self._ground_edges(layer, i, j, turn)
                    if not m.flies:
                        continue
                    for h in range(H):
                        can_dock = self.transition[h, i, j] and (not m.lands_only_at_goal or (i, j) == self.goal)
                        if can_dock:
                            descent = float(self.m.transition_rise("dock", self.rise[i, j]).team_wh)
                            self.edges["a", layer, i, j].append((("g", layer, h, i, j), dock + descent))
                        if self._can_undock(h, i, j):
                            self.edges["g", layer, h, i, j].append((("t", layer, i, j), 0.0))
                    for d in range(8):
                        a, b = i + DIRS[d][0], j + DIRS[d][1]
                        if self._inside(a, b) and self._air_step(i, j, d) is not None:
                            self.edges["a", layer, i, j].append((("a", layer, a, b), self._air_step(i, j, d)))
                    if any(self._can_undock(h, i, j) for h in range(H)):
                        self._climb_edges(layer, i, j, undock)

    def _can_undock(self, h, i, j):
        return self.valid[h, i, j] and self._clear_site(i, j) if self.m.lands_only_at_goal else self.transition[h, i, j]

    def _ground_edges(self, layer, i, j, turn):
        if not self.m.drives:
            return
        for h in range(self.H):
            if not self.valid[h, i, j]:
                continue
            for d in (h, h + 4):
                a, b = i + DIRS[d][0], j + DIRS[d][1]
                if self._inside(a, b) and self.valid[h, a, b]:
                    self.edges["g", layer, h, i, j].append((("g", layer, h, a, b), self._step_cost(i, j, d)))
        length, width = self.m.footprint_m
        for h in range(self.H):
            h2 = (h + 1) % 4
            if not (self.valid[h, i, j] and self.valid[h2, i, j]):
                continue
            sweep = _sweep_cells(length, width, h * math.pi / 4, (h + 1) * math.pi / 4, self.res)
            if all(self._inside(i + di, j + dj) and self.free[i + di, j + dj] for di, dj in sweep):
                self.edges["g", layer, h, i, j].append((("g", layer, h2, i, j), turn))
                self.edges["g", layer, h2, i, j].append((("g", layer, h, i, j), turn))

    def _climb_edges(self, layer, i, j, undock):
        """takeoff(x) -> climb states (x + n e_d, d, n) -> air after K straight steps."""
        target = layer - 1 if self.layers > 1 else layer
        if target < 0:
            return
        undock += float(self.m.transition_rise("undock", self.rise[i, j]).team_wh)  # from the site's altitude
        if self.K == 0:
            self.edges["t", layer, i, j].append((("a", target, i, j), undock))
            return
        for d in range(8):
            prev, cost = ("t", layer, i, j), undock
            for n in range(1, self.K + 1):
                a, b = i + n * DIRS[d][0], j + n * DIRS[d][1]
                if not self._inside(a, b):
                    break
                step = self._air_step(a - DIRS[d][0], b - DIRS[d][1], d)
                if step is None:
                    break
                state = ("a", target, a, b) if n == self.K else ("c", target, i, j, d, n)
                self.edges[prev].append((state, cost + step))
                prev, cost = state, 0.0

    def _dijkstra(self):
        reverse = defaultdict(list)
        for s, out in self.edges.items():
            for t, c in out:
                reverse[t].append((s, c))
        value = {}
        heap = []
        gi, gj = self.goal
        for layer in range(self.layers):
            for h in range(self.H):
                if self.valid[h, gi, gj]:
                    heap.append((0.0, ("g", layer, h, gi, gj)))
        heapq.heapify(heap)
        while heap:
            v, s = heapq.heappop(heap)
            if s in value:
                continue
            value[s] = v
            for p, c in reverse[s]:
                if p not in value:
                    heapq.heappush(heap, (v + c, p))
        return value

    def lattice_values(self, lattice) -> np.ndarray:
        """The reference's V in the lattice's state numbering (inf where the reference has no value)."""
        out = np.full(lattice.n_states, np.inf)
        for s, v in self.value.items():
            if s[0] == "g":
                _, layer, h, i, j = s
                out[lattice.state(h, i, j, layer)] = v
            elif s[0] == "a":
                _, layer, i, j = s
                out[lattice.state(self.H, i, j, layer)] = v
            elif s[0] == "t":
                _, layer, i, j = s
                out[lattice.state(self.H + 1, i, j, layer)] = v
        return out
