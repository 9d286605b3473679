"""Coordinated ground motion: rigid-body allocation, track speeds, saturation, path following."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.geometry import AssemblyGeometry
from fleet.ground import (
    PathFollower,
    allocate_tracks,
    rigid_body_velocities,
    track_speeds,
    twist_from_track_speeds,
)


def test_rigid_body_velocities_are_exact():
    rho = np.array([[1.0, 2.0], [-1.0, 0.5], [0.0, 0.0]])
    v = rigid_body_velocities([0.5, -0.25, 0.25], rho)
    # v_i = v_0 + w J rho_i = (v_x - w y_i, v_y + w x_i)
    assert v.tolist() == [[0.0, 0.0], [0.375, -0.5], [0.5, -0.25]]


def test_track_speeds_split_the_forward_speed_by_the_yaw_rate():
    v = np.array([[0.25, 0.0], [0.5, 0.125]])
    t = track_speeds(v, 0.25, track_spacing_m=0.5, mount_yaw_rad=np.zeros(2))
    assert t.tolist() == [[0.1875, 0.3125], [0.4375, 0.5625]]
    # a rover mounted sideways (90 deg) takes its forward speed from v_y
    t = track_speeds(np.array([[0.0, 0.5]]), 0.0, track_spacing_m=0.5, mount_yaw_rad=np.array([np.pi / 2]))
    np.testing.assert_allclose(t, [[0.5, 0.5]], atol=1e-15)


def test_harp_geometry_turning_in_place_spins_every_rover_about_the_centre():
    g = AssemblyGeometry()
    alloc = allocate_tracks([0.0, 0.0, 0.2], g)
    assert alloc.scale == 1.0
    # pure rotation: every rover's velocity is perpendicular to its attachment vector
    np.testing.assert_allclose(np.sum(alloc.rover_velocities * g.attachment_m, axis=1), 0.0, atol=1e-15)
    speeds = np.hypot(*alloc.rover_velocities.T)
    np.testing.assert_allclose(speeds, 0.2 * np.hypot(0.455, 0.435))
    # a rover's forward speed is -w y_i (its x-component), the track difference is w s
    expected_forward = -0.2 * g.attachment_m[:, 1]
    np.testing.assert_allclose(alloc.track_speeds.mean(axis=1), expected_forward)
    np.testing.assert_allclose(alloc.track_speeds[:, 1] - alloc.track_speeds[:, 0], 0.2 * 0.558)


def test_max_track_speed_comes_from_85_rpm():
    g = AssemblyGeometry()
    assert g.max_track_speed_mps == pytest.approx(85 * 2 * math.pi * g.sprocket_radius_m / 60)


def test_saturation_scales_the_whole_twist_keeping_track_ratios_and_rigidity():
    g = AssemblyGeometry()
    twist = np.array([1.0, 0.0, 0.8])
    free = track_speeds(
        rigid_body_velocities(twist, g.attachment_m), 0.8, track_spacing_m=g.track_spacing_m, mount_yaw_rad=np.zeros(4)
    )
    alloc = allocate_tracks(twist, g)
    assert 0 < alloc.scale < 1
    assert np.abs(alloc.track_speeds).max() == pytest.approx(g.max_track_speed_mps, rel=1e-12)
    # ratio of every track speed to every other is unchanged
    np.testing.assert_allclose(alloc.track_speeds / alloc.scale, free, rtol=1e-12)
    # the applied twist is the scaled one, and the rover velocities are its rigid-body velocities
    np.testing.assert_allclose(alloc.twist, alloc.scale * twist)
    np.testing.assert_allclose(alloc.rover_velocities, rigid_body_velocities(alloc.twist, g.attachment_m), atol=1e-15)
    # same instantaneous centre of rotation: v / w unchanged
    assert alloc.twist[0] / alloc.twist[2] == pytest.approx(twist[0] / twist[2])


@settings(max_examples=200, deadline=None)
@given(
    vx=st.floats(-2, 2),
    vy=st.floats(-0.5, 0.5),
    w=st.floats(-3, 3),
)
def test_allocation_never_exceeds_the_track_limit(vx, vy, w):
    g = AssemblyGeometry()
    alloc = allocate_tracks([vx, vy, w], g)
    limit = g.max_track_speed_mps
    assert np.abs(alloc.track_speeds).max() <= limit * (1 + 1e-12)
    if alloc.scale < 1:
        assert np.abs(alloc.track_speeds).max() == pytest.approx(limit)
    else:
        assert np.array_equal(alloc.twist, np.array([vx, vy, w]))
    free = track_speeds(
        rigid_body_velocities([vx, vy, w], g.attachment_m),
        w,
        track_spacing_m=g.track_spacing_m,
        mount_yaw_rad=np.zeros(4),
    )
    np.testing.assert_allclose(alloc.track_speeds, alloc.scale * free, atol=1e-12)


def test_track_speeds_give_back_the_twist():
    g = AssemblyGeometry()
    alloc = allocate_tracks([0.1, 0.0, -0.1], g)
    assert alloc.scale == 1.0
    np.testing.assert_allclose(twist_from_track_speeds(alloc.track_speeds, g), [0.1, 0.0, -0.1], atol=1e-12)
    # saturated: the tracks give back the scaled twist
    alloc = allocate_tracks([0.3, 0.0, -0.4], g)
    assert alloc.scale < 1.0
    np.testing.assert_allclose(twist_from_track_speeds(alloc.track_speeds, g), alloc.twist, atol=1e-12)
    # parallel tracks cannot say anything about a lateral velocity: it comes back 0
    alloc = allocate_tracks([0.1, 0.05, 0.05], g)
    np.testing.assert_allclose(twist_from_track_speeds(alloc.track_speeds, g), [0.1, 0.0, 0.05], atol=1e-12)


def drive(follower: PathFollower, x: float, y: float, yaw: float, geometry: AssemblyGeometry, seconds: float = 120.0):
    """Integrate the assembled vehicle's pose under the follower and the saturated allocation."""
    dt = 0.02
    track = []
    for _ in range(round(seconds / dt)):
        if follower.done(x, y):
            break
        twist = allocate_tracks(follower.command(x, y, yaw), geometry).twist
        yaw += twist[2] * dt
        x += twist[0] * math.cos(yaw) * dt
        y += twist[0] * math.sin(yaw) * dt
        track.append((x, y))
    return x, y, yaw, np.array(track)


