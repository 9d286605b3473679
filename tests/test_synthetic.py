"""Synthetic scout scans: deterministic, scan-like, and with the terrain features each scene promises."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from planner.synthetic import field_course, planner_case, scene_map


def test_scenes_are_deterministic_for_a_seed():
    a, b = planner_case(2, seed=5), planner_case(2, seed=5)
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.array_equal(planner_case(2, seed=6).points[:100], a.points[:100])


def test_field_course_obstacle_band_blocks_ground_travel():
    scene = field_course()
    terrain = scene_map(scene)
    assert terrain.shape == (80, 180)  # 8 x 18 m at 0.1 m
    xs, _ = terrain.grid.axes()
    band = (xs > 4.5) & (xs < 11.5)
    blocked_cols = terrain.obstacle[:, band].any(axis=0)
    assert blocked_cols.all()
    # Not even a disc as wide as the vehicle (1.37 m; its footprint contains one) gets from start to goal.
    free = terrain.observed & ~terrain.obstacle
    r = int(np.ceil(0.685 / terrain.resolution))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = (xx**2 + yy**2) * terrain.resolution**2 <= 0.685**2
    labels, _ = ndimage.label(ndimage.binary_erosion(free, structure=disc))
    (si,), (sj,) = terrain.grid.cell_of([scene.starts[0][0]], [scene.starts[0][1]])
    (gi,), (gj,) = terrain.grid.cell_of([scene.goal[0]], [scene.goal[1]])
    assert labels[si, sj] > 0 and labels[gi, gj] > 0
    assert labels[si, sj] != labels[gi, gj]
    # Start and goal lie on free, observed ground outside the band.
    for x, y in [*scene.starts, scene.goal]:
        i, j = terrain.grid.cell_of(x, y)
        assert terrain.observed[i, j] and not terrain.obstacle[i, j]
    assert not terrain.obstacle[:, xs < 4.0].mean() > 0.01
    assert terrain.observed.mean() > 0.95


def test_scans_have_density_falloff_noise_and_occlusion():
    scene = planner_case(1)
    terrain = scene_map(scene)
    counts = terrain.count[terrain.observed & ~terrain.inferred]
    assert counts.min() >= 1 and counts.max() > 2 * np.median(counts)  # denser near the scout
    assert (terrain.count[terrain.inferred] == 0).all()
    assert 0.002 < (~terrain.observed).mean() < 0.1  # holes, but open ground is seen
    assert 0.005 < np.nanmedian(terrain.roughness) < 0.05  # RTK-grade noise, not a perfect surface


def test_planner_cases_cut_or_keep_the_ground_layer():
    # Case 1: the cliff is an obstacle line from the bottom of the map to the top.
    cliff = scene_map(planner_case(1))
    cut = cliff.obstacle | ~cliff.observed
    xs, _ = cliff.grid.axes()
    assert cut[:, (xs > 16) & (xs < 21)].any(axis=1).all()
    # Case 2: starts and goal on free ground, few obstacles.
    rolling = scene_map(planner_case(2))
    assert rolling.obstacle.mean() < 0.03
    # Case 3: the ravine's walls cross the map.
    ravine = scene_map(planner_case(3))
    _, ys = ravine.grid.axes()
    assert ravine.obstacle[(ys > 10) & (ys < 18)].any(axis=0).all()
