"""Flight clears what stands on the ground, judged against the raw cloud and the simulated world."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fleet.commands import commands_from_route
from fleet.sim.team import SimTeam, start_pose_for_route
from fleet.sim.world import SimWorld
from planner.flight import flight_heights, max_filter_square, slope_envelope
from planner.plan import plan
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
    tree = cKDTree(made.points[:, :2])
    worst = np.inf
    for segment in route.segments:
        if segment.mode != "air":
            continue
        a, b = segment.points[:-1], segment.points[1:]
        for f in np.linspace(0.0, 1.0, 5):
            for q in a + (b - a) * f:
                near = tree.query_ball_point(q[:2], reach)
                if near:
                    worst = min(worst, q[2] - made.points[near, 2].max())
    assert worst >= 1.0


def test_the_map_names_the_tallest_object():
    terrain = scene_map(conifer_band())
    tallest = terrain.metadata["quality"]["tallest_objects"][0]
    assert 9.0 <= tallest["height_m"] <= 12.5 and 11.0 <= tallest["x"] <= 20.0
    assert np.nanmax(terrain.surface) > 9.0 and np.nanmax(terrain.elevation) < 1.0


def _fly(terrain, scene, seed=0):
    (route,) = plan(terrain, scene.goal, scene.starts).routes
    team = SimTeam(terrain=terrain, start=start_pose_for_route(route), world=SimWorld(world_points(scene)), seed=seed)
    results = []
    for command in commands_from_route(route):
        results.append(team.execute(command))
        if not results[-1].ok:
            break
    return team, results


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_mission_across_the_conifers_flies_clear(seed):
    scene = conifer_band(seed)
    team, results = _fly(scene_map(scene), scene, seed)
    assert all(r.ok for r in results) and team.lost == []
    assert not [e for e in team.events if e.kind == "collision"]


@pytest.mark.slow
@pytest.mark.parametrize("scene", [wall_field, conifer_band], ids=["wall", "forest"])
def test_flight_over_the_ground_alone_hits_what_stands_there(scene):
    """Today's heights (clearance above the ground model only): the simulated world is hit."""
    made = scene()
    ground_only = dataclasses.replace(scene_map(made), surface=np.zeros((0, 0)))
    team, results = _fly(ground_only, made)
    assert not results[-1].ok and results[-1].failure.code == "collision"
    (event,) = [e for e in team.events if e.kind == "collision"]
    assert event.module == team.lost[0]
