"""``harp plan``: energy-aware route and mobility-mode plan; ``harp compare``: the four platforms side by side.

JSON (``--json``) of ``harp plan``: ``platform``, ``goal``, ``params`` (everything the plan used),
``routes`` (one per start: ``start``, ``feasible``, ``reason``, ``team_energy_wh``, ``payload_energy_wh``,
``ground_length_m``, ``air_length_m``, ``segments``, ``transitions``, ``module_energy_wh``,
``battery_warnings``), ``mean_payload_energy_wh``, ``mean_team_energy_wh`` and ``lattice`` (its size).
``harp compare --json``: ``goal``, ``starts``, ``platforms`` (an object keyed by platform name whose
values are ``harp plan``'s JSON for that platform) and ``report`` (:func:`planner.report.comparison_report`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from backend.cli.common import app, fail, print_json
from planner.errors import InputError

XY = tuple[float, float]


def _point(text: str, option: str) -> XY:
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = (float(p) for p in parts)
    except ValueError:
        fail(f"{option} must be X,Y in metres (map frame), got {text!r}")
    return (x, y)


def _inputs(
    map_path: Path,
    goal: str | None,
    starts: list[str] | None,
    params: Path | None,
    preset: str | None = None,
    fence_path: Path | None = None,
) -> tuple[Any, XY, list[XY], Any, Any]:
    from planner.platforms import load_overrides
    from planner.terrain import TerrainMap

    if goal is None:
        fail("give the goal: --goal X,Y")
    goal_xy = _point(goal, "--goal")
    if not starts:
        fail("give at least one --start X,Y")
    start_xy = [_point(s, "--start") for s in starts]
    try:
        terrain = TerrainMap.load(map_path)
        overrides = load_overrides(params) if params is not None else None
        fence = _load_fence(fence_path, terrain) if fence_path is not None else None
    except InputError as exc:
        fail(str(exc))
    if preset is not None:
        overrides = {**(overrides or {}), "preset": preset}
    return terrain, goal_xy, start_xy, overrides, fence


def _load_fence(path: Path, terrain: Any) -> Any:
    """The GeoJSON fence at ``path`` (:func:`planner.fence.fence_from_geojson`) placed on ``terrain``."""
    import json

    from planner.fence import fence_from_geojson

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read the fence {path}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"the fence {path} is not JSON: {exc}") from None
    try:
        return fence_from_geojson(data, terrain.geo_origin)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


MapArg = Annotated[Path, typer.Argument(metavar="MAP.npz", help="Terrain map written by `harp map`.")]
GoalOpt = Annotated[str | None, typer.Option("--goal", metavar="X,Y", help="Goal position (m, map frame).")]
StartOpt = Annotated[
    list[str] | None,
    typer.Option("--start", metavar="X,Y", help="Start position (m, map frame); repeat for more."),
]
ParamsOpt = Annotated[
    Path | None,
    typer.Option(
        "--params",
        metavar="FILE",
        help='JSON overrides: {"energy": {...}, "lattice": {...}, "flight": {...}, "drive": {...}, '
        '"terms": {...}} and/or per-platform sections {"harp": {...}}.',
    ),
]
PresetOpt = Annotated[
    str | None,
    typer.Option(
        "--preset",
        metavar="default|paper",
        help="Parameter preset: default (the paper's terms and ours, as the team flies), paper (the appendix's "
        "terms only: no carried-payload electronics, turns, leg acceleration or drive stops).",
    ),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the plan as JSON on stdout.")]
FenceOpt = Annotated[
    Path | None,
    typer.Option(
        "--fence",
        metavar="FILE",
        help='GeoJSON geofence: Polygon features with properties {"zone": "keep_in"|"keep_out", "ceiling_m": '
        "metres above ground or null}; WGS84 [lon, lat] on a geo-referenced map, or map-frame metres with "
        '"frame": "map" at the top. The routes never leave the keep-in nor enter a keep-out.',
    ),
]


@app.command("plan")
def plan_command(
    map_path: MapArg,
    goal: GoalOpt = None,
    start: StartOpt = None,
    platform: Annotated[
        str, typer.Option(metavar="harp|monolithic|aerial|ground", help="Platform to plan for.")
    ] = "harp",
    params: ParamsOpt = None,
    preset: PresetOpt = None,
    fence: FenceOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Plan minimum-energy routes and mobility modes from each start to the goal on one cost-to-go. The search
    runs compiled ahead of time once `harp compile` has built it for this source (on a 500 x 500 map it starts
    half a second sooner), else on numba's JIT; the plans are the same."""
    from planner.compiled import compiled_kernels
    from planner.plan import plan

    terrain, goal_xy, starts, overrides, site_fence = _inputs(map_path, goal, start, params, preset, fence)
    try:
        with compiled_kernels():
            result = plan(terrain, goal_xy, starts, platform=platform, overrides=overrides, fence=site_fence)
    except InputError as exc:
        fail(str(exc))
    if as_json:
        print_json(result.to_dict())
        return
    typer.echo(f"{result.platform} plan to goal ({goal_xy[0]:g}, {goal_xy[1]:g}) on {map_path}")
    for route in result.routes:
        typer.echo(_route_text(route))


