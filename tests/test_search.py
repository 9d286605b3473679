"""Reverse Dijkstra and routes: hand-drawn grids with exact costs, an independent reference, properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.errors import InputError
from planner.lattice import build_lattice, footprint_offsets
from planner.plan import Planner, compare_platforms, plan
from planner.platforms import platform_model
from planner.search import cost_to_go
from tests.planner_helpers import Reference, make_map, random_map

# A vehicle smaller than a 1 m cell: every footprint is its own cell, so costs are easy to write down.
TINY = {"vehicle_length_m": 0.5, "vehicle_width_m": 0.5, "rover_size_m": 0.25, "landing_tolerance_m": 0.0}


def tiny(**lattice):
    return {"lattice": {**TINY, **lattice}}


def step(model, length=1.0):
    """Team energy of one flat ground step and one air step of ``length`` (m) on the test maps."""
    return float(model.ground_move(length, 0.01, 0.0).team_wh), float(model.air(length).team_wh)


def legs(model):
    """Team energy (Wh) that a flight leg adds beyond its steps and transitions: its acceleration and
    braking, and the stop of the drive before its undock."""
    return float(model.departure(0.0).team_wh - model.air(0.0).team_wh + model.stop().team_wh)


def corridor(rows=3, cols=12, walls=()):
    obstacle = np.zeros((rows, cols), bool)
    for c in walls:
        obstacle[:, c] = True
    return make_map(np.zeros((rows, cols)), obstacle=obstacle)


def test_straight_corridor_exact_cost_and_route():
    terrain = corridor(cols=7)
    route = plan(terrain, (6.5, 1.5), [(0.5, 1.5)], overrides=tiny()).routes[0]
    e, _ = step(platform_model("harp"))
    assert route.feasible and route.reason is None
    assert route.team_energy_wh == pytest.approx(6 * e, rel=1e-12)
    (segment,) = route.segments
    assert segment.mode == "ground" and segment.length_m == pytest.approx(6.0)
    np.testing.assert_allclose(segment.points[:, 0], np.arange(7) + 0.5)
    np.testing.assert_allclose(segment.points[:, 1], 1.5)
    assert route.transitions == [] and route.air_length_m == 0.0
    model = platform_model("harp")
    carried = float(model.ground_move(1.0, 0.01, 0.0).payload_wh)
    assert route.payload_energy_wh == pytest.approx(6 * carried, rel=1e-12)
    assert route.module_energy_wh["rover"] == pytest.approx(
        6 * float(model.ground_move(1.0, 0.01, 0.0).modules["rover"])
    )


def test_l_shaped_corridor_cuts_the_corner_with_two_45_degree_turns():
    obstacle = np.ones((5, 5), bool)
    obstacle[0, :] = False
    obstacle[:, 4] = False
    terrain = make_map(np.zeros((5, 5)), obstacle=obstacle)
    p = Planner(terrain, (4.5, 4.5), overrides=tiny(allowed_modes=["ground"]))
    route = p.route((0.5, 0.5))
    e, _ = step(p.model)
    diagonal, _ = step(p.model, math.sqrt(2))
    # east 3 cells, turn 45 degrees, one diagonal step round the corner, turn 45 degrees, north 3 cells
    assert route.team_energy_wh == pytest.approx(6 * e + diagonal + 2 * p.lattice.turn_cost, rel=1e-12)
    assert p.lattice.turn_cost == pytest.approx(float(p.model.turn(math.pi / 4).team_wh))
    xy = route.segments[0].points[:, :2]
    expected = [(x + 0.5, 0.5) for x in range(4)] + [(4.5, y + 0.5) for y in range(1, 5)]
    np.testing.assert_allclose(xy, expected)
    assert route.ground_length_m == pytest.approx(6 + math.sqrt(2))


@pytest.mark.parametrize(("min_leg", "air_steps"), [(0.0, 2), (2.0, 2), (3.5, 4)])
def test_flight_over_a_wall_takes_the_shortest_allowed_leg(min_leg, air_steps):
    terrain = corridor(walls=(5,))
    p = Planner(terrain, (11.5, 1.5), overrides=tiny(min_flight_leg_m=min_leg))
    route = p.route((0.5, 1.5))
    e, a = step(p.model)
    undock, dock = float(p.model.undock().team_wh), float(p.model.dock().team_wh)
    expected = (11 - air_steps) * e + air_steps * a + undock + dock + legs(p.model)
    assert route.team_energy_wh == pytest.approx(expected, rel=1e-12)
    assert [s.mode for s in route.segments] == ["ground", "air", "ground"]
    assert [t.kind for t in route.transitions] == ["undock", "dock"]
    assert route.air_length_m == pytest.approx(air_steps)
    assert route.ground_length_m == pytest.approx(11 - air_steps)
    air = route.segments[1]
    assert air.points[0, 0] == route.transitions[0].x and air.points[-1, 0] == route.transitions[1].x
    assert route.transitions[1].x - route.transitions[0].x == pytest.approx(air_steps)
    assert np.all(air.points[:, 2] == pytest.approx(p.model.energy.flight_clearance_m))
    assert route.transitions[0].team_energy_wh == pytest.approx(undock)
    assert route.transitions[1].payload_energy_wh == pytest.approx(float(p.model.dock().payload_wh))
    assert route.transitions[0].heading_deg == 0.0


def test_flight_leg_cap():
    # two walls far apart: two short flights beat one long one, unless legs are capped at one
    terrain = corridor(cols=40, walls=(3, 36))
    starts, goal = [(0.5, 1.5)], (39.5, 1.5)

    def route(**lattice):
        return plan(terrain, goal, starts, overrides=tiny(min_flight_leg_m=0.0, **lattice)).routes[0]

    free, zero, one, two = route(), route(max_flight_legs=0), route(max_flight_legs=1), route(max_flight_legs=2)
    assert len(free.transitions) == 4
    assert not zero.feasible and "at most 0 flight leg" in zero.reason
    assert len(one.transitions) == 2 and one.air_length_m == pytest.approx(35.0)
    assert one.team_energy_wh > free.team_energy_wh
    assert two.team_energy_wh == pytest.approx(free.team_energy_wh, rel=1e-12)
    e, a = step(platform_model("harp"))
    model = platform_model("harp")
    transitions = float(model.undock().team_wh + model.dock().team_wh) + legs(model)
    assert free.team_energy_wh == pytest.approx(35 * e + 4 * a + 2 * transitions, rel=1e-12)
    assert one.team_energy_wh == pytest.approx(4 * e + 35 * a + transitions, rel=1e-12)


def test_aerial_platform_flies_start_to_goal():
    terrain = corridor(walls=(5,))
    p = Planner(terrain, (11.5, 1.5), platform="aerial", overrides=tiny())
    route = p.route((0.5, 1.5))
    _, a = step(p.model)
    takeoff, landing = float(p.model.undock().team_wh), float(p.model.dock().team_wh)
    assert route.team_energy_wh == pytest.approx(takeoff + 11 * a + landing + legs(p.model), rel=1e-12)
    assert route.payload_energy_wh == pytest.approx(route.team_energy_wh)
    assert [s.mode for s in route.segments] == ["air"]
    assert (route.transitions[0].x, route.transitions[1].x) == (0.5, 11.5)


def test_ground_platform_is_infeasible_across_a_wall_and_says_why():
    terrain = corridor(walls=(5,))
    route = plan(terrain, (11.5, 1.5), [(0.5, 1.5)], platform="ground", overrides=tiny()).routes[0]
    assert not route.feasible and "ground layer is cut" in route.reason
    assert route.to_dict()["segments"] == []


def test_footprint_that_does_not_fit_at_the_goal():
    obstacle = np.zeros((9, 9), bool)
    obstacle[4, 5] = True
    terrain = make_map(np.zeros((9, 9)), res=0.5, obstacle=obstacle)
    # the assembled vehicle (3 x 3 cells at 0.5 m) touches the obstacle at every heading from (4, 4)
    route = plan(terrain, (2.25, 2.25), [(0.75, 0.75)]).routes[0]
    assert not route.feasible and "does not fit at the goal" in route.reason


@pytest.mark.parametrize(
    ("goal", "start", "match"),
    [
        ((50.0, 1.5), (0.5, 1.5), r"goal \(50, 1.5\) is outside the map"),
        ((11.5, 1.5), (-1.0, 1.5), r"start \(-1, 1.5\) is outside the map"),
        ((5.5, 1.5), (0.5, 1.5), r"goal \(5.5, 1.5\) is on an obstacle cell \(row 1, column 5\)"),
        ((11.5, 1.5), (0.5, 0.5), r"start \(0.5, 0.5\) is on an unobserved cell \(row 0, column 0\)"),
    ],
)
def test_bad_start_or_goal_names_which_and_where(goal, start, match):
    unobserved = np.zeros((3, 12), bool)
    unobserved[0, 0] = True
    obstacle = np.zeros((3, 12), bool)
    obstacle[:, 5] = True
    terrain = make_map(np.zeros((3, 12)), obstacle=obstacle, unobserved=unobserved)
    with pytest.raises(InputError, match=match):
        plan(terrain, goal, [start], overrides=tiny())


def test_start_at_the_goal_is_free():
    route = plan(corridor(), (3.5, 1.5), [(3.5, 1.5)], overrides=tiny()).routes[0]
    assert route.feasible and route.team_energy_wh == 0.0
    assert [s.mode for s in route.segments] == ["ground"] and len(route.segments[0].points) == 1


def test_plan_records_the_parameters_it_used():
    overrides = {"energy": {"air_speed_m_s": 2.5}, "lattice": TINY}
    result = plan(corridor(), (11.5, 1.5), [(0.5, 1.5)], overrides=overrides)
    data = result.to_dict()
    assert data["params"]["energy"]["air_speed_m_s"] == 2.5
    assert data["params"]["lattice"]["vehicle_length_m"] == 0.5
    assert data["params"]["platform"] == "harp"
    assert set(data) >= {"platform", "goal", "params", "routes"}


def test_battery_reserve_is_flagged_with_module_and_deficit():
    overrides = {"energy": {"rover_battery_mah": 10.0}, "lattice": TINY}
    route = plan(corridor(walls=(5,)), (11.5, 1.5), [(0.5, 1.5)], overrides=overrides).routes[0]
    (warning,) = route.battery_warnings
    assert warning["module"] == "rover"
    budget = 10.0 * 22.2 / 1000 * 0.75
    assert warning["budget_wh"] == pytest.approx(budget)
    assert warning["deficit_wh"] == pytest.approx(route.module_energy_wh["rover"] - budget)


def test_layers_mark_infeasible_cells_inf():
    terrain = corridor(walls=(5,))
    p = Planner(terrain, (11.5, 1.5), platform="ground", overrides=tiny())
    ground = p.ground_layer()
    assert ground.shape == terrain.shape
    assert np.isinf(ground[:, :6]).all() and np.isfinite(ground[:, 6:]).all()
    assert np.isinf(p.air_layer()).all()
    assert ground[1, 11] == 0.0


# --- the reference --------------------------------------------------------------------------------------


def _reference_check(terrain, platform, goal, overrides=None):
    model = platform_model(platform, overrides)
    lattice = build_lattice(terrain, model)
    ctg = cost_to_go(lattice, goal)
    ref = Reference(terrain, model, goal).lattice_values(lattice)
    fast = ctg.value
    assert np.array_equal(np.isinf(fast), np.isinf(ref))
    both = np.isfinite(ref)
    np.testing.assert_allclose(fast[both], ref[both], rtol=1e-9, atol=0)
    return ctg


def _free_goal(terrain, seed):
    lattice = build_lattice(terrain, platform_model("harp"))
    cells = np.argwhere(lattice.ground_valid.any(axis=2))
    return tuple(int(v) for v in cells[np.random.default_rng(seed).integers(len(cells))])


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("platform", ["harp", "monolithic", "aerial", "ground"])
def test_matches_the_reference_on_random_maps(seed, platform):
    terrain = random_map(seed)
    ctg = _reference_check(terrain, platform, _free_goal(terrain, seed))
    assert np.isfinite(ctg.value).sum() > 0


def test_matches_the_reference_with_capped_legs_and_no_minimum_leg():
    terrain = random_map(11)
    goal = _free_goal(terrain, 11)
    _reference_check(terrain, "harp", goal, {"lattice": {"max_flight_legs": 1}})
    _reference_check(terrain, "harp", goal, {"lattice": {"min_flight_leg_m": 0.0, "max_flight_legs": 2}})


# --- properties -----------------------------------------------------------------------------------------

PROPERTY = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def maps_and_goals(draw):
    terrain = random_map(draw(st.integers(0, 10_000)))
    lattice = build_lattice(terrain, platform_model("harp"))
    cells = np.argwhere(lattice.ground_valid.any(axis=2))
    if len(cells) < 2:
        return terrain, None, None
    goal = tuple(int(v) for v in cells[draw(st.integers(0, len(cells) - 1))])
    start = tuple(int(v) for v in cells[draw(st.integers(0, len(cells) - 1))])
    return terrain, goal, start


def _xy(terrain, cell):
    x, y = terrain.grid.cell_centers(cell[0], cell[1])
    return float(x), float(y)


@PROPERTY
@given(
    maps_and_goals(), st.sampled_from(["harp", "monolithic", "aerial", "ground"]), st.sampled_from(["default", "paper"])
)
def test_v_is_zero_on_goal_states_and_routes_sum_to_v(case, platform, preset):
    """With either preset: the paper's prices no turn, and a route must still follow V to the goal."""
    terrain, goal, start = case
    if goal is None:
        return
    p = Planner(terrain, _xy(terrain, goal), platform=platform, overrides={"preset": preset})
    lat, value = p.lattice, p.cost_to_go.value
    for h in range(lat.headings):
        if lat.ground_valid[goal[0], goal[1], h]:
            assert value[lat.state(h, goal[0], goal[1], lat.layers - 1)] == 0.0
    route = p.route(_xy(terrain, start))
    v_start = value[p.cost_to_go.start_state(*start)]
    if not route.feasible:
        assert not np.isfinite(v_start)
        return
    assert route.team_energy_wh == pytest.approx(v_start, rel=1e-9, abs=1e-12)
    parts = sum(s.team_energy_wh for s in route.segments) + sum(t.team_energy_wh for t in route.transitions)
    assert parts == pytest.approx(v_start, rel=1e-9, abs=1e-12)


