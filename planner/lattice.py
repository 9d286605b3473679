"""The hybrid air-ground lattice: which states exist and what every edge costs (paper, Method and Appendix).

Grid convention: :mod:`planner.grid` (row ``i`` along y, column ``j`` along x). Directions ``d = 0..7``
point counter-clockwise from +x in 45 degree steps: ``(di, dj) = DIRECTIONS[d]``.

States, per flight-leg layer (one layer, or ``max_flight_legs + 1`` when legs are capped):

- ``ground(h, i, j)``: the vehicle stands on cell ``(i, j)`` with heading class ``h``. Assembled vehicles
  have ``H = 4`` classes, ``h * 45`` degrees modulo 180 (a tracked vehicle drives both ways along its
  axis, and its rectangle is symmetric); the aerial platform's parked payload has ``H = 1``.
  A ground state exists where the footprint at that heading lies on observed, non-obstacle cells inside
  the map and the pitch and roll on its four support points (the rovers) are within limits.
- ``air(i, j)``: the team flies over cell ``(i, j)`` at its flight altitude: ``flight_clearance_m`` above the
  highest surface (ground, walls, crowns) within the formation's reach (:mod:`planner.flight`). Aerial
  edges join all 8 neighbours wherever that altitude is under the ceiling: flying over unobserved cells is
  allowed. The altitude is a property of the cell, not a state: an air step costs its cruise plus the climb
  or descent between its cells' altitudes.
- ``takeoff(i, j)``: a bookkeeping state between undocking at ``(i, j)`` and free flight (see below).

Edges (costs in Wh of the whole team, from :class:`~planner.platforms.PlatformModel`):

- ground moves along the heading axis (``d = h`` or ``h + 4``); the swept footprint of a one-cell move
  along the vehicle's own axis is the union of its footprints at both ends, so the move is feasible when
  both ground states exist;
- turns in place between neighbouring heading classes (45 degrees), feasible when the footprint swept
  by the rotation stays free; their cost is the turn energy;
- dock (air to ground) and undock (ground to takeoff): only where the assembled footprint, grown by the
  landing tolerance, lies outside the unsafe-landing set ``L`` (and the ground state exists) and the cell's
  flight altitude is under the ceiling. Next to something tall the team climbs straight up from the site,
  gathered in its docking geometry, to the cell's flight altitude before it spreads (and gathers there
  before it descends to dock): that climb or descent beyond the plain cruise height is priced on the edge. For the
  monolithic vehicle they are a plain landing and takeoff; the aerial platform's payload takes off where
  it stands and lands only at the goal, on its own footprint (the search masks ``dock_ok`` to the goal);
- minimum flight leg: after takeoff at ``x`` the team climbs out straight, ``K = ceil(min_flight_leg_m /
  res)`` air steps in one of the 8 directions, before it may land or turn; so every leg is at least
  ``min_flight_leg_m`` long. The climb-out states (bookkeeping states ``(cell, direction, steps flown)``
  in a plain lattice) have one successor each, so they are folded into 8 edges ``takeoff(x) ->
  air(x + K e_d)`` costing the undock energy plus ``K`` air steps. A straight climb-out costs nothing
  against free flight for landing sites at least ``2K`` cells (Chebyshev) away (an octile path to them
  starts with ``K`` equal steps); closer hops pay a little more than the octile distance.

Modes a platform may not use (``LatticeParams.allowed_modes``) get no edges: their states stay unreachable.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.fence import Fence, FenceRaster, rasterize
from planner.flight import FlightHeights, flight_heights
from planner.grid import Grid
from planner.platforms import PlatformModel
from planner.terrain import TerrainMap

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

DIRECTIONS = np.array([(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)], dtype=np.int64)
"""``(di, dj)`` of direction ``d``: ``d * 45`` degrees counter-clockwise from +x."""
ASSEMBLED_HEADINGS = 4
TURN_STEP_RAD = math.pi / 4
SWEEP_STEP_DEG = 0.25


def direction_length(d: int, resolution: float) -> float:
    """Horizontal length (m) of one step in direction ``d``."""
    return resolution * (math.sqrt(2.0) if d % 2 else 1.0)


# --- footprints -----------------------------------------------------------------------------------------


def rectangle_contains(dx: FloatArray, dy: FloatArray, length: float, width: float, heading_rad: float) -> BoolArray:
    """Whether offsets ``(dx, dy)`` (m) lie in a ``length x width`` rectangle centred at 0, long axis at heading."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    along = dx * c + dy * s
    across = -dx * s + dy * c
    eps = 1e-9
    return (np.abs(along) <= length / 2 + eps) & (np.abs(across) <= width / 2 + eps)


