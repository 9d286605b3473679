"""Broken cloud files of every format, as a flaky radio link or a hostile client delivers them: each is read
or refused with a clear :class:`InputError` (a 4xx through the API), never another exception or a crash.

Seeds are small honest files of each format; hypothesis truncates them, flips bytes, rewrites the numbers
of their headers (huge, negative, zero) and splices junk into them.
"""

from __future__ import annotations

import re
from pathlib import Path

import laspy
import numpy as np
import open3d as o3d
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.errors import InputError
from planner.ingest import read_point_cloud

MAX_POINTS = 10_000
SUFFIXES = (".pcd", ".ascii.pcd", ".compressed.pcd", ".ply", ".ascii.ply", ".xyz", ".pts", ".las", ".laz")


def _seed(directory: Path, name: str) -> bytes:
    points = np.random.default_rng(1).uniform(0.0, 5.0, (200, 3))
    path = directory / ("seed" + name)
    if name.endswith((".las", ".laz")):
        header = laspy.LasHeader(point_format=3, version="1.2")
        header.scales, header.offsets = np.full(3, 0.001), np.zeros(3)
        las = laspy.LasData(header)
        las.x, las.y, las.z = points.T
        las.write(path)
    elif name == ".pts":
        path.write_text(f"{len(points)}\n" + "".join(f"{x:.3f} {y:.3f} {z:.3f} 10\n" for x, y, z in points))
    else:
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        options = {"write_ascii": ".ascii" in name or name == ".xyz", "compressed": ".compressed" in name}
        assert o3d.io.write_point_cloud(str(path), cloud, **options)
    return path.read_bytes()


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, bytes]:
    directory = tmp_path_factory.mktemp("seeds")
    return {name: _seed(directory, name) for name in SUFFIXES}


NUMBERS = st.sampled_from([b"0", b"-1", b"-4000000000", b"4294967295", b"18446744073709551615", b"1e308", b"nan"])


@st.composite
def damage(draw: st.DrawFn, data: bytes) -> bytes:
    """One to three of: truncation, flipped bytes, a header number rewritten, junk spliced in."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["truncate", "flip", "number", "splice"]))
        if kind == "truncate" and out:
            del out[draw(st.integers(0, len(out) - 1)) :]
        elif kind == "flip" and out:
            for _ in range(draw(st.integers(1, 8))):
                at = draw(st.integers(0, len(out) - 1))
                out[at] = draw(st.integers(0, 255))
        elif kind == "number":
            head = bytes(out[:512])
            numbers = [m.span() for m in re.finditer(rb"-?\d+", head)]
            if numbers:
                start, end = draw(st.sampled_from(numbers))
                out[start:end] = draw(NUMBERS)
        else:
            at = draw(st.integers(0, len(out)))
            out[at:at] = draw(st.binary(min_size=1, max_size=64))
    return bytes(out)


@settings(max_examples=300, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_a_broken_cloud_file_is_read_or_refused_clearly(seeds, tmp_path_factory, data):
    suffix = data.draw(st.sampled_from(SUFFIXES))
    content = data.draw(damage(seeds[suffix]))
    path = tmp_path_factory.mktemp("broken") / ("broken" + suffix)
    path.write_bytes(content)
    try:
        cloud = read_point_cloud(path, max_points=MAX_POINTS)
    except InputError as exc:
        assert str(exc) and "Traceback" not in str(exc)
        return
    assert cloud.xyz.ndim == 2 and cloud.xyz.shape[1] == 3 and len(cloud.xyz) <= MAX_POINTS
