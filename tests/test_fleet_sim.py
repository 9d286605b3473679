"""The simulated team: a whole hand-made mission, determinism, energy accounting, hold/resume/abort, telemetry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.commands import Abort, Dock, DriveAssembled, FlyFormation, Hold, Resume, Undock, commands_from_route
from fleet.errors import CommandAborted, CommandRejected
from fleet.geometry import MODULES
from fleet.sim import SimParams, SimTeam, StartPose, start_pose_for_route
from planner.energy import (
    EnergyParams,
    flight_power_w,
    ground_energy_wh,
)
from planner.geo import GeoOrigin
from planner.route import Route
from planner.terrain import TerrainMap
from tests.fleet_helpers import hand_route, line


def flat_map(safe: bool = True) -> TerrainMap:
    shape = (100, 200)  # 10 x 20 m at 0.1 m
    return TerrainMap(
        elevation=np.zeros(shape),
        roughness=np.full(shape, 0.01),
        count=np.full(shape, 20, dtype=np.int32),
        observed=np.ones(shape, dtype=bool),
        obstacle=np.zeros(shape, dtype=bool),
        unsafe_landing=np.full(shape, not safe),
        slope=np.zeros(shape),
        resolution=0.1,
        origin=(-3.0, -3.0),
    )


def run_route(team: SimTeam, route: Route):
    return [team.execute(c) for c in commands_from_route(route)]


def test_a_whole_mission_runs_to_the_goal_with_segments_in_order():
    route = hand_route()
    team = SimTeam(seed=5, start=start_pose_for_route(route))
    results = run_route(team, route)
    assert [r.kind for r in results] == ["drive_assembled", "undock", "fly_formation", "dock", "drive_assembled"]
    for r in results:  # the dock may need its retry; any run must end in success here
        if r.kind == "dock" and not r.ok:
            pytest.fail(f"dock failed twice with seed 5: {r.failure}")
        assert r.ok, r.failure
    assert team.physics.mode == ["assembled"] * 5 and team.physics.locks.all()
    assert math.hypot(team.physics.pose[0] - 13.0, team.physics.pose[1] - 5.0) < 0.1
    # events: each command started and completed in order; docking attempts inside the dock
    started = [e for e in team.events if e.kind == "segment_started"]
    completed = [e for e in team.events if e.kind == "segment_completed"]
    assert [e.data["command"] for e in started] == [r.kind for r in results]
    assert [e.command_id for e in completed] == [r.command_id for r in results]
    seq = [(e.kind, e.command_id) for e in team.events if e.kind in ("segment_started", "segment_completed")]
    assert seq == [(k, r.command_id) for r in results for k in ("segment_started", "segment_completed")]
    dock = results[3]
    attempts = [e for e in team.events if e.kind == "docking_attempt"]
    assert attempts and all(e.command_id == dock.command_id for e in attempts)
    assert attempts[-1].data["success"] and attempts[-1].data["touchdown_error_m"] < 0.15
    assert all(a.t_s <= b.t_s for a, b in zip(team.events, team.events[1:], strict=False))
    # energy per module is reported, per command and in total, and adds up
    total = team.energy_by_module()
    assert set(total) == set(MODULES)
    assert total["scout"] == 0.0 and all(total[m] > 0 for m in MODULES if m != "scout")
    for module in MODULES:
        assert sum(r.energy_wh[module] for r in results) == pytest.approx(total[module], abs=1e-9)
    assert team.telemetry().module("payload").energy_used_wh == pytest.approx(total["payload"])


def test_the_simulation_is_deterministic_for_a_seed():
    def run(seed):
        route = hand_route()
        team = SimTeam(seed=seed, start=start_pose_for_route(route))
        results = run_route(team, route)
        return (
            [(e.seq, e.t_s, e.kind, repr(e.data)) for e in team.events],
            team.physics.pos.tobytes(),
            [r.energy_wh for r in results],
        )

    a, b, c = run(21), run(21), run(22)
    assert a == b
    assert a[1] != c[1]


def test_flight_energy_is_the_planners_phase_power_times_time():
    e = EnergyParams()
    team = SimTeam(seed=1, start=StartPose(0, 0, 0, 0, flying_altitude_m=1.5))
    before = team.energy_by_module()
    team.advance(10.0)  # hovering: cruise power
    used = {m: team.energy_by_module()[m] - before[m] for m in MODULES}
    assert used["rover1"] == pytest.approx(float(flight_power_w(e, "rover", "cruise")) * 10.0 / 3600, rel=1e-3)
    assert used["payload"] == pytest.approx(float(flight_power_w(e, "payload", "cruise")) * 10.0 / 3600, rel=1e-3)
    assert used["scout"] == 0.0


def test_ground_energy_follows_the_planners_ground_model():
    e = EnergyParams()
    team = SimTeam(seed=2, start=StartPose(0, 0, 0, 0))
    r = team.execute(DriveAssembled(path=line((0, 0), (4, 0), 0.0)))
    assert r.ok
    # electronics for the time it took, plus traction F_tr dl / eta over the 4 m (flat, smooth ground)
    traction = float(ground_energy_wh(4.0, 0.0, 0.0, e, electronics_w=0.0))
    expected = e.rover_electronics_w * r.duration_s / 3600 + traction
    assert r.energy_wh["rover1"] == pytest.approx(expected, rel=0.06)  # plus heading corrections and slip
    # the planner's own estimate (nominal speed, no slow-down at the end) is close
    assert r.energy_wh["rover1"] == pytest.approx(float(ground_energy_wh(4.0, 0.0, 0.0, e)), rel=0.15)
    assert r.energy_wh["payload"] == pytest.approx(e.payload_electronics_w * r.duration_s / 3600, rel=1e-6)


def test_tracks_never_exceed_their_rated_speed_on_a_curved_drive():
    team = SimTeam(seed=3, start=StartPose(0, 0, 0, 0))
    path = np.array([[0, 0, 0], [1.5, 0, 0], [2.5, 1.0, 0], [2.5, 2.5, 0], [1.0, 3.0, 0]], dtype=float)
    cid = team.start(DriveAssembled(path=path))
    limit = team.params.geometry.max_track_speed_mps
    peak = 0.0
    while cid not in team.results:
        team.step()
        peak = max(peak, float(np.abs(team.physics.last_tracks).max()))
    assert team.results[cid].ok
    assert limit * 0.95 < peak <= limit * (1 + 1e-12)  # it drives at the limit and never above


def test_commands_in_the_wrong_mode_or_while_busy_are_rejected():
    team = SimTeam(seed=0, start=StartPose(0, 0, 0, 0))
    with pytest.raises(CommandRejected, match="undock first"):
        team.start(FlyFormation(path=line((0, 0), (1, 0), 1.5), heading_deg=0))
    with pytest.raises(CommandRejected, match="dock rejected: the team is assembled; undock first"):
        team.start(Dock(x=0, y=0, heading_deg=0))
    with pytest.raises(CommandRejected, match="no command is held"):
        team.start(Resume())
    team.start(DriveAssembled(path=line((0, 0), (2, 0), 0.0)))
    with pytest.raises(CommandRejected, match="still running"):
        team.start(Undock(x=0, y=0, heading_deg=0))


def test_hold_pauses_a_flight_and_resume_finishes_it():
    team = SimTeam(seed=4, start=StartPose(0, 0, 0, 0, flying_altitude_m=1.5))
    cid = team.start(FlyFormation(path=line((0, 0), (8, 0), 1.5), heading_deg=0, timeout_s=40.0))
    team.advance(4.0)
    hold = team.execute(Hold())
    assert hold.ok and team.held
    x_held = team.physics.pos[0, 0]
    fraction = team.progress().fraction
    team.advance(60.0)  # longer than the command's time bound: held time does not count
    assert abs(team.physics.pos[0, 0] - x_held) < 0.5
    assert team.progress().fraction == fraction and team.progress().status == "held"
    assert team.execute(Resume()).ok
    while cid not in team.results:
        team.step()
    assert team.results[cid].ok
    assert team.physics.pos[0, 0] == pytest.approx(8.0, abs=0.35)
    kinds = [e.kind for e in team.events]
    assert kinds.index("hold") < kinds.index("resumed") < kinds.index("segment_completed")


def test_abort_stops_the_command_and_hovers_without_a_map():
    team = SimTeam(seed=6, start=StartPose(0, 0, 0, 0, flying_altitude_m=1.5))
    cid = team.start(FlyFormation(path=line((0, 0), (8, 0), 1.5), heading_deg=0))
    team.advance(3.0)
    abort = team.execute(Abort())
    assert isinstance(team.results[cid].failure, CommandAborted)
    assert abort.ok and abort.data["landed"] == [] and len(abort.data["hovering"]) == 5
    assert team.physics.mode == ["flying"] * 5
    assert float(np.linalg.norm(team.physics.vel, axis=1).max()) < 0.3


def test_abort_lands_where_the_map_says_it_is_safe():
    team = SimTeam(seed=7, start=StartPose(0, 0, 0, 0, flying_altitude_m=1.5), terrain=flat_map(safe=True))
    team.start(FlyFormation(path=line((0, 0), (6, 0), 1.5), heading_deg=0))
    team.advance(2.0)
    abort = team.execute(Abort())
    assert abort.ok and sorted(abort.data["landed"]) == sorted(["payload", "rover1", "rover2", "rover3", "rover4"])
    assert team.physics.mode == ["landed"] * 5
    np.testing.assert_allclose(team.physics.pos[:, 2], 0.0, atol=1e-9)
    # unsafe everywhere: hover instead
    team = SimTeam(seed=7, start=StartPose(0, 0, 0, 0, flying_altitude_m=1.5), terrain=flat_map(safe=False))
    assert team.execute(Abort()).data["landed"] == []


def test_telemetry_reports_every_module_with_geo_position():
    origin = GeoOrigin(36.0, -78.9, 100.0)
    team = SimTeam(seed=8, start=StartPose(1.0, 2.0, 0.0, 90.0), geo_origin=origin)
    team.advance(1.0)
    frame = team.telemetry()
    assert [m.module for m in frame.modules] == list(MODULES)
    payload = frame.module("payload")
    assert payload.mode == "assembled" and payload.locks == (True, True, True, True) and payload.link == "ok"
    assert frame.module("rover3").locks == (True,) and frame.module("scout").locks == ()
    assert payload.position_m[0] == pytest.approx(1.0, abs=0.05) and payload.yaw_deg == pytest.approx(90.0, abs=2)
    lat, lon, _ = payload.geo
    assert lat == pytest.approx(36.0 + 2.0 / 111_000, abs=2e-6) and lon == pytest.approx(-78.9, abs=2e-5)
    assert 0.99 < payload.battery_soc <= 1.0
    assert payload.to_dict()["module"] == "payload"


def test_rtk_noise_is_centimetre_grade():
    team = SimTeam(seed=9, start=StartPose(0, 0, 0, 0))
    errors = []
    for _ in range(500):
        team.step()
        errors.append(team.physics.est_pos - team.physics.pos)
    errors = np.array(errors)
    horizontal = np.hypot(errors[..., 0], errors[..., 1])
    assert 0.003 < float(np.sqrt((horizontal**2).mean())) < 0.03
    assert float(np.abs(errors[..., 2]).mean()) < 0.04


def test_undock_and_dock_change_modes_and_locks():
    team = SimTeam(seed=10, start=StartPose(0, 0, 0, 0))
    r = team.execute(Undock(x=0, y=0, heading_deg=0, altitude_m=1.5))
    assert r.ok and team.physics.mode == ["flying"] * 5 and not team.physics.locks.any()
    assert float(np.abs(team.physics.pos[:, 2] - 1.5).max()) < 0.2
    r = team.execute(Dock(x=1.0, y=0.5, heading_deg=45.0, ground_z_m=0.0, max_attempts=3))
    assert r.ok and team.physics.mode == ["assembled"] * 5 and team.physics.locks.all()
    assert math.degrees(team.physics.pose[2]) == pytest.approx(45.0, abs=3.0)
    assert 1 <= len(r.data["attempts"]) <= 3


def test_sim_params_overrides_are_checked():
    p = SimParams().with_overrides(wind={"gust_sigma_mps": 0.0}, dt_s=0.01)
    assert p.wind.gust_sigma_mps == 0.0 and p.dt_s == 0.01
    with pytest.raises(ValueError, match="unknown wind parameter"):
        SimParams().with_overrides(wind={"gusts": 1.0})
    with pytest.raises(ValueError, match="unknown simulation parameter"):
        SimParams().with_overrides(weather=1)
    with pytest.raises(ValueError, match="dt_s"):
        SimParams(dt_s=0.2)


def test_abort_on_the_ground_stops_the_vehicle_and_a_landed_team_can_fly_again():
    team = SimTeam(seed=12, start=StartPose(0, 0, 0, 0))
    cid = team.start(DriveAssembled(path=line((0, 0), (3, 0), 0.0)))
    team.advance(3.0)
    abort = team.execute(Abort())
    assert isinstance(team.results[cid].failure, CommandAborted) and abort.ok
    x = team.physics.pose[0]
    team.advance(2.0)
    assert team.physics.pose[0] == x and team.physics.mode == ["assembled"] * 5
    # a team that an abort landed in the field takes off again for the next flight
    team = SimTeam(seed=13, start=StartPose(0, 0, 0, 0, flying_altitude_m=1.5), terrain=flat_map(safe=True))
    team.execute(Abort())
    assert team.physics.mode == ["landed"] * 5
    r = team.execute(FlyFormation(path=line((0, 0), (3, 0), 1.5), heading_deg=0))
    assert r.ok and team.physics.mode == ["flying"] * 5


def test_track_figures_have_one_source():
    from fleet.geometry import AssemblyGeometry

    slow = EnergyParams().with_overrides({"sprocket_radius_m": 0.02})
    with pytest.raises(ValueError, match="disagree on the tracks"):
        SimParams(energy=slow)
    params = SimParams(energy=slow, geometry=AssemblyGeometry.from_energy(slow))
    assert params.geometry.max_track_speed_mps == pytest.approx(slow.ground_speed_m_s)
