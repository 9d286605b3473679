"""The paper's planning findings on the project's synthetic scout scans (planner.synthetic).

- Case 2 (continuous ground access): every route stays in assembled ground mode.
- Cases 1 and 3 (the ground layer is cut): routes fly over the cut and return to ground before the goal;
  HARP's payload spends less than the monolithic and aerial-only baselines; ground-only is infeasible.
- Case 1 reproduces the paper's comparison (Fig. 5); on the short demo course HARP loses to aerial-only.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from planner.plan import compare_platforms
from planner.report import comparison_report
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
        # its price holds 0.25 retries (p = 0.8): at 1.25 attempts it is priced as planned, a retry costs more
        assert dock.expected_retries == pytest.approx(0.25) and dock.retry_payload_energy_wh > 0
        (team_once, payload_once), (team_twice, payload_twice) = dock.energy_at_attempts(1), dock.energy_at_attempts(2)
        assert team_once < dock.team_energy_wh < team_twice and payload_once < dock.payload_energy_wh < payload_twice
        assert route.transitions[0].retry_team_energy_wh == 0.0  # an undock does not retry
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


def test_case_1_reproduces_the_papers_comparison():
    """Paper: 4.18 < 5.73 < 6.10 Wh, reductions of 27.1 % and 31.5 %, ground-only infeasible.

    The paper prices level cruise: its comparison is reproduced with the climbs over the cliff left out
    (the default prices them; see the next test)."""
    _, scene, terrain, _ = planned(1)
    plans = compare_platforms(terrain, scene.goal, scene.starts, overrides={"terms": {"climbs": False}})
    report = comparison_report(plans, scene.goal, list(scene.starts))
    means = {name: row["mean_payload_wh"] for name, row in report["platforms"].items()}
    assert means["harp"] < means["monolithic"] < means["aerial"] and means["ground"] is None
    assert report["platforms"]["ground"]["feasible"] == "0 of 3"
    assert report["reductions_pct"]["monolithic"] == pytest.approx(27.1, abs=3.0)
    assert report["reductions_pct"]["aerial"] == pytest.approx(31.5, abs=3.0)
    assert report["paper"]["payload_wh"]["harp"] == 4.18 and report["preset"] == "default"


def test_pricing_the_climb_onto_the_plateau_keeps_harp_ahead_on_case_1():
    """Every platform climbs the 1.5 m cliff; the heavy monolithic pays most for it, the aerial-only payload
    least (it climbs while it cruises), and HARP still spends the least payload energy."""
    _, scene, terrain, plans = planned(1)
    level = compare_platforms(terrain, scene.goal, scene.starts, overrides={"terms": {"climbs": False}})
    means = {name: plans[name].mean_energy("payload_energy_wh") for name in ("harp", "monolithic", "aerial")}
    level_means = {name: level[name].mean_energy("payload_energy_wh") for name in means}
    assert means["harp"] < min(means["monolithic"], means["aerial"])
    assert all(means[name] > level_means[name] for name in means)
    for route in plans["harp"].routes:  # onto the plateau: its air leg ends 1.5 m above where it began
        (air,) = [s for s in route.segments if s.mode == "air"]
        assert air.points[:, 2].max() > 1.5 + 1.5 - 0.3


def test_the_paper_preset_keeps_harp_ahead_on_case_1():
    _, scene, terrain, _ = planned(1)
    plans = compare_platforms(terrain, scene.goal, scene.starts, overrides={"preset": "paper"})
    report = comparison_report(plans, scene.goal, list(scene.starts))
    means = {name: row["mean_payload_wh"] for name, row in report["platforms"].items()}
    assert means["harp"] < means["monolithic"] < means["aerial"] and means["ground"] is None
    assert report["preset"] == "paper"
    for route in plans["harp"].routes:  # the appendix's carried payload draws nothing: all of it is flight
        ground = [s for s in route.segments if s.mode == "ground"]
        assert ground and all(s.payload_energy_wh == 0.0 for s in ground)


def test_on_the_demo_course_the_docking_overhead_does_not_pay_back():
    """8.5 m of flight: the payload alone flies it for less than HARP's undock and dock cost it."""
    scene = field_course()
    plans = compare_platforms(scene_map(scene), scene.goal, scene.starts)
    (harp,), (aerial,) = plans["harp"].routes, plans["aerial"].routes
    assert harp.payload_energy_wh > aerial.payload_energy_wh
    transitions = sum(t.payload_energy_wh for t in harp.transitions)
    assert harp.payload_energy_wh - transitions < aerial.payload_energy_wh  # without them HARP would win
    report = comparison_report(plans, scene.goal, list(scene.starts))
    assert report["reductions_pct"]["aerial"] < 0 and report["paper"] is None
