"""Reading clouds from disk (open3d, laspy), cleaning, and the real LiDAR samples."""

from __future__ import annotations

import laspy
import numpy as np
import pytest
from pyproj import CRS

from planner.errors import CloudReadError, InputError
from planner.ingest import CloudFilters, map_from_file, read_point_cloud, write_point_cloud
from planner.terrain import TerrainParams


def grid_points(n: int = 20, res: float = 0.1, per_cell: int = 4) -> np.ndarray:
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, n * res, size=(n * n * per_cell, 2))
    return np.column_stack([xy, rng.normal(0.0, 0.005, len(xy))])


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz"])
def test_open3d_formats_round_trip(tmp_path, suffix):
    pts = grid_points()
    path = write_point_cloud(pts, tmp_path / f"c{suffix}")
    cloud = read_point_cloud(path)
    np.testing.assert_allclose(cloud.xyz, pts, atol=1e-6)
    assert cloud.crs_wkt is None


def test_pts_format(tmp_path):
    pts = grid_points(5)
    path = tmp_path / "c.pts"
    lines = [str(len(pts))] + [f"{x} {y} {z} 10 1 2 3" for x, y, z in pts]
    path.write_text("\n".join(lines) + "\n")
    np.testing.assert_allclose(read_point_cloud(path).xyz, pts, atol=1e-6)


