"""Benchmark: the paper's field-course mission on the simulated team at full fidelity.

The mission is the paper's end-to-end field demonstration (26.12 m: 1.31 m assembled driving, undock at
(1.31, 0.048), 22.7 m of formation flight around the obstacle region, dock at (10.79, 4.74), 2.11 m of
driving): RTK noise, gusts, touchdown dispersion, energy accounting, watchdogs and 10 Hz telemetry with
geo positions, run through the asyncio adapter at unlimited speed exactly as the mission executor drives it.

``--route planned`` runs instead the planner's own route on the synthetic field course (about 17 m, two
transitions), with its terrain map.

Prints simulated seconds per wall second (goal: at least 50x real time) and the ratio of the full
simulation's cost per step to a baseline measured in the same run: the bare integrator loop (the compiled
sense and flight kernels alone, same number of steps, no controllers, events or telemetry).

    .venv/bin/python benchmarks/bench_fleet_sim.py [--route paper|planned] [--repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import math
import time

import numpy as np

from fleet.commands import DriveAssembled, commands_from_route
from fleet.sim import SimParams, StartPose, start_pose_for_route
from fleet.sim.adapter import SimFleetAdapter
from fleet.sim.kernels import flight_step, sense_step
from fleet.sim.physics import TeamPhysics
from planner.route import Route, Segment, Transition
from planner.synthetic import DEMO_GEO_ORIGIN
from planner.terrain import TerrainMap


def polyline(points: list[tuple[float, float]], z: float, spacing: float = 0.1) -> np.ndarray:
    out = [np.array(points[0])]
    for a, b in itertools.pairwise(points):
        a, b = np.array(a), np.array(b)
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        out.extend(a + (b - a) * k / n for k in range(1, n + 1))
    xy = np.array(out)
    return np.column_stack([xy, np.full(len(xy), z)])


def field_course_route() -> Route:
    """The paper's field mission: 3.42 m on the ground, 22.7 m in the air, transitions where it reports them."""
    undock, dock = (1.31, 0.048), (10.79, 4.74)
    heading = math.radians(25.0)
    end = (dock[0] + 2.11 * math.cos(heading), dock[1] + 2.11 * math.sin(heading))
    ground1 = polyline([(0.0, 0.0), undock], 0.0)
    air = polyline([undock, (3.5, 7.0), (14.4, 7.5), dock], 1.5)
    ground2 = polyline([dock, end], 0.0)

    def seg(mode: str, p: np.ndarray) -> Segment:
        return Segment(mode, p, float(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1).sum()), 0.0, 0.0)

    segments = [seg("ground", ground1), seg("air", air), seg("ground", ground2)]
    first_heading = math.degrees(math.atan2(undock[1], undock[0]))
    return Route(
        start=(0.0, 0.0),
        feasible=True,
        segments=segments,
        transitions=[
            Transition("undock", undock[0], undock[1], first_heading),
            Transition("dock", dock[0], dock[1], math.degrees(heading)),
        ],
        ground_length_m=segments[0].length_m + segments[2].length_m,
        air_length_m=segments[1].length_m,
    )


def planned_field_course_route() -> tuple[Route, TerrainMap]:
    """The planner's route on the synthetic field course, and the map it was planned on."""
    from planner.plan import plan
    from planner.synthetic import field_course, scene_map

    scene = field_course()
    terrain = scene_map(scene)
    return plan(terrain, scene.goal, scene.starts).routes[0], terrain


async def run_mission(
    route: Route, seed: int, terrain: TerrainMap | None = None
) -> tuple[float, int, list[str], dict[str, float], float]:
    fleet = SimFleetAdapter(seed=seed, start=start_pose_for_route(route), terrain=terrain, geo_origin=DEMO_GEO_ORIGIN)
    async with fleet:
        telemetry = fleet.subscribe_telemetry(maxsize=0)
        events = fleet.subscribe_events()
        t0 = time.perf_counter()
        outcomes = []
        for command in commands_from_route(route):
            result = await fleet.run(command)
            outcomes.append(f"{result.kind}:{'ok' if result.ok else result.failure.code}")
        wall = time.perf_counter() - t0
        frames = telemetry.pending()
        events.pending()
        return wall, fleet.team.steps, outcomes, fleet.team.energy_by_module(), float(frames[-1].t_s)


