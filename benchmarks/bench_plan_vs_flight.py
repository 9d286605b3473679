"""Benchmark: does the simulated team spend what the plan says? Executed over planned energy, by phase.

Plans the synthetic field course (ground, undock, formation flight, dock, ground) once, then flies it on the
simulated team for every seed (RTK noise, gusts, touchdown dispersion, docking retries as they come) and
prints executed over planned energy for the team and the payload: per seed, and per phase (ground, undock,
flight, dock) as mean, min and max over the seeds. The baseline, flown in the same process, is the same
mission on the ideal team (``SimParams.ideal``: no noise, wind, slip or touchdown slide; docks capture at
once): what is left there is the model's own error, not the weather's or the dice's. Then the duration of
each undock and dock phase on that team against the plan's timing of it.

Targets: mean within 2 % for team and payload, each phase within 10 %. Each seed within 15 % holds against
the plan priced at the docking attempts the seed flew: the plan's own price holds the expected 0.25 retries,
and one retry costs about a fifth of this short mission's payload energy, so no expected price can also be
within 15 % of a seed that retried.

    .venv/bin/python benchmarks/bench_plan_vs_flight.py [--seeds 20] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
from collections import defaultdict

import numpy as np

from fleet.commands import Dock, commands_from_route
from fleet.sim import SimParams, SimTeam, start_pose_for_route
from planner import manoeuvres
from planner.energy import EnergyParams
from planner.manoeuvres import FlightParams
from planner.plan import plan
from planner.synthetic import field_course, scene_map
from storage.metrics import PHASES

E, F = EnergyParams(), FlightParams()


def fly(route, commands, terrain, seed: int, params: SimParams) -> list[dict]:
    """One mission: per command, its phase, attempts, and executed and planned energy (Wh)."""
    team = SimTeam(seed=seed, start=start_pose_for_route(route), terrain=terrain, params=params)
    rows = []
    for command in commands:
        result = team.execute(command)
        if not result.ok:
            raise SystemExit(f"seed {seed}: {command.kind} failed: {result.failure}")
        part = (
            route.segments[command.segment_index]
            if command.segment_index is not None
            else route.transitions[command.transition_index]
        )
        attempts = len(result.data.get("attempts", [])) if command.kind == "dock" else 1
        team_at, payload_at = (
            part.energy_at_attempts(attempts)
            if command.kind == "dock"
            else (part.team_energy_wh, part.payload_energy_wh)
        )
        rows.append(
            {
                "phase": PHASES[command.kind],
                "attempts": attempts,
                "team": (sum(result.energy_wh.values()), part.team_energy_wh),
                "payload": (result.energy_wh["payload"], part.payload_energy_wh),
                "team_at_attempts": (sum(result.energy_wh.values()), team_at),
                "payload_at_attempts": (result.energy_wh["payload"], payload_at),
            }
        )
    return rows


def phase_times(route, commands, terrain) -> list[tuple[str, str, float, float]]:
    """``(command, phase, flown s, planned s)`` of the undock and dock on the ideal team (the plan's dock
    phases without its expected retries, which the ideal team never flies)."""
    team = SimTeam(seed=1, start=start_pose_for_route(route), terrain=terrain, params=SimParams.ideal())
    planned = {"undock": manoeuvres.undock_timeline(E, F), "dock": manoeuvres.dock_timeline(E, F)}
    marks: list[tuple[str, float]] = []

    def spy(phase: str, fraction: float) -> None:
        if not marks or marks[-1][0] != phase:
            marks.append((phase, team.t))

    team.on_phase = spy
    out = []
    for command in commands:
        marks.clear()
        team.execute(command)
        marks.append(("end", team.t))
        if command.kind in planned:
            flown = {a[0]: b[1] - a[1] for a, b in itertools.pairwise(marks)}
            out += [
                (command.kind, p.name, flown[p.name], p.duration_s) for p in planned[command.kind] if p.name in flown
            ]
    return out


def ratios(rows: list[dict]) -> dict[str, float]:
    """Executed over planned, team and payload; ``*_at_attempts``: over the plan priced at the docking
    attempts flown (a seed whose dock retried is set against the price of that retry)."""
    whos = ("team", "payload", "team_at_attempts", "payload_at_attempts")
    return {who: sum(r[who][0] for r in rows) / sum(r[who][1] for r in rows) for who in whos}


def summary(values: list[float]) -> dict[str, float]:
    return {"mean": float(np.mean(values)), "min": float(np.min(values)), "max": float(np.max(values))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    scene = field_course()
    terrain = scene_map(scene)
    route = plan(terrain, scene.goal, [scene.starts[0]]).routes[0]
    # three attempts per dock, as the executor's default retry budget gives
    commands = [
        dataclasses.replace(c, max_attempts=3) if isinstance(c, Dock) else c for c in commands_from_route(route)
    ]
    baseline = fly(route, commands, terrain, 1, SimParams.ideal())
    runs = {seed: fly(route, commands, terrain, seed, SimParams()) for seed in range(1, args.seeds + 1)}

    timing = phase_times(route, commands, terrain)
    per_seed = {seed: ratios(rows) for seed, rows in runs.items()}
    phases: dict[str, dict[str, list[float]]] = defaultdict(lambda: {"team": [], "payload": []})
    for rows in runs.values():
        for phase in PHASES.values():
            chosen = [r for r in rows if r["phase"] == phase]
            for who in ("team", "payload"):
                phases[phase][who].append(sum(r[who][0] for r in chosen) / sum(r[who][1] for r in chosen))
    retries = sum(r["attempts"] - 1 for rows in runs.values() for r in rows if r["phase"] == "dock")
    team = np.array([v["team"] for v in per_seed.values()])
    payload = np.array([v["payload"] for v in per_seed.values()])
    team_at = np.array([v["team_at_attempts"] for v in per_seed.values()])
    payload_at = np.array([v["payload_at_attempts"] for v in per_seed.values()])
    report = {
        "seeds": args.seeds,
        "planned_team_wh": route.team_energy_wh,
        "planned_payload_wh": route.payload_energy_wh,
        "mean_team_ratio": float(team.mean()),
        "mean_payload_ratio": float(payload.mean()),
        "seed_team_ratio_range": [float(team.min()), float(team.max())],
        "seed_payload_ratio_range": [float(payload.min()), float(payload.max())],
        "seed_team_ratio_at_attempts_range": [float(team_at.min()), float(team_at.max())],
        "seed_payload_ratio_at_attempts_range": [float(payload_at.min()), float(payload_at.max())],
        "docking_retries": retries,
        "by_phase": {phase: {who: summary(v) for who, v in values.items()} for phase, values in phases.items()},
        "baseline_windless": ratios(baseline),
        "ideal_phase_seconds": [{"command": c, "phase": p, "flown_s": f, "planned_s": t} for c, p, f, t in timing],
        "per_seed": per_seed,
    }
    if args.json:
        print(json.dumps(report, indent=1))
        return
    print(f"field course, planned {route.team_energy_wh:.2f} Wh team, {route.payload_energy_wh:.2f} Wh payload")
    print(f"{args.seeds} seeds, {retries} docking retries ({retries / args.seeds:.2f} per dock; plan prices 0.25)")
    print(f"executed / planned, mean: team {team.mean():.3f}, payload {payload.mean():.3f}")
    print(f"  per seed: team {team.min():.3f}..{team.max():.3f}, payload {payload.min():.3f}..{payload.max():.3f}")
    print(f"  per seed, against the plan at the docking attempts flown: team {team_at.min():.3f}..{team_at.max():.3f}, "
          f"payload {payload_at.min():.3f}..{payload_at.max():.3f}")  # fmt: skip
    base = report["baseline_windless"]
    print(f"  baseline, windless and noise-free, docks at once (the plan prices 0.25 retries): "
          f"team {base['team']:.3f}, payload {base['payload']:.3f}")  # fmt: skip
    print("phase durations on the ideal team, flown / planned (s):")
    for command, phase, flown, planned in timing:
        print(f"  {command:6s} {phase:18s} {flown:6.2f} / {planned:6.2f}")
    print("by phase (mean, min..max over seeds):")
    for phase, values in phases.items():
        cells = [f"{who} {np.mean(v):.3f} ({np.min(v):.3f}..{np.max(v):.3f})" for who, v in values.items()]
        print(f"  {phase:7s} " + "   ".join(cells))


if __name__ == "__main__":
    main()
