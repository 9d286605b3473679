"""The one command lifecycle both fleet backends use: its events, its refusals and its time bounds, on
hand-made runs (exact answers; the backends' own tests fly it)."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.commands import Abort, Dock, DriveAssembled, FlyFormation, Undock
from fleet.errors import CommandAborted, CommandRejected, CommandTimeout, LinkLost
from fleet.runs import CommandLifecycle, CommandRun, check_mode, link_lost, time_bound_s
from fleet.sim.params import FailsafeParams
from planner.energy import EnergyParams


class Team:
    """A clock, energy meters and an event list standing in for a backend."""

    def __init__(self) -> None:
        self.t, self.wh, self.events = 0.0, {"payload": 0.0, "rover1": 0.0}, []
        self.life = CommandLifecycle(lambda *e: self.events.append(e), lambda: self.t, lambda: dict(self.wh))

    def run(self, cid: int, command, bound_s: float = 100.0) -> CommandRun:
        return CommandRun(cid, command, self.t, bound_s, dict(self.wh))


def drive() -> DriveAssembled:
    return DriveAssembled(path=np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]]))


def test_a_command_starts_is_held_resumed_and_completes_with_its_energy_and_events():
    team = Team()
    run = team.life.open(team.run(1, drive()))
    with pytest.raises(CommandRejected, match=r"drive_assembled \(command 1\) is still running"):
        team.life.check_idle(Undock(x=0, y=0, heading_deg=0))
    run.set_phase("driving", 0.5)
    run.set_phase("driving", 0.2)  # progress never goes back
    assert team.life.hold() is run and team.life.hold() is None  # holding twice holds once
    assert team.life.progress_if_changed().status == "held" and team.life.progress_if_changed() is None
    team.life.resume()
    team.t, team.wh = 12.5, {"payload": 1.25, "rover1": 2.0}
    result = team.life.finish(run, None, {"path_error_m": 0.1})
    assert team.life.run is None and result.ok
    assert result.energy_wh == {"payload": 1.25, "rover1": 2.0} and result.data == {"path_error_m": 0.1}
    kinds = [e[0] for e in team.events]
    assert kinds == ["segment_started", "hold", "resumed", "segment_completed"]
    assert all(e[1] == 1 for e in team.events)
    assert team.events[-1][3]["energy_wh"] == {"payload": 1.25, "rover1": 2.0}
    assert team.events[1][3] == {"command": "drive_assembled", "phase": "driving"} and run.fraction == 0.5


def test_a_failure_asks_for_an_operator_and_an_abort_does_not():
    team = Team()
    run = team.life.open(team.run(1, drive()))
    team.life.finish(run, LinkLost("no heartbeat from rover1 for 2.0 s", module="rover1"))
    assert [e[0] for e in team.events[-2:]] == ["segment_failed", "intervention_requested"]
    assert team.events[-1][2] == "rover1" and team.events[-1][3]["reason"] == "link_lost"
    stopped = []
    run = team.life.open(team.run(2, drive()))
    safe_stop = team.life.abort(team.run(3, Abort()), lambda r, f: stopped.append((r.id, f)))
    assert team.life.run is safe_stop and stopped[0][0] == 2 and isinstance(stopped[0][1], CommandAborted)
    assert team.events[-1][:2] == ("aborted", 3) and team.events[-1][3] == {"stopped": 2}
    team.life.finish(run, stopped[0][1])  # the stopped command ends later, and leaves the safe stop running
    assert team.life.run is safe_stop and team.events[-1][0] == "segment_failed"
    with pytest.raises(CommandRejected, match="already bringing the team to a safe stop"):
        team.life.abort(team.run(4, Abort()), lambda r, f: None)
    assert team.life.hold() is None  # a safe stop is not held
    with pytest.raises(CommandRejected, match="no command is held"):
        team.life.resume()


def test_time_bounds_are_the_factor_times_the_nominal_duration_plus_the_margin():
    e, bounds = EnergyParams(), FailsafeParams(time_factor=2.0, time_margin_s=5.0, abort_bound_s=30.0)
    path = np.array([[0.0, 0.0, 2.0], [30.0, 40.0, 2.0]])
    assert time_bound_s(drive(), e, bounds, max_attempts=3) == 2.0 * 5.0 / e.ground_speed_m_s + 5.0
    fly = FlyFormation(path=path, heading_deg=0, speed_mps=5.0)
    assert time_bound_s(fly, e, bounds, max_attempts=3) == 2.0 * (50.0 / 5.0 + 10.0) + 5.0
    per_attempt = 2.0 * e.flight_clearance_m / e.descent_rate_m_s + e.dock_lock_s + 10.0
    dock = Dock(x=0, y=0, heading_deg=0, max_attempts=2)
    assert time_bound_s(dock, e, bounds, max_attempts=3) == pytest.approx(2.0 * (20.0 + 2 * per_attempt) + 5.0)
    assert time_bound_s(Abort(), e, bounds, max_attempts=3) == 30.0
    assert time_bound_s(Undock(x=0, y=0, heading_deg=0, timeout_s=7.0), e, bounds, max_attempts=3) == 7.0
    assert time_bound_s(drive(), e, bounds, max_attempts=3, nominal_s=10.0) == 25.0


def test_a_run_times_out_after_its_bound_of_active_time():
    run = CommandRun(1, drive(), 0.0, 1.0, {})
    assert run.overdue(0.6, 0.6) is None
    failure = run.overdue(0.6, 1.2)
    assert isinstance(failure, CommandTimeout) and failure.detail == {"bound_s": 1.0, "phase": "starting"}


def test_one_set_of_words_for_a_command_the_configuration_refuses():
    with pytest.raises(CommandRejected, match=r"^undock rejected: the team is not assembled$"):
        check_mode(Undock(x=0, y=0, heading_deg=0), all_assembled=False, any_assembled=True)
    with pytest.raises(CommandRejected, match=r"^dock rejected: the team is assembled; undock first$"):
        check_mode(Dock(x=0, y=0, heading_deg=0), all_assembled=False, any_assembled=True)
    check_mode(drive(), all_assembled=True, any_assembled=True)
    assert link_lost("rover2", None, 3.0, 1.5).message == "no heartbeat from rover2 yet"
    assert link_lost("rover2", 2.25, 3.0, 1.5).detail == {"silent_s": 2.25, "timeout_s": 1.5}