def _route_text(route: Any) -> str:
    start = f"  start ({route.start[0]:g}, {route.start[1]:g}): "
    if not route.feasible:
        return start + f"infeasible: {route.reason}"
    modes = " -> ".join(s.mode for s in route.segments)
    lines = [
        start + f"team {route.team_energy_wh:.2f} Wh, payload {route.payload_energy_wh:.2f} Wh; "
        f"ground {route.ground_length_m:.2f} m, air {route.air_length_m:.2f} m; {modes}"
    ]
    lines += [f"    {t.kind} at ({t.x:.2f}, {t.y:.2f}), heading {t.heading_deg:.0f} deg" for t in route.transitions]
    lines += [
        f"    battery: {w['module']} {w['energy_wh']:.2f} of {w['budget_wh']:.2f} Wh, "
        f"{w['deficit_wh']:.2f} Wh into its reserve"
        for w in route.battery_warnings
    ]
    return "\n".join(lines)


@app.command("compare")
def compare_command(
    map_path: MapArg,
    goal: GoalOpt = None,
    start: StartOpt = None,
    params: ParamsOpt = None,
    preset: PresetOpt = None,
    report: Annotated[
        bool,
        typer.Option(
            "--report",
            help="Print the paper's comparison: payload energy per start, mean, feasibility and HARP's reductions, "
            "with the paper's figures where the goal and starts are the paper's case 1.",
        ),
    ] = False,
    fence: FenceOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Plan the four platforms (harp, monolithic, aerial, ground) on the same map, goal and starts."""
    from planner.compiled import compiled_kernels
    from planner.plan import compare_platforms
    from planner.report import comparison_report, report_text

    terrain, goal_xy, starts, overrides, site_fence = _inputs(map_path, goal, start, params, preset, fence)
    try:
        with compiled_kernels():
            plans = compare_platforms(terrain, goal_xy, starts, overrides=overrides, fence=site_fence)
    except InputError as exc:
        fail(str(exc))
    summary = comparison_report(plans, goal_xy, starts)
    if as_json:
        print_json(
            {
                "goal": list(goal_xy),
                "starts": [list(s) for s in starts],
                "platforms": {name: p.to_dict() for name, p in plans.items()},
                "report": summary,
            }
        )
        return
    typer.echo(report_text(summary, starts) if report else _compare_table(plans, starts))


@app.command("compile")
def compile_command() -> None:
    """Compile the planner's search ahead of time, so `harp plan` and `harp compare` start without numba. Run
    once after installing or updating (scripts/setup.sh does). The module is kept in planner/__pycache__ under a
    key of the search's source: after an edit, the commands use numba's JIT until it is compiled again. Needs a
    C compiler; exits 1 with the reason if it cannot compile (planning still works, on the JIT)."""
    from planner import compiled

    typer.echo("harp: compiling the search kernels (a few seconds)", err=True)
    try:
        path = compiled.build()
    except compiled.CompileError as exc:
        typer.echo(f"harp: error: {exc}", err=True)
        raise typer.Exit(1) from None
    typer.echo(str(path))


def _compare_table(plans: dict[str, Any], starts: list[XY]) -> str:
    """Payload / team energy (Wh) per platform and start, and the means over the feasible starts."""
    head = ["platform", *(f"start ({x:g}, {y:g})" for x, y in starts), "mean payload Wh", "mean team Wh"]
    rows = [head]
    for name, p in plans.items():
        cells = [
            f"{r.payload_energy_wh:.2f} / {r.team_energy_wh:.2f}" if r.feasible else "infeasible" for r in p.routes
        ]
        mean_p, mean_t = p.mean_energy("payload_energy_wh"), p.mean_energy("team_energy_wh")
        rows.append([name, *cells, _fmt(mean_p), _fmt(mean_t)])
    widths = [max(len(row[k]) for row in rows) for k in range(len(head))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    reasons = {
        f"{name}, start ({r.start[0]:g}, {r.start[1]:g})": r.reason
        for name, p in plans.items()
        for r in p.routes
        if not r.feasible
    }
    lines.append("cells: payload / team energy (Wh)")
    lines += [f"{where}: {reason}" for where, reason in reasons.items()]
    return "\n".join(lines)


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"
