"""Re-planning in flight: a route on from where the team is, read from the plan's cost-to-go (exact costs on
hand-made corridors), and the cost-to-go searched again without a docking site that failed."""

from __future__ import annotations

import pytest

from fleet.commands import Dock, DriveAssembled, FlyFormation, commands_from_route, commands_with_replans
from planner.errors import InputError
from planner.plan import Planner
from tests.test_search import corridor, step, tiny

GOAL = (11.5, 0.5)


@pytest.fixture(scope="module")
def planner():
    """A one-row corridor with a wall at column 5; legs of any length; the goal at its east end."""
    return Planner(corridor(rows=1, walls=(5,)), GOAL, overrides=tiny(min_flight_leg_m=0.0))


def test_from_the_ground_it_is_the_planned_route(planner):
    again = planner.route_from((0.5, 0.5), "ground")
    assert again.team_energy_wh == planner.route((0.5, 0.5)).team_energy_wh
    assert [s.mode for s in again.segments] == ["ground", "air", "ground"]


def test_from_the_air_over_the_wall_it_docks_beyond_it(planner):
    route = planner.route_from((5.5, 0.5), "air")
    e, a = step(planner.model)
    dock = float(planner.model.dock().team_wh)
    assert [s.mode for s in route.segments] == ["air", "ground"]
    assert [(t.kind, t.x) for t in route.transitions] == [("dock", 6.5)]
    assert route.team_energy_wh == pytest.approx(a + dock + 5 * e, rel=1e-12)  # one air step, dock, five steps
    kinds = [type(c) for c in commands_from_route(route, start_mode="air")]
    assert kinds == [FlyFormation, Dock, DriveAssembled]
    with pytest.raises(ValueError, match="need 'undock'"):
        commands_from_route(route)  # from the ground it would need an undock first


def test_heading_picks_the_team_s_heading_class_when_it_reaches_the_goal(planner):
    north = planner.route_from((2.5, 0.5), "ground", heading_deg=90.0)  # classes are 45 deg, modulo 180
    east = planner.route_from((2.5, 0.5), "ground", heading_deg=0.0)
    assert north.team_energy_wh == pytest.approx(east.team_energy_wh + 2 * planner.lattice.turn_cost, rel=1e-12)


def test_a_failed_site_is_left_out_and_the_next_one_taken(planner):
    e, a = step(planner.model)
    before = planner.route_from((5.5, 0.5), "air")
    other = planner.without_dock_sites([(6.5, 0.5)], radius_m=0.6)
    after = other.route_from((5.5, 0.5), "air")
    assert [(t.kind, t.x) for t in after.transitions] == [("dock", 7.5)]
    assert after.team_energy_wh - before.team_energy_wh == pytest.approx(a - e, rel=1e-9)  # a step flown, not driven
    assert planner.route_from((5.5, 0.5), "air").transitions[0].x == 6.5  # the original is untouched


def test_with_no_site_left_it_says_why_and_a_team_off_the_map_is_refused(planner):
    stranded = planner.without_dock_sites([(8.5, 0.5)], radius_m=3.1).route_from((5.5, 0.5), "air")
    assert not stranded.feasible and "no route reaches the goal" in stranded.reason
    with pytest.raises(InputError, match=r"the team's position .* outside the map"):
        planner.route_from((40.0, 0.5), "air")
    assert planner.route_from((5.5, 0.5), "air").feasible  # over the wall is fine in the air...
    with pytest.raises(InputError, match="obstacle"):
        planner.route_from((5.5, 0.5), "ground")  # ...not on the ground


def test_a_resumed_mission_applies_its_stored_replans_again(planner):
    """What the executor builds from the plan's route and its ``replanned`` events, as a resumed mission does."""
    planned = planner.route((0.5, 0.5))
    over_the_wall = planner.route_from((5.5, 0.5), "air")
    event = {"from_command": 2, "from_state": {"mode": "air"}, "route": over_the_wall.to_dict()}
    commands, pieces = commands_with_replans(planned, [event], docking_attempts=3)
    first = commands_from_route(planned)
    assert [c.kind for c in commands[:2]] == [c.kind for c in first[:2]]  # drive, undock: as planned
    assert [c.kind for c in commands[2:]] == ["fly_formation", "dock", "drive_assembled"]  # then the re-plan's
    assert [start for start, _ in pieces] == [0, 2] and commands[3].max_attempts == 3
    with pytest.raises(ValueError, match="starts at command 9"):
        commands_with_replans(planned, [{**event, "from_command": 9}])
    with pytest.raises(ValueError, match="lacks"):
        commands_with_replans(planned, [{"from_command": 1}])


def test_a_new_goal_is_searched_on_the_same_lattice_and_priced_exactly(planner):
    nearer = planner.with_goal((8.5, 0.5))
    fresh = Planner(corridor(rows=1, walls=(5,)), (8.5, 0.5), overrides=tiny(min_flight_leg_m=0.0))
    route = nearer.route_from((5.5, 0.5), "air")
    assert route.team_energy_wh == pytest.approx(fresh.cost_to_go.value[fresh.lattice.state(4, 0, 5)], rel=1e-12)
    assert route.segments[-1].points[-1, 0] == 8.5 and nearer.lattice is planner.lattice  # no lattice rebuilt
    assert planner.goal == GOAL  # the mission's planner is untouched until the new one is taken
    with pytest.raises(InputError, match=r"goal .* obstacle"):
        planner.with_goal((5.5, 0.5))


def test_a_reported_object_closes_its_cells_to_the_ground_and_stands_to_flight(planner):
    """On the corridor (no wall between column 8 and the goal), an object over column 9: the team at column 7
    cannot drive through it any more, so it flies over it, at the clearance over the object's top."""
    ground = planner.route_from((7.5, 0.5), "ground", 0.0)
    assert [s.mode for s in ground.segments] == ["ground"]
    other = planner.with_objects([(9.0, 0.0, 10.0, 1.0, 2.0)])  # one cell, 2 m over the ground
    assert other.terrain.obstacle[0, 9] and not planner.terrain.obstacle[0, 9]  # the original is untouched
    route = other.route_from((7.5, 0.5), "ground", 0.0)
    assert route.feasible and "air" in [s.mode for s in route.segments]
    clearance = other.model.energy.flight_clearance_m
    over = [p for s in route.segments if s.mode == "air" for p in s.points if 9.0 <= p[0] <= 10.0]
    assert over and min(p[2] for p in over) >= 2.0 + clearance - 1e-9
    with pytest.raises(InputError, match="covers the goal"):
        planner.with_objects([(11.0, 0.0, 12.0, 1.0, 1.0)])
    with pytest.raises(InputError, match="off the map"):
        planner.with_objects([(50.0, 50.0, 51.0, 51.0, 1.0)])
