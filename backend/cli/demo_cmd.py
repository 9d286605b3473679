"""``harp demo``: the paper's end-to-end field mission on the simulated team, no browser needed."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from backend.cli.common import app, fail, print_json


@app.command("demo")
def demo_command(
    data_dir: Annotated[Path, typer.Option(help="Data folder (database, maps, logs).")] = Path("data"),
    speed: Annotated[float, typer.Option(help="Times faster than real time; 0 = as fast as possible.")] = 0.0,
    seed: Annotated[int, typer.Option(help="Seed of the simulated team (noise, gusts, touchdown).")] = 7,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as one JSON object.")] = False,
    full: Annotated[
        bool, typer.Option("--full", help="The whole field loop: the scout surveys first; plan on its scan's map.")
    ] = False,
) -> None:
    """Map, plan and fly the field course: ground, undock, formation flight, dock, ground; print a summary
    (state, segments, transitions, docking attempts, autonomy ratio, energy) and where the logs are. With
    --full, the scout first flies its survey of the course and the team plans on the map its scan became."""
    import asyncio

    from backend.demo import run_demo
    from backend.settings import Settings

    if not (math.isfinite(speed) and speed >= 0):
        fail(f"--speed must be 0 (as fast as possible) or a positive factor, got {speed}")
    settings = Settings(data_dir=data_dir, demo_map=False)
    summary = asyncio.run(run_demo(settings, speed=speed or math.inf, seed=seed, full=full))
    if as_json:
        print_json(summary)
        if summary["state"] != "completed":
            raise typer.Exit(1)
        return
    survey = summary.get("survey")
    if survey is not None:
        quality = survey["map_quality"] or {}
        typer.echo(
            f"survey {survey['mission_id']}: {survey['state']} in {survey['mission_time_s']} s, {survey['lines']} "
            f"line(s), scout {survey['scout_energy_wh'] or 0:.2f} Wh (planned {survey['planned_scout_energy_wh']:.2f});"
            f" map {survey['map_id']}: coverage {quality.get('coverage', 0):.1%}"
        )
        if survey["map_id"] is None:
            typer.echo(f"harp: the survey made no map: {(survey['failure'] or {}).get('message', survey['state'])}",
                       err=True)  # fmt: skip
            raise typer.Exit(1)
    typer.echo(f"mission {summary['mission_id']}: {summary['state']} in {summary['mission_time_s']} s of mission time")
    for s in summary["segments"]:
        typer.echo(f"  {s['index']}: {s['kind']:<16} {s['state']:<10} {s['duration_s']:>7.1f} s")
    errors = ", ".join(
        f"{a['touchdown_error_m']:.3f} m{'' if a['success'] else ' (failed)'}" for a in summary["docking_attempts"]
    )
    typer.echo(f"  docking touchdown errors: {errors or 'none'}")
    typer.echo(
        f"  autonomy ratio {summary['autonomy_ratio']:.2%}; energy: team {summary['team_energy_wh']:.2f} Wh "
        f"(planned {summary['planned_team_energy_wh']:.2f}), payload {summary['payload_energy_wh']:.2f} Wh "
        f"(planned {summary['planned_payload_energy_wh']:.2f})"
    )
    for fmt, path in summary["logs"].items():
        typer.echo(f"  log ({fmt}): {path}")
