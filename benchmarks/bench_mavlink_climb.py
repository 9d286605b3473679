"""How fast the MAVLink team's formation leg climbs and descends, against the rates the plan prices it at.

The tall-site scenario of ``tests/test_mavlink_field_mission.py`` over the simulated MAVLink vehicles (real
pymavlink messages on loopback UDP): a gathered undock to 5.5 m, a leg that climbs 1.5 m over 3.2 m and comes
down again, a gathered dock. Prints the payload's fastest climb and descent over the leg and their ratios to
``climb_rate_m_s`` and ``descent_rate_m_s`` (1 and 0.5 m/s): at most about 1 with the autopilot's overshoot.

    .venv/bin/python benchmarks/bench_mavlink_climb.py
"""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' MAVLink fixtures, from the checkout

from fleet.commands import Dock, FlyFormation, Undock
from fleet.sim.team import StartPose
from planner.energy import EnergyParams
from planner.synthetic import field_course, scene_map
from tests.mavlink_fixtures import adapter_for, sim_vehicles

TOP = 5.5


async def fly(terrain) -> tuple[list, list]:
    commands = [
        Undock(x=3.0, y=1.5, heading_deg=0.0, altitude_m=TOP),
        FlyFormation(path=np.array([[3.0, 1.5, TOP], [6.0, 2.5, TOP + 1.5], [13.0, 5.0, TOP]]), heading_deg=15.0),
        Dock(x=13.0, y=5.0, heading_deg=15.0),
    ]
    with sim_vehicles(start=StartPose(3.0, 1.5, 0.0, 0.0), terrain=terrain) as (_, base):
        async with adapter_for(base, terrain=terrain) as fleet:
            frames = fleet.subscribe_telemetry(maxsize=0)
            results = [await fleet.run(c) for c in commands]
    return results, frames.pending()


def main() -> None:
    results, frames = asyncio.run(fly(scene_map(field_course())))
    if not all(r.ok for r in results):
        raise SystemExit(f"the scenario failed: {[r.failure for r in results if not r.ok]}")
    leg = [f for f in frames if results[0].ended_s <= f.t_s <= results[1].ended_s]
    vz = np.array([f.module("payload").velocity_mps[2] for f in leg])
    e = EnergyParams()
    print(f"formation leg: fastest climb {vz.max():.2f} m/s ({vz.max() / e.climb_rate_m_s:.2f} x the climb rate), "
          f"fastest descent {-vz.min():.2f} m/s ({-vz.min() / e.descent_rate_m_s:.2f} x the descent rate)")  # fmt: skip


if __name__ == "__main__":
    main()
