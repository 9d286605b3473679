"""`harp demo --json`: the paper's end-to-end field mission on the simulated team, as a user runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _demo(tmp_path: Path, *args: str, timeout_s: float = 300) -> subprocess.CompletedProcess[str]:
    """``harp demo ARGS`` as a user runs it, in its own process, from ``tmp_path``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-m", "backend.cli", "demo", *args]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=timeout_s, cwd=tmp_path)


def test_demo_runs_the_field_mission(tmp_path):
    result = _demo(tmp_path, "--json", "--data-dir", str(tmp_path / "data"))
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["state"] == "completed" and summary["autonomy_ratio"] == 1.0
    kinds = [s["kind"] for s in summary["segments"] if s["state"] == "succeeded"]
    assert kinds == ["drive_assembled", "undock", "fly_formation", "dock", "drive_assembled"]
    assert [t["kind"] for t in summary["transitions"]] == ["undock", "dock"]
    assert summary["docking_attempts"] and summary["docking_attempts"][-1]["success"]
    assert summary["team_energy_wh"] > summary["payload_energy_wh"] > 0
    dock = next(s for s in summary["segments"] if s["kind"] == "dock")
    assert dock["attempts"] == len(summary["docking_attempts"])  # the attempts are the dock command's
    retries = dock["attempts"] - 1 - summary["transitions"][1]["expected_retries"]
    retry_wh = summary["transitions"][1]["retry_payload_energy_wh"]
    assert dock["planned_at_attempts_payload_wh"] == pytest.approx(dock["planned_payload_wh"] + retries * retry_wh)
    for path in summary["logs"].values():
        assert Path(path).stat().st_size > 0
    assert summary["mission_id"] >= 1 and summary["air_length_m"] > 0 < summary["ground_length_m"]


def test_demo_rejects_a_bad_speed(tmp_path):
    result = _demo(tmp_path, "--speed", "-3", timeout_s=60)
    assert result.returncode == 2 and result.stderr.strip().startswith("harp: error: --speed")


@pytest.mark.slow
def test_demo_full_surveys_first_and_the_team_flies_the_plan_made_on_the_surveys_map(tmp_path):
    result = _demo(tmp_path, "--full", "--json", "--data-dir", str(tmp_path / "data"))
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    survey = summary["survey"]
    assert survey["state"] == "completed" and survey["lines"] == 1 and survey["map_id"] == 2  # the course is 1
    assert survey["scout_energy_wh"] == pytest.approx(survey["planned_scout_energy_wh"], rel=0.1)
    assert survey["map_quality"]["coverage"] > 0.95 and survey["map_quality"]["ground_source"] == "filter"
    assert summary["state"] == "completed" and summary["mission_id"] == survey["mission_id"] + 1
    kinds = [s["kind"] for s in summary["segments"] if s["state"] == "succeeded"]
    assert kinds == ["drive_assembled", "undock", "fly_formation", "dock", "drive_assembled"]
