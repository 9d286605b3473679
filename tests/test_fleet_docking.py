"""Docking geometry and criteria (pure parts of paper, "Vertical Docking and Reconfiguration")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.docking import (
    DockingAttempt,
    DockingCriteria,
    docking_failure,
    docking_formation,
    docking_positions,
    formation_centre,
    judge_attempt,
    lock_misalignment,
    touchdown_error,
)
from fleet.errors import DockingMiss, LockFailure
from fleet.geometry import AssemblyGeometry


def square_geometry() -> AssemblyGeometry:
    return AssemblyGeometry(attachment_m=np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]]))


def test_docking_positions_turn_the_attachment_vectors_to_the_heading():
    g = AssemblyGeometry()
    assert docking_positions([2.0, 1.0], 0.0, g).tolist() == [
        [2.455, 1.435],
        [1.545, 1.435],
        [1.545, 0.565],
        [2.455, 0.565],
    ]
    turned = docking_positions([0.0, 0.0], math.pi / 2, g)
    np.testing.assert_allclose(turned[0], [-0.435, 0.455], atol=1e-15)  # front-left now points along +y


def test_touchdown_error_is_the_distance_to_the_formation_centre():
    rovers = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    assert formation_centre(rovers).tolist() == [0.0, 0.0]
    assert touchdown_error([3.0, 4.0], rovers) == 5.0
    assert touchdown_error([0.0, 0.0, 7.0], rovers) == 0.0  # height does not count


def test_lock_misalignment_is_zero_on_the_geometry_and_grows_with_offset_and_yaw():
    g = square_geometry()
    rovers = docking_positions([0.0, 0.0], 0.0, g)
    assert lock_misalignment([0.0, 0.0], 0.0, rovers, g).tolist() == [0.0, 0.0, 0.0, 0.0]
    assert lock_misalignment([0.25, 0.0], 0.0, rovers, g).tolist() == [0.25, 0.25, 0.25, 0.25]
    # a yaw error moves every arm by 2 |rho| sin(angle / 2)
    angle = 0.1
    expected = 2 * math.hypot(0.5, 0.5) * math.sin(angle / 2)
    np.testing.assert_allclose(lock_misalignment([0.0, 0.0], angle, rovers, g), expected)


@pytest.mark.parametrize(
    ("error", "locks", "outcome"),
    [
        (0.11, [True] * 4, "docked"),
        (0.1499, [True] * 4, "docked"),
        (0.15, [True] * 4, "miss"),  # success needs the error strictly below 0.15 m
        (0.2, [False] * 4, "miss"),
        (0.05, [True, True, False, True], "locks"),
    ],
)
def test_attempt_success_needs_error_below_tolerance_and_all_four_locks(error, locks, outcome):
    attempt = judge_attempt(1, error, locks, DockingCriteria(), t_s=3.0)
    assert attempt.outcome == outcome
    assert attempt.success is (outcome == "docked")
    assert attempt.to_dict()["locks_engaged"] == locks


def test_docking_criteria_are_validated():
    with pytest.raises(ValueError, match="max_touchdown_error_m"):
        DockingCriteria(max_touchdown_error_m=0.0)
    with pytest.raises(ValueError, match="max_attempts"):
        DockingCriteria(max_attempts=0)


def test_docking_formation_has_rover_one_as_leader_and_zero_error_in_the_geometry():
    g = AssemblyGeometry()
    psi = math.radians(30.0)
    ctrl = docking_formation(psi, g, kp=np.asarray(2.0), kd=np.asarray(3.0))
    assert ctrl.followers == 3  # rovers 2..4; the payload is not in the graph
    targets = docking_positions([5.0, -1.0], psi, g)
    e, de = ctrl.errors(targets[1:], np.zeros((3, 2)), targets[0], np.zeros(2))
    np.testing.assert_allclose(e, 0.0, atol=1e-12)
    np.testing.assert_allclose(de, 0.0, atol=1e-12)
    # rover 3 displaced: its own error, and its ring neighbours see it too
    moved = targets[1:].copy()
    moved[1] += [0.1, 0.0]
    e, _ = ctrl.errors(moved, np.zeros((3, 2)), targets[0], np.zeros(2))
    assert e[1, 0] == pytest.approx(0.3)  # pinned (1) + two neighbours (1 each)
    assert e[0, 0] == pytest.approx(-0.1) and e[2, 0] == pytest.approx(-0.1)


def test_a_failed_dock_ends_in_one_typed_failure_for_every_backend():
    """Both teams end a failed dock through ``docking_failure``: the last attempt decides the type."""
    miss = DockingAttempt(2, 0.2345, (True, True, True, True), "miss", t_s=9.0)
    failure = docking_failure([DockingAttempt(1, 0.01, (True, False, True, True), "locks"), miss], 0.15)
    assert isinstance(failure, DockingMiss) and failure.module == "payload"
    assert str(failure) == (
        "docking failed after 2 attempt(s): touchdown 0.234 m from the formation centre (tolerance 0.15 m)"
    )
    assert [a["outcome"] for a in failure.detail["attempts"]] == ["locks", "miss"]
    locks = docking_failure([DockingAttempt(1, 0.01, (True, False, True, False), "locks")], 0.15)
    assert isinstance(locks, LockFailure) and locks.module == "rover2"
    assert str(locks) == "docking failed after 1 attempt(s): lock(s) of rover2, rover4 did not engage"
