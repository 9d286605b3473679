"""Flight clears what stands on the ground, judged against the raw cloud and the simulated world."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fleet.commands import commands_from_route
from fleet.sim.team import SimTeam, start_pose_for_route
from fleet.sim.world import SimWorld
from planner.flight import air_clearance_m, flight_heights, max_filter_square, slope_envelope
from planner.plan import plan
from planner.route import Route, Segment
from planner.synthetic import conifer_band, scene_map, wall_field, world_points
from tests.planner_helpers import make_map


def test_altitude_is_clearance_over_the_highest_surface_within_reach():
    z = np.zeros((5, 9))
    surface = z.copy()
    surface[2, 4] = 4.0  # a 4 m post in the middle
    terrain = make_map(z, res=1.0, surface=surface)
    heights = flight_heights(terrain, clearance_m=1.5, reach_m=0.0, ceiling_m=120.0)
    # reach 0 plus one diagonal step: the post counts two cells around it (ceil(sqrt 2) = 2)
    assert heights.reach_cells == 2
    assert heights.altitude[2, 2] == 5.5 and heights.altitude[2, 1] == 1.5
    assert heights.rise[2, 3] == 4.0 and heights.rise[0, 0] == 0.0


def test_slope_limit_and_ceiling():
    z = np.zeros((1, 7))
    surface = z.copy()
    surface[0, 3] = 3.0
    terrain = make_map(z, res=1.0, surface=surface)
    heights = flight_heights(terrain, clearance_m=1.0, reach_m=0.0, ceiling_m=120.0, slope=1.0)
    # reach 0 plus a diagonal: the post counts 2 cells either side; then the altitude falls 1 m per cell
    assert heights.altitude[0].tolist() == [3.0, 4.0, 4.0, 4.0, 4.0, 4.0, 3.0]
    low = flight_heights(terrain, clearance_m=1.0, reach_m=0.0, ceiling_m=3.5)
    assert np.isinf(low.altitude[0, 1:6]).all() and low.altitude[0, 0] == 1.0  # 4 m over the ground near the post


def test_slope_envelope_falls_by_the_slope_per_step():
    out = slope_envelope(np.array([[0.0, 0.0, 3.0, 0.0, 0.0, 0.0]]), 1.0)
    assert out.tolist() == [[1.0, 2.0, 3.0, 2.0, 1.0, 0.0]]
    diag = slope_envelope(np.array([[0.0, 0.0], [0.0, 2.0]]), 1.0)
    assert diag[0, 0] == pytest.approx(2.0 - np.sqrt(2.0))


def test_air_clearance_judges_points_between_route_points():
    """A 2 m post under the middle of a 2 m leg at 3 m: 1 m clear there; a 1 m reach misses a post 1.5 m off."""
    leg = Segment("air", np.array([[0.0, 0.0, 3.0], [2.0, 0.0, 3.0]]), 2.0, 0.0, 0.0)
    route = Route(start=(0.0, 0.0), feasible=True, segments=[leg])
    post = np.array([[1.0, 0.0, 2.0], [1.0, 1.5, 2.9]])
    assert air_clearance_m(route, post, 0.5) == pytest.approx(1.0)
    assert air_clearance_m(route, post, 1.6) == pytest.approx(0.1)
    assert air_clearance_m(route, post[:1] + np.array([5.0, 0.0, 0.0]), 0.5) == np.inf


def test_max_filter_square_matches_a_plain_window():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(9, 11))
    out = max_filter_square(a, 2)
    padded = np.pad(a, 2, constant_values=-np.inf)
    ref = np.array([[padded[i : i + 5, j : j + 5].max() for j in range(11)] for i in range(9)])
    assert np.array_equal(out, ref)


@pytest.mark.parametrize("scene", [wall_field, conifer_band], ids=["wall", "forest"])
def test_every_air_point_clears_every_return_under_the_formation_by_a_metre(scene):
    made = scene()
    terrain = scene_map(made)
    result = plan(terrain, made.goal, made.starts)
    (route,) = result.routes
    assert route.feasible and [s.mode for s in route.segments] == ["ground", "air", "ground"]
    reach = result.planner.model.flight_reach_m
    assert air_clearance_m(route, made.points, reach) >= 1.0  # the scout's raw scan
    assert air_clearance_m(route, world_points(made), reach) >= 1.0  # the scene itself, what the scan missed too


def test_the_map_names_the_tallest_object():
    terrain = scene_map(conifer_band())
    tallest = terrain.metadata["quality"]["tallest_objects"][0]
    assert 9.0 <= tallest["height_m"] <= 12.5 and 11.0 <= tallest["x"] <= 20.0
    assert np.nanmax(terrain.surface) > 9.0 and np.nanmax(terrain.elevation) < 1.0


def _fly(terrain, scene, seed=0):
    (route,) = plan(terrain, scene.goal, scene.starts).routes
    team = SimTeam(terrain=terrain, start=start_pose_for_route(route), world=SimWorld(world_points(scene)), seed=seed)
    commands = commands_from_route(route)
    results = []
    for command in commands:
        results.append(team.execute(command))
        if not results[-1].ok:
            break
    return team, results, commands


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_mission_across_the_conifers_flies_clear(seed):
    scene = conifer_band(seed)
    team, results, commands = _fly(scene_map(scene), scene, seed)
    assert len(results) == len(commands) >= 5 and all(r.ok for r in results) and team.lost == []
    assert not [e for e in team.events if e.kind == "collision"]
    x, y, _ = team.telemetry().module("payload").position_m
    assert np.hypot(x - scene.goal[0], y - scene.goal[1]) < 0.5  # the whole route, to the goal


@pytest.mark.slow
@pytest.mark.parametrize("scene", [wall_field, conifer_band], ids=["wall", "forest"])
def test_flight_over_the_ground_alone_hits_what_stands_there(scene):
    """Today's heights (clearance above the ground model only): the simulated world is hit."""
    made = scene()
    ground_only = dataclasses.replace(scene_map(made), surface=np.zeros((0, 0)))
    team, results, _ = _fly(ground_only, made)
    assert not results[-1].ok and results[-1].failure.code == "collision"
    (event,) = [e for e in team.events if e.kind == "collision"]
    assert event.module == team.lost[0]