def _reach(length: float, width: float, resolution: float) -> int:
    """Cells from the centre that bound a ``length x width`` rectangle at any heading."""
    return math.ceil(math.hypot(length, width) / 2 / resolution) + 1


def _candidate_offsets(length: float, width: float, resolution: float) -> tuple[IntArray, IntArray]:
    reach = _reach(length, width, resolution)
    di, dj = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    return di.ravel().astype(np.int64), dj.ravel().astype(np.int64)


@functools.lru_cache(maxsize=256)
def footprint_offsets(length: float, width: float, heading_rad: float, resolution: float) -> IntArray:
    """Cells ``(di, dj)`` (``(M, 2)``, read-only) whose centres lie in the rectangle at ``heading_rad``,
    centred on a cell. Cached: it depends on the vehicle and the resolution only."""
    di, dj = _candidate_offsets(length, width, resolution)
    dx, dy = (dj * resolution).astype(np.float64), (di * resolution).astype(np.float64)
    inside = rectangle_contains(dx, dy, length, width, heading_rad)
    return _read_only(np.stack([di[inside], dj[inside]], axis=1))


def _read_only(a: IntArray) -> IntArray:
    a.flags.writeable = False
    return a


@functools.lru_cache(maxsize=256)
def sweep_offsets(length: float, width: float, heading0_rad: float, heading1_rad: float, resolution: float) -> IntArray:
    """Cells (``(M, 2)``, read-only) covered by the rectangle while it rotates in place from ``heading0`` to
    ``heading1``.

    The rotation is sampled every 0.25 degrees, both ends included. Cached like :func:`footprint_offsets`.
    """
    di, dj = _candidate_offsets(length, width, resolution)
    steps = max(2, math.ceil(abs(math.degrees(heading1_rad - heading0_rad)) / SWEEP_STEP_DEG) + 1)
    angles = np.linspace(heading0_rad, heading1_rad, steps)[:, None]
    x, y = dj * resolution, di * resolution
    along = x * np.cos(angles) + y * np.sin(angles)
    across = -x * np.sin(angles) + y * np.cos(angles)
    eps = 1e-9
    inside = ((np.abs(along) <= length / 2 + eps) & (np.abs(across) <= width / 2 + eps)).any(axis=0)
    return _read_only(np.stack([di[inside], dj[inside]], axis=1))


def row_intervals(offsets: IntArray) -> IntArray:
    """The offsets as runs ``(di, dj_lo, dj_hi)`` (``(R, 3)``) of consecutive columns per row."""
    if offsets.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    order = np.lexsort((offsets[:, 1], offsets[:, 0]))
    rows, cols = offsets[order, 0], offsets[order, 1]
    starts = np.ones(rows.size, dtype=bool)
    starts[1:] = (np.diff(rows) != 0) | (np.diff(cols) > 1)
    first = np.flatnonzero(starts)
    last = np.concatenate([first[1:], [rows.size]]) - 1
    return np.stack([rows[first], cols[first], cols[last]], axis=1).astype(np.int64)