def test_path_follower_drives_a_straight_path_to_its_end():
    g = AssemblyGeometry()
    f = PathFollower(np.array([[0.0, 0.0], [3.0, 0.0]]), speed_mps=0.2)
    x, y, _, track = drive(f, 0.0, 0.1, 0.0, g)
    assert f.done(x, y) and math.hypot(x - 3.0, y) <= f.goal_tolerance_m
    assert np.abs(track[len(track) // 2 :, 1]).max() < 0.02  # converged onto the line
    assert f.fraction == pytest.approx(1.0, abs=0.05)


def test_path_follower_turns_corners_in_place_when_needed():
    g = AssemblyGeometry()
    path = np.array([[0.0, 0.0], [1.5, 0.0], [1.5, 1.5], [0.0, 1.5]])
    f = PathFollower(path, speed_mps=0.25)
    x, y, _, track = drive(f, 0.0, 0.0, math.pi, g)  # starts facing away from the path
    assert math.hypot(x - 0.0, y - 1.5) <= f.goal_tolerance_m
    # never strays far from the polyline
    seg_dist = []
    for px, py in track:
        d = min(_dist_to_segment(px, py, path[k], path[k + 1]) for k in range(len(path) - 1))
        seg_dist.append(d)
    assert max(seg_dist) < 0.35


def _dist_to_segment(px, py, a, b):
    d = b - a
    t = max(0.0, min(1.0, ((px - a[0]) * d[0] + (py - a[1]) * d[1]) / float(d @ d)))
    return math.hypot(px - a[0] - t * d[0], py - a[1] - t * d[1])


def test_path_follower_rejects_bad_input():
    with pytest.raises(ValueError, match="path_xy"):
        PathFollower(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="speed_mps"):
        PathFollower(np.zeros((2, 2)), speed_mps=0.0)
    # a one-point path is finished where it is
    f = PathFollower(np.array([[1.0, 1.0]]))
    assert f.done(1.0, 1.0) and f.command(1.0, 1.0, 0.0).tolist() == [0.0, 0.0, 0.0]
