"""A whole plan from the planner, on the synthetic field course, runs on the simulated team to the goal."""

from __future__ import annotations

import asyncio
import math

import pytest

from fleet.commands import Dock, DriveAssembled, FlyFormation, Undock, commands_from_route
from fleet.geometry import MODULES
from fleet.sim import SimFleetAdapter, start_pose_for_route
from planner.plan import plan
from planner.synthetic import field_course, scene_map


@pytest.fixture(scope="module")
def field_plan():
    scene = field_course()
    terrain = scene_map(scene)
    result = plan(terrain, scene.goal, scene.starts)
    route = result.routes[0]
    assert route.feasible, route.reason
    return scene, terrain, route


def test_the_field_course_plan_runs_to_the_goal_in_order(field_plan):
    scene, terrain, route = field_plan
    commands = commands_from_route(route)
    # the paper's field demonstration: drive, undock, fly in formation, dock, drive
    assert [type(c) for c in commands] == [DriveAssembled, Undock, FlyFormation, Dock, DriveAssembled]

    async def mission():
        fleet = SimFleetAdapter(seed=11, start=start_pose_for_route(route), terrain=terrain)
        async with fleet:
            events = fleet.subscribe_events()
            telemetry = fleet.subscribe_telemetry(maxsize=0)
            results = [await fleet.run(c) for c in commands]
            return results, events.pending(), telemetry.pending(), fleet.telemetry(), fleet.team

    results, events, frames, last, team = asyncio.run(asyncio.wait_for(mission(), 120))
    for r in results:
        assert r.ok, r.failure

    # at the goal, assembled and locked
    payload = last.module("payload")
    assert payload.mode == "assembled" and payload.locks == (True,) * 4
    assert math.hypot(team.physics.pose[0] - scene.goal[0], team.physics.pose[1] - scene.goal[1]) < 0.15
    assert last.module("rover1").geo is not None  # the synthetic map carries a geo origin

    # segments and transitions happen in the route's order, each started before it completed
    lifecycle = [(e.kind, e.data.get("segment_index"), e.data.get("transition_index")) for e in events
                 if e.kind in ("segment_started", "segment_completed")]  # fmt: skip
    expected = []
    for c in commands:
        key = (c.segment_index, c.transition_index)
        expected += [("segment_started", *key), ("segment_completed", *key)]
    assert lifecycle == expected
    assert [e.kind for e in events].count("docking_attempt") >= 1
    modes = [f.module("payload").mode for f in frames]
    runs = [m for k, m in enumerate(modes) if k == 0 or m != modes[k - 1]]
    assert runs[0] == "assembled" and runs[-1] == "assembled" and "flying" in runs

    # energy per module is reported and compares with the plan
    used = team.energy_by_module()
    assert set(used) == set(MODULES) and used["scout"] == 0.0
    assert all(used[m] > 0 for m in ("payload", "rover1", "rover2", "rover3", "rover4"))
    executed_team = sum(used.values())
    executed_payload = used["payload"]
    assert route.team_energy_wh <= executed_team <= 3.0 * route.team_energy_wh
    assert route.payload_energy_wh <= executed_payload <= 3.0 * route.payload_energy_wh
    for command, result in zip(commands, results, strict=True):
        if command.segment_index is not None:
            planned = route.segments[command.segment_index].team_energy_wh
            assert 0.9 * planned <= sum(result.energy_wh.values()) <= 1.6 * planned, command.kind