@dataclass(frozen=True)
class FreeRuns:
    """How many consecutive ``free`` cells start at each cell and run towards +j (towards +x).

    ``runs`` is the ``(rows + 2 margin, cols + 2 margin)`` count for the grid padded by ``margin`` blocked
    cells; a footprint row run ``[lo, hi]`` at offset ``di`` is free iff the count where it starts is at
    least ``hi - lo + 1``: one lookup per row run of a footprint.
    """

    runs: NDArray[np.int32]
    margin: int
    shape: tuple[int, int]

    @classmethod
    def of(cls, free: BoolArray, margin: int) -> FreeRuns:
        padded = np.pad(free, margin, constant_values=False)
        width = padded.shape[1]
        index = np.broadcast_to(np.arange(width, dtype=np.int32), padded.shape)
        blocked_at = np.where(padded, np.int32(width), index)
        next_blocked = np.minimum.accumulate(blocked_at[:, ::-1], axis=1)[:, ::-1]
        return cls((next_blocked - index).astype(np.int32), margin, free.shape)

    def fits(self, offsets: IntArray) -> BoolArray:
        """``(rows, cols)``: every cell of the footprint ``offsets``, centred on the cell, is free."""
        rows, cols = self.shape
        m = self.margin
        if offsets.size and int(np.abs(offsets).max()) > m:
            raise ValueError(f"footprint reaches {int(np.abs(offsets).max())} cells, beyond the margin {m}")
        ok = np.ones((rows, cols), dtype=bool)
        for di, lo, hi in row_intervals(offsets):
            ok &= self.runs[m + di : m + di + rows, m + lo : m + lo + cols] >= hi - lo + 1
        return ok


def footprint_fits(free: BoolArray, offsets: IntArray) -> BoolArray:
    """``(rows, cols)``: whether every cell of the footprint ``offsets`` centred on a cell is ``free``.

    Cells outside the grid are not free. See :class:`FreeRuns` to test several footprints on one mask.
    """
    margin = int(np.abs(offsets).max()) if offsets.size else 0
    return FreeRuns.of(free, margin).fits(offsets)


# --- attitude -------------------------------------------------------------------------------------------


def support_steps(heading_class: int, length: float, width: float, rover: float, resolution: float) -> tuple[int, int]:
    """Steps ``(n_along, n_across)`` from the centre to the rovers' cells along the heading's 8-directions.

    A rover's centre sits ``(length - rover) / 2`` along and ``(width - rover) / 2`` across the vehicle's
    centre; each is rounded to whole steps in directions ``h`` and ``h + 2``. A count of 0 (the vehicle is
    about one cell across) leaves that axis's attitude to the map's slope and step classification.
    """
    step_along = direction_length(heading_class, resolution)
    step_across = direction_length(heading_class + 2, resolution)
    n_along = round((length - rover) / 2 / step_along)
    n_across = round((width - rover) / 2 / step_across)
    return n_along, n_across


def _shifted(values: FloatArray, di: int, dj: int, outside: float = np.nan) -> FloatArray:
    """``out[i, j] = values[i + di, j + dj]``, ``outside`` (NaN) beyond the grid."""
    out = np.full(values.shape, outside)
    here, there = _overlap(values.shape, di, dj)
    out[here] = values[there]
    return out


def support_rises(
    elevation: FloatArray, heading_class: int, length: float, width: float, rover: float, resolution: float
) -> tuple[FloatArray, FloatArray, float, float]:
    """Rise (m) of the vehicle along and across its heading on every cell, and the baselines (m) they span.

    The four rovers rest on the cells ``centre +- n_along e_h +- n_across e_(h+2)`` (see
    :func:`support_steps`): the along rise is front pair's mean height minus the back pair's, the across
    rise left minus right. NaN where a support cell is unobserved or off the grid; 0 along an axis with no
    support steps.
    """
    n_along, n_across = support_steps(heading_class, length, width, rover, resolution)
    ea, ec = DIRECTIONS[heading_class], DIRECTIONS[(heading_class + 2) % 8]
    reach = int(n_along * np.abs(ea).max() + n_across * np.abs(ec).max())
    rows, cols = elevation.shape
    padded = np.pad(elevation.astype(np.float64, copy=False), reach, constant_values=np.nan)
    z = {}
    for sa in (1, -1):
        for sc in (1, -1):
            di = int(sa * n_along * ea[0] + sc * n_across * ec[0])
            dj = int(sa * n_along * ea[1] + sc * n_across * ec[1])
            z[sa, sc] = padded[reach + di : reach + di + rows, reach + dj : reach + dj + cols]
    rise_along = (z[1, 1] + z[1, -1] - z[-1, 1] - z[-1, -1]) / 2
    rise_across = (z[1, 1] + z[-1, 1] - z[1, -1] - z[-1, -1]) / 2
    base_along = 2 * n_along * direction_length(heading_class, resolution)
    base_across = 2 * n_across * direction_length(heading_class + 2, resolution)
    return rise_along, rise_across, base_along, base_across


