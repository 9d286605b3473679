"""`harp map` and `harp demo-cloud` as a user runs them: real processes, stdout JSON, exit codes (the table of
bad input runs in-process, its first case also as a process)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.cli_helpers import harp, harp_here

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def demo_cloud(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cloud") / "field.ply"
    result = harp("demo-cloud", str(path))
    assert result.returncode == 0, result.stderr
    return path


def test_map_json_summary(demo_cloud, tmp_path):
    out = tmp_path / "field.npz"
    result = harp(
        "map",
        str(demo_cloud),
        "-o",
        str(out),
        "--resolution",
        "0.1",
        "--json",
        "--preview",
        str(tmp_path / "p.png"),
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["shape"] == [80, 180]
    assert summary["resolution"] == 0.1 and summary["origin"] == [0.0, 0.0]
    assert summary["points_in"] == summary["points_used"] > 100_000
    for key in ("observed_fraction", "obstacle_fraction", "unsafe_landing_fraction"):
        assert 0.0 <= summary[key] <= 1.0
    assert summary["obstacle_fraction"] > 0.05  # the obstacle band
    assert -0.2 < summary["elevation"]["min"] < summary["elevation"]["max"] < 0.8
    assert summary["output"] == str(out) and out.is_file()
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"


def test_map_reports_quality_and_warns_on_stderr(tmp_path):
    from planner.ingest import write_point_cloud
    from planner.synthetic import flat_field

    cloud = tmp_path / "sparse.ply"
    write_point_cloud(flat_field(50.0, 10.0, seed=3), cloud)  # 0.5 returns per 0.1 m cell
    result = harp("map", str(cloud), "-o", str(tmp_path / "m.npz"), "--json")
    assert result.returncode == 0, result.stderr
    quality = json.loads(result.stdout)["quality"]
    assert quality["ground_source"] == "filter" and quality["returns_per_cell"]["median"] == 0.0
    assert quality["suggested_resolution_m"] == 0.5
    assert "harp: warning: 0.0 ground returns per cell at 0.1 m: use --resolution 0.5 or coarser" in result.stderr
    auto = harp("map", str(cloud), "-o", str(tmp_path / "a.npz"), "--resolution", "auto", "--json")
    summary = json.loads(auto.stdout)
    assert summary["resolution"] == 0.5 and summary["quality"]["resolution_auto"]
    assert summary["quality"]["coverage"] > 0.95 and "warning" not in auto.stderr
    raw = harp("map", str(cloud), "-o", str(tmp_path / "r.npz"), "--resolution", "1", "--no-ground-filter", "--json")
    assert json.loads(raw.stdout)["quality"]["ground_source"] == "none"
    assert "no ground class and no ground filter" in raw.stderr


def test_plan_and_map_commands_do_not_import_the_server():
    code = (
        "import sys, backend.cli; from backend.cli import plan_cmd, map_cmd; import planner.plan; "
        "print(sorted(m for m in ('fastapi', 'sqlalchemy', 'viser', 'open3d', 'scipy.ndimage') if m in sys.modules))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_help_explains_itself():
    result = harp("--help")
    assert result.returncode == 0
    assert "map" in result.stdout and "demo-cloud" in result.stdout
    assert "terrain map" in harp("map", "--help").stdout


@pytest.mark.parametrize(
    ("name", "content", "args", "message"),
    [
        ("empty.pcd", b"", [], "the file is empty"),
        ("bad.pcd", b"VERSION x\nFIELDS\n", [], "corrupt or truncated"),
        ("bad.laz", b"LASF\x00\x01garbage", [], "not a readable LAS/LAZ"),
        ("cloud.txt", b"1 2 3\n", [], "unknown point-cloud extension"),
        ("nan.xyz", b"nan nan nan\ninf 0 0\n", [], "NaN or infinite"),
        ("ok.xyz", b"0 0 0\n1 1 0\n", ["--resolution", "0"], "resolution_m must be a positive"),
        ("ok.xyz", b"0 0 0\n1 1 0\n", ["--resolution", "-1"], "resolution_m must be a positive"),
        ("far.xyz", b"0 0 0\n5000 5000 0\n", ["--resolution", "0.1"], "use a coarser resolution"),
    ],
)
def test_bad_input_one_line_exit_2(tmp_path, name, content, args, message):
    path = tmp_path / name
    path.write_bytes(content)
    out = tmp_path / "out.npz"
    run = harp if name == "empty.pcd" else harp_here
    result = run("map", str(path), "-o", str(out), *args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("harp: error:"), result.stderr
    assert message in lines[0]
    assert "Traceback" not in result.stderr
    assert not out.exists()
