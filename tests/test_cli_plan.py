"""`harp plan` and `harp compare` as a user runs them: real processes, stdout JSON, exit codes (the table of
bad input runs in-process, its first case also as a process)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from planner.synthetic import planner_case, scene_map
from tests.cli_helpers import harp, harp_here
from tests.planner_helpers import make_map

ROOT = Path(__file__).resolve().parents[1]
ROUTE_FIELDS = {
    "start",
    "feasible",
    "reason",
    "team_energy_wh",
    "payload_energy_wh",
    "ground_length_m",
    "air_length_m",
    "segments",
    "transitions",
}


@pytest.fixture(scope="module")
def case1(tmp_path_factory):
    scene = planner_case(1)
    path = tmp_path_factory.mktemp("maps") / "case1.npz"
    scene_map(scene).save(path)
    args = ["--goal", "{},{}".format(*scene.goal)]
    for start in scene.starts:
        args += ["--start", "{},{}".format(*start)]
    return path, args, scene


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    """3 x 12 m at 1 m: a wall at x = 5..6, an unobserved cell at (0.5, 0.5)."""
    obstacle = np.zeros((3, 12), bool)
    obstacle[:, 5] = True
    unobserved = np.zeros((3, 12), bool)
    unobserved[0, 0] = True
    path = tmp_path_factory.mktemp("maps") / "small.npz"
    make_map(np.zeros((3, 12)), obstacle=obstacle, unobserved=unobserved).save(path)
    return path


def test_plan_json_has_the_documented_fields(case1):
    path, args, scene = case1
    result = harp("plan", str(path), *args, "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["platform"] == "harp"
    assert data["goal"] == list(scene.goal)
    assert data["params"]["energy"]["rover_mass_kg"] == 3.7
    assert data["params"]["lattice"]["vehicle_length_m"] == 1.41
    assert len(data["routes"]) == 3
    for route, start in zip(data["routes"], scene.starts, strict=True):
        assert set(route) >= ROUTE_FIELDS
        assert route["start"] == list(start) and route["feasible"] is True
        for segment in route["segments"]:
            assert segment["mode"] in ("ground", "air")
            assert set(segment) >= {"mode", "length_m", "team_energy_wh", "payload_energy_wh", "points"}
            assert all(len(p) == 3 for p in segment["points"])
        for transition in route["transitions"]:
            assert transition["kind"] in ("undock", "dock")
            assert set(transition) >= {"kind", "x", "y", "heading_deg"}
        total = sum(s["team_energy_wh"] for s in route["segments"]) + sum(
            t["team_energy_wh"] for t in route["transitions"]
        )
        assert total == pytest.approx(route["team_energy_wh"], rel=1e-9)


def test_plan_text_output(case1):
    path, args, _ = case1
    result = harp("plan", str(path), *args)
    assert result.returncode == 0, result.stderr
    assert "harp plan to goal (25, 15)" in result.stdout
    assert result.stdout.count("undock at") == 3 and "ground -> air -> ground" in result.stdout


def test_compare_json_and_table(case1):
    path, args, _ = case1
    result = harp("compare", str(path), *args, "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert list(data["platforms"]) == ["harp", "monolithic", "aerial", "ground"]
    for name, p in data["platforms"].items():
        assert p["platform"] == name and len(p["routes"]) == 3
        assert {"mean_payload_energy_wh", "mean_team_energy_wh", "params", "routes"} <= set(p)
    ground = data["platforms"]["ground"]
    assert ground["mean_payload_energy_wh"] is None
    assert all(not r["feasible"] and r["reason"] for r in ground["routes"])
    harp_mean = data["platforms"]["harp"]["mean_payload_energy_wh"]
    assert harp_mean == pytest.approx(np.mean([r["payload_energy_wh"] for r in data["platforms"]["harp"]["routes"]]))
    table = harp("compare", str(path), *args)
    assert table.returncode == 0, table.stderr
    lines = table.stdout.splitlines()
    assert lines[0].split()[0] == "platform" and "mean payload Wh" in lines[0]
    assert any(line.startswith("ground") and "infeasible" in line for line in lines)


def test_compare_report_sets_the_papers_table_beside_ours(case1):
    path, args, _ = case1
    result = harp("compare", str(path), *args, "--report")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert "paper Wh" in lines[0] and "feasible" in lines[0]
    harp_row = next(line for line in lines if line.startswith("harp "))
    assert harp_row.split()[-1] == "4.18" and "3 of 3" in harp_row
    assert any(line.startswith("HARP against monolithic:") and "(paper 27.1 %)" in line for line in lines)
    assert "preset default" in result.stdout
    paper = harp("compare", str(path), *args, "--report", "--preset", "paper", "--json")
    assert paper.returncode == 0, paper.stderr
    report = json.loads(paper.stdout)["report"]
    assert report["preset"] == "paper" and report["paper"]["reductions_pct"] == {"monolithic": 27.1, "aerial": 31.5}
    assert set(report["reductions_pct"]) == {"monolithic", "aerial"}


def test_an_unknown_preset_or_impossible_parameter_exits_2_naming_it(small_map, tmp_path):
    args = ["--goal", "11.5,1.5", "--start", "0.5,2.5"]
    result = harp("plan", str(small_map), *args, "--preset", "fast")
    assert result.returncode == 2 and "unknown preset 'fast'; choose one of default, paper" in result.stderr
    params = tmp_path / "heavy.json"
    params.write_text(json.dumps({"energy": {"docking_success_probability": 1.5}}))
    result = harp("compare", str(small_map), *args, "--params", str(params))
    assert result.returncode == 2 and "docking_success_probability must be at most 1" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def test_params_file_overrides_and_is_recorded(small_map, tmp_path):
    params = tmp_path / "params.json"
    params.write_text(json.dumps({"energy": {"air_speed_m_s": 2.0}, "lattice": {"min_flight_leg_m": 0.5}}))
    result = harp("plan", str(small_map), "--goal", "11.5,1.5", "--start", "0.5,2.5", "--params", str(params), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["params"]["energy"]["air_speed_m_s"] == 2.0
    assert data["params"]["lattice"]["min_flight_leg_m"] == 0.5


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--goal", "30,1.5", "--start", "0.5,2.5"], "goal (30, 1.5) is outside the map"),
        (["--goal", "5.5,1.5", "--start", "0.5,2.5"], "goal (5.5, 1.5) is on an obstacle cell (row 1, column 5)"),
        (["--goal", "11.5,1.5", "--start", "0.5,0.5"], "start (0.5, 0.5) is on an unobserved cell (row 0, column 0)"),
        (
            ["--goal", "11.5,1.5", "--start", "0.5,2.5", "--start", "1.5,-4"],
            "start 2 (1.5, -4) is outside the map",
        ),
        (["--goal", "11.5", "--start", "0.5,2.5"], "--goal must be X,Y"),
        (["--goal", "11.5,1.5", "--start", "0.5,2.5", "--platform", "boat"], "unknown platform 'boat'"),
        (["--goal", "11.5,1.5"], "give at least one --start X,Y"),
        (["--start", "0.5,2.5"], "give the goal: --goal X,Y"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(small_map, args, message):
    run = harp if message == "goal (30, 1.5) is outside the map" else harp_here
    for command in ("plan", "compare"):
        if command == "compare" and "--platform" in args:
            continue
        result = run(command, str(small_map), *args)
        assert result.returncode == 2
        assert result.stdout == ""
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr


def test_bad_params_file_is_one_line_and_exit_2(small_map, tmp_path):
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"lattice": {"min_flight_leg": 1.0}}))
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    for path, message in [
        (unknown, "unknown lattice parameter(s): min_flight_leg"),
        (broken, "not valid JSON"),
        (tmp_path / "missing.json", "cannot read parameter file"),
    ]:
        result = harp("plan", str(small_map), "--goal", "11.5,1.5", "--start", "0.5,2.5", "--params", str(path))
        assert result.returncode == 2
        assert len(result.stderr.strip().splitlines()) == 1 and message in result.stderr


def test_missing_map_is_one_line_and_exit_2(tmp_path):
    result = harp("plan", str(tmp_path / "nope.npz"), "--goal", "1,1", "--start", "0,0")
    assert result.returncode == 2 and "does not exist" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_infeasible_route_is_reported_not_an_error(small_map):
    result = harp("plan", str(small_map), "--goal", "11.5,1.5", "--start", "0.5,2.5", "--platform", "ground", "--json")
    assert result.returncode == 0, result.stderr
    (route,) = json.loads(result.stdout)["routes"]
    assert route["feasible"] is False and "ground layer is cut" in route["reason"]


def test_plan_stays_inside_a_geojson_fence_and_a_bad_fence_exits_2(small_map, tmp_path):
    """The 3 x 12 m map with its wall at x = 5..6: a keep-out with no ceiling over the wall's crossing leaves
    no way to the goal; one with a 4 m ceiling is flown over, and the plan records the fence it used."""

    def fence_file(ceiling, ring=((4.0, -1.0), (7.0, -1.0), (7.0, 4.0), (4.0, 4.0))):
        coords = [[x, y] for x, y in ring] + [list(ring[0])]
        data = {"type": "FeatureCollection", "frame": "map", "features": [{"type": "Feature",
                "properties": {"zone": "keep_out", "ceiling_m": ceiling, "name": "mast"},
                "geometry": {"type": "Polygon", "coordinates": [coords]}}]}  # fmt: skip
        path = tmp_path / f"fence-{ceiling}.geojson"
        path.write_text(json.dumps(data))
        return path

    args = ["plan", str(small_map), "--goal", "11.5,1.5", "--start", "1.5,1.5", "--json"]
    over = harp_here(*args, "--params", str(_tiny(tmp_path)), "--fence", str(fence_file(4.0)))
    assert over.returncode == 0, over.stderr
    data = json.loads(over.stdout)
    (route,) = data["routes"]
    assert data["fence"]["features"][0]["properties"]["name"] == "mast"
    air = [p for s in route["segments"] if s["mode"] == "air" for p in s["points"] if 4.0 <= p[0] <= 7.0]
    assert route["feasible"] and air and min(p[2] for p in air) >= 4.0 + 1.5 - 1e-9
    shut = harp_here(*args, "--params", str(_tiny(tmp_path)), "--fence", str(fence_file(None)))
    assert shut.returncode == 0 and not json.loads(shut.stdout)["routes"][0]["feasible"]
    bowtie = fence_file(None, ((1.0, 0.0), (3.0, 2.0), (3.0, 0.0), (1.0, 2.0)))
    bad = harp_here(*args, "--fence", str(bowtie))
    assert bad.returncode == 2 and "crosses itself" in bad.stderr and "harp: error:" in bad.stderr
    missing = harp_here(*args, "--fence", str(tmp_path / "nope.geojson"))
    assert missing.returncode == 2 and "cannot read the fence" in missing.stderr


def _tiny(tmp_path):
    """A platform small enough for the 3 m wide map (legs of any length)."""
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps({"lattice": {"vehicle_length_m": 0.5, "vehicle_width_m": 0.5, "rover_size_m": 0.25,
                                            "min_flight_leg_m": 0.0}}))  # fmt: skip
    return path
