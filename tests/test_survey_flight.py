"""The scout's survey on the simulated team, and the checks and prices of a survey area: tiny cases with
answers worked by hand."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.commands import Abort, FlySurvey, Hold, Resume
from fleet.errors import CommandRejected
from fleet.sim.physics import SCOUT_PARKED_M
from fleet.sim.team import SimTeam, StartPose
from planner.energy import EnergyParams, battery_budget_wh
from planner.survey import self_intersection, simulated_world, surface_points, survey_cost, turn_time_s
from planner.synthetic import field_course, scene_map

LINES = np.array([[5.0, 0.0], [25.0, 0.0], [25.0, 8.0], [5.0, 8.0]])


def _team() -> SimTeam:
    return SimTeam(seed=1, start=StartPose(SCOUT_PARKED_M, 0.0))  # the scout parks at (0, 0)


def test_the_scout_flies_its_lines_at_altitude_scans_only_on_them_and_lands_back_home():
    team = _team()
    result = team.execute(FlySurvey(waypoints=LINES, altitude_m=4.0, speed_mps=2.0, home_xy_m=(0.0, 0.0)))
    assert result.ok, result.failure
    scan = np.array(result.data["scan"])  # t, true xyz, estimated xyz, yaw
    assert result.data["waypoints_reached"] == 4
    assert result.data["length_m"] == pytest.approx(5.0 + 48.0 + np.hypot(5.0, 8.0), abs=1e-3)
    assert np.all(np.abs(scan[:, 3] - 4.0) < 0.15)  # level at 4 m above the take-off point
    assert scan[:, 1].min() > 4.4 and scan[:, 1].max() < 25.6  # the first waypoint to the last (turns: 0.6 m)
    assert np.all(np.diff(scan[:, 0]) >= 0.2 - 1e-9)
    assert np.abs(scan[:, 1:4] - scan[:, 4:7]).max() < 0.05  # its estimate is RTK grade
    scout = team.telemetry().modules[0]
    assert scout.module == "scout" and scout.mode == "landed" and np.hypot(*scout.position_m[:2]) < 0.35
    assert result.energy_wh["scout"] > 0 and team.scout.flying is False
    # the team stayed parked: a survey is the scout's alone
    assert {m.mode for m in team.telemetry().modules[1:]} == {"assembled"}


def test_the_scout_shows_as_flying_in_telemetry_while_it_surveys():
    team = _team()
    team.start(FlySurvey(waypoints=LINES, altitude_m=4.0))
    team.advance(10.0)
    scout = team.telemetry().modules[0]
    assert scout.mode == "flying" and scout.position_m[2] > 3.5 and np.linalg.norm(scout.velocity_mps[:2]) > 0.5


def test_a_held_survey_hovers_the_scout_and_resumes_its_lines():
    team = _team()
    cid = team.start(FlySurvey(waypoints=LINES, altitude_m=4.0))
    team.advance(12.0)
    team.start(Hold())
    here = np.array(team.telemetry().modules[0].position_m)
    team.advance(10.0)
    assert np.linalg.norm(np.array(team.telemetry().modules[0].position_m) - here) < 0.5
    team.start(Resume())
    while cid not in team.results:
        team.step()
    assert team.results[cid].ok and team.results[cid].data["waypoints_reached"] == 4


def test_an_aborted_survey_lands_the_scout_where_it_is():
    team = _team()
    cid = team.start(FlySurvey(waypoints=LINES, altitude_m=4.0))
    team.advance(15.0)
    x, y = team.telemetry().modules[0].position_m[:2]
    stop = team.start(Abort())
    while stop not in team.results:
        team.step()
    assert not team.results[cid].ok and not team.scout.flying
    assert np.hypot(*(np.array(team.telemetry().modules[0].position_m[:2]) - (x, y))) < 1.0


def test_a_second_survey_while_the_scout_flies_is_rejected():
    team = _team()
    team.start(FlySurvey(waypoints=LINES, altitude_m=4.0))
    team.advance(5.0)
    with pytest.raises(CommandRejected, match="still running"):
        team.start(FlySurvey(waypoints=LINES, altitude_m=4.0))


@pytest.mark.parametrize(
    ("polygon", "expected"),
    [
        ([[0, 0], [4, 0], [4, 3], [0, 3]], None),
        ([[0, 0], [4, 3], [4, 0], [0, 3]], (0, 2)),  # a bow tie
        ([[0, 0], [4, 0], [4, 4], [2, 0], [0, 4]], (0, 2)),  # vertex 3 touches edge 0
        ([[0, 0], [4, 0], [4, 4], [0, 4], [0, 0]], None),  # closed by repeating the first vertex
        ([[0, 0], [6, 0], [6, 2], [2, 2], [2, 4], [4, 4], [4, -2], [0, -2]], (0, 5)),  # edge 5 runs down through edge 0
    ],
)
def test_self_intersection_names_the_first_two_edges_that_meet(polygon, expected):
    assert self_intersection(polygon) == expected


def test_a_survey_is_priced_by_climb_cruise_and_descent_power_against_the_scouts_usable_charge():
    e = EnergyParams()  # climb 1 m/s at 290 W, cruise at 230 W, descend 0.5 m/s at 210 W (the scout's own mass)
    cost = survey_cost(100.0, 4.0, 2.0, e)
    assert cost.duration_s == pytest.approx(4.0 + 50.0 + 8.0)  # the model's flight time, not a measured one
    assert cost.energy_wh == pytest.approx((290 * 4 + 230 * 50 + 210 * 8) / 3600)
    assert cost.budget_wh == pytest.approx(battery_budget_wh(e, "scout")) and cost.fits
    assert not survey_cost(1e6, 4.0, 2.0, e).fits


def test_the_simulated_world_is_the_kept_cloud_and_the_ground_where_it_left_cells_empty():
    terrain = scene_map(field_course())
    ground = surface_points(terrain)
    measured = terrain.observed & ~terrain.inferred
    assert ground.shape == (4 * int(measured.sum()), 3)
    i, j = terrain.grid.cell_of(ground[:, 0], ground[:, 1])
    assert np.array_equal(ground[:, 2], terrain.elevation[i, j])  # each point in its own cell, at its height
    assert np.array_equal(np.bincount(np.ravel_multi_index((i, j), terrain.shape), minlength=measured.size),
                          4 * measured.ravel())  # four in every measured cell, none elsewhere  # fmt: skip
    half = np.array([[x, y, 0.0] for x in np.arange(0.05, 9.0, 0.1) for y in np.arange(0.05, 8.0, 0.1)])
    world = simulated_world(terrain, half)  # a cloud over the west half only
    assert world.shape[0] == half.shape[0] + 4 * int(((terrain.observed & ~terrain.inferred)[:, 90:]).sum())


def test_a_waypoint_adds_the_time_of_slowing_to_the_turn_speed_and_back():
    # 2 m/s to 0.3 m/s and back at 1 m/s^2: 3.4 s over 3.91 m, which takes 1.955 s at 2 m/s
    assert turn_time_s(2.0) == pytest.approx(3.4 - 3.91 / 2.0)
    assert turn_time_s(0.3) == 0.0
    turned = survey_cost(100.0, 4.0, 2.0, EnergyParams(), turns=2)  # each turn flown at cruise power
    assert turned.duration_s == pytest.approx(62.0 + 2 * 1.445)
    assert turned.energy_wh == pytest.approx((290 * 4 + 230 * (50 + 2 * 1.445) + 210 * 8) / 3600)
