"""Survey-built maps against the map surveyed: does the team route the same on the map the scout's scan
became as on the synthetic field course's own map, over many seeds of the scout's noise?

For each seed: the simulated scout flies the field course's survey (the same request ``harp demo --full``
makes), its scan is simulated over the course's map and kept cloud and rasterized as the server does
(``backend.services.surveys``), then the harp plan from the course's start to its goal is made on both maps.
Printed per seed: the same modes in order or not, each transition's distance to its counterpart (m), the
route energy ratio, the scout's energy against its planned price, and the time of each step. The target of
issue 15: same modes, transitions within 1 m.

Run: ``.venv/bin/python benchmarks/bench_survey.py [--seeds 12]``. Not a test.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from backend.demo import FIELD_SURVEY  # noqa: E402
from backend.services.plans import compute_plan  # noqa: E402
from backend.services.surveys import simulated_scan, survey_request  # noqa: E402
from fleet.commands import FlySurvey  # noqa: E402
from fleet.sim.physics import SCOUT_PARKED_M, StartPose  # noqa: E402
from fleet.sim.team import SimTeam  # noqa: E402
from planner.platforms import default_platform_params  # noqa: E402
from planner.rasterize import build_terrain_map  # noqa: E402
from planner.synthetic import field_course, scene_map  # noqa: E402
from planner.terrain import TerrainParams  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=12)
    args = parser.parse_args()
    scene = field_course()
    world = scene_map(scene)
    params = TerrainParams(
        **{k: v for k, v in world.metadata["params"].items() if k in TerrainParams.__dataclass_fields__}
    )
    start, goal = list(scene.starts[0]), list(scene.goal)
    survey = survey_request(world, {**FIELD_SURVEY, "home": start}, default_platform_params("harp").energy)
    reference = compute_plan(world, goal, [start], "harp", {}).routes[0]
    print(f"reference route: {[s.mode for s in reference.segments]}, {reference.team_energy_wh:.3f} Wh; survey: "
          f"{survey['lines']} line(s) at {survey['altitude_m']} m, priced {survey['energy_wh']:.3f} Wh")  # fmt: skip
    within, same, offsets = 0, 0, []
    for seed in range(args.seeds):
        t0 = time.perf_counter()
        x, y = survey["home"]
        team = SimTeam(seed=seed, start=StartPose(x + SCOUT_PARKED_M, y, world.ground_height_m(x, y, 0.0)),
                       terrain=world)  # fmt: skip
        flown = team.execute(FlySurvey.from_dict(survey["command"]))
        t1 = time.perf_counter()
        cloud = simulated_scan(world, scene.points, flown.data["scan"], seed=seed)
        made = build_terrain_map(cloud, params)
        t2 = time.perf_counter()
        route = compute_plan(made, goal, [start], "harp", {}).routes[0]
        t3 = time.perf_counter()
        modes = [s.mode for s in route.segments] == [s.mode for s in reference.segments]
        gaps = [
            float(np.hypot(a.x - b.x, a.y - b.y))
            for a, b in zip(route.transitions, reference.transitions, strict=False)
        ]
        ok = modes and len(route.transitions) == len(reference.transitions) and max(gaps, default=0.0) <= 1.0
        same += modes
        within += ok
        offsets += gaps
        energy, scout = route.team_energy_wh / reference.team_energy_wh, flown.energy_wh["scout"]
        print(f"seed {seed:2d}: modes {'same' if modes else 'DIFFER'}, transitions off by "
              f"{', '.join(f'{g:.2f}' for g in gaps)} m, route energy x{energy:.4f}, scout {scout:.3f} Wh "
              f"(x{scout / survey['energy_wh']:.3f} of its price); flight {t1 - t0:.2f} s, scan+map {t2 - t1:.2f} s, "
              f"plan {t3 - t2:.2f} s")  # fmt: skip
    print(f"{same} of {args.seeds} seeds route in the same modes; {within} of {args.seeds} with every transition "
          f"within 1 m; median offset {np.median(offsets):.2f} m, worst {max(offsets):.2f} m")  # fmt: skip


if __name__ == "__main__":
    main()