@PROPERTY
@given(maps_and_goals(), st.integers(0, 10_000))
def test_adding_obstacles_never_lowers_v(case, seed):
    terrain, goal, _ = case
    if goal is None:
        return
    model = platform_model("harp")
    before = cost_to_go(build_lattice(terrain, model), goal).value
    rng = np.random.default_rng(seed)
    extra = (rng.random(terrain.shape) < 0.05) & terrain.observed
    extra[goal] = False
    blocked = make_map(
        terrain.elevation,
        res=terrain.resolution,
        obstacle=terrain.obstacle | extra,
        unobserved=~terrain.observed,
        unsafe=terrain.unsafe_landing & terrain.observed,
        roughness=np.nan_to_num(terrain.roughness),
        surface=terrain.surface,
    )
    after = cost_to_go(build_lattice(blocked, model), goal).value
    reachable = np.isfinite(before)
    assert np.all(np.isinf(after[~reachable]))
    assert np.all(after[reachable] >= before[reachable] * (1 - 1e-12))


@PROPERTY
@given(maps_and_goals())
def test_routes_keep_footprints_free_transitions_safe_and_legs_long(case):
    terrain, goal, start = case
    if goal is None:
        return
    p = Planner(terrain, _xy(terrain, goal))
    route = p.route(_xy(terrain, start))
    if not route.feasible:
        return
    res = terrain.resolution
    length, width = p.model.footprint_m
    free = terrain.observed & ~terrain.obstacle
    safe = terrain.observed & ~terrain.unsafe_landing
    grid = terrain.grid

    def fits(mask, x, y, heading_deg, grow=0.0):
        i, j = grid.cell_of(x, y)
        offsets = footprint_offsets(length + grow, width + grow, math.radians(heading_deg % 180), res)
        a, b = offsets[:, 0] + i, offsets[:, 1] + j
        return bool(grid.contains(a, b).all() and mask[a, b].all())

    for segment in route.segments:
        if segment.mode == "ground":
            pts = segment.points
            for (x0, y0), (x1, y1) in zip(pts[:-1, :2], pts[1:, :2], strict=True):
                heading = math.degrees(math.atan2(y1 - y0, x1 - x0))
                assert fits(free, x0, y0, heading) and fits(free, x1, y1, heading)
        else:
            assert segment.length_m >= p.model.lattice.min_flight_leg_m - 1e-9
    for t in route.transitions:
        assert fits(safe, t.x, t.y, t.heading_deg, 2 * p.model.lattice.landing_tolerance_m)


def test_compare_runs_every_platform_on_one_map():
    plans = compare_platforms(corridor(walls=(5,)), (11.5, 1.5), [(0.5, 1.5), (1.5, 0.5)], overrides=tiny())
    assert list(plans) == ["harp", "monolithic", "aerial", "ground"]
    assert plans["ground"].mean_energy("team_energy_wh") is None
    assert plans["harp"].mean_energy("payload_energy_wh") == pytest.approx(
        np.mean([r.payload_energy_wh for r in plans["harp"].routes])
    )
