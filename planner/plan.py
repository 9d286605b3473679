"""Plans: one cost-to-go per goal and platform, then a minimum-energy route per start.

:class:`Planner` builds the lattice of a platform on a terrain map, runs the reverse Dijkstra from the
goal once, and reads any number of starts' routes from it (:meth:`Planner.route`). :func:`plan` does that
for a list of starts and returns a :class:`Plan` that records the parameters it used;
:func:`compare_platforms` plans the four platforms side by side.

Coordinates are metres in the map frame (``(x, y)``, see :mod:`planner.grid`). A start or goal outside
the map, on an obstacle or on an unobserved cell raises :class:`~planner.errors.InputError` naming which
one and where; a start the goal cannot be reached from gets a route with ``feasible`` False and a reason.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.energy import battery_warnings
from planner.errors import InputError
from planner.fence import Fence, rasterize
from planner.lattice import (
    DIRECTIONS,
    TURN_STEP_RAD,
    Lattice,
    build_lattice,
    ground_edge_geometry,
    straight_path,
)
from planner.platforms import PLATFORMS, EdgeEnergy, PlatformModel, PlatformParams, platform_model
from planner.route import Mode, Route, Segment, Transition
from planner.search import CostToGo, cost_to_go
from planner.terrain import TerrainMap

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
XY = tuple[float, float]

# direction index of a one-cell step (di, dj): _STEP_DIRECTION[di + 1, dj + 1]
_STEP_DIRECTION = np.full((3, 3), -1, dtype=np.int64)
for _d, (_di, _dj) in enumerate(DIRECTIONS):
    _STEP_DIRECTION[_di + 1, _dj + 1] = _d


def locate(terrain: TerrainMap, xy: XY, what: str, *, over_anything: bool = False) -> tuple[int, int]:
    """Cell ``(i, j)`` of ``xy`` (m); :class:`InputError` naming ``what`` if it is off the map, unobserved or
    on an obstacle (``over_anything``: only off the map, for a team in the air)."""
    x, y = (float(v) for v in xy)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"{what} ({x}, {y}) is not a finite position")
    grid = terrain.grid
    (i,), (j,) = grid.cell_of([x], [y])
    if not grid.contains(i, j):
        x0, x1, y0, y1 = grid.extent
        raise InputError(f"{what} ({x:g}, {y:g}) is outside the map (x {x0:g} .. {x1:g} m, y {y0:g} .. {y1:g} m)")
    if over_anything:
        return int(i), int(j)
    if not terrain.observed[i, j]:
        raise InputError(f"{what} ({x:g}, {y:g}) is on an unobserved cell (row {i}, column {j})")
    if terrain.obstacle[i, j]:
        raise InputError(f"{what} ({x:g}, {y:g}) is on an obstacle cell (row {i}, column {j})")
    return int(i), int(j)


class Planner:
    """The cost-to-go of one platform towards one goal on one map; routes for any number of starts.

    Construction validates the goal, builds the lattice and runs the search (the expensive part, once);
    :meth:`route` then costs a few milliseconds per start.
    """

    def __init__(
        self,
        terrain: TerrainMap,
        goal: XY,
        *,
        platform: str = "harp",
        overrides: dict[str, Any] | None = None,
        fence: Fence | None = None,
    ) -> None:
        self.terrain = terrain
        self.fence = fence or None
        self.goal = (float(goal[0]), float(goal[1]))
        self.model: PlatformModel = platform_model(platform, overrides)
        self.goal_cell = self.check_position(self.goal, "goal")
        self.lattice: Lattice = build_lattice(terrain, self.model, self.fence)
        self.cost_to_go: CostToGo = cost_to_go(self.lattice, self.goal_cell)
        # observed layers (NaN elsewhere), shared by every route read from this cost-to-go
        self._elevation = np.where(terrain.observed, terrain.elevation, np.nan)
        self._roughness = np.where(terrain.observed, np.nan_to_num(terrain.roughness), np.nan)

    @property
    def platform(self) -> str:
        return self.model.name

    @property
    def params(self) -> PlatformParams:
        return self.model.params

    def ground_layer(self) -> FloatArray:
        """``(rows, cols)`` cost-to-go (Wh) in ground mode, min over headings and bookkeeping; inf: infeasible."""
        return self.cost_to_go.ground_layer()

    def air_layer(self) -> FloatArray:
        """``(rows, cols)`` cost-to-go (Wh) in the air; inf where flight cannot reach the goal."""
        return self.cost_to_go.air_layer()

    def check_position(self, xy: XY, what: str) -> tuple[int, int]:
        """The cell of a start or goal ``xy`` (m); :class:`InputError` naming ``what`` if it is off the map,
        unobserved, on an obstacle, outside the fence, or under a ceiling lower than what stands there."""
        i, j = locate(self.terrain, xy, what)
        if self.fence is not None:
            self.fence.check_position(xy, what)
        if self.model.flies:
            ceiling = min(self.model.lattice.ceiling_m, self.fence.keep_in_ceiling_m if self.fence else math.inf)
            standing = float(self.terrain.surface[i, j] - self.terrain.elevation[i, j])
            if standing > ceiling:
                raise InputError(
                    f"the ceiling at the {what} ({ceiling:g} m above ground) is below what stands there, "
                    f"{standing:.1f} m above ground: raise the ceiling or move the {what}"
                )
        return i, j

    def route(self, start: XY, what: str = "start") -> Route:
        """The minimum-energy route from ``start`` (m), or an infeasible :class:`Route` with the reason."""
        start = (float(start[0]), float(start[1]))
        i, j = self.check_position(start, what)
        if self.lattice.ground_valid[i, j].any():
            state = self.cost_to_go.start_state(i, j)
            if np.isfinite(self.cost_to_go.value[state]):
                return self._assemble(start, self.cost_to_go.states_from(state))
        return Route(start=start, feasible=False, reason=self._why_infeasible(i, j))

    def route_from(self, position: XY, mode: Mode, heading_deg: float | None = None) -> Route:
        """The minimum-energy route on from where the team is now, read from the cost-to-go (no new search):
        at ``position`` (m), assembled on the ground (``mode`` "ground": the heading class nearest
        ``heading_deg`` when that state can reach the goal, else the best heading) or in formation flight
        ("air"). Used to re-plan a mission in flight; an infeasible :class:`Route` says why."""
        start = (float(position[0]), float(position[1]))
        i, j = locate(self.terrain, start, "the team's position", over_anything=mode == "air")
        lat, value = self.lattice, self.cost_to_go.value
        top = lat.layers - 1
        if mode == "air":
            state = lat.state(lat.headings, i, j, top)
        else:
            state = self.cost_to_go.start_state(i, j)
            if heading_deg is not None and lat.headings > 1:
                nearest = lat.state(round(heading_deg / math.degrees(TURN_STEP_RAD)) % lat.headings, i, j, top)
                state = nearest if np.isfinite(value[nearest]) else state
        if not np.isfinite(value[state]):
            where = "in the air" if mode == "air" else "on the ground"
            reason = f"no route reaches the goal from the team's position {where}"
            return Route(start=start, feasible=False, reason=self._goal_problem() or reason)
        return self._assemble(start, self.cost_to_go.states_from(state))

    def with_goal(self, goal: XY) -> Planner:
        """This planner's lattice (with any docking sites left out) searched again towards another goal:
        seconds on a large map, so call it off the event loop. :class:`InputError` if the goal is off the map,
        unobserved, on an obstacle, or the platform does not fit or cannot land there."""
        other = copy.copy(self)
        other.goal = (float(goal[0]), float(goal[1]))
        other.goal_cell = other.check_position(other.goal, "goal")
        problem = other._goal_problem()
        if problem is not None:
            raise InputError(problem)
        other.cost_to_go = cost_to_go(self.lattice, other.goal_cell)
        return other

    def without_dock_sites(self, sites: list[XY], radius_m: float) -> Planner:
        """This planner with docking forbidden within ``radius_m`` of each site (where docking failed), its
        cost-to-go searched again: seconds on a large map, so call it off the event loop."""
        xs, ys = self.terrain.grid.axes()
        keep = np.ones(self.terrain.grid.shape, dtype=bool)
        for x, y in sites:
            keep &= (xs[None, :] - x) ** 2 + (ys[:, None] - y) ** 2 > radius_m**2
        other = copy.copy(self)
        other.lattice = dataclasses.replace(self.lattice, dock_ok=self.lattice.dock_ok & keep[:, :, None])
        other.cost_to_go = cost_to_go(other.lattice, self.goal_cell)
        return other

    def with_objects(self, boxes: list[tuple[float, float, float, float, float]]) -> Planner:
        """This planner with objects the map does not hold put onto it (an operator's report of a parked
        vehicle or a fallen tree), its lattice built and searched again: seconds on a large map, so call it
        off the event loop. Each box is ``(x0, y0, x1, y1, height_m)`` (m, map frame; height over the highest
        ground under it): its cells are obstacles to the footprint, no landing site, and stand ``height_m``
        tall to flight. Docking sites left out before stay out. :class:`InputError` if one covers the goal."""
        t = self.terrain
        xs, ys = t.grid.axes()
        half = t.resolution / 2
        covered = np.zeros(t.shape, dtype=bool)
        surface = np.array(t.surface if t.surface.shape == t.shape else np.where(t.observed, t.elevation, np.nan))
        for x0, y0, x1, y1, height in boxes:
            inside = ((xs[None, :] + half >= min(x0, x1)) & (xs[None, :] - half <= max(x0, x1))) & (
                (ys[:, None] + half >= min(y0, y1)) & (ys[:, None] - half <= max(y0, y1))
            )
            if not inside.any():
                raise InputError(f"the object at ({x0:g}, {y0:g}) .. ({x1:g}, {y1:g}) m is off the map")
            ground = t.elevation[inside]
            top = (float(np.nanmax(ground)) if np.isfinite(ground).any() else 0.0) + float(height)
            surface[inside] = np.fmax(surface[inside], top)
            covered |= inside
        if covered[self.goal_cell]:
            raise InputError("the reported object covers the goal: change the goal first")
        terrain = dataclasses.replace(
            t, obstacle=t.obstacle | covered, unsafe_landing=t.unsafe_landing | covered, surface=surface
        )
        other = copy.copy(self)
        other.terrain = terrain
        lattice = build_lattice(terrain, self.model, self.fence)
        other.lattice = dataclasses.replace(lattice, dock_ok=lattice.dock_ok & self.lattice.dock_ok)
        other.cost_to_go = cost_to_go(other.lattice, self.goal_cell)
        return other

    # --- reasons ---------------------------------------------------------------------------------------

    def _body(self) -> str:
        length, width = self.model.footprint_m
        what = "payload module" if self.model.name == "aerial" else "assembled vehicle"
        return f"{what} ({length:g} x {width:g} m)"

    def _why_not_fit(self) -> str:
        if self.model.drives:
            return "its footprint touches obstacle, unobserved or off-map cells, or pitch/roll exceed the limits"
        return "its footprint touches obstacle, unobserved or off-map cells"

    def _why_infeasible(self, i: int, j: int) -> str:
        goal = self._goal_problem()
        if goal is not None:
            return goal
        if not self.lattice.ground_valid[i, j].any():
            return f"the {self._body()} does not fit at the start at any heading ({self._why_not_fit()})"
        return self._unreachable()

    def _goal_problem(self) -> str | None:
        gi, gj = self.goal_cell
        if not self.lattice.ground_valid[gi, gj].any():
            return f"the {self._body()} does not fit at the goal at any heading ({self._why_not_fit()})"
        if self.model.lands_only_at_goal and not self.lattice.dock_ok[gi, gj].any():
            tol = self.model.lattice.landing_tolerance_m
            return (
                f"the payload cannot land at the goal: its footprint grown by the {tol:g} m landing tolerance "
                "touches unsafe-landing cells"
            )
        return None

    def _unreachable(self) -> str:
        legs = self.model.lattice.max_flight_legs
        if not self.model.flies:
            return "no ground route reaches the goal from this start: the ground layer is cut between them"
        if legs is not None:
            return f"the goal cannot be reached from this start with at most {legs} flight leg(s)"
        if not self.model.drives:
            return "no flight from this start reaches the goal"
        return (
            "the goal cannot be reached from this start: no ground route, and no pair of safe transition "
            "sites links the start's and the goal's ground regions by air"
        )

    # --- route assembly --------------------------------------------------------------------------------

    def _assemble(self, start: XY, states: IntArray) -> Route:
        _, kind, ci, cj = self.lattice.decode(states)
        edges = _classify_edges(self.lattice, kind, ci, cj)
        energy = self._edge_energies(edges, ci, cj)
        return _route_from_edges(self, start, kind, ci, cj, edges, energy)

    def _edge_energies(self, edges: _Edges, ci: IntArray, cj: IntArray) -> _EdgeEnergy:
        """Energy of every edge of the route: the team's as the search priced it, and each module's share.

        The undock energy sits on the climb-out edge, next to its air steps, and is kept apart as a
        transition energy, like the dock energy.
        """
        lat, model = self.lattice, self.model
        out = _EdgeEnergy.zeros(edges.kind.size, model.modules)
        moves = edges.kind == MOVE
        if moves.any():
            i, j, d = ci[:-1][moves], cj[:-1][moves], edges.direction[moves]
            geometry = self._geometry(i * lat.grid.cols + j, d)
            out.put(moves, lat.move_cost[i, j, d], model.ground_move(*geometry))
        out.put(edges.kind == TURN, lat.turn_cost, model.turn(TURN_STEP_RAD))
        climbs = edges.kind == CLIMB
        if climbs.any():
            m = edges.direction[climbs]
            x_i, x_j = ci[:-1][climbs], cj[:-1][climbs]
            # the climb-out edge prices the undock up to the site's altitude with its steps (departure_extra):
            # that part is the undock's, as the team flies it, and the rest the leg's
            rise = model.transition_rise("undock", np.nan_to_num(lat.heights.rise[x_i, x_j]))
            departure = _plus(
                model.departure(lat.departure_steps * _step_lengths(lat, m)), self._climb_out_steps(x_i, x_j, m)
            )
            out.put(climbs, lat.departure_cost[m] + lat.climb_out_extra(x_i, x_j, m) - rise.team_wh, departure)
            out.put(climbs, model.undock().team_wh + rise.team_wh, _plus(model.undock(), rise), transition=True)
        undocks = edges.kind == UNDOCK
        if undocks.any():
            stop = model.stop()
            out.put(undocks, stop.team_wh, stop)  # the drive before the undock slows to a stop
        flights = edges.kind == FLY
        if flights.any():
            d = edges.direction[flights]
            i, j = ci[:-1][flights], cj[:-1][flights]
            dz = lat.air_altitude[ci[1:][flights], cj[1:][flights]] - lat.air_altitude[i, j]
            out.put(flights, lat.air_step(i, j, d), model.air_profile(_step_lengths(lat, d), dz))
        docks = edges.kind == DOCK
        if docks.any():
            site_i, site_j = ci[1:][docks], cj[1:][docks]
            descent = model.transition_rise("dock", np.nan_to_num(lat.heights.rise[site_i, site_j]))
            out.put(
                docks, lat.dock_cost + lat.dock_extra[site_i, site_j], _plus(model.dock(), descent), transition=True
            )
        return out

    def _climb_out_steps(self, i: IntArray, j: IntArray, m: IntArray) -> EdgeEnergy:
        """Per-module climbs and descents of the ``K`` steps of climb-outs ``m`` from takeoff cells ``(i, j)``
        beyond their level cruise, as :attr:`Lattice.climb_in` prices them for the team."""
        lat = self.lattice
        model = self.model
        total = model.transition_rise("undock", np.zeros(i.size))
        length = _step_lengths(lat, m)
        level = model.air(length)
        for step in range(lat.departure_steps):
            oi, oj = np.sign(lat.departure[m, 0]), np.sign(lat.departure[m, 1])
            a = lat.air_altitude[i + step * oi, j + step * oj]
            b = lat.air_altitude[i + (step + 1) * oi, j + (step + 1) * oj]
            total = _plus(total, _minus(model.air_profile(length, b - a), level))
        return total

    def flight_altitude(self, i: IntArray, j: IntArray) -> FloatArray:
        """Flight altitude (m, map frame) over cells ``(i, j)``: ``flight_clearance_m`` above the highest
        surface within the formation's reach (:mod:`planner.flight`)."""
        return self.lattice.air_altitude[i, j]

    def _geometry(self, cells: IntArray, d: IntArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:func:`ground_edge_geometry` of route steps from flat ``cells`` in per-step directions ``d``."""
        length, rough, grade = (np.empty(cells.size) for _ in range(3))
        for direction in np.unique(d):
            sel = d == direction
            length[sel], rough[sel], grade[sel] = ground_edge_geometry(
                self._elevation, self._roughness, self.terrain.resolution, cells[sel], int(direction)
            )
        return length, rough, grade


def _plus(a: EdgeEnergy, b: EdgeEnergy) -> EdgeEnergy:
    """The energies of two parts of one edge, summed (team and per module)."""
    return EdgeEnergy(a.team_wh + b.team_wh, {k: a.modules[k] + b.modules[k] for k in a.modules}, a.payload_key)


def _minus(a: EdgeEnergy, b: EdgeEnergy) -> EdgeEnergy:
    return EdgeEnergy(a.team_wh - b.team_wh, {k: a.modules[k] - b.modules[k] for k in a.modules}, a.payload_key)


def _step_lengths(lat: Lattice, d: IntArray) -> FloatArray:
    """Horizontal length (m) of one step in each direction of ``d`` (a climb-out index is its direction)."""
    res = lat.grid.resolution
    return np.where(np.asarray(d) % 2 == 1, res * math.sqrt(2.0), res)


MOVE, TURN, UNDOCK, CLIMB, FLY, DOCK = range(6)


@dataclass
class _Edges:
    """The route's edges, one per consecutive state pair: kind, and direction (or climb-out index)."""

    kind: IntArray
    direction: IntArray


@dataclass
class _EdgeEnergy:
    """Per edge (Wh): team and per-module energy of the segment it belongs to, and of its transition."""

    team: FloatArray
    modules: dict[str, FloatArray]
    transition_team: FloatArray
    transition_modules: dict[str, FloatArray]

    @classmethod
    def zeros(cls, n: int, modules: dict[str, int]) -> _EdgeEnergy:
        return cls(np.zeros(n), {m: np.zeros(n) for m in modules}, np.zeros(n), {m: np.zeros(n) for m in modules})

    def put(self, mask: NDArray[np.bool_], team_wh: Any, energy: EdgeEnergy, transition: bool = False) -> None:
        team, modules = (self.transition_team, self.transition_modules) if transition else (self.team, self.modules)
        team[mask] = team_wh
        for name, values in modules.items():
            values[mask] = energy.modules[name]


def _classify_edges(lat: Lattice, kind: IntArray, ci: IntArray, cj: IntArray) -> _Edges:
    h = lat.headings
    ground, air, takeoff = kind < h, kind == h, kind == h + 1
    di, dj = np.diff(ci), np.diff(cj)
    same = (di == 0) & (dj == 0)
    edge = np.full(di.size, -1, dtype=np.int64)
    edge[ground[:-1] & ground[1:] & ~same] = MOVE
    edge[ground[:-1] & ground[1:] & same] = TURN
    edge[ground[:-1] & takeoff[1:]] = UNDOCK
    edge[takeoff[:-1] & air[1:]] = CLIMB
    edge[air[:-1] & air[1:]] = FLY
    edge[air[:-1] & ground[1:]] = DOCK
    if (edge < 0).any():
        raise RuntimeError("the route has an edge the lattice does not define")
    direction = np.full(di.size, -1, dtype=np.int64)
    step = (edge == MOVE) | (edge == FLY)
    direction[step] = _STEP_DIRECTION[di[step] + 1, dj[step] + 1]
    climbs = np.flatnonzero(edge == CLIMB)
    if climbs.size:
        offsets = np.stack([di[climbs], dj[climbs]], axis=1)
        direction[climbs] = (lat.departure[None, :, :] == offsets[:, None, :]).all(axis=2).argmax(axis=1)
    return _Edges(edge, direction)


def _route_from_edges(
    planner: Planner, start: XY, kind: IntArray, ci: IntArray, cj: IntArray, edges: _Edges, energy: _EdgeEnergy
) -> Route:
    """Cut the route into ground and air segments at its transitions and total the energies."""
    lat, model = planner.lattice, planner.model
    key = model.payload_key
    lengths = np.zeros(edges.kind.size)
    steps = (edges.kind == MOVE) | (edges.kind == FLY)
    lengths[steps] = _step_lengths(lat, edges.direction[steps])
    climbs = edges.kind == CLIMB
    lengths[climbs] = lat.departure_steps * _step_lengths(lat, edges.direction[climbs])
    segments: list[Segment] = []
    transitions: list[Transition] = []
    cuts = np.flatnonzero((edges.kind == UNDOCK) | (edges.kind == DOCK))
    bounds = [0, *(cuts + 1).tolist(), kind.size]
    unspent = (0.0, 0.0)  # the stop before an undock where the route starts: no drive, the transition has it
    for a, b in itertools.pairwise(bounds):
        # states a .. b-1 are in one mode; edges a .. b-2 lie inside it, and the undock edge b-1 holds the
        # stop of the drive before it
        inner = slice(a, b - 1)
        priced = slice(a, b) if b < kind.size and edges.kind[b - 1] == UNDOCK else inner
        cells = _segment_cells(kind, ci, cj, edges, a, b)
        mode: Mode = "ground" if kind[a] < lat.headings else "air"
        if mode == "ground":
            z = planner.terrain.elevation[cells[:, 0], cells[:, 1]]
        else:
            z = planner.flight_altitude(cells[:, 0], cells[:, 1])
        x, y = lat.grid.cell_centers(cells[:, 0], cells[:, 1])
        team = float(energy.team[priced].sum())
        payload = float(energy.modules[key][priced].sum())
        # a segment of one point and no energy of its own (undocking where the route starts...) says
        # nothing, unless it is all there is (the start is the goal)
        if cells.shape[0] > 1 or float(energy.team[inner].sum()) > 0 or (b == kind.size and not segments):
            points = np.stack([x, y, z], axis=1)
            below = None
            if mode == "air" and lat.heights.top is not None:
                ground = np.where(planner.terrain.observed, planner.terrain.elevation, np.nan)[cells[:, 0], cells[:, 1]]
                below = np.stack([ground, lat.heights.top[cells[:, 0], cells[:, 1]]], axis=1)
            segments.append(Segment(mode, points, float(lengths[inner].sum()), team, payload, below))
        else:
            unspent = (team, payload)
        if b < kind.size:
            t = _transition(planner, kind, ci, cj, edges, energy, b - 1)
            transitions.append(
                dataclasses.replace(
                    t, team_energy_wh=t.team_energy_wh + unspent[0], payload_energy_wh=t.payload_energy_wh + unspent[1]
                )
            )
            unspent = (0.0, 0.0)
    modules = {
        name: float(energy.modules[name].sum() + energy.transition_modules[name].sum()) for name in model.modules
    }
    return Route(
        start=start,
        feasible=True,
        segments=segments,
        transitions=transitions,
        team_energy_wh=float(energy.team.sum() + energy.transition_team.sum()),
        payload_energy_wh=modules[key],
        ground_length_m=float(sum(s.length_m for s in segments if s.mode == "ground")),
        air_length_m=float(sum(s.length_m for s in segments if s.mode == "air")),
        module_energy_wh=modules,
        battery_warnings=[w.to_dict() for w in battery_warnings(modules, model.energy)],
    )


def _segment_cells(kind: IntArray, ci: IntArray, cj: IntArray, edges: _Edges, a: int, b: int) -> IntArray:
    """Cells ``(K, 2)`` a segment (states ``a .. b-1``) passes over, in order, without repeats from turns.

    A climb-out edge jumps ``K`` cells in a straight line: its intermediate cells are filled in.
    """
    cells = np.stack([ci[a:b], cj[a:b]], axis=1)
    climbs = np.flatnonzero(edges.kind[a : b - 1] == CLIMB) if b - 1 > a else np.zeros(0, np.int64)
    for k in climbs[::-1]:  # from the back, so earlier indices stay valid
        step = cells[k + 1] - cells[k]
        path = straight_path((int(cells[k, 0]), int(cells[k, 1])), (int(step[0]), int(step[1])))
        cells = np.concatenate([cells[: k + 1], path[1:-1], cells[k + 1 :]])
    keep = np.ones(cells.shape[0], dtype=bool)
    keep[1:] = (np.diff(cells, axis=0) != 0).any(axis=1)
    return cells[keep]


def _transition(
    planner: Planner, kind: IntArray, ci: IntArray, cj: IntArray, edges: _Edges, energy: _EdgeEnergy, k: int
) -> Transition:
    """The transition at edge ``k``: undock (ground -> takeoff) or dock (air -> ground).

    Its heading is the direction of the ground move next to it when there is one, else the heading class.
    """
    lat = planner.lattice
    undock = edges.kind[k] == UNDOCK
    ground_state = k if undock else k + 1
    heading = lat.heading_rad(int(kind[ground_state]))
    near = k - 1 if undock else k + 1
    if 0 <= near < edges.kind.size and edges.kind[near] == MOVE:
        heading = float(edges.direction[near]) * math.pi / 4
    x, y = lat.grid.cell_centers(ci[ground_state], cj[ground_state])
    priced = k + 1 if undock else k  # the undock energy sits on the climb-out edge after it
    retries, retry_team, retry_payload = (0.0, 0.0, 0.0) if undock else planner.model.dock_retry()
    return Transition(
        "undock" if undock else "dock",
        float(x),
        float(y),
        math.degrees(heading) % 360.0,
        float(energy.transition_team[priced]),
        float(energy.transition_modules[planner.model.payload_key][priced]),
        retries,
        retry_team,
        retry_payload,
    )


@dataclass
class Plan:
    """Routes of one platform from several starts to one goal, and the parameters they were planned with."""

    platform: str
    goal: XY
    params: PlatformParams
    routes: list[Route]
    planner: Planner

    def feasible_routes(self) -> list[Route]:
        return [r for r in self.routes if r.feasible]

    def mean_energy(self, attribute: str) -> float | None:
        """Mean of ``team_energy_wh`` or ``payload_energy_wh`` over the feasible routes (None if none)."""
        values = [getattr(r, attribute) for r in self.feasible_routes()]
        return float(np.mean(values)) if values else None

    def to_dict(self) -> dict[str, Any]:
        lat = self.planner.lattice
        return {
            "platform": self.platform,
            "goal": [self.goal[0], self.goal[1]],
            "params": self.params.to_dict(),
            "routes": [r.to_dict() for r in self.routes],
            "fence": None if self.planner.fence is None else self.planner.fence.to_geojson(),
            "mean_payload_energy_wh": self.mean_energy("payload_energy_wh"),
            "mean_team_energy_wh": self.mean_energy("team_energy_wh"),
            "lattice": {
                "shape": [lat.grid.rows, lat.grid.cols],
                "resolution": lat.grid.resolution,
                "headings": lat.headings,
                "flight_leg_layers": lat.layers,
                "climb_out_steps": lat.departure_steps,
                "states": lat.state_count,
                "reachable_states": int(np.isfinite(self.planner.cost_to_go.value).sum()),
            },
        }


def compile_kernels() -> None:
    """Plan a tiny flat field, on the ground and from the air, so numba compiles the search kernels (or loads
    them from its disk cache, about half a second). A first compile holds the GIL for seconds: a server does
    this once as it starts, before a mission's threads (MAVLink links and their watchdogs) need the CPU."""
    shape = (6, 12)
    flat = np.zeros(shape)
    clear = np.zeros(shape, dtype=bool)
    terrain = TerrainMap(
        elevation=flat, roughness=flat + 0.01, count=np.full(shape, 10, np.int32), observed=~clear,
        obstacle=clear, unsafe_landing=clear, slope=flat, resolution=1.0, origin=(0.0, 0.0),
    )  # fmt: skip
    tiny = {"lattice": {"vehicle_length_m": 0.5, "vehicle_width_m": 0.5, "rover_size_m": 0.25}}
    planner = Planner(terrain, (10.5, 2.5), overrides=tiny)
    planner.route_from((1.5, 2.5), "ground", 0.0)
    planner.route_from((5.5, 2.5), "air")


def plan(
    terrain: TerrainMap,
    goal: XY,
    starts: list[XY],
    *,
    platform: str = "harp",
    overrides: dict[str, Any] | None = None,
    fence: Fence | None = None,
) -> Plan:
    """Plan ``platform``'s minimum-energy routes from every start to ``goal`` on one cost-to-go, inside
    ``fence`` if given."""
    if not starts:
        raise InputError("give at least one start")
    names = [f"start {k}" if len(starts) > 1 else "start" for k in range(1, len(starts) + 1)]
    if fence:
        rasterize(fence, terrain.grid)  # a fence that leaves nothing open says so before any start is judged
    locate(terrain, goal, "goal")
    for name, start in zip(names, starts, strict=True):
        locate(terrain, start, name)  # fail on a bad start before the search, not after
        if fence:
            fence.check_position((float(start[0]), float(start[1])), name)
    planner = Planner(terrain, goal, platform=platform, overrides=overrides, fence=fence)
    routes = [planner.route(s, name) for name, s in zip(names, starts, strict=True)]
    return Plan(planner.platform, planner.goal, planner.params, routes, planner)


def compare_platforms(
    terrain: TerrainMap,
    goal: XY,
    starts: list[XY],
    *,
    overrides: dict[str, Any] | None = None,
    fence: Fence | None = None,
) -> dict[str, Plan]:
    """:func:`plan` for every platform (``harp``, ``monolithic``, ``aerial``, ``ground``) on the same inputs."""
    return {name: plan(terrain, goal, starts, platform=name, overrides=overrides, fence=fence) for name in PLATFORMS}
