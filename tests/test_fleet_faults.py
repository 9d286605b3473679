"""Injected faults end the command in their typed failure within a bounded simulated time, never a hang."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.commands import Dock, DriveAssembled, FlyFormation, Undock
from fleet.errors import (
    CommandTimeout,
    DockingFailed,
    DockingMiss,
    LinkLost,
    LockFailure,
    LowBattery,
    ModuleUnresponsive,
)
from fleet.sim import Fault, SimParams, SimTeam, StartPose
from tests.fleet_helpers import line

FLYING = StartPose(0, 0, 0, 0, flying_altitude_m=1.5)
GROUND = StartPose(0, 0, 0, 0)
# no touchdown slide: a docking attempt can only fail by the injected fault
STEADY = SimParams().with_overrides(touchdown={"slide_mean_m": 0.0, "slide_sigma_m": 0.0}, lock_fault_probability=0.0)


def dock_command():
    return Dock(x=2.0, y=1.0, heading_deg=20.0, ground_z_m=0.0)


def fly_command():
    return FlyFormation(path=line((0, 0), (12, 0), 1.5), heading_deg=0.0)


def drive_command():
    return DriveAssembled(path=line((0, 0), (4, 0), 0.0))


def undock_command():
    return Undock(x=0.0, y=0.0, heading_deg=0.0, altitude_m=1.5)


WATCHDOG_S = 0.1 + 0.02  # watchdogs run at the telemetry rate (10 Hz), plus one step


@pytest.mark.parametrize(
    ("fault", "start", "command", "failure_type", "module", "detect_within_s"),
    [
        (Fault("lock_failure", module="rover2", during="dock"), FLYING, dock_command, LockFailure, "rover2", None),
        (Fault("docking_miss", module="payload", during="dock"), FLYING, dock_command, DockingMiss, "payload", None),
        (
            Fault("link_loss", module="rover3", during="fly_formation", after_s=3.0),
            FLYING,
            fly_command,
            LinkLost,
            "rover3",
            1.5 + WATCHDOG_S,
        ),
        (
            Fault("low_battery", module="payload", during="drive_assembled", after_s=2.0, soc=0.1),
            GROUND,
            drive_command,
            LowBattery,
            "payload",
            WATCHDOG_S,
        ),
        (
            Fault("unresponsive", module="rover1", during="undock", after_s=6.0),
            GROUND,
            undock_command,
            ModuleUnresponsive,
            "rover1",
            2.0 + WATCHDOG_S,
        ),
    ],
    ids=["lock_failure", "docking_miss", "link_loss", "low_battery", "unresponsive"],
)
def test_each_fault_ends_in_its_typed_failure_within_a_bounded_time(
    fault, start, command, failure_type, module, detect_within_s
):
    team = SimTeam(STEADY, seed=3, start=start, faults=[fault])
    cmd = command()
    bound = team.time_bound_s(cmd)
    cid = team.start(cmd)
    t0 = team.t
    while cid not in team.results:
        team.step()
        assert team.t - t0 <= bound + 1.0, "the command outlived its time bound"
    result = team.results[cid]
    assert type(result.failure) is failure_type
    assert result.failure.module == module
    assert result.failure.to_dict()["code"] == failure_type.code
    if detect_within_s is not None:
        assert 0 < result.ended_s - (t0 + fault.after_s) <= detect_within_s
        raised = [e for e in team.events if e.kind == "fault_raised"]
        assert raised[0].module == module and raised[0].data["code"] == failure_type.code
    else:
        assert isinstance(result.failure, DockingFailed)
        attempts = result.failure.detail["attempts"]
        assert len(attempts) == team.params.docking.max_attempts
        outcome = "locks" if failure_type is LockFailure else "miss"
        assert all(a["outcome"] == outcome for a in attempts)
    kinds = [e.kind for e in team.events]
    assert kinds[-2:] == ["segment_failed", "intervention_requested"]
    # afterwards the team holds where it is: nothing runs away
    team.advance(3.0)
    assert float(np.linalg.norm(team.physics.vel, axis=1).max()) < 0.5


def test_a_lock_that_fails_once_is_recovered_by_the_retry():
    team = SimTeam(
        STEADY, seed=4, start=FLYING, faults=[Fault("lock_failure", module="rover4", during="dock", attempts=1)]
    )
    result = team.execute(dock_command())
    assert result.ok
    first, second = result.data["attempts"]
    assert first["outcome"] == "locks" and first["locks_engaged"] == [True, True, True, False]
    assert second["outcome"] == "docked"


def test_a_short_link_blip_is_reported_but_does_not_fail_the_flight():
    team = SimTeam(
        seed=5,
        start=FLYING,
        faults=[Fault("link_loss", module="rover2", during="fly_formation", after_s=2.0, duration_s=0.6)],
    )
    cid = team.start(fly_command())
    links, frozen = [], []
    while cid not in team.results:
        team.step()
        frame = team.telemetry().module("rover2")
        links.append(frame.link)
        if frame.link == "lost":
            frozen.append(frame.position_m)
    assert team.results[cid].ok
    assert "lost" in links and links[-1] == "ok"
    assert len(set(frozen)) == 1  # the lost module's telemetry is its last received sample


def test_a_permanent_fault_fails_the_next_command_at_once():
    team = SimTeam(seed=6, start=FLYING, faults=[Fault("link_loss", module="payload", after_s=1.0)])
    first = team.execute(fly_command())
    assert isinstance(first.failure, LinkLost)
    second = team.execute(dock_command())
    assert isinstance(second.failure, LinkLost) and second.duration_s <= WATCHDOG_S


def test_a_command_that_overruns_its_bound_times_out():
    team = SimTeam(seed=7, start=FLYING)
    result = team.execute(FlyFormation(path=line((0, 0), (12, 0), 1.5), heading_deg=0, timeout_s=2.0))
    assert isinstance(result.failure, CommandTimeout)
    assert 2.0 - 1e-9 <= result.duration_s <= 2.0 + WATCHDOG_S


def test_a_scout_fault_is_raised_but_does_not_stop_the_team():
    team = SimTeam(seed=8, start=GROUND, faults=[Fault("link_loss", module="scout", after_s=0.5)])
    result = team.execute(drive_command())
    assert result.ok
    raised = [e for e in team.events if e.kind == "fault_raised"]
    assert [(e.module, e.data["code"]) for e in raised] == [("scout", "link_lost")]
    assert team.telemetry().module("scout").link == "lost"


def test_faults_are_validated_and_read_from_configuration():
    f = Fault.from_dict({"kind": "link_loss", "module": "rover3", "after_s": 4})
    assert f.to_dict()["module"] == "rover3"
    with pytest.raises(ValueError, match="unknown fault kind"):
        Fault("meteor")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="needs a rover"):
        Fault("lock_failure", module="payload")
    with pytest.raises(ValueError, match="unknown fault field"):
        Fault.from_dict({"kind": "link_loss", "when": 3})
    with pytest.raises(ValueError, match="'during' must be one of"):
        Fault("link_loss", during="landing")


def test_after_a_failed_dock_a_new_dock_command_reuses_the_landed_rovers():
    """The paper's loop: the attempts fail, a person is asked, then the dock is tried again."""
    faults = [Fault("docking_miss", during="dock", attempts=2)]
    team = SimTeam(STEADY, seed=9, start=FLYING, faults=faults)
    failed = team.execute(dock_command())
    assert isinstance(failed.failure, DockingMiss)
    assert [team.physics.mode[k] for k in range(1, 5)] == ["landed"] * 4  # the rovers wait in the docking geometry
    rovers_before = team.physics.pos[1:, :2].copy()
    again = team.execute(dock_command())
    assert again.ok and len(again.data["attempts"]) == 1
    moved = np.abs(team.physics.pos[1:, :2] - rovers_before).max()
    assert moved < 0.05  # rovers did not take off again: the guides only nudged them
    assert team.physics.mode == ["assembled"] * 5
