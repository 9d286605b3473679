"""Flight clearance over tall things, judged on the raw cloud, and what the height profile costs the planner.

For the wall and conifer scenes: the worst margin between every air point of HARP's route (and points
between them) and the highest return within the formation's reach, over the raw scan and over the scene
itself; the same for heights over the ground model alone (what the planner flew before). Then 20 seeds of
the conifer mission flown by the simulated team against the scene, counting collisions. Then the plan time
on a 1000 x 1000 map with tall blobs, the climbs priced, against the same plan with the climbs term off (in
this process; the height computation itself is in both: compare against an older checkout for that).

    .venv/bin/python benchmarks/bench_flight_clearance.py
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from plan_big_map import big_map  # this folder is on the path of a script run from it

from fleet.commands import commands_from_route
from fleet.sim.team import SimTeam, start_pose_for_route
from fleet.sim.world import SimWorld
from planner.flight import air_clearance_m
from planner.plan import Planner, plan
from planner.synthetic import conifer_band, scene_map, wall_field, world_points


def clearances() -> None:
    for make in (wall_field, conifer_band):
        scene = make()
        terrain = scene_map(scene)
        result = plan(terrain, scene.goal, scene.starts)
        reach = result.planner.model.flight_reach_m
        world = world_points(scene)
        route = result.routes[0]
        ground_only = plan(dataclasses.replace(terrain, surface=np.zeros((0, 0))), scene.goal, scene.starts).routes[0]
        print(
            f"{scene.name:7s} worst margin: raw scan {air_clearance_m(route, scene.points, reach):5.2f} m, "
            f"scene {air_clearance_m(route, world, reach):5.2f} m; "
            f"ground-only heights: scene {air_clearance_m(ground_only, world, reach):5.2f} m"
        )


def forest_missions(seeds: int) -> None:
    """Each seed: a new scan of the conifer band, its map and plan, flown by a simulated team in the scene."""
    hits = 0
    for seed in range(seeds):
        scene = conifer_band(seed)
        terrain = scene_map(scene)
        (route,) = plan(terrain, scene.goal, scene.starts).routes
        team = SimTeam(
            terrain=terrain, start=start_pose_for_route(route), world=SimWorld(world_points(scene)), seed=seed
        )
        for command in commands_from_route(route):
            if not team.execute(command).ok:
                break
        hits += len(team.lost)
    print(f"forest missions: {seeds} seeds, {hits} collision(s)")


def plan_time() -> None:
    terrain = big_map()
    goal = (95.0, 50.0)
    medians = {}
    for label, overrides in (("level (baseline)", {"terms": {"climbs": False}}), ("height profile", None)):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            Planner(terrain, goal, overrides=overrides)
            times.append(time.perf_counter() - t0)
        medians[label] = float(np.median(times))
        print(f"1000 x 1000 plan, {label:16s}: median {medians[label]:.2f} s")
    print(f"  ratio against the baseline: {medians['height profile'] / medians['level (baseline)']:.2f}x")


def main() -> None:
    clearances()
    forest_missions(20)
    plan_time()


if __name__ == "__main__":
    main()