def write_las(path, pts, crs=None, classes=None):
    header = laspy.LasHeader(point_format=1, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = pts.min(axis=0)
    if crs is not None:
        header.add_crs(crs)
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
    if classes is not None:
        las.classification = classes
    las.write(path)


def canopy_plot(n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """A 2 x 2 m plot at 0.5 m: flat ground at z = 0 (class 2) under a canopy at 8 m (class 5) with twelve
    times as many returns (dense forest: ground is under 10 % of them), and one noise return (class 7)."""
    rng = np.random.default_rng(4)
    ground = np.column_stack([rng.uniform(0, 2, (n * 16, 2)), np.zeros(n * 16)])
    canopy = np.column_stack([rng.uniform(0, 2, (n * 192, 2)), np.full(n * 192, 8.0)])
    points = np.vstack([ground, canopy, [[1.0, 1.0, -40.0]]])
    classes = np.concatenate([np.full(len(ground), 2), np.full(len(canopy), 5), [7]]).astype(np.uint8)
    return points, classes


def test_classified_las_takes_the_ground_from_ground_returns_through_every_filter(tmp_path):
    points, classes = canopy_plot()
    write_las(tmp_path / "plot.las", points, classes=classes)
    cloud = read_point_cloud(tmp_path / "plot.las")
    assert cloud.classes is not None and (cloud.classes == classes).all()
    params = TerrainParams(resolution_m=0.5, smoothing_radius_m=0.0)
    for filters in (None, CloudFilters(crop_box=(0, 0, -50, 2, 2, 50)), CloudFilters(voxel_size_m=0.2)):
        terrain = map_from_file(tmp_path / "plot.las", params, filters=filters)
        assert terrain.observed.all() and np.abs(terrain.elevation).max() < 2e-3  # the ground, to the mm
        ground = terrain.metadata["ground"]
        assert ground["source"] == "classes" and ground["noise_points_dropped"] <= 1
    unfiltered = TerrainParams(resolution_m=0.5, use_classes=False, ground_filter=False)
    ignored = map_from_file(tmp_path / "plot.las", unfiltered)
    assert ignored.metadata["ground"]["source"] == "none"
    assert np.nanmax(ignored.elevation) > 4.0  # all returns: the canopy lifts the 10th percentile
    filtered = map_from_file(tmp_path / "plot.las", TerrainParams(resolution_m=0.5, use_classes=False))
    assert filtered.metadata["ground"]["source"] == "filter"
    assert filtered.observed.all() and np.abs(filtered.elevation).max() < 2e-3  # SMRF finds the same ground


def test_a_las_file_that_classifies_nothing_is_read_as_unclassified(tmp_path):
    points, _ = canopy_plot(2)
    write_las(tmp_path / "raw.las", points, classes=np.ones(len(points), dtype=np.uint8))
    assert read_point_cloud(tmp_path / "raw.las").classes is None


@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_las_and_laz(tmp_path, suffix):
    pts = grid_points() + np.array([500_000.0, 4_000_000.0, 100.0])
    write_las(tmp_path / f"c{suffix}", pts, CRS.from_epsg(32617))
    cloud = read_point_cloud(tmp_path / f"c{suffix}")
    np.testing.assert_allclose(cloud.xyz, pts, atol=1e-3)
    terrain = map_from_file(tmp_path / f"c{suffix}", TerrainParams(resolution_m=0.5))
    assert terrain.metadata["source_crs"] == "EPSG:32617"
    assert terrain.geo_origin is not None and 35.0 < terrain.geo_origin.lat_deg < 37.0
    assert abs(terrain.origin[0]) < 2.0 and abs(terrain.origin[1]) < 2.0  # re-centred on the cloud


def test_bad_files(tmp_path):
    empty = tmp_path / "e.pcd"
    empty.write_bytes(b"")
    with pytest.raises(CloudReadError, match="empty"):
        read_point_cloud(empty)
    corrupt = tmp_path / "c.pcd"
    corrupt.write_text("VERSION banana\nFIELDS q\n")
    with pytest.raises(CloudReadError, match="corrupt or truncated"):
        read_point_cloud(corrupt)
    bad_las = tmp_path / "c.laz"
    bad_las.write_bytes(b"LASF" + b"\x00" * 50)
    with pytest.raises(CloudReadError, match="not a readable LAS/LAZ"):
        read_point_cloud(bad_las)
    with pytest.raises(CloudReadError, match=r"unknown point-cloud extension '\.txt'"):
        read_point_cloud(tmp_path / "c.txt")
    with pytest.raises(CloudReadError, match="no such file"):
        read_point_cloud(tmp_path / "missing.ply")


def test_truncated_las(tmp_path):
    path = tmp_path / "t.las"
    write_las(path, grid_points())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CloudReadError):
        read_point_cloud(path)


def test_filters_drop_nonfinite_crop_and_voxel(tmp_path):
    pts = grid_points(per_cell=6)
    pts[:10] = np.nan
    pts[10:12, 2] = np.inf
    path = tmp_path / "c.ply"
    write_point_cloud(pts, path)
    terrain = map_from_file(path, TerrainParams(resolution_m=0.1))
    assert terrain.metadata["points_in"] == len(pts)
    assert terrain.metadata["points_used"] == len(pts) - 12
    cropped = map_from_file(path, filters=CloudFilters(crop_box=(0, 0, -1, 1, 1, 1)))
    assert cropped.shape == (10, 10)
    voxel = map_from_file(path, filters=CloudFilters(voxel_size_m=0.1, remove_outliers=True))
    assert voxel.metadata["points_used"] <= 21 * 21  # at most one point per 0.1 m voxel
    with pytest.raises(InputError, match="crop box"):
        CloudFilters(crop_box=(1, 0, 0, 0, 1, 1))
    all_nan = tmp_path / "n.xyz"
    all_nan.write_text("nan nan nan\ninf 1 2\n")
    with pytest.raises(InputError):
        map_from_file(all_nan)


@pytest.mark.shared_data
def test_mid360_fastlio_map_has_unobserved_holes(shared_lidar):
    terrain = map_from_file(shared_lidar / "mid360_fastlio_scans.pcd", TerrainParams(resolution_m=0.5))
    assert terrain.metadata["points_in"] == 57_075
    # Sparse ground: most of the bounding box is unobserved, and unobserved cells are never obstacles.
    assert 0.005 < terrain.observed.mean() < 0.2
    assert not (terrain.obstacle & ~terrain.observed).any()
    assert terrain.unsafe_landing[~terrain.observed].all()
    # Holes inside the scanned area: unobserved cells with observed cells on both sides along a row.
    rows = terrain.observed
    inside = np.maximum.accumulate(rows, axis=1) & np.maximum.accumulate(rows[:, ::-1], axis=1)[:, ::-1]
    assert (inside & ~rows).sum() > 1000
    quality = terrain.metadata["quality"]  # the operator is told why the map is almost empty
    assert quality["ground_source"] == "filter"
    assert any("use --resolution" in w for w in quality["warnings"])
    # most of its ground lies between sparse returns: interpolated, and said to be
    assert quality["interpolated_fraction"] > 0.5 and quality["measured_fraction"] < 0.25
    assert any("interpolated between sparse ground returns" in w for w in quality["warnings"])
    assert terrain.unsafe_landing[terrain.inferred & (terrain.ground_distance > 0.5)].all()
    measured_only = map_from_file(
        shared_lidar / "mid360_fastlio_scans.pcd", TerrainParams(resolution_m=0.5, max_ground_gap_m=0.0)
    )
    assert any("ground is known on" in w for w in measured_only.metadata["quality"]["warnings"])


@pytest.mark.shared_data
def test_lidr_topography_unclassified_the_filter_finds_the_files_own_ground(shared_lidar):
    path = shared_lidar / "lidR_Topography.laz"
    exact = TerrainParams(resolution_m=2.0, smoothing_radius_m=0.0, max_hole_cells=0)
    reference = map_from_file(path, exact)  # the file's class-2 returns, 10th percentile per cell
    truth = np.where(reference.count > 0, reference.elevation, np.nan)
    for ground_filter, most_off in ((True, 0.05), (False, 1.0)):
        terrain = map_from_file(path, TerrainParams(resolution_m=2.0, use_classes=False, ground_filter=ground_filter))
        both = terrain.observed & np.isfinite(truth)
        off = (np.abs(terrain.elevation - truth)[both] > 0.5).mean()
        if ground_filter:
            assert off <= most_off  # PDAL's SMRF: 1.6 %
            assert both.sum() >= 0.9 * np.isfinite(truth).sum()  # ground known where the file has ground
            assert terrain.metadata["ground"]["source"] == "filter"
        else:
            assert off > 0.2  # what the canopy does to the 10th percentile without the filter


@pytest.mark.shared_data
def test_lidr_topography_elevations_and_geo_origin(shared_lidar):
    path = shared_lidar / "lidR_Topography.laz"
    las = laspy.read(path)
    ground_z = np.asarray(las.z)[np.asarray(las.classification) == 2]
    for resolution in (2.0, 5.0):  # ground returns give h: the forest canopy does not lift it
        terrain = map_from_file(path, TerrainParams(resolution_m=resolution))
        h = terrain.elevation[terrain.observed]
        assert ground_z.min() - 0.5 <= h.min() and h.max() <= ground_z.max() + 0.5
        classes = terrain.metadata["ground"]
        assert classes["ground_points"] == ground_z.size and classes["water_points"] == 3897
        assert classes["water_cells"] > 0
    assert terrain.observed.mean() > 0.3  # about 0.1 ground returns per square metre under the canopy
    all_returns = map_from_file(path, TerrainParams(resolution_m=2.0, use_classes=False, ground_filter=False))
    assert np.nanmax(all_returns.elevation) > ground_z.max() + 2.0  # what the canopy does to h otherwise
    coarse = map_from_file(path, TerrainParams(resolution_m=5.0, use_classes=False, ground_filter=False))
    assert coarse.observed.mean() > 0.8
    assert terrain.metadata["source_crs"] == "EPSG:2949"
    origin = terrain.geo_origin
    assert origin is not None
    from pyproj import Transformer

    lon, lat = Transformer.from_crs("EPSG:2949", "EPSG:4326", always_xy=True).transform(
        0.5 * (las.x.min() + las.x.max()), 0.5 * (las.y.min() + las.y.max())
    )
    assert (origin.lat_deg, origin.lon_deg) == pytest.approx((lat, lon), abs=1e-9)
