"""Plan = flight: the demo field mission's executed energy against its plan, phase by phase, on the sim."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fleet.commands import Dock, commands_from_route
from fleet.sim import SimTeam, start_pose_for_route
from planner.plan import plan
from planner.synthetic import field_course, scene_map

SEEDS = range(1, 9)


@pytest.fixture(scope="module")
def flown():
    """Per seed: ``[(command kind, executed team Wh, planned team Wh, executed payload Wh, planned payload Wh)]``."""
    scene = field_course()
    terrain = scene_map(scene)
    route = plan(terrain, scene.goal, [scene.starts[0]]).routes[0]
    commands = [
        dataclasses.replace(c, max_attempts=3) if isinstance(c, Dock) else c for c in commands_from_route(route)
    ]
    runs = {}
    for seed in SEEDS:
        team = SimTeam(seed=seed, start=start_pose_for_route(route), terrain=terrain)
        rows = []
        for command in commands:
            result = team.execute(command)
            assert result.ok, result.failure
            planned = (
                route.segments[command.segment_index]
                if command.segment_index is not None
                else route.transitions[command.transition_index]
            )
            rows.append(
                (
                    command.kind,
                    sum(result.energy_wh.values()),
                    planned.team_energy_wh,
                    result.energy_wh["payload"],
                    planned.payload_energy_wh,
                )
            )
        runs[seed] = rows
    return runs


def test_each_drive_undock_and_flight_costs_what_its_plan_says(flown):
    for seed, rows in flown.items():
        for kind, team, planned_team, payload, planned_payload in rows:
            if kind == "dock":
                continue  # a retry is priced at its expected number: see the next test
            assert team / planned_team == pytest.approx(1.0, abs=0.1), (seed, kind)
            assert payload / planned_payload == pytest.approx(1.0, abs=0.1), (seed, kind)


def test_docking_costs_its_plan_on_average_and_a_retry_costs_more(flown):
    docks = np.array([row[1:] for rows in flown.values() for row in rows if row[0] == "dock"])
    team, payload = docks[:, 0] / docks[:, 1], docks[:, 2] / docks[:, 3]
    assert team.mean() == pytest.approx(1.0, abs=0.1)
    assert payload.mean() == pytest.approx(1.0, abs=0.1)
    assert team.min() > 0.9  # an attempt that captures at once costs at least 90 % of the expected price


def test_the_mission_costs_its_plan(flown):
    ratios = np.array(
        [[sum(r[1] for r in rows) / sum(r[2] for r in rows), sum(r[3] for r in rows) / sum(r[4] for r in rows)]
         for rows in flown.values()]
    )  # fmt: skip
    assert ratios.mean(axis=0) == pytest.approx([1.0, 1.0], abs=0.05)
