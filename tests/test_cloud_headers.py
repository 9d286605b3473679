"""Cloud files whose headers lie: refused from the header alone, before any reader allocates."""

from __future__ import annotations

import struct
from pathlib import Path

import laspy
import numpy as np
import pytest

from planner.errors import CloudReadError, CloudTooLargeError, InputError
from planner.ingest import CloudFilters, clean_points, read_point_cloud, write_point_cloud

SHARED_LIDAR = Path(__file__).resolve().parents[2] / "shared" / "data" / "lidar"

PCD_HEAD = (
    "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {kind}\n"
)


def cloud(n: int = 500) -> np.ndarray:
    return np.random.default_rng(0).uniform(0.0, 5.0, (n, 3))


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("a.pcd", PCD_HEAD.format(n=10**9, kind="ascii") + "0 0 0\n", "claims 1,000,000,000 points"),
        ("b.pcd", PCD_HEAD.format(n=4 * 10**9, kind="binary") + "\0" * 24, "claims 4,000,000,000 points"),
        ("c.pcd", PCD_HEAD.format(n=10, kind="binary_compressed") + "\0" * 4, "truncated"),
        (
            "d.ply",
            "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\n"
            "property float z\nend_header\n" + "\0" * 12,
            "claims 4,000,000,000 vertices",
        ),
        ("e.ply", "ply\nformat ascii 1.0\nelement vertex 100\nproperty float x\nend_header\n0 0 0\n", "100 vertices"),
        (  # 12 KB declaring 49 M vertices behind an empty face element: open3d would zero-fill 3.4 GB
            "h.ply",
            "ply\nformat binary_little_endian 1.0\nelement face 0\nproperty list uchar int vertex_indices\n"
            "element vertex 49000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
            + "\0"
            * 12_000,
            "claims 49,000,000 vertices",
        ),
        ("f.pts", "1000000000\n0 0 0\n", "claims 1,000,000,000 points"),
        ("g.pcd", PCD_HEAD.format(n=-5, kind="ascii"), "negative"),
    ],
)
def test_lying_headers_are_refused_before_reading(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content.encode())
    with pytest.raises(CloudReadError, match=message):
        read_point_cloud(path)


def test_honest_files_of_every_kind_still_read(tmp_path):
    import open3d as o3d

    points = cloud()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    for name, options in (
        ("c.pcd", {"compressed": True}),
        ("a.pcd", {"write_ascii": True}),
        ("a.ply", {"write_ascii": True}),
        ("b.ply", {}),
    ):
        assert o3d.io.write_point_cloud(str(tmp_path / name), pcd, **options)
        assert read_point_cloud(tmp_path / name).xyz.shape == points.shape, name
    write_point_cloud(points, tmp_path / "b.pcd")
    assert read_point_cloud(tmp_path / "b.pcd").xyz.shape == points.shape
    # a binary mesh's faces after its vertices are data too: counted, and the file still reads as its vertices
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(points), o3d.utility.Vector3iVector([[0, 1, 2]] * 9))
    assert o3d.io.write_triangle_mesh(str(tmp_path / "mesh.ply"), mesh)
    assert read_point_cloud(tmp_path / "mesh.ply").xyz.shape == points.shape


def las_file(path, points):
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales, header.offsets = np.full(3, 0.001), np.zeros(3)
    las = laspy.LasData(header)
    las.x, las.y, las.z = points.T
    las.write(path)


@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_a_las_header_claiming_more_points_than_its_bytes_is_refused(tmp_path, suffix):
    honest = tmp_path / f"ok{suffix}"
    las_file(honest, cloud())
    data = bytearray(honest.read_bytes())
    data[107:111] = struct.pack("<I", 4_000_000_000)  # the LAS 1.2 point count
    liar = tmp_path / f"liar{suffix}"
    liar.write_bytes(bytes(data))
    with pytest.raises(CloudReadError, match=r"claims 4,000,000,000 points, more than its [\d,]+ bytes"):
        read_point_cloud(liar)
    with pytest.raises(CloudTooLargeError, match="the limit is 100"):
        read_point_cloud(honest, max_points=100)  # before a point is decompressed
    assert read_point_cloud(honest, max_points=500).xyz.shape == (500, 3)


def test_a_padded_laz_bomb_is_counted_by_its_compressed_points_not_its_file(tmp_path):
    """Two million identical points compress to a few KB; padded at the end past a bit per point, the file
    passed a check on its size and its reader would allocate for every point. Its chunks are what count."""
    bomb = tmp_path / "bomb.laz"
    las_file(bomb, np.zeros((2_000_000, 3)))
    packed = bomb.stat().st_size
    assert packed < 2_000_000 // 8  # far less than a bit per point
    with bomb.open("ab") as f:
        f.write(b"\0" * (2_000_000 // 8))
    with pytest.raises(CloudReadError, match=r"claims 2,000,000 points, more than its [\d,]+ bytes of point data"):
        read_point_cloud(bomb)
    real = next(iter(sorted(SHARED_LIDAR.glob("*.laz"))), None) if SHARED_LIDAR.is_dir() else None
    if real is not None:  # a real scan, about 7 bytes a point, reads as before
        assert read_point_cloud(real).xyz.shape[0] > 10_000


def test_a_point_limit_is_checked_on_the_header_of_every_format(tmp_path):
    write_point_cloud(cloud(), tmp_path / "c.ply")
    with pytest.raises(CloudTooLargeError, match="500 points; the limit is 499"):
        read_point_cloud(tmp_path / "c.ply", max_points=499)


def test_a_voxel_too_small_for_the_extent_is_a_clear_error():
    with pytest.raises(InputError, match="too small for the cloud's"):
        clean_points(cloud(), CloudFilters(voxel_size_m=1e-9))