async def paced_drive(speed_factor: float) -> tuple[float, float]:
    """Simulated and wall seconds of one 1.5 m drive at ``speed_factor``: the paced clock's own figure."""
    path = np.column_stack([np.linspace(0.0, 1.5, 12), np.zeros(12), np.zeros(12)])
    async with SimFleetAdapter(seed=5, start=StartPose(0, 0, 0, 0), speed_factor=speed_factor) as fleet:
        t0 = time.perf_counter()
        result = await fleet.run(DriveAssembled(path=path))
        return result.duration_s, time.perf_counter() - t0


def bare_integrator(steps: int) -> float:
    """Wall time of ``steps`` steps of the compiled sense and flight kernels alone (5 hovering modules)."""
    ph = TeamPhysics(SimParams(), start=StartPose(0.0, 0.0, 0.0, 0.0, flying_altitude_m=1.5))
    fp = ph.params.flight
    flying = np.ones(5, dtype=bool)
    normals = np.random.default_rng(0).standard_normal((256, ph._normals.shape[1]))
    args = (ph.bias_decay, ph.bias_kick, ph.white_sigma, 0.02, 0.01, ph.local_decay, ph.local_kick, ph.gust_decay,
            ph.gust_kick)  # fmt: skip
    t0 = time.perf_counter()
    for k in range(steps):
        sense_step(ph.pos, ph.vel, ph.yaw, ph.bias, ph.local, ph.gust, normals[k % 256], *args,
                   ph.est_pos, ph.est_vel, ph.est_yaw)  # fmt: skip
        flight_step(ph.pos, ph.vel, ph.acc, ph.yaw, ph.dist_hat, ph.u, ph.yaw_ref, ph.wind_mean,
                    ph.gust, ph.local, flying, ph.landing, ph.floor, ph.dt, fp.actuator_tau_s,
                    fp.disturbance_tau_s, 0.35, fp.max_accel_xy_mps2, fp.max_accel_z_mps2, fp.yaw_gain, 0.78,
                    ph.touched)  # fmt: skip
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--route", choices=["paper", "planned"], default="paper", help="which field-course mission")
    parser.add_argument("--repeat", type=int, default=3, help="runs of the mission (best is reported)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()

    route, terrain = (field_course_route(), None) if args.route == "paper" else planned_field_course_route()
    asyncio.run(run_mission(route, args.seed, terrain))  # warm-up: numba's cached kernels load, caches fill
    bare_integrator(100)
    runs = [asyncio.run(run_mission(route, args.seed, terrain)) for _ in range(args.repeat)]
    wall, steps, outcomes, energy, sim_s = min(runs, key=lambda r: r[0])
    bare = min(bare_integrator(steps) for _ in range(args.repeat))
    paced_sim_s, paced_wall_s = asyncio.run(paced_drive(25.0))
    figures = {
        "route": args.route,
        "mission_length_m": round(route.ground_length_m + route.air_length_m, 2),
        "ground_m": round(route.ground_length_m, 2),
        "air_m": round(route.air_length_m, 2),
        "transitions": len(route.transitions),
        "commands": outcomes,
        "simulated_s": round(sim_s, 2),
        "steps": steps,
        "wall_s": round(wall, 3),
        "sim_s_per_wall_s": round(sim_s / wall, 1),
        "goal_sim_s_per_wall_s": 50,
        "bare_integrator_wall_s": round(bare, 4),
        "cost_vs_bare_integrator": round(wall / bare, 1),
        "energy_wh": {k: round(v, 3) for k, v in energy.items()},
        "paced_25x": {"simulated_s": round(paced_sim_s, 2), "wall_s": round(paced_wall_s, 3),
                      "achieved_factor": round(paced_sim_s / paced_wall_s, 1)},
    }  # fmt: skip
    if args.json:
        print(json.dumps(figures))
        return
    print(f"field-course mission ({args.route}): {figures['mission_length_m']} m ({figures['ground_m']} m ground, "
          f"{figures['air_m']} m air), {figures['transitions']} transitions")  # fmt: skip
    print(f"commands: {', '.join(outcomes)}")
    print(f"simulated {sim_s:.1f} s in {wall:.3f} s wall ({steps} steps of {1000 * 0.02:.0f} ms)")
    print(f"speed: {sim_s / wall:.0f} simulated seconds per wall second (goal >= 50)")
    print(f"baseline, bare integrator loop, same steps: {bare:.4f} s; full simulation costs {wall / bare:.1f}x it")
    print("energy (Wh): " + ", ".join(f"{k} {v:.2f}" for k, v in energy.items()))
    print(f"paced at 25x: {paced_sim_s:.2f} simulated s in {paced_wall_s:.3f} wall s "
          f"({paced_sim_s / paced_wall_s:.1f}x; at most 25x: the clock never runs ahead)")  # fmt: skip


if __name__ == "__main__":
    main()