def attitude_deg(
    elevation: FloatArray, heading_class: int, length: float, width: float, rover: float, resolution: float
) -> tuple[FloatArray, FloatArray]:
    """Pitch and roll (deg, ``(rows, cols)``) of the vehicle at heading class ``h`` on every cell.

    Pitch and roll are the slopes of :func:`support_rises` over their baselines; NaN where unknown (and
    along an axis the grid cannot resolve).
    """
    along, across, base_along, base_across = support_rises(elevation, heading_class, length, width, rover, resolution)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.degrees(np.arctan(along / base_along)), np.degrees(np.arctan(across / base_across))


def attitude_within(elevation: FloatArray, heading_class: int, model: PlatformModel, resolution: float) -> BoolArray:
    """``(rows, cols)``: pitch and roll at heading class ``h`` are within the platform's limits (and known)."""
    lat = model.lattice
    length, width = model.footprint_m
    along, across, base_along, base_across = support_rises(
        elevation, heading_class, length, width, lat.rover_size_m, resolution
    )
    with np.errstate(invalid="ignore"):
        pitch_ok = np.abs(along) <= base_along * math.tan(math.radians(lat.max_pitch_deg))
        roll_ok = np.abs(across) <= base_across * math.tan(math.radians(lat.max_roll_deg))
    return pitch_ok & roll_ok


# --- edges ----------------------------------------------------------------------------------------------