def test_climb_out_prices_are_energies_or_infeasible():
    """Off the grid or over the ceiling a climb-out is inf, never a huge finite number: the search's bucket
    queue is sized by the dearest finite edge, and a 1e308 Wh edge would put every state in one bucket."""
    from planner.lattice import build_lattice
    from planner.platforms import platform_model
    from planner.search import _max_edge_cost

    terrain = scene_map(wall_field())
    for platform in ("harp", "ground"):
        lattice = build_lattice(terrain, platform_model(platform))
        extra = lattice.climb_in
        assert np.isinf(extra).any() and np.abs(extra[np.isfinite(extra)]).max(initial=0.0) < 100.0
        assert _max_edge_cost(lattice) < 100.0


@pytest.mark.parametrize("scene", [wall_field, conifer_band], ids=["wall", "forest"])
def test_every_module_s_exported_mission_clears_the_raw_cloud(scene):
    """The QGC .plan and WPL files fly each module's leg as the mission waypoints of :func:`leg_mission`: the
    route's altitudes, shifted by the module's formation offset, simplified. Every rover's and the payload's
    waypoints (and the lines between them) stand 1 m above every return within its body's reach."""
    from fleet.mavlink.missions import aerial_legs, simplify_path

    made = scene()
    (route,) = plan(scene_map(made), made.goal, made.starts).routes
    legs = aerial_legs(route)
    assert {leg.module for leg in legs} == {"payload", "rover1", "rover2", "rover3", "rover4"}
    for leg in legs:
        waypoints = simplify_path(leg.path_m)
        flown = Route(start=(0.0, 0.0), feasible=True, segments=[Segment("air", waypoints, 0.0, 0.0, 0.0)])
        body = 0.45 if leg.module == "payload" else 0.25
        assert air_clearance_m(flown, made.points, body * np.sqrt(2.0)) >= 1.0, leg.module
