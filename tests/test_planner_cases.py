"""The paper's planning findings on the project's synthetic scout scans (planner.synthetic).

- Case 2 (continuous ground access): every route stays in assembled ground mode.
- Cases 1 and 3 (the ground layer is cut): routes fly over the cut and return to ground before the goal;
  HARP's payload spends less than the monolithic and aerial-only baselines; ground-only is infeasible.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from planner.plan import compare_platforms
from planner.synthetic import field_course, planner_case, scene_map


@functools.cache
def planned(number):
    scene = planner_case(number)
    terrain = scene_map(scene)
    return number, scene, terrain, compare_platforms(terrain, scene.goal, scene.starts)


@pytest.fixture(params=[1, 3], ids=lambda c: f"case{c}")
def cut_case(request):
    return planned(request.param)


@pytest.fixture(params=[1, 2, 3], ids=lambda c: f"case{c}")
def any_case(request):
    return planned(request.param)


def test_continuous_ground_access_stays_on_the_ground():
    _, scene, _, plans = planned(2)
    for route in plans["harp"].routes:
        assert route.feasible
        assert [s.mode for s in route.segments] == ["ground"] and route.transitions == []
        assert route.air_length_m == 0.0
        end = route.segments[-1].points[-1, :2]
        assert np.hypot(*(end - np.asarray(scene.goal))) < scene.resolution_m
    assert all(r.feasible for r in plans["ground"].routes)


def test_cut_ground_layer_is_flown_over_and_left_on_the_ground(cut_case):
    _, scene, _, plans = cut_case
    for route in plans["harp"].routes:
        assert route.feasible
        modes = [s.mode for s in route.segments]
        assert "air" in modes and modes[0] == "ground"
        kinds = [t.kind for t in route.transitions]
        assert kinds[0] == "undock" and kinds[-1] == "dock"  # the team is assembled again at the goal
        assert route.ground_length_m > 0 and route.air_length_m > 0
        dock = route.transitions[-1]
        assert np.hypot(dock.x - scene.goal[0], dock.y - scene.goal[1]) > 0  # lands before the goal...
        assert modes[-1] == "ground"  # ...and drives the rest of the way
    for route in plans["ground"].routes:
        assert not route.feasible and "cut" in route.reason


def test_harp_payload_spends_less_than_the_baselines_on_cut_maps(cut_case):
    _, _, _, plans = cut_case
    harp = plans["harp"].mean_energy("payload_energy_wh")
    assert harp < plans["monolithic"].mean_energy("payload_energy_wh")
    assert harp < plans["aerial"].mean_energy("payload_energy_wh")
    assert plans["ground"].mean_energy("payload_energy_wh") is None
    for mine, mono, aerial in zip(*(plans[p].routes for p in ("harp", "monolithic", "aerial")), strict=True):
        assert mine.payload_energy_wh < min(mono.payload_energy_wh, aerial.payload_energy_wh)


def test_cost_to_go_layers_show_the_cut(any_case):
    number, scene, terrain, plans = any_case
    ground_only = plans["ground"].planner.ground_layer()
    harp = plans["harp"].planner
    (si,), (sj,) = terrain.grid.cell_of([scene.starts[0][0]], [scene.starts[0][1]])
    assert np.isfinite(harp.ground_layer()[si, sj])
    assert np.isfinite(harp.air_layer()).mean() > 0.99  # flying over anything, unobserved cells too
    assert np.isfinite(ground_only[si, sj]) == (number == 2)


def test_field_course_flies_over_the_obstacle_band():
    scene = field_course()
    terrain = scene_map(scene)
    plans = compare_platforms(terrain, scene.goal, scene.starts)
    (route,) = plans["harp"].routes
    assert [s.mode for s in route.segments] == ["ground", "air", "ground"]
    undock, dock = route.transitions
    assert undock.x < 4.5 and dock.x > 11.5  # the band of boxes spans x = 4.5 .. 11.5 m
    assert not plans["ground"].routes[0].feasible
