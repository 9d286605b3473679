"""The hybrid lattice's geometry and feasibility rules on hand-drawn grids."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.lattice import (
    attitude_deg,
    build_lattice,
    departure_offsets,
    footprint_fits,
    footprint_offsets,
    row_intervals,
    straight_path,
    support_steps,
    sweep_offsets,
)
from planner.platforms import platform_model
from tests.planner_helpers import make_map


def as_set(offsets):
    return {(int(a), int(b)) for a, b in offsets}


def test_footprint_of_the_assembled_vehicle_at_half_metre_cells():
    # 1.41 m along x, 1.37 m across: cell centres within 0.705 m and 0.685 m of the centre
    assert as_set(footprint_offsets(1.41, 1.37, 0.0, 0.5)) == {(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)}
    # at 45 degrees the diagonal neighbours (0.707 m away along or across) fall outside
    assert as_set(footprint_offsets(1.41, 1.37, math.pi / 4, 0.5)) == {(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)}


def test_footprint_at_default_resolution_spans_the_vehicle():
    cells = footprint_offsets(1.41, 1.37, 0.0, 0.1)
    assert cells[:, 1].min() == -7 and cells[:, 1].max() == 7  # x: |b| * 0.1 <= 0.705
    assert cells[:, 0].min() == -6 and cells[:, 0].max() == 6  # y: |a| * 0.1 <= 0.685
    assert len(cells) == 15 * 13
    turned = footprint_offsets(1.41, 1.37, math.pi / 2, 0.1)
    assert as_set(turned) == {(b, -a) for a, b in cells}  # 90 degrees: rows and columns swap


def test_sweep_covers_both_ends_and_the_corners_between():
    a = as_set(footprint_offsets(1.41, 1.37, 0.0, 0.1))
    b = as_set(footprint_offsets(1.41, 1.37, math.pi / 4, 0.1))
    sweep = as_set(sweep_offsets(1.41, 1.37, 0.0, math.pi / 4, 0.1))
    assert a | b <= sweep and len(sweep) > len(a | b)
    assert max(math.hypot(i, j) for i, j in sweep) * 0.1 <= math.hypot(0.705, 0.685) + 1e-9


def test_row_intervals_split_gaps():
    offsets = np.array([(0, -1), (0, 0), (0, 2), (1, 5)])
    assert row_intervals(offsets).tolist() == [[0, -1, 0], [0, 2, 2], [1, 5, 5]]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4]))
def test_footprint_fits_matches_brute_force(seed, theta):
    rng = np.random.default_rng(seed)
    free = rng.random((11, 13)) > 0.08
    offsets = footprint_offsets(1.41, 1.37, theta, 0.25)
    fast = footprint_fits(free, offsets)
    for i in range(11):
        for j in range(13):
            cells = [(i + a, j + b) for a, b in offsets]
            slow = all(0 <= a < 11 and 0 <= b < 13 and free[a, b] for a, b in cells)
            assert fast[i, j] == slow


def test_support_points_and_attitude_on_a_tilted_plane():
    assert support_steps(0, 1.41, 1.37, 0.5, 0.1) == (5, 4)  # 0.455 m along, 0.435 m across
    rows, cols = 30, 30
    _, x = np.mgrid[0:rows, 0:cols] * 0.1
    z = np.tan(math.radians(10)) * x  # rises 10 degrees towards +x
    pitch, roll = attitude_deg(z, 0, 1.41, 1.37, 0.5, 0.1)
    assert pitch[15, 15] == pytest.approx(10.0) and roll[15, 15] == pytest.approx(0.0, abs=1e-9)
    pitch, roll = attitude_deg(z, 2, 1.41, 1.37, 0.5, 0.1)  # heading +y: the slope is to the side
    assert pitch[15, 15] == pytest.approx(0.0, abs=1e-9) and abs(roll[15, 15]) == pytest.approx(10.0)
    assert np.isnan(pitch[0, 0])  # support cells off the map


def test_attitude_limits_remove_ground_states():
    _, x = np.mgrid[0:30, 0:30] * 0.1
    slope = make_map(np.tan(math.radians(18)) * x, res=0.1)
    lattice = build_lattice(slope, platform_model("harp"))
    # 18 degrees: climbable straight up (pitch limit 20) but not across (roll limit 15)
    assert lattice.ground_valid[15, 15, 0] and not lattice.ground_valid[15, 15, 2]


def test_ground_states_need_the_footprint_on_free_observed_cells():
    obstacle = np.zeros((9, 9), bool)
    obstacle[4, 6] = True
    unobserved = np.zeros((9, 9), bool)
    unobserved[0, 0] = True
    lattice = build_lattice(
        make_map(np.zeros((9, 9)), res=0.5, obstacle=obstacle, unobserved=unobserved), platform_model("harp")
    )
    valid = lattice.ground_valid[:, :, 0]
    assert not valid[4, 5] and not valid[4, 7] and not valid[3, 5] and valid[4, 4]
    assert not valid[1, 1]  # touches the unobserved corner
    assert not valid[0, 4]  # hangs off the map
    # the 45 degree footprint (a plus sign at 0.5 m) misses the obstacle diagonally
    assert lattice.ground_valid[3, 5, 1]


def test_transitions_need_the_grown_footprint_outside_unsafe_landing():
    unsafe = np.zeros((15, 15), bool)
    unsafe[7, 11] = True
    terrain = make_map(np.zeros((15, 15)), res=0.25, unsafe=unsafe)
    lattice = build_lattice(terrain, platform_model("harp"))
    # footprint +-2 cells along x at 0.25 m; grown by 0.1 m each side it reaches 0.805 m: still 3 cells
    assert lattice.ground_valid[7, 8, 0] and not lattice.dock_ok[7, 8, 0] and not lattice.undock_ok[7, 8, 0]
    assert lattice.dock_ok[7, 7, 0] and lattice.undock_ok[7, 7, 0]
    ground_only = build_lattice(terrain, platform_model("ground"))
    assert not ground_only.dock_ok.any() and not ground_only.undock_ok.any() and not ground_only.flies


def test_move_costs_are_the_platform_prices_and_inf_where_blocked():
    z = np.zeros((9, 9))
    z[:, 5:] = 0.05
    terrain = make_map(z, res=0.5)
    model = platform_model("harp")
    lattice = build_lattice(terrain, model)
    run = 0.5
    up = model.ground_move(math.hypot(run, 0.05), 0.01, math.atan(0.05 / run)).team_wh
    down = model.ground_move(math.hypot(run, 0.05), 0.01, -math.atan(0.05 / run)).team_wh
    assert lattice.move_cost[4, 4, 0] == pytest.approx(float(up), rel=1e-12)
    assert lattice.move_cost[4, 5, 4] == pytest.approx(float(down), rel=1e-12)
    assert up > down
    assert np.isinf(lattice.move_cost[0, 4, 6])  # off the map
    diagonal = model.ground_move(math.hypot(run * math.sqrt(2), 0.05), 0.01, math.atan(0.05 / (run * math.sqrt(2))))
    assert lattice.move_cost[4, 4, 1] == pytest.approx(float(diagonal.team_wh), rel=1e-12)
    assert np.isinf(lattice.move_cost[0, 4, 0])  # the footprint on row 0 hangs off the map


def test_departures_are_straight_and_at_least_the_minimum_leg():
    offsets, diagonal = departure_offsets(3)
    assert {tuple(o) for o in offsets.tolist()} == {
        (3 * a, 3 * b) for a, b in [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)]
    }
    assert diagonal.tolist() == [0, 1, 0, 1, 0, 1, 0, 1]
    assert departure_offsets(0)[0].tolist() == [[0, 0]]
    assert straight_path((2, 2), (-3, 3)).tolist() == [[2, 2], [1, 3], [0, 4], [-1, 5]]
    lattice = build_lattice(make_map(np.zeros((5, 5)), res=0.25), platform_model("harp"))
    assert lattice.departure_steps == math.ceil(1.5 / 0.25)
    air = float(platform_model("harp").air(0.25).team_wh)
    accelerate_and_brake = (4 * 420 + 560) * (1.0 / 0.5) / 3600  # v / a at cruise power, once per leg
    assert lattice.departure_cost[0] == pytest.approx(6 * air + accelerate_and_brake)


def test_aerial_platform_parks_and_lands_the_payload_only():
    terrain = make_map(np.zeros((12, 12)), res=0.25)
    lattice = build_lattice(terrain, platform_model("aerial"))
    assert lattice.headings == 1 and np.isinf(lattice.move_cost).all() and not lattice.turn_ok.any()
    # the payload's 0.9 m square footprint fits nearer the edge than the assembled vehicle's
    assert lattice.ground_valid[1, 1, 0]
    harp = build_lattice(terrain, platform_model("harp"))
    assert not harp.ground_valid[1, 1].any() and harp.ground_valid[2, 2, 0]


def test_state_numbering_round_trips():
    lattice = build_lattice(make_map(np.zeros((4, 5))), platform_model("harp", {"lattice": {"max_flight_legs": 2}}))
    s = lattice.state(5, 3, 4, 2)
    assert [int(v[0]) for v in lattice.decode(np.array([s]))] == [2, 5, 3, 4]
    assert lattice.n_states == 3 * 4 * 5 * 8


def test_run_sums_along_a_direction_are_exact_and_inf_where_the_run_leaves_the_grid():
    from planner.lattice import _add_run_sum

    steps = np.array([[1.0, 2.0, 3.0, 4.0, 5.0], [10.0, 20.0, 30.0, 40.0, 50.0]])
    total = np.full(steps.shape, 0.5)
    scratch = np.empty((2, *steps.shape))
    scratch[0] = steps
    _add_run_sum(total, scratch, 0, 1, 3)  # three steps east of each cell, its own included
    assert total.tolist() == [[6.5, 9.5, 12.5, np.inf, np.inf], [60.5, 90.5, 120.5, np.inf, np.inf]]
    total, scratch[0] = np.zeros(steps.shape), steps
    _add_run_sum(total, scratch, -1, -1, 2)  # north-west, two steps: the second row but its first cell
    assert total.tolist() == [[np.inf] * 5, [np.inf, 21.0, 32.0, 43.0, 54.0]]
    total, scratch[0] = np.zeros(steps.shape), steps
    _add_run_sum(total, scratch, 0, 1, 7)  # longer than the grid
    assert np.isinf(total).all()
