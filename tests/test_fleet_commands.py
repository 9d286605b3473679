"""Commands and the command sequence of a route."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.commands import Dock, DriveAssembled, FlyFormation, Undock, commands_from_route
from planner.route import Route, Segment, Transition


def seg(mode, pts):
    p = np.asarray(pts, dtype=float)
    return Segment(mode, p, float(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1).sum()), 1.0, 0.2)


def field_route() -> Route:
    return Route(
        start=(0.0, 0.0),
        feasible=True,
        segments=[
            seg("ground", [[0, 0, 0.0], [1, 0, 0.0], [1.3, 0.05, 0.01]]),
            seg("air", [[1.3, 0.05, 1.5], [6, 2, 1.6], [10.8, 4.7, 1.5]]),
            seg("ground", [[10.8, 4.7, 0.1], [12, 5, 0.12]]),
        ],
        transitions=[Transition("undock", 1.3, 0.05, 10.0), Transition("dock", 10.8, 4.7, 14.0)],
    )


def test_route_becomes_drive_undock_fly_dock_drive():
    commands = commands_from_route(field_route())
    assert [type(c) for c in commands] == [DriveAssembled, Undock, FlyFormation, Dock, DriveAssembled]
    drive, undock, fly, dock, last = commands
    assert [c.segment_index for c in commands] == [0, None, 1, None, 2]
    assert [c.transition_index for c in commands] == [None, 0, None, 1, None]
    assert (undock.x, undock.y, undock.heading_deg, undock.altitude_m) == (1.3, 0.05, 10.0, 1.5)
    assert fly.heading_deg == 14.0  # the formation arrives turned to the docking heading
    assert (dock.x, dock.y, dock.heading_deg, dock.ground_z_m) == (10.8, 4.7, 14.0, 0.1)
    assert drive.path.shape == (3, 3) and last.path[-1].tolist() == [12, 5, 0.12]
    assert drive.length_m == pytest.approx(1.0 + np.hypot(0.3, 0.05))


def test_route_starting_in_the_air_undocks_first_and_one_ending_in_the_air_docks_last():
    route = Route(
        start=(0.0, 0.0),
        feasible=True,
        segments=[seg("air", [[0, 0, 1.5], [5, 0, 1.5]])],
        transitions=[Transition("undock", 0, 0, 0.0), Transition("dock", 5, 0, 90.0)],
    )
    kinds = [c.kind for c in commands_from_route(route)]
    assert kinds == ["undock", "fly_formation", "dock"]


@pytest.mark.parametrize(
    ("transitions", "message"),
    [
        ([Transition("dock", 1.3, 0.05, 0.0), Transition("undock", 10.8, 4.7, 0.0)], "is 'dock' where"),
        ([Transition("undock", 1.3, 0.05, 0.0)], "without a transition"),
        (
            [Transition("undock", 1, 0, 0), Transition("dock", 2, 0, 0), Transition("undock", 3, 0, 0)],
            "3 transitions but its segments use 2",
        ),
    ],
)
def test_transitions_that_do_not_match_the_segments_are_rejected(transitions, message):
    route = field_route()
    bad = Route(route.start, True, segments=route.segments, transitions=transitions)
    with pytest.raises(ValueError, match=message):
        commands_from_route(bad)


def test_infeasible_route_has_nothing_to_execute():
    with pytest.raises(ValueError, match="infeasible"):
        commands_from_route(Route((0, 0), False, reason="ground-only cannot reach the goal"))


def test_commands_validate_their_fields():
    with pytest.raises(ValueError, match=r"\(K, 3\)"):
        DriveAssembled(path=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="timeout_s"):
        FlyFormation(path=np.zeros((2, 3)), heading_deg=0.0, timeout_s=-1.0)
    with pytest.raises(ValueError, match="max_attempts"):
        Dock(x=0, y=0, heading_deg=0, max_attempts=0)
    with pytest.raises(ValueError, match="finite"):
        Undock(x=float("nan"), y=0, heading_deg=0)
    d = Dock(x=1.0, y=2.0, heading_deg=30.0, transition_index=1).describe()
    assert d == {"command": "dock", "transition_index": 1, "x": 1.0, "y": 2.0, "heading_deg": 30.0}
