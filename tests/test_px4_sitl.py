"""The MAVLink fleet adapter against a real PX4 autopilot (SITL with its SIH simulator, no Gazebo).

``../shared/tools/px4-sitl`` runs PX4 in a private network namespace (it binds its UDP ports on every
interface); each session runs ``tests/px4_session.py`` inside that namespace and judges what it printed.
Skipped, with the reason, where the tool or root (for the namespace) is missing.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PX4 = ROOT.parent / "shared" / "tools" / "px4-sitl" / "px4-sitl"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.px4,
    # one namespace and one set of PX4 instances: these run in one worker, the browser walks' and the heavy
    # fault tests' (a PX4 beside a server on its own PostgreSQL missed its takeoff altitude in time)
    pytest.mark.xdist_group("browser"),
    pytest.mark.skipif(not PX4.exists(), reason=f"PX4 SITL not found at {PX4} (a clone on its own has no ../shared)"),
    pytest.mark.skipif(os.geteuid() != 0, reason="PX4 SITL's private network namespace needs root"),
    pytest.mark.skipif(shutil.which("unshare") is None, reason="PX4 SITL needs unshare and nsenter (util-linux)"),
]


MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5001, 5002
WALL_TOP_M = 2.0
"""The top of the wall the formation session's leg crosses, above the payload's start (tests/px4_session.py)."""


def _px4(*args: str, timeout_s: float = 60.0, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    run_env = {**os.environ, **(env or {})}
    return subprocess.run(
        [str(PX4), *args], capture_output=True, text=True, timeout=timeout_s, check=False, env=run_env
    )


def _fresh(instances: list[int]) -> None:
    home = Path(os.environ.get("PX4_SITL_HOME", f"/tmp/px4-sitl-{os.getuid()}"))
    for n in instances:
        shutil.rmtree(home / "px4-sitl" / "rootfs" / str(n), ignore_errors=True)  # last run's parameters
    _px4("stop-all")


@pytest.fixture
def px4_instance() -> Iterator[None]:
    """PX4 instance 0 (system id 1, sending to 127.0.0.1:14540 in the namespace), fresh parameters."""
    _fresh([0])
    started = _px4("start", "0", timeout_s=180.0)  # the first start unpacks PX4
    assert started.returncode == 0, started.stderr
    try:
        yield
    finally:
        _px4("stop-all")


def _session(name: str, timeout_s: float) -> dict:
    done = _px4("exec", sys.executable, "-m", "tests.px4_session", name, timeout_s=timeout_s)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    assert lines, f"the session printed nothing to judge:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    out = json.loads(lines[-1])
    print(name, json.dumps(out))  # shown with -s, and in the report of a failure
    assert "error" not in out, out["error"]
    return out


def test_the_adapter_flies_one_px4_vehicle(px4_instance):
    out = _session("single", timeout_s=300.0)
    assert out["home"] is not None  # HOME_POSITION read
    # PX4 took the site's fence (an inclusion square and an exclusion square, four vertices each) and kept it
    assert (
        out["fence_commands"]
        == [MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4 + [MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION] * 4
    )
    assert out["mission_round_trip"]
    assert out["climbed"]  # a takeoff confirmed by its climb, not by its acknowledgement
    # PX4 reports energy_consumed -1, and SITL counts no charge either (current_consumed stays 0): the energy
    # is the charge fraction lost times the module's pack, and a flight costs some
    assert out["energy_source"] in ("current_consumed", "battery_remaining")
    assert out["energy_after_wh"] > out["energy_before_wh"] + 0.05
    assert 0.0 < out["soc"] <= 1.0
    # PX4 refuses to arm in the OFFBOARD it returns to; STATUSTEXT says only "Resolve system health failures
    # first", the reason comes from its arming-check events, decoded with the metadata read from the vehicle
    assert out["events_known"] > 100
    assert out["offboard_loss_action"] == 5  # the adapter set hold-on-offboard-loss, PX4 took it
    assert out["refusal"] is not None and "arming check: No offboard signal" in out["refusal"], out["refusal"]
    assert out["rearmed"]  # armed again from the mode PX4 left it in after the landing
    stats = out["stats"]
    assert stats["unknown"] > 0  # PX4 speaks dialects beyond common
    assert stats["lost"] < stats["unknown"] / 2  # ... and their messages are not counted as lost


def test_px4_flies_a_survey_missions_command_to_its_landing(px4_instance):
    out = _session("survey", timeout_s=400.0)
    assert out["ok"], out["failure"]
    assert out["reached"][-1] == out["items"] - 1 and out["on_ground"]  # every item, the landing last
    assert out["energy_wh"] > 0.05


@pytest.fixture
def px4_pair() -> Iterator[None]:
    """PX4 instances 1 and 5 (rover 1 and the payload: system ids 2 and 6), on the ground at their docking
    places: two instances is what this 2-core machine flies reliably beside the simulated rest of the team."""
    from tests.px4_session import formation_homes

    _fresh([1, 5])
    homes = formation_homes()
    try:
        for n, module in ((5, "payload"), (1, "rover1")):
            lat, lon, alt = homes[module]
            env = {"PX4_HOME_LAT": repr(lat), "PX4_HOME_LON": repr(lon), "PX4_HOME_ALT": repr(alt)}
            env["PX4_PARAM_PD_GRIPPER_EN"] = "1"  # the lock is PX4's gripper, off by default (the adapter checks)
            started = _px4("start", str(n), timeout_s=180.0, env=env)
            assert started.returncode == 0, started.stderr
        yield
    finally:
        _px4("stop-all")


def test_a_formation_leg_with_two_px4_modules_in_the_team(px4_pair):
    out = _session("formation", timeout_s=400.0)
    assert out["ok"], out["failure"]
    end, goal = out["payload_end"], out["goal"]
    assert abs(end[0] - goal[0]) < 1.0 and abs(end[1] - goal[1]) < 1.0
    # rover 1 (PX4) came along the 8 m: it ends near the payload, not where it started. How closely it
    # tracks its formation place (0.91, 0.87) m off the payload depends on the machine's speed (0.7 m idle,
    # 1.3 m beside a CPU burner), so that is a figure the session prints, not an assertion.
    assert math.dist(out["rover1_offset"][:2], (0.91, 0.87)) < 3.0
    assert out["energy_wh"]["payload"] > 0.0 and out["energy_wh"]["rover1"] > 0.0
    # the real PX4 payload climbed before the 2 m wall and crossed it above its top, where the leg flew at
    # 3.5 m (how high and how fast it climbed are figures the session prints)
    assert out["lowest_over_wall_m"] is not None and out["lowest_over_wall_m"] > WALL_TOP_M
