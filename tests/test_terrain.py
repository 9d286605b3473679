"""Terrain map from points: percentiles, smoothing, classification, unobserved cells, save/load."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from planner.errors import GridTooLargeError, InputError, MapFormatError
from planner.grid import Grid
from planner.rasterize import build_terrain_map, cell_statistics, slope_degrees, smooth_observed, step_obstacle
from planner.terrain import TerrainMap, TerrainParams


def cell_cloud(zs_per_cell: dict[tuple[int, int], list[float]], res: float = 1.0) -> np.ndarray:
    """Points at the centres of cells (i, j) of a grid anchored at (0, 0), with the given heights."""
    rows = [((j + 0.5) * res, (i + 0.5) * res, z) for (i, j), zs in zs_per_cell.items() for z in zs]
    return np.asarray(rows, dtype=np.float64)


def test_grid_convention_cell_centres_and_lookup():
    grid = Grid(rows=3, cols=4, resolution=0.5, origin_x=10.0, origin_y=-2.0)
    x, y = grid.cell_centers(2, 1)
    assert (float(x), float(y)) == (10.75, -0.75)
    i, j = grid.cell_of([10.74, 11.99], [-0.76, -2.0])
    assert i.tolist() == [2, 0] and j.tolist() == [1, 3]
    assert grid.extent == (10.0, 12.0, -2.0, -0.5)


def test_quantiles_match_numpy_percentiles_exactly():
    zs = {
        (0, 0): [1.0, 2.0, 3.0, 4.0, 5.0],
        (0, 1): [0.3, -0.7, 2.2, 9.0],
        (1, 0): [7.0],
        (1, 1): [2.5, 2.5, 2.5],
    }
    points = cell_cloud(zs)
    stats = cell_statistics(points, grid=Grid(2, 2, 1.0, 0.0, 0.0))
    assert stats.count.tolist() == [[5, 4], [1, 3]]
    for (i, j), values in zs.items():
        assert stats.q10[i, j] == pytest.approx(np.percentile(values, 10), abs=1e-9)
        for q, layer in ((25, stats.q25), (75, stats.q75)):
            if len(values) >= 3:
                assert layer[i, j] == pytest.approx(np.percentile(values, q), abs=1e-9)
            else:  # one return gives an elevation, not an interquartile range
                assert np.isnan(layer[i, j])
    # Hand-computed: 10th percentile of 1..5 is 1.4, IQR of 1..5 is 4 - 2 = 2.
    assert stats.q10[0, 0] == pytest.approx(1.4, abs=1e-12)
    assert stats.q75[0, 0] - stats.q25[0, 0] == pytest.approx(2.0, abs=1e-12)


def test_quantiles_on_random_cloud_match_per_cell_numpy():
    rng = np.random.default_rng(7)
    points = np.column_stack([rng.uniform(0, 3, 4000), rng.uniform(0, 2, 4000), rng.normal(50, 3, 4000)])
    grid = Grid(4, 6, 0.5, 0.0, 0.0)
    stats = cell_statistics(points, grid=grid)
    i, j = grid.cell_of(points[:, 0], points[:, 1])
    for ci in range(4):
        for cj in range(6):
            z = points[(i == ci) & (j == cj), 2]
            assert stats.count[ci, cj] == z.size
            assert stats.q10[ci, cj] == pytest.approx(np.percentile(z, 10), abs=1e-9)
            assert stats.q75[ci, cj] == pytest.approx(np.percentile(z, 75), abs=1e-9)


def test_smoothing_averages_observed_neighbours_only():
    values = np.array([[1.0, 2.0, np.nan], [4.0, 5.0, 6.0]])
    observed = np.isfinite(values)
    out = smooth_observed(values, observed, 1)
    assert out[0, 0] == pytest.approx((1 + 2 + 4 + 5) / 4)
    assert out[1, 2] == pytest.approx((2 + 5 + 6) / 3)
    assert np.isnan(out[0, 2])


def test_slope_of_a_plane_and_edges():
    res = 0.5
    x = np.arange(5) * res
    plane = np.tile(x * np.tan(np.radians(30.0)), (4, 1))  # rises 30 deg along x
    slope = slope_degrees(plane, res)
    np.testing.assert_allclose(slope, 30.0, atol=1e-9)
    plane[1, 2] = np.nan
    slope = slope_degrees(plane, res)
    assert np.isnan(slope[1, 2])
    np.testing.assert_allclose(slope[1, [1, 3]], 30.0, atol=1e-9)  # one-sided next to the hole


def test_step_threshold_allows_grade_plus_step():
    res, max_step, max_slope = 0.1, 0.07, 20.0
    limit = max_step + res * np.tan(np.radians(max_slope))
    ground = np.array([[0.0, limit - 1e-6, 2 * limit - 2e-6]])
    assert not step_obstacle(ground, res, max_step, max_slope).any()
    ground = np.array([[0.0, 0.0, limit + 1e-6]])
    assert step_obstacle(ground, res, max_step, max_slope).tolist() == [[False, True, True]]


def flat_patch(n: int, res: float, z: float = 0.0, per_cell: int = 5, spread: float = 0.0) -> list:
    return {(i, j): list(z + np.linspace(-spread, spread, per_cell)) for i in range(n) for j in range(n)}


def test_classification_obstacles_roughness_and_unobserved():
    res = 0.1
    zs = flat_patch(7, res, per_cell=5)
    zs[(3, 3)] = [0.0, 0.0, 0.0, 0.3, 0.35]  # two returns 30 cm up: an object in the body band
    zs[(1, 5)] = [0.0, 0.0, 0.0, 1.5, 1.6]  # returns 1.5 m up: overhead, drivable under
    zs[(5, 1)] = [-0.06, -0.03, 0.0, 0.03, 0.06]  # IQR 6 cm: rough, unsafe to land, still drivable
    zs[(6, 6)] = [0.0, 0.0]  # two returns: unobserved with min_returns=3
    terrain = build_terrain_map(cell_cloud(zs, res), TerrainParams(resolution_m=res, min_returns=3))
    assert terrain.shape == (7, 7)
    assert terrain.obstacle[3, 3] and terrain.unsafe_landing[3, 3]
    assert not terrain.obstacle[1, 5]
    assert terrain.unsafe_landing[1, 5]  # no landing through the overhead returns
    assert not terrain.obstacle[5, 1] and terrain.unsafe_landing[5, 1]
    assert terrain.roughness[5, 1] == pytest.approx(0.06)
    assert not terrain.observed[6, 6] and np.isnan(terrain.elevation[6, 6])
    assert terrain.unsafe_landing[6, 6] and not terrain.obstacle[6, 6]
    assert terrain.count[6, 6] == 2
    free = terrain.observed & ~terrain.obstacle
    assert free.sum() == 49 - 1 - 1
    assert terrain.metadata["quality"]["ground_source"] == "filter"


def test_one_return_observes_a_cell_and_its_roughness_comes_from_its_neighbours():
    res = 0.1
    zs = flat_patch(5, res, per_cell=4, spread=0.01)  # IQR 0.01 m everywhere
    zs[(2, 2)] = [0.02]  # one return: elevation known, roughness borrowed
    zs[(0, 0)] = [0.0]  # a corner: its neighbours lend theirs too
    params = TerrainParams(resolution_m=res, smoothing_radius_m=0.0, ground_filter=False)
    terrain = build_terrain_map(cell_cloud(zs, res), params)
    assert terrain.observed.all() and not terrain.inferred.any()
    assert terrain.elevation[2, 2] == pytest.approx(0.02)
    assert terrain.roughness[2, 2] == pytest.approx(0.01) and not terrain.unsafe_landing[2, 2]
    lonely = build_terrain_map(cell_cloud({(0, 0): [0.0], (0, 3): [0.0]}, res), params)
    assert lonely.observed.tolist() == [[True, False, False, True]]
    assert np.isnan(lonely.roughness[0, 0]) and lonely.unsafe_landing.all()  # unknown: no landing site


def test_wall_blocks_both_sides_of_the_step():
    res = 0.1
    zs = {(i, j): [0.0 if j < 4 else 0.3] * 4 for i in range(3) for j in range(8)}
    terrain = build_terrain_map(cell_cloud(zs, res), TerrainParams(resolution_m=res))
    assert terrain.obstacle[:, 3].all() and terrain.obstacle[:, 4].all()
    assert not terrain.obstacle[:, [0, 7]].any()


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(InputError, match="resolution_m"):
        TerrainParams(resolution_m=0.0)
    with pytest.raises(InputError, match="resolution_m"):
        TerrainParams(resolution_m=float("nan"))
    with pytest.raises(InputError, match="no points"):
        build_terrain_map(np.empty((0, 3)))
    with pytest.raises(InputError, match="finite"):
        build_terrain_map(np.array([[0.0, 0.0, np.inf]]))
    far = np.array([[0.0, 0.0, 0.0], [1000.0, 1000.0, 0.0]])
    with pytest.raises(GridTooLargeError, match=r"coarser resolution \(at least"):
        build_terrain_map(far, TerrainParams(resolution_m=0.01, max_cells=1_000_000))
    with pytest.raises(InputError, match="unknown terrain parameter"):
        TerrainParams.from_dict({"resolution": 1.0})


def test_save_load_round_trip(tmp_path):
    zs = flat_patch(5, 0.2, per_cell=4, spread=0.01)
    zs[(0, 0)] = [0.0]
    terrain = build_terrain_map(cell_cloud(zs, 0.2), TerrainParams(resolution_m=0.2), metadata={"source": "t"})
    path = terrain.save(tmp_path / "maps" / "m.npz")
    assert [p.name for p in path.parent.iterdir()] == ["m.npz"]  # no temporary left behind
    loaded = TerrainMap.load(path)
    for name in ("elevation", "roughness", "count", "observed", "obstacle", "unsafe_landing", "slope"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(terrain, name))
    assert loaded.resolution == 0.2 and loaded.origin == terrain.origin
    assert loaded.metadata["source"] == "t" and loaded.metadata["params"]["resolution_m"] == 0.2
    with np.load(path) as npz:
        assert set(npz.files) >= {"elevation", "resolution", "origin", "metadata"}
        assert str(npz["elevation"].dtype) == "float64"


def test_load_rejects_foreign_files(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(MapFormatError, match="not a readable terrain map"):
        TerrainMap.load(junk)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(MapFormatError, match="missing"):
        TerrainMap.load(other)
    with pytest.raises(MapFormatError, match="does not exist"):
        TerrainMap.load(tmp_path / "none.npz")


def test_cell_lookup_of_absurd_coordinates_stays_outside():
    grid = Grid(rows=3, cols=4, resolution=0.5, origin_x=0.0, origin_y=0.0)
    i, j = grid.cell_of([1e308, -1e308, np.nan, np.inf], [1e308, 0.1, 0.1, 0.1])
    assert not grid.contains(i, j).any()


def test_classes_ground_alone_gives_h_water_is_an_obstacle_noise_is_dropped():
    # One row of 1 m cells: (0,0) ground under canopy and a noise return; (0,1) water only; (0,2) ground and
    # more water returns (a shore); (0,3) ground with a low bush in the body band.
    cells = {
        (0, 0): ([0.0] * 3, 2),
        (0, 1): ([0.0] * 4, 9),
        (0, 2): ([0.0] * 3, 2),
        (0, 3): ([0.0] * 3, 2),
    }
    extra = {(0, 0): ([10.0] * 30, 5), (0, 2): ([0.0] * 5, 9), (0, 3): ([0.3] * 2, 3)}
    parts = [(cell_cloud({c: zs}), code) for group in (cells, extra) for c, (zs, code) in group.items()]
    parts.append((cell_cloud({(0, 0): [-50.0]}), 7))
    points = np.vstack([p for p, _ in parts])
    classes = np.concatenate([np.full(len(p), code) for p, code in parts]).astype(np.uint8)
    params = TerrainParams(resolution_m=1.0, smoothing_radius_m=0.0, ground_filter=False)

    terrain = build_terrain_map(points, params, classes=classes)
    assert terrain.shape == (1, 4)
    assert terrain.observed.tolist() == [[True, False, True, True]]  # water alone is no ground
    assert terrain.elevation[0, [0, 2, 3]].tolist() == [0.0, 0.0, 0.0]
    assert terrain.obstacle.tolist() == [[False, False, True, True]]  # the shore, the bush
    assert terrain.unsafe_landing.tolist() == [[True, True, True, True]]  # (0, 0): no landing through canopy
    assert terrain.metadata["ground"] == {
        "source": "classes",
        "ground_points": 9,
        "water_points": 9,
        "noise_points_dropped": 1,
        "water_cells": 2,
    }

    plain = build_terrain_map(points, params)  # the same returns, unclassified
    column = np.sort(points[(points[:, 0] < 1.0)][:, 2])
    assert plain.elevation[0, 0] == pytest.approx(np.quantile(column, 0.1))
    assert plain.metadata["ground"] == {"source": "none", "ground_points": len(points)}
    assert "no ground class and no ground filter" in " ".join(plain.metadata["quality"]["warnings"])


def test_classes_must_match_the_points():
    with pytest.raises(InputError, match="one code per point"):
        build_terrain_map(cell_cloud({(0, 0): [0.0] * 3}), classes=np.array([2, 2], dtype=np.uint8))


def tilted_cells(n: int, res: float, per_cell: int = 3) -> dict:
    """Cells of a plane z = 0.02 i + 0.01 j (m), ``per_cell`` equal returns each."""
    return {(i, j): [0.02 * i + 0.01 * j] * per_cell for i in range(n) for j in range(n)}


def test_a_small_hole_in_planar_ground_is_filled_from_its_rim_and_marked_inferred():
    from planner.rasterize import fill_small_holes

    n = 9
    ground = np.array([[0.02 * i + 0.01 * j for j in range(n)] for i in range(n)])
    measured = np.ones((n, n), dtype=bool)
    measured[4, 4] = measured[4, 5] = False  # a two-cell hole inside
    measured[0, 3] = False  # a hole on the edge: not enclosed
    filled, inferred = fill_small_holes(np.where(measured, ground, np.nan), measured, max_cells=8, planarity_m=0.01)
    assert np.argwhere(inferred).tolist() == [[4, 4], [4, 5]]
    assert filled[4, 4] == pytest.approx(ground[4, 4], abs=1e-12) and filled[4, 5] == pytest.approx(ground[4, 5])
    assert np.isnan(filled[0, 3])
    bumpy = np.where(measured, ground, np.nan)
    bumpy[3, 4] += 0.05  # a rim cell 5 cm off the plane: a step could hide in the hole
    assert not fill_small_holes(bumpy, measured, max_cells=8, planarity_m=0.01)[1].any()
    assert not fill_small_holes(bumpy, measured, max_cells=1, planarity_m=1.0)[1].any()  # too big a hole


def gentle_cells(n: int, res: float, per_cell: int = 3, grade: tuple[float, float] = (0.05, 0.025)) -> dict:
    """Cells of a plane rising ``grade`` (m/m) along rows and columns (3.2 degrees by default)."""
    return {(i, j): [res * (grade[0] * i + grade[1] * j)] * per_cell for i in range(n) for j in range(n)}


def test_a_gap_in_well_covered_gentle_ground_is_a_landing_site_and_a_wide_or_steep_one_is_not():
    res = 0.1
    params = TerrainParams(resolution_m=res, ground_filter=False)
    zs = gentle_cells(15, res)
    del zs[(7, 7)]
    terrain = build_terrain_map(cell_cloud(zs, res), params)
    assert terrain.inferred[7, 7] and terrain.inferred.sum() == 1
    assert terrain.observed[7, 7] and not terrain.obstacle[7, 7] and not terrain.unsafe_landing[7, 7]
    rim = [terrain.roughness[7 + di, 7 + dj] for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
    assert terrain.count[7, 7] == 0 and terrain.roughness[7, 7] == max(rim)  # its rim's roughness
    assert terrain.summary()["inferred_fraction"] == pytest.approx(1 / 225)
    assert not terrain.unsafe_landing.any()  # the whole plane is a landing site

    square = {(i, j) for i in range(6, 10) for j in range(6, 10)}  # 16 cells, 0.16 m²: a foot still spans it
    for gone in square:
        zs.pop(gone, None)
    sixteen = build_terrain_map(cell_cloud(zs, res), params)
    assert sixteen.inferred.sum() == 16 and not sixteen.unsafe_landing[sixteen.inferred].any()
    del zs[(5, 7)]  # seventeen: a wide gap, a puddle or a shadow; still drivable (a TIN of the ground around)
    wide = build_terrain_map(cell_cloud(zs, res), params)
    assert wide.inferred.sum() == 17 and wide.unsafe_landing[wide.inferred].all()
    assert not wide.obstacle[wide.inferred].any()
    assert not wide.unsafe_landing[~wide.inferred & (wide.count > 0)].any()  # the measured ground around is fine

    measured_only = replace(params, max_landing_hole_m2=0.0)
    assert build_terrain_map(cell_cloud(zs, res), measured_only).unsafe_landing[wide.inferred].all()
    kept = build_terrain_map(cell_cloud(zs, res), replace(params, max_hole_cells=0, max_ground_gap_m=0.0))
    assert not kept.observed[7, 7] and kept.unsafe_landing[7, 7]

    # the same ground tilted to 15 degrees: drivable (the tracks take 20), no landing site measured or not
    steep = gentle_cells(15, res, grade=(float(np.tan(np.radians(15.0))), 0.0))
    del steep[(7, 7)]
    tilted = build_terrain_map(cell_cloud(steep, res), params)
    assert not tilted.obstacle[2:-2, 2:-2].any() and tilted.unsafe_landing[2:-2, 2:-2].all()


def test_sparse_ground_is_interpolated_on_a_tin_within_the_gap_and_never_landed_on():
    from planner.rasterize import interpolate_sparse_ground

    n = 13
    plane = np.array([[0.02 * i + 0.01 * j for j in range(n)] for i in range(n)])
    measured = np.zeros((n, n), dtype=bool)
    measured[::4, ::4] = True  # ground returns every fourth cell: 4 cells apart, as under canopy
    measured[12, 12] = False  # a far corner with no return near it
    filled, interpolated = interpolate_sparse_ground(
        np.where(measured, plane, np.nan), measured, measured, max_gap_cells=2.0
    )
    # within 2 cells of a measured centre and inside the triangulation: the plane, exactly (a TIN of a plane)
    reach = np.array(
        [[min(np.hypot(i - a, j - b) for a, b in np.argwhere(measured)) for j in range(n)] for i in range(n)]
    )
    assert not interpolated[measured].any()
    inside_hull = ~((np.arange(n)[:, None] > 8) & (np.arange(n)[None, :] > 8) & (np.add.outer(range(n), range(n)) > 20))
    assert (interpolated == (~measured & (reach <= 2.0) & inside_hull)).all()
    assert np.allclose(filled[interpolated], plane[interpolated], atol=1e-12)
    assert np.isnan(filled[~measured & ~interpolated]).all()
    assert interpolate_sparse_ground(plane, measured, measured, max_gap_cells=0.0)[1].sum() == 0
    line = np.zeros((n, n), dtype=bool)
    line[6, ::3] = True  # collinear ground: no triangle, nothing interpolated
    assert interpolate_sparse_ground(np.where(line, 0.0, np.nan), line, line, max_gap_cells=3.0)[1].sum() == 0

    # in a map: drivable, inferred, no landing; its distance to ground is kept as a layer
    res = 1.0
    zs = {(int(i), int(j)): [float(plane[i, j])] * 3 for i, j in np.argwhere(measured)}
    terrain = build_terrain_map(
        cell_cloud(zs, res), TerrainParams(resolution_m=res, ground_filter=False, max_ground_gap_m=2.0)
    )
    tin = terrain.inferred & (terrain.count == 0)
    assert tin.any() and terrain.observed[tin].all() and terrain.unsafe_landing[tin].all()
    assert not terrain.obstacle[tin].any()
    expected = np.array(
        [
            [min(np.hypot(i - a, j - b) for a, b in np.argwhere(terrain.count > 0)) for j in range(terrain.shape[1])]
            for i in range(terrain.shape[0])
        ]
    )
    assert np.allclose(terrain.ground_distance, expected * res)
    assert terrain.metadata["quality"]["interpolated_fraction"] > 0
    assert TerrainParams(max_ground_gap_m=3.0).ground_gap_cells(5.0) == pytest.approx(np.sqrt(2.0))  # neighbours
    assert TerrainParams(max_ground_gap_m=3.0).ground_gap_cells(0.5) == pytest.approx(6.0)
    with pytest.raises(InputError, match="max_ground_gap_m"):
        TerrainParams(max_ground_gap_m=-1.0)


def test_a_shadow_on_a_dense_scan_is_not_taken_for_sparse_ground():
    """A 10 x 10-cell gap in ground measured in every cell around it is the shadow of something, not ground
    sampled sparsely: only its edge, a few cells in, is interpolated; its middle stays unobserved. The same
    gap among ground measured every fourth cell is sampling, and is filled."""
    from planner.rasterize import GAP_SPACINGS, interpolate_sparse_ground

    n = 40
    plane = np.array([[0.02 * i + 0.01 * j for j in range(n)] for i in range(n)])
    dense = np.ones((n, n), dtype=bool)
    dense[15:25, 15:25] = False
    _, shadow = interpolate_sparse_ground(np.where(dense, plane, np.nan), dense, dense, max_gap_cells=30.0)
    assert shadow[15, 15:25].all() and not shadow[19:21, 19:21].any()  # the rim's ring, not the middle
    spacing = np.sqrt(n * n / dense.sum())  # about one cell
    assert np.argwhere(shadow).min(axis=0).tolist() == [15, 15]
    depth = max(min(i - 14, 25 - i, j - 14, 25 - j) for i, j in np.argwhere(shadow))
    assert depth <= GAP_SPACINGS * spacing * 1.2 + 1
    sparse = np.zeros((n, n), dtype=bool)
    sparse[::4, ::4] = True
    sparse[15:25, 15:25] = False
    _, sampled = interpolate_sparse_ground(np.where(sparse, plane, np.nan), sparse, sparse, max_gap_cells=30.0)
    assert sampled[19:21, 19:21].all()


def test_smoothing_radius_is_in_metres():
    params = TerrainParams(smoothing_radius_m=0.1)
    assert [params.smoothing_radius_cells(r) for r in (0.05, 0.1, 0.2, 0.25, 5.0)] == [2, 1, 1, 0, 0]
    old = TerrainParams.from_dict({"resolution_m": 0.2, "smoothing_radius_cells": 2})  # a map recorded before
    assert old.smoothing_radius_m == pytest.approx(0.4)


def test_auto_resolution_picks_the_finest_cell_with_the_wanted_returns():
    from planner.map_quality import auto_resolution

    xs = np.arange(0.0, 20.0, 0.1) + 0.05  # 100 returns per square metre, evenly
    x, y = (a.ravel() for a in np.meshgrid(xs, xs))
    points = np.column_stack([x, y, np.zeros_like(x)])
    assert auto_resolution(points, 4.0) == 0.2  # 4 returns in 0.04 m²
    assert auto_resolution(points, 1.0) == 0.1
    assert auto_resolution(points, 30.0) == 1.0  # 0.55 m wanted: the next rung of the ladder
    assert auto_resolution(points, 4.0, max_cells=100) == 2.5  # 20 x 20 m in at most 100 cells
    terrain = build_terrain_map(points, TerrainParams(resolution_m=None, ground_filter=False))
    assert terrain.resolution == 0.2 and terrain.metadata["quality"]["resolution_auto"]
    assert terrain.metadata["params"]["resolution_m"] == 0.2
    assert terrain.metadata["quality"]["returns_per_cell"] == {"median": 4.0, "p5": 4.0}


def test_a_version_1_map_still_loads(tmp_path):
    zs = flat_patch(4, 0.2, per_cell=4, spread=0.01)
    terrain = build_terrain_map(cell_cloud(zs, 0.2), TerrainParams(resolution_m=0.2))
    layers = {n: getattr(terrain, n) for n in ("elevation", "roughness", "count", "observed", "obstacle")}
    path = tmp_path / "v1.npz"
    np.savez_compressed(
        path,
        **layers,
        unsafe_landing=terrain.unsafe_landing,
        slope=terrain.slope,
        resolution=np.float64(0.2),
        origin=np.zeros(2),
        metadata=np.asarray('{"format_version": 1}'),
    )
    loaded = TerrainMap.load(path)
    assert not loaded.inferred.any() and loaded.inferred.shape == loaded.shape
    np.testing.assert_array_equal(loaded.observed, terrain.observed)


def test_a_cloud_without_ground_still_gives_a_map_with_warnings():
    # Only a canopy at 10 m and one return far below it: the filter takes the lowest returns for ground
    rng = np.random.default_rng(1)
    canopy = np.column_stack([rng.uniform(0, 30, (3000, 2)), rng.uniform(9.0, 11.0, 3000)])
    terrain = build_terrain_map(canopy, TerrainParams(resolution_m=0.5, min_returns=50))
    quality = terrain.metadata["quality"]
    assert not terrain.observed.any() and quality["coverage"] == 0.0
    assert any("ground is known on 0.0%" in w for w in quality["warnings"])
    assert terrain.summary()["elevation"] == {"min": None, "max": None}


@pytest.mark.parametrize(("density_per_m2", "res"), [(400.0, 0.1), (100.0, 0.2)])
def test_a_sparse_scan_of_a_flat_field_is_drivable_and_routed_on_the_ground(density_per_m2, res):
    from planner.plan import plan
    from planner.synthetic import flat_field

    terrain = build_terrain_map(flat_field(density_per_m2, 12.0, seed=4), TerrainParams(resolution_m=res))
    edge = round(1.0 / res)
    interior = (terrain.observed & ~terrain.obstacle)[edge:-edge, edge:-edge]
    assert interior.mean() >= 0.95  # about 4 returns a cell: a quarter of the cells hold fewer than 3
    route = plan(terrain, (9.0, 9.0), [(3.0, 3.0)]).routes[0]
    assert route.feasible and route.air_length_m == 0.0 and route.ground_length_m > 8.0


def test_point_queries_read_the_cell_under_a_position_and_fall_back_off_the_map():
    from tests.planner_helpers import make_map

    elevation = np.array([[1.0, 2.0], [3.0, 4.0]])
    unobserved = np.array([[False, True], [False, False]])
    unsafe = np.array([[False, False], [True, False]])
    terrain = make_map(elevation, res=1.0, unobserved=unobserved, unsafe=unsafe, roughness=0.02)
    assert terrain.grid.cell(0.5, 1.5) == (1, 0) and terrain.grid.cell(2.5, 0.5) is None
    assert terrain.ground_height_m(1.5, 1.5, default=-1.0) == 4.0
    assert terrain.ground_height_m(1.5, 0.5, default=-1.0) == -1.0  # unobserved: NaN elevation
    assert terrain.ground_height_m(-0.5, 0.5, default=-1.0) == -1.0  # off the map
    assert terrain.roughness_m(0.5, 0.5) == 0.02 and terrain.roughness_m(9.0, 9.0, default=0.5) == 0.5
    assert terrain.safe_to_land(0.5, 0.5) and not terrain.safe_to_land(0.5, 1.5)
    assert not terrain.safe_to_land(1.5, 0.5)  # unobserved cells are never landing sites
    assert not terrain.safe_to_land(5.0, 5.0)


def test_a_classified_cloud_without_ground_too_wide_for_the_grid_is_refused_before_the_ground_filter(monkeypatch):
    """A damaged file's wild coordinates, classes all 'unclassified': the grid check comes first, as for an
    unclassified cloud (the ground filter allocated 430 MiB on such a file before the refusal)."""
    import planner.rasterize as rasterize
    from planner.errors import GridTooLargeError

    def filter_ran(*_args, **_kwargs):
        raise AssertionError("the ground filter ran before the grid was checked")

    monkeypatch.setattr(rasterize, "ground_mask", filter_ran)
    points = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 1.0], [-1.7e7, 1.7e7, 3.0]])
    with pytest.raises(GridTooLargeError, match="exceeds the limit"):
        build_terrain_map(points, TerrainParams(resolution_m=0.1), classes=np.zeros(3, dtype=np.uint8))