def ground_edge_geometry(
    elevation: FloatArray, roughness: FloatArray, resolution: float, cells: IntArray, d: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Surface length (m), roughness (m) and grade (rad, uphill > 0) of one step from ``cells`` in direction ``d``.

    ``cells`` are flat indices ``i * cols + j`` into the ``(rows, cols)`` maps; the step must stay on the
    grid. Grade from the cell-centre elevations, roughness the mean of both cells', length along the
    surface ``sqrt(run^2 + rise^2)``.
    """
    cols = elevation.shape[1]
    di, dj = (int(v) for v in DIRECTIONS[d])
    to = cells + di * cols + dj
    h, r = elevation.ravel(), roughness.ravel()
    run = direction_length(d, resolution)
    rise = h[to] - h[cells]
    return np.sqrt(run * run + rise * rise), 0.5 * (r[to] + r[cells]), np.arctan(rise / run)


def departure_offsets(k: int) -> tuple[IntArray, NDArray[np.int64]]:
    """Offsets ``(M, 2)`` where a climb-out of ``k`` straight steps ends, and whether each is diagonal.

    ``k = 0`` (no minimum leg) gives the takeoff cell itself.
    """
    if k == 0:
        return np.zeros((1, 2), dtype=np.int64), np.zeros(1, dtype=np.int64)
    return k * DIRECTIONS, np.arange(8, dtype=np.int64) % 2


def straight_path(start: tuple[int, int], offset: tuple[int, int]) -> IntArray:
    """Cells ``(n + 1, 2)`` from ``start`` along a straight 8-direction ``offset`` (both ends included)."""
    n = max(abs(offset[0]), abs(offset[1]))
    steps = np.arange(n + 1)[:, None] * np.sign(np.asarray(offset, dtype=np.int64))[None, :]
    return np.asarray(start, dtype=np.int64) + steps


@dataclass
class Lattice:
    """Feasibility and team costs (Wh) of every lattice edge on one map, for one platform.

    Arrays are indexed ``[i, j, h]`` (row, column, heading class) or ``[i, j, d]`` (direction of a move
    starting at ``(i, j)``), cell-major so that a state's edges sit together in memory; ``inf`` marks an
    infeasible move. States are numbered cell-major too (see :meth:`state`).
    """

    grid: Grid
    model: PlatformModel
    headings: int
    ground_valid: BoolArray
    """``(rows, cols, H)``: the ground state exists (footprint free, attitude within limits)."""
    move_cost: FloatArray
    """``(rows, cols, 8)``: team energy of one ground step from ``(i, j)`` in direction ``d``; inf if infeasible."""
    turn_ok: BoolArray
    """``(rows, cols, H)``: turning in place between classes ``h`` and ``(h + 1) % H`` is collision-free."""
    turn_cost: float
    """Team energy of one 45 degree turn in place."""
    undock_ok: BoolArray
    """``(rows, cols, H)``: ground state ``(i, j, h)`` may undock (take off)."""
    dock_ok: BoolArray
    """``(rows, cols, H)``: the team may land and dock into ground state ``(i, j, h)`` (a safe transition
    site; platforms that land only at the goal are further restricted by the search)."""
    flies: bool
    air_in: FloatArray
    """``(rows, cols, 8)``: team energy of the air step *arriving* at ``(i, j)`` in direction ``d`` (from
    ``(i, j) - DIRECTIONS[d]``), with its climb or descent between the cells' flight altitudes; inf where it
    cannot be flown. Arrivals, as the reverse search reads them (:meth:`air_step` reads a step forward)."""
    undock_cost: float
    """Team energy of an undock and takeoff, with the stop of the drive before it (:meth:`PlatformModel.stop`)."""
    dock_cost: float
    departure_steps: int
    """K: straight air steps of every climb-out before the team may land or turn."""
    departure: IntArray
    """``(M, 2)`` offsets where a climb-out ends (``K`` times each direction; the cell itself if K = 0)."""
    departure_cost: FloatArray
    """``(M,)`` team energy of the air steps of each climb-out, with the leg's acceleration and braking
    (:meth:`PlatformModel.departure`; the undock energy is ``undock_cost``)."""
    layers: int
    """Flight-leg layers: 1, or ``max_flight_legs + 1`` (layer = legs still allowed)."""
    heights: FlightHeights
    """Flight altitude over every cell (m, map frame; inf above the ceiling) and its rise over open cruise."""
    dock_extra: FloatArray
    """``(rows, cols)`` team energy a dock there costs beyond one from the plain cruise height: it comes down
    from the cell's flight altitude (:meth:`PlatformModel.transition_rise`)."""
    climb_in: FloatArray
    """``(rows, cols, M)`` team energy of climb-out ``m`` *arriving* at ``(i, j)`` (from the takeoff cell
    ``(i, j) - departure[m]``) beyond its level cruise: the undock up to the takeoff cell's flight altitude
    (:meth:`PlatformModel.transition_rise`), then the climbs and descents of its ``K`` steps; inf where it
    would cross the ceiling or leave the grid, or its takeoff cell cannot undock (:meth:`climb_out_extra`
    reads it from the takeoff cell)."""

    @property
    def air_altitude(self) -> FloatArray:
        return self.heights.altitude

    def air_step(self, i: IntArray, j: IntArray, d: IntArray) -> FloatArray:
        """Team energy of the air steps from cells ``(i, j)`` in directions ``d`` (on the grid)."""
        return self.air_in[i + DIRECTIONS[d, 0], j + DIRECTIONS[d, 1], d]

    def climb_out_extra(self, i: IntArray, j: IntArray, m: IntArray) -> FloatArray:
        """:attr:`climb_in` of climb-outs ``m`` from takeoff cells ``(i, j)`` (ending on the grid)."""
        return self.climb_in[i + self.departure[m, 0], j + self.departure[m, 1], m]

    @property
    def capped(self) -> bool:
        return self.model.lattice.max_flight_legs is not None

    @property
    def cells(self) -> int:
        return self.grid.rows * self.grid.cols

    @property
    def kinds(self) -> int:
        """State kinds per cell: H ground headings, air, takeoff."""
        return self.headings + 2

    @property
    def slots(self) -> int:
        """States reserved per cell: ``kinds`` rounded up to a power of two (spare slots stay unreachable).

        A power of two turns the search's state decoding into shifts instead of integer divisions.
        """
        return 1 << (self.kinds - 1).bit_length()

    @property
    def n_states(self) -> int:
        """Size of the state arrays (``slots`` per cell, spare slots included)."""
        return self.layers * self.cells * self.slots

    @property
    def state_count(self) -> int:
        """Number of lattice states: ``kinds`` per cell and flight-leg layer."""
        return self.layers * self.cells * self.kinds

    def heading_rad(self, h: int) -> float:
        return h * TURN_STEP_RAD if self.headings == ASSEMBLED_HEADINGS else 0.0

    def state(self, kind: int, i: int, j: int, layer: int = 0) -> int:
        """Index of state ``kind`` (``0..H-1`` ground heading, ``H`` air, ``H + 1`` takeoff) at ``(i, j)``.

        ``((layer * rows + i) * cols + j) * slots + kind``.
        """
        return ((layer * self.grid.rows + i) * self.grid.cols + j) * self.slots + kind

    def decode(self, states: IntArray) -> tuple[IntArray, IntArray, IntArray, IntArray]:
        """``(layer, kind, i, j)`` arrays of state indices."""
        states = np.asarray(states, dtype=np.int64)
        kind = states % self.slots
        cell = states // self.slots
        layer = cell // self.cells
        cell = cell % self.cells
        return layer, kind, cell // self.grid.cols, cell % self.grid.cols


MIN_TURN_WH = 1e-9
"""Least price of a turn in the search: a tie-breaker, a million times below any priced turn."""


def build_lattice(terrain: TerrainMap, model: PlatformModel, fence: Fence | None = None) -> Lattice:
    """Build the lattice of ``model``'s platform on ``terrain`` (see the module docstring for the rules),
    inside ``fence`` if given (:mod:`planner.fence`: its closed cells are obstacles to the footprint, and
    :func:`~planner.flight.flight_heights` keeps the formation out of its air)."""
    raster = rasterize(fence, terrain.grid) if fence else None
    if raster is not None:
        closed = raster.ground_closed
        terrain = dataclasses.replace(
            terrain, obstacle=terrain.obstacle | closed, unsafe_landing=terrain.unsafe_landing | closed
        )
    grid = terrain.grid
    res = grid.resolution
    lat = model.lattice
    headings = ASSEMBLED_HEADINGS if model.drives else 1
    ground_valid, transition_safe = _ground_states(terrain, model, headings)
    turn_ok = _turns(terrain, model, ground_valid)
    flies = model.flies
    k = math.ceil(lat.min_flight_leg_m / res - 1e-9) if lat.min_flight_leg_m > 0 else 0
    departure, diagonal = departure_offsets(k)
    heights = _flight_heights(terrain, model, raster)
    flyable = heights.flyable[:, :, None]
    # the aerial platform's parked payload may take off wherever it stands
    undock_ok = (ground_valid if model.lands_only_at_goal else transition_safe) & flies & flyable
    # no transition happens where flight is closed (dock_ok and undock_ok need flyable cells): price none there
    rise = np.where(np.isfinite(heights.rise), heights.rise, 0.0)
    undock_rise = np.asarray(model.transition_rise("undock", rise).team_wh)
    air_in, climb_in = _arrivals(heights.altitude, undock_ok, undock_rise, departure, model, res)
    return Lattice(
        grid=grid,
        model=model,
        headings=headings,
        ground_valid=ground_valid,
        move_cost=_move_costs(terrain, model, ground_valid),
        turn_ok=turn_ok,
        # a free turn (the paper preset prices none) would tie with the moves: the route could not follow V
        turn_cost=max(float(model.turn(TURN_STEP_RAD).team_wh), MIN_TURN_WH),
        undock_ok=undock_ok,
        dock_ok=transition_safe & flies & flyable,
        flies=flies,
        air_in=air_in,
        undock_cost=float(model.undock().team_wh + model.stop().team_wh),
        dock_cost=float(model.dock().team_wh),
        departure_steps=k,
        departure=departure,
        departure_cost=np.asarray(model.departure(k * res * np.where(diagonal == 1, math.sqrt(2.0), 1.0)).team_wh),
        layers=(lat.max_flight_legs + 1) if lat.max_flight_legs is not None else 1,
        heights=heights,
        dock_extra=np.asarray(model.transition_rise("dock", rise).team_wh),
        climb_in=climb_in,
    )


def _flight_heights(terrain: TerrainMap, model: PlatformModel, fence: FenceRaster | None) -> FlightHeights:
    """The platform's flight altitude over every cell; none (inf) for a platform that never flies."""
    if not model.flies:
        nowhere = np.full(terrain.shape, np.inf)
        return FlightHeights(nowhere, np.where(terrain.observed, 0.0, np.nan), 0)
    e = model.energy
    return flight_heights(
        terrain,
        clearance_m=e.flight_clearance_m,
        reach_m=model.flight_reach_m,
        ceiling_m=model.lattice.ceiling_m,
        slope=min(e.climb_rate_m_s, e.descent_rate_m_s) / e.air_speed_m_s,
        fence=fence,
    )


def _arrivals(
    altitude: FloatArray,
    undock_ok: BoolArray,
    undock_rise: FloatArray,
    departure: IntArray,
    model: PlatformModel,
    resolution_m: float,
) -> tuple[FloatArray, FloatArray]:
    """:attr:`Lattice.air_in` and :attr:`Lattice.climb_in`, a direction at a time (climb-out ``m`` flies
    direction ``m``, so each direction's steps are priced once and summed while at hand).

    ``air_in`` ``(rows, cols, 8)``: team energy (Wh) of the air step arriving at each cell in each direction,
    its climb or descent included (:meth:`PlatformModel.air_profile`); inf from off the grid or where either
    end is above the ceiling (or the platform never flies). ``climb_in`` ``(rows, cols, M)``: what climb-out
    ``m`` arriving at each cell costs beyond its level cruise: the undock up to its takeoff cell's own
    altitude (``undock_rise``), plus what its ``K`` straight steps cost beyond level flight (the arrivals of
    its last ``K`` cells, less the cruise; ``O(log K)`` shifted sums); inf where its takeoff cell cannot
    undock or is off the grid."""
    rows, cols = altitude.shape
    if not np.isfinite(altitude).any():  # a platform that never flies
        return np.full((rows, cols, 8), np.inf), np.full((rows, cols, departure.shape[0]), np.inf)
    air_in = np.empty((rows, cols, 8))  # every plane written below
    climb_in = np.empty((rows, cols, departure.shape[0]))
    known = np.where(np.isfinite(altitude), altitude, np.nan)
    rise_at_takeoff = np.where(undock_ok.any(axis=2), undock_rise, np.inf)
    # planes reused for every direction (fresh pages cost a large map more than the arithmetic)
    rise, extra, scratch = np.empty((rows, cols)), np.empty((rows, cols)), np.empty((2, rows, cols))
    for d in range(8):
        di, dj = (int(v) for v in DIRECTIONS[d])
        here, back = _overlap(known.shape, -di, -dj)  # back: the cell one step back, where there is one
        rise.fill(np.nan)
        with np.errstate(invalid="ignore"):
            np.subtract(known[here], known[back], out=rise[here])
            energy = model.air_profile_team_wh(direction_length(d, resolution_m), rise)
        energy[np.isnan(energy)] = np.inf
        air_in[:, :, d] = energy
        if d >= departure.shape[0]:
            continue  # K = 0: one climb-out, the takeoff cell itself
        oi, oj = int(departure[d, 0]), int(departure[d, 1])
        extra.fill(0.0)
        if oi or oj:
            np.subtract(energy, float(model.air(direction_length(d, resolution_m)).team_wh), out=scratch[0])
            _add_run_sum(extra, scratch, -di, -dj, max(abs(oi), abs(oj)))
        _add_shifted(extra, rise_at_takeoff, -oi, -oj)
        climb_in[:, :, d] = extra
    return air_in, climb_in


def _overlap(shape: tuple[int, int], di: int, dj: int) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """Slices ``(here, there)`` of a ``shape`` grid: ``there`` are the cells ``(i + di, j + dj)`` of the cells
    ``here``, every cell whose offset stays on the grid."""

    def axis(n: int, d: int) -> tuple[slice, slice]:
        d = max(-n, min(n, d))  # a step longer than the grid: no cell stays on it
        return (slice(0, n - d), slice(d, n)) if d >= 0 else (slice(-d, n), slice(0, n + d))

    (hi, ti), (hj, tj) = axis(shape[0], di), axis(shape[1], dj)
    return (hi, hj), (ti, tj)


def _add_shifted(total: FloatArray, values: FloatArray, di: int, dj: int) -> None:
    """``total[i, j] += values[i + di, j + dj]`` in place; inf where that cell is off the grid."""
    here, there = _overlap(values.shape, di, dj)
    total[here] += values[there]
    rows, cols = values.shape
    if di:  # the rows (columns) whose offset leaves the grid
        total[slice(max(rows - di, 0), rows) if di > 0 else slice(0, -di), :] = np.inf
    if dj:
        total[:, slice(max(cols - dj, 0), cols) if dj > 0 else slice(0, -dj)] = np.inf


def _add_run_sum(total: FloatArray, scratch: FloatArray, di: int, dj: int, n: int) -> None:
    """``total += sum_{k < n} step[i + k di, j + k dj]`` for every cell (inf where the run leaves the grid),
    ``step`` given in ``scratch[0]`` (``scratch`` ``(2, rows, cols)`` is overwritten): binary doubling, so
    ``O(log n)`` passes over the grid."""
    block, spare = scratch[0], scratch[1]  # block[i, j] = sum of ``span`` steps from (i, j)
    offset, span = 0, 1
    while n:
        if n & 1:
            _add_shifted(total, block, offset * di, offset * dj)
            offset += span
        n >>= 1
        if n:
            np.copyto(spare, block)
            _add_shifted(block, spare, span * di, span * dj)
            span *= 2


def _ground_states(terrain: TerrainMap, model: PlatformModel, headings: int) -> tuple[BoolArray, BoolArray]:
    """``(rows, cols, H)`` masks: ground state exists; and it is also a safe transition site.

    A transition site needs the footprint grown by the landing tolerance on every side outside ``L``.
    """
    res = terrain.resolution
    lat = model.lattice
    length, width = model.footprint_m
    free = terrain.observed & ~terrain.obstacle
    safe = terrain.observed & ~terrain.unsafe_landing
    margin = 2 * lat.landing_tolerance_m
    reach = _reach(length + margin, width + margin, res)
    free_runs, safe_runs = FreeRuns.of(free, reach), FreeRuns.of(safe, reach)
    valid = np.zeros((*terrain.shape, headings), dtype=bool)
    transition = np.zeros_like(valid)
    for h in range(headings):
        theta = h * TURN_STEP_RAD
        ok = free_runs.fits(footprint_offsets(length, width, theta, res))
        if model.drives:
            ok &= attitude_within(terrain.elevation, h, model, res)
        valid[:, :, h] = ok
        grown = footprint_offsets(length + margin, width + margin, theta, res)
        transition[:, :, h] = ok & safe_runs.fits(grown)
    return valid, transition


def _turns(terrain: TerrainMap, model: PlatformModel, ground_valid: BoolArray) -> BoolArray:
    """``(rows, cols, H)``: the rotation from class ``h`` to ``h + 1`` sweeps only free cells."""
    turn_ok = np.zeros_like(ground_valid)
    headings = ground_valid.shape[2]
    if not model.drives:
        return turn_ok
    length, width = model.footprint_m
    free_runs = FreeRuns.of(terrain.observed & ~terrain.obstacle, _reach(length, width, terrain.resolution))
    for h in range(headings):
        sweep = sweep_offsets(length, width, h * TURN_STEP_RAD, (h + 1) * TURN_STEP_RAD, terrain.resolution)
        both = ground_valid[:, :, h] & ground_valid[:, :, (h + 1) % headings]
        turn_ok[:, :, h] = both & free_runs.fits(sweep)
    return turn_ok


def _move_costs(terrain: TerrainMap, model: PlatformModel, ground_valid: BoolArray) -> FloatArray:
    """``(rows, cols, 8)`` team energy of each ground step; inf where either end's ground state is missing.

    A step and its reverse share length and roughness and have opposite grades: directions ``d`` and
    ``d + 4`` are priced together, on the cells where both ends exist.
    """
    rows, cols = terrain.shape
    cost = np.full((rows * cols, 8), np.inf)
    if model.drives:
        elevation = np.where(terrain.observed, terrain.elevation, np.nan)
        roughness = np.where(terrain.observed, np.nan_to_num(terrain.roughness), np.nan)
        for d in range(4):
            di, dj = (int(v) for v in DIRECTIONS[d])
            here = ground_valid[:, :, d]
            there = np.pad(here, 1)[1 + di : 1 + di + rows, 1 + dj : 1 + dj + cols]
            cells = np.flatnonzero(here & there)
            length, rough, grade = ground_edge_geometry(elevation, roughness, terrain.resolution, cells, d)
            cost[cells, d] = model.ground_move(length, rough, grade).team_wh
            cost[cells + di * cols + dj, d + 4] = model.ground_move(length, rough, -grade).team_wh
    return cost.reshape(rows, cols, 8)
