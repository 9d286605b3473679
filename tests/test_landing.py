"""Landing judged over the footprint: the plane through a window's returns, and the hazards a scan's random
gaps must not hide (a stone, a ditch, a slope, a pond)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from planner.landing import fit_windows, vouched_landing, window_cells
from planner.rasterize import build_terrain_map
from planner.terrain import TerrainParams

RES = 0.1
PARAMS = TerrainParams(resolution_m=RES, ground_filter=False)


def test_window_sides_are_odd_and_at_least_three_cells():
    assert window_cells(1.0, 0.1) == 11 and window_cells(1.0, 0.2) == 5 and window_cells(0.1, 0.5) == 3


def test_a_plane_is_fitted_exactly_and_its_spread_measured():
    # 5 x 5 cells of 1 m, one return each at the centre, on z = 0.1 x + 0.2 y
    rows, cols = np.mgrid[0:5, 0:5].astype(float)
    z = 0.1 * cols + 0.2 * rows
    count = np.ones((5, 5), dtype=np.int32)
    fit = fit_windows(count, z, z * z, 1.0, 3.0)
    assert fit.window_cells == 3
    assert fit.rms_m == pytest.approx(np.zeros((5, 5)), abs=1e-6)  # a micrometre: the square root of rounding
    assert fit.slope_deg == pytest.approx(np.full((5, 5), math.degrees(math.atan(math.hypot(0.1, 0.2)))))
    assert fit.coverage == pytest.approx(np.ones((5, 5)))  # a window over the edge: judged on what it holds

    # flat ground, the centre cell with two returns at +-0.1 m: a 3 x 3 window of 10 returns, spread 0.1/sqrt(5)
    sum_z, sum_zz, count = np.zeros((5, 5)), np.zeros((5, 5)), np.ones((5, 5), dtype=np.int32)
    count[2, 2], sum_zz[2, 2] = 2, 0.02
    fit = fit_windows(count, sum_z, sum_zz, 1.0, 3.0)
    assert fit.rms_m[2, 2] == pytest.approx(0.1 / math.sqrt(5)) and fit.slope_deg[2, 2] == pytest.approx(0.0)
    assert fit.rms_m[0, 0] == pytest.approx(0.0)  # its window leaves the centre out


def test_a_window_whose_returns_lie_on_one_line_fits_no_plane_and_vouches_for_nothing():
    count = np.zeros((5, 5), dtype=np.int32)
    count[2, :] = 1
    fit = fit_windows(count, np.zeros((5, 5)), np.zeros((5, 5)), 1.0, 3.0)
    assert np.isnan(fit.rms_m).all() and np.isnan(fit.slope_deg).all()
    ok = vouched_landing(fit, np.zeros((5, 5), bool), min_coverage=0.0, max_roughness_m=1.0)
    assert not ok.any()


def test_a_window_near_an_obstacle_or_poorly_covered_vouches_for_nothing():
    count = np.ones((7, 7), dtype=np.int32)
    count[0:3, 0:3] = 0  # a 3 x 3 gap in the corner
    fit = fit_windows(count, np.zeros((7, 7)), np.zeros((7, 7)), 1.0, 3.0)
    obstacle = np.zeros((7, 7), bool)
    obstacle[6, 6] = True
    ok = vouched_landing(fit, obstacle, min_coverage=0.75, max_roughness_m=0.05)
    assert not ok[0, 0] and not ok[1, 1]  # the gap's own windows hold too few returns
    assert not ok[5, 5] and not ok[6, 5] and ok[4, 4]  # next to the obstacle, then clear of it
    assert ok[3, 3]  # 7 of 9 covered (78 %)


def poisson_field(density_per_m2: float, side_m: float, seed: int = 0) -> np.ndarray:
    """A flat field as a LiDAR samples it: returns uniform at random, 1 cm of noise."""
    rng = np.random.default_rng(seed)
    n = rng.poisson(density_per_m2 * side_m * side_m)
    xy = rng.uniform(0.0, side_m, (n, 2))
    return np.column_stack([xy, rng.normal(0.0, 0.01, n)])


def landable_footprints(terrain, side_m: float = 1.0) -> np.ndarray:
    """Per cell, whether the ``side_m`` square centred on it lies wholly on landable cells (off the map: no)."""
    k = round(side_m / terrain.resolution)
    ok = (terrain.observed & ~terrain.unsafe_landing).astype(np.float64)
    return ndimage.uniform_filter(ok, size=k, mode="constant") > 1 - 1e-9


def touching(mask: np.ndarray, side_m: float = 1.0, res: float = RES) -> np.ndarray:
    """Cells whose ``side_m`` footprint covers a cell of ``mask``."""
    k = round(side_m / res)
    return ndimage.uniform_filter(mask.astype(np.float64), size=k, mode="constant") > 1e-9


def interior(terrain, side_m: float = 1.0) -> np.ndarray:
    k = round(side_m / terrain.resolution)
    inside = np.zeros(terrain.shape, bool)
    inside[k // 2 : terrain.shape[0] - k // 2, k // 2 : terrain.shape[1] - k // 2] = True
    return inside


@pytest.mark.parametrize(("density", "res"), [(400.0, 0.1), (200.0, 0.1), (100.0, 0.2)])
def test_a_flat_field_at_a_scouts_density_is_landable_almost_everywhere(density, res):
    terrain = build_terrain_map(poisson_field(density, 8.0), TerrainParams(resolution_m=res, ground_filter=False))
    assert (terrain.count == 0).mean() > 0.01  # the scan's random gaps are there
    share = landable_footprints(terrain)[interior(terrain)].mean()
    assert share >= 0.95, f"{share:.1%} of 1 m footprints landable"


def cells_of(terrain, inside) -> np.ndarray:
    """The cells whose centres satisfy ``inside(x, y)``."""
    rows, cols = np.mgrid[0 : terrain.shape[0], 0 : terrain.shape[1]]
    x = terrain.origin[0] + (cols + 0.5) * terrain.resolution
    y = terrain.origin[1] + (rows + 0.5) * terrain.resolution
    return inside(x, y)


def test_a_stone_a_ditch_and_a_pond_are_no_landing_site_though_the_ground_around_is():
    pts = poisson_field(400.0, 8.0, seed=3)
    x, y = pts[:, 0], pts[:, 1]
    stone = (np.abs(x - 2.0) < 0.1) & (np.abs(y - 2.0) < 0.1)
    pts[stone, 2] += 0.10  # a 10 cm stone, 20 cm across
    ditch = (y > 5.0) & (y < 5.3) & (x < 4.0)
    pts[ditch, 2] -= 0.12  # a 12 cm ditch, 30 cm wide
    pond = np.hypot(x - 6.0, y - 2.0) < 0.5  # a pond the pulses do not come back from
    terrain = build_terrain_map(pts[~pond], PARAMS)
    landable = landable_footprints(terrain)
    hazards = {
        "stone": cells_of(terrain, lambda cx, cy: (np.abs(cx - 2.0) < 0.1) & (np.abs(cy - 2.0) < 0.1)),
        "ditch": cells_of(terrain, lambda cx, cy: (cy > 5.0) & (cy < 5.3) & (cx < 4.0)),
        "pond": cells_of(terrain, lambda cx, cy: np.hypot(cx - 6.0, cy - 2.0) < 0.5 - RES / math.sqrt(2)),  # inside
    }
    for name, cells in hazards.items():
        assert cells.any()
        assert not landable[touching(cells)].any(), f"a footprint over the {name} is landable"
    clear = interior(terrain) & ~touching(np.logical_or.reduce(list(hazards.values())), side_m=2.2)
    assert landable[clear].mean() >= 0.95  # the field around them still is


def test_a_stone_the_file_does_not_call_ground_is_no_landing_site():
    pts = poisson_field(400.0, 4.0, seed=4)
    x, y = pts[:, 0], pts[:, 1]
    stone = (np.abs(x - 2.0) < 0.1) & (np.abs(y - 2.0) < 0.1)
    pts[stone, 2] += 0.10
    classes = np.where(stone, 1, 2).astype(np.uint8)  # unclassified: the stone's returns are no ground
    terrain = build_terrain_map(pts, TerrainParams(resolution_m=RES), classes=classes)
    cells = cells_of(terrain, lambda cx, cy: (np.abs(cx - 2.0) < 0.1) & (np.abs(cy - 2.0) < 0.1))
    assert terrain.inferred[cells].all()  # a gap in the ground...
    assert terrain.unsafe_landing[cells].all()  # ...with something standing in it


def test_a_fifteen_degree_slope_is_driven_but_never_landed_on():
    pts = poisson_field(400.0, 4.0, seed=5)
    pts[:, 2] += np.tan(np.radians(15.0)) * pts[:, 0]
    terrain = build_terrain_map(pts, PARAMS)
    inside = interior(terrain)
    assert not terrain.obstacle[inside].any()
    assert not landable_footprints(terrain)[inside].any()
    gentle = poisson_field(400.0, 4.0, seed=5)
    gentle[:, 2] += np.tan(np.radians(6.0)) * gentle[:, 0]
    assert landable_footprints(build_terrain_map(gentle, PARAMS))[inside].mean() >= 0.95


def test_the_aerial_only_platform_lands_at_its_goal_on_a_dense_scan():
    from planner.plan import Planner

    terrain = build_terrain_map(poisson_field(400.0, 8.0, seed=6), PARAMS)
    route = Planner(terrain, (4.0, 4.0), platform="aerial").route((1.0, 1.0))
    assert route.feasible, route.reason
