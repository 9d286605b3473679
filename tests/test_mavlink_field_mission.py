"""The field mission through the MAVLink adapter against the simulated team's MAVLink vehicles, and a lost link.

Everything runs over real pymavlink messages on loopback UDP; the simulation runs six times faster than the wall
clock (the adapter's ``time_scale`` says so), every network timeout is in wall seconds.
"""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from fleet.commands import FlyFormation, commands_from_route
from fleet.errors import CommandRejected, LinkLost
from fleet.geometry import ROVERS, TEAM
from fleet.sim.team import StartPose, start_pose_for_route
from planner.synthetic import field_course, scene_map
from tests.mavlink_fixtures import adapter_for, mavlink_threads, sim_vehicles
from tests.mission_fixtures import FIELD_ROUTE


@pytest.fixture(scope="module")
def field_map():
    return scene_map(field_course())


@pytest.mark.slow
def test_field_mission_runs_through_mavlink(field_map):
    async def scenario():
        with sim_vehicles(start=start_pose_for_route(FIELD_ROUTE), terrain=field_map) as (vehicles, base):
            async with adapter_for(base, terrain=field_map) as fleet:
                assert fleet.assembled
                events = fleet.subscribe_events()
                frames = fleet.subscribe_telemetry(maxsize=0)
                results = [await fleet.run(c) for c in commands_from_route(FIELD_ROUTE)]
                final = fleet.telemetry()
                stats = fleet.link_stats()
                gaps = vehicles.call(lambda t: {m: t.autopilots[m].longest_offboard_gap_s for m in TEAM})
                counts = vehicles.call(lambda t: {m: t.autopilots[m].setpoints for m in TEAM})
        return results, events.pending(), frames.pending(), final, stats, gaps, counts

    results, events, frames, final, stats, gaps, counts = asyncio.run(scenario())
    assert [r.kind for r in results] == ["drive_assembled", "undock", "fly_formation", "dock", "drive_assembled"]
    assert all(r.ok for r in results), [r.failure for r in results if not r.ok]
    dock = results[3].data["attempts"][-1]
    assert dock["success"] and dock["touchdown_error_m"] < 0.15
    # the team ends assembled at the goal, every lock engaged
    payload = final.module("payload")
    assert payload.mode == "assembled" and all(payload.locks)
    assert np.hypot(payload.position_m[0] - 16.5, payload.position_m[1] - 6.0) < 0.15
    # the flight drew the payload's energy (from BATTERY_STATUS), more per metre than driving
    fly, drive = results[2], results[4]
    assert fly.energy_wh["payload"] / 10.6 > drive.energy_wh["payload"] / 3.64 > 0
    # the modes the telemetry went through, and the events in order
    modes = [f.module("rover1").mode for f in frames]
    assert modes[0] == "assembled" and "flying" in modes and modes[-1] == "assembled"
    kinds = [e.kind for e in events]
    assert kinds.count("segment_completed") == 5 and "segment_failed" not in kinds
    assert [e.seq for e in events] == sorted(e.seq for e in events)
    # offboard setpoints never paused for 0.5 s (PX4 needs more than 2 Hz) and every module got them
    assert max(gaps.values()) < 0.5 and min(counts.values()) > 50
    # clean links carry nothing malformed, foreign, late or lost
    wire = ("malformed", "unknown", "foreign", "duplicate", "out_of_order", "lost")
    assert all(s[k] == 0 for s in stats.values() for k in wire), stats
    assert mavlink_threads() == []  # every socket's thread and the simulation's ended with the test


def test_lost_heartbeat_fails_the_leg_and_the_team_holds():
    start = StartPose(4.0, 2.0, 0.0, 15.0, flying_altitude_m=2.0)
    path = np.array([[4.0, 2.0, 2.0], [12.0, 4.0, 2.0]])

    async def scenario():
        with sim_vehicles(start=start) as (vehicles, base):
            async with adapter_for(base, link_timeout_s=1.0, setpoint_hz=20.0) as fleet:
                events = fleet.subscribe_events()
                handle = await fleet.submit(FlyFormation(path=path, heading_deg=15.0))
                while handle.progress.fraction < 0.2:
                    await asyncio.sleep(0.05)
                cut = time.monotonic()
                vehicles.call(lambda t: t.cut_link("rover3"))
                result = await handle.wait(10.0)
                detected = time.monotonic() - cut
                held_at = {m: fleet.estimate(m)[0].copy() for m in TEAM if m != "rover3"}
                await asyncio.sleep(1.0)  # six seconds of simulated time
                drift = {m: float(np.hypot(*(fleet.estimate(m)[0] - held_at[m])[:2])) for m in held_at}
                modes = vehicles.call(lambda t: {m: t.autopilots[m].mode for m in TEAM})
                links = {m.module: m.link for m in fleet.telemetry().modules}
                with pytest.raises(CommandRejected, match="rover3"):
                    await fleet.submit(FlyFormation(path=path[::-1], heading_deg=15.0))
        return result, detected, drift, modes, links, events.pending()

    result, detected, drift, modes, links, events = asyncio.run(scenario())
    assert isinstance(result.failure, LinkLost) and result.failure.module == "rover3"
    # not before the link timeout (less the heartbeat period before the cut); how late is the machine's
    # business: the silence the watchdog measured is what the failure reports
    assert detected >= 1.0 - 0.25 and result.failure.detail["silent_s"] >= 1.0
    kinds = [(e.kind, e.module) for e in events]
    assert ("fault_raised", "rover3") in kinds and ("intervention_requested", "rover3") in kinds
    assert kinds.index(("fault_raised", "rover3")) < kinds.index(("segment_failed", "rover3"))
    assert links["rover3"] == "lost" and all(links[m] == "ok" for m in TEAM if m != "rover3")
    # the others hover where the failure found them, still under the adapter's setpoints
    assert max(drift.values()) < 0.3, drift
    assert all(modes[m] == "OFFBOARD" for m in TEAM if m != "rover3"), modes


@pytest.mark.slow
def test_next_to_something_tall_the_mavlink_team_climbs_and_comes_down_gathered(field_map):
    """An undock to 5.5 m (the site's flight altitude next to something tall) climbs gathered, straight up in the
    docking geometry, before the rovers spread; the dock from up there gathers at altitude and comes down
    gathered, as the simulated team and the plan do. (How fast the leg climbs: benchmarks/bench_mavlink_climb.py.)"""
    from fleet.commands import Dock, Undock

    top = 5.5
    commands = [
        Undock(x=3.0, y=1.5, heading_deg=0.0, altitude_m=top),
        FlyFormation(path=np.array([[3.0, 1.5, top], [6.0, 2.5, top + 1.5], [13.0, 5.0, top]]), heading_deg=15.0),
        Dock(x=13.0, y=5.0, heading_deg=15.0),
    ]

    async def scenario():
        with sim_vehicles(start=StartPose(3.0, 1.5, 0.0, 0.0), terrain=field_map) as (_, base):
            async with adapter_for(base, terrain=field_map) as fleet:
                frames = fleet.subscribe_telemetry(maxsize=0)
                results = [await fleet.run(c) for c in commands]
        return results, frames.pending()

    results, frames = asyncio.run(scenario())
    assert all(r.ok for r in results), [r.failure for r in results if not r.ok]

    def spread(frame):  # the rovers' largest horizontal distance from the payload (m)
        p = np.array(frame.module("payload").position_m[:2])
        return max(float(np.hypot(*(np.array(frame.module(r).position_m[:2]) - p))) for r in ROVERS)

    def payload_z(frame):
        return frame.module("payload").position_m[2]

    undock = [f for f in frames if f.t_s <= results[0].ended_s]
    dock = [f for f in frames if f.t_s >= results[1].ended_s]
    low = [f for f in undock + dock if 1.5 < payload_z(f) < top - 1.0]  # between the hover and the flight
    assert low and max(spread(f) for f in low) < 0.8  # gathered: the flight formation spreads 1.26 m
    assert spread(frames_at(undock, results[0].ended_s)) > 1.0  # and spread at the top, to fly


def frames_at(frames, t_s):
    return min(frames, key=lambda f: abs(f.t_s - t_s))
