"""``harp export``: plans and maps for field tools; ``harp survey``: the scout's lawn-mower survey as a .plan."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from backend.cli.common import app, fail, print_json
from planner.errors import InputError


def _write(files: list[Any], output: Path, *, folder: bool) -> list[str]:
    from storage.log_exports import write_chunks

    written = []
    try:
        if folder:
            output.mkdir(parents=True, exist_ok=True)
        for f in files:
            target = output / f.filename if folder else output
            target.parent.mkdir(parents=True, exist_ok=True)
            write_chunks([f.content], target)  # atomic: a full disk leaves no half file
            written.append(str(target))
    except OSError as exc:
        fail(f"cannot write {output}: {exc.strerror or exc}")
    return written


def _stored_plan(plan_id: int, data_dir: Path | None, fmt: str, **options: Any) -> list[Any]:
    from backend.services.field_files import stored_plan_export
    from backend.services.files import ContentStore
    from backend.settings import Settings
    from storage.db import make_engine, session_factory

    settings = Settings(**({"data_dir": data_dir} if data_dir is not None else {}))
    engine = make_engine(settings.resolved_database_url)
    try:
        with session_factory(engine)() as session:
            return stored_plan_export(session, ContentStore(settings.data_dir), plan_id, fmt, **options)
    finally:
        engine.dispose()


def _file_plan(path: Path, fmt: str, **options: Any) -> list[Any]:
    from backend.services import field_files as service
    from planner.geo import GeoOrigin
    from planner.terrain import TerrainMap

    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        fail(f"cannot read plan JSON {path}: {exc}")
    terrain = TerrainMap.load(options["map_path"]) if options["map_path"] is not None else None
    origin = (
        GeoOrigin.parse(options["geo_origin"])
        if options["geo_origin"]
        else service.geo_origin_from_json(data) or (terrain.geo_origin if terrain is not None else None)
    )
    if fmt == "geotiff":
        if terrain is None:
            fail("--format geotiff needs the plan's terrain map: --map MAP.npz")
        import numpy as np

        ctg = dict(np.load(options["cost_to_go"])) if options["cost_to_go"] is not None else None
        return [service.geotiff_file(terrain, cost_to_go=ctg, layers=options["layers"], name=path.stem)]
    if origin is None:
        fail("the plan's geo origin is unknown: give --geo-origin LAT,LON[,ALT] or --map MAP.npz with one")
    routes = service.routes_from_json(data)
    if fmt == "geojson":
        return [service.geojson_file(routes, origin, name=path.stem)]
    return service.mission_files(
        routes, fmt, origin, route_index=options["route_index"], modules=options["modules"], terrain=terrain
    )  # type: ignore[arg-type]


@app.command("export")
def export_command(
    plan_file: Annotated[
        Path | None, typer.Argument(metavar="[PLAN_JSON]", help="A plan JSON (harp plan --json) or one route.")
    ] = None,
    output: Annotated[
        Path, typer.Option("-o", "--output", help="File to write (geojson, geotiff) or folder (qgc, wpl).")
    ] = Path("export"),
    fmt: Annotated[str, typer.Option("--format", "-f", help="qgc, wpl, geojson or geotiff.")] = "qgc",
    plan_id: Annotated[int | None, typer.Option(help="Export a stored plan instead of a file.")] = None,
    data_dir: Annotated[
        Path | None, typer.Option(help="Data folder of the stored plan (default HARP_DATA_DIR).")
    ] = None,
    route_index: Annotated[int, typer.Option("--route", help="Which route of the plan (qgc, wpl).")] = 0,
    module: Annotated[list[str] | None, typer.Option(help="Only these modules' legs (qgc, wpl); repeatable.")] = None,
    map_path: Annotated[Path | None, typer.Option("--map", help="The plan's terrain map (.npz).")] = None,
    cost_to_go: Annotated[
        Path | None, typer.Option(help="The plan's cost-to-go (.npz with cost_to_go_ground/_air), for geotiff.")
    ] = None,
    geo_origin: Annotated[str | None, typer.Option(help="LAT,LON[,ALT] of the map frame's origin.")] = None,
    layers: Annotated[str | None, typer.Option(help="Comma-separated GeoTIFF layers (default: all).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print what was written as JSON.")] = False,
) -> None:
    """Write a plan for field tools: QGroundControl .plan and QGC WPL .waypoints of every module's aerial legs,
    GeoJSON of the routes, GeoTIFF of the terrain and cost-to-go layers in the map's CRS."""
    from backend.errors import DomainError
    from backend.services.field_files import FORMATS, check_modules

    if fmt not in FORMATS:
        fail(f"unknown --format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if (plan_file is None) == (plan_id is None):
        fail("give a PLAN_JSON file or --plan-id, exactly one")
    chosen_layers = [n.strip() for n in layers.split(",") if n.strip()] if layers else None
    try:
        modules = check_modules(module)
        if plan_id is not None:
            files = _stored_plan(plan_id, data_dir, fmt, route_index=route_index, modules=modules, layers=chosen_layers)
        else:
            assert plan_file is not None
            files = _file_plan(
                plan_file,
                fmt,
                route_index=route_index,
                modules=modules,
                map_path=map_path,
                cost_to_go=cost_to_go,
                geo_origin=geo_origin,
                layers=chosen_layers,
            )
    except (DomainError, InputError, ValueError) as exc:
        fail(str(getattr(exc, "message", exc)))
    written = _write(files, output, folder=fmt in ("qgc", "wpl"))
    if as_json:
        print_json({"format": fmt, "files": written})
    else:
        typer.echo("\n".join(written))


@app.command("survey")
def survey_command(
    polygon: Annotated[str, typer.Argument(help="Area of interest: X,Y;X,Y;X,Y... in the map frame (m).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="The .plan to write.")] = Path("scout_survey.plan"),
    geo_origin: Annotated[str | None, typer.Option(help="LAT,LON[,ALT] of the map frame's origin.")] = None,
    map_path: Annotated[
        Path | None, typer.Option("--map", help="A terrain map (.npz) carrying the geo origin.")
    ] = None,
    overlap: Annotated[float, typer.Option(help="Share of the swath adjacent lines share, in [0, 1).")] = 0.3,
    altitude: Annotated[float | None, typer.Option(help="Altitude above ground (m); or --spacing.")] = None,
    spacing: Annotated[float | None, typer.Option(help="Line spacing (m); the altitude follows.")] = None,
    angle: Annotated[float | None, typer.Option(help="Line direction (deg from east; default: longest edge).")] = None,
    speed: Annotated[float, typer.Option(help="Survey speed (m/s).")] = 2.0,
    home: Annotated[
        str | None, typer.Option(help="Takeoff point X,Y[,Z] (m); default: the first line's start.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the pattern's figures as JSON.")] = False,
    fly_sim: Annotated[
        Path | None,
        typer.Option(
            "--fly-sim",
            help="Also fly it on the simulated scout over --map (its world) and write the LiDAR's scan here "
            "(.ply .pcd .xyz); `harp map` makes it a terrain map.",
        ),
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the simulated scout (--fly-sim).")] = 0,
    raise_altitude: Annotated[
        bool,
        typer.Option(
            "--raise-altitude",
            help="With --map: when the altitude is too low for what stands under the lines (the map's surface, "
            "clear by the flight clearance), fly the same lines higher instead of refusing.",
        ),
    ] = False,
) -> None:
    """The scout's lawn-mower survey over a polygon, altitude and line spacing from the LiDAR swath overlap
    (Livox Mid-360), as a QGroundControl .plan; with --map, checked against the map and the scout's battery
    as a survey mission is (its battery, and its altitude against what stands under the lines), and with
    --fly-sim flown on the simulated scout."""
    import numpy as np

    from backend.errors import DomainError
    from backend.services.field_files import survey_file
    from backend.services.surveys import survey_request
    from planner.geo import GeoOrigin
    from planner.platforms import default_platform_params
    from planner.terrain import TerrainMap

    try:
        vertices = np.array([[float(v) for v in p.split(",")] for p in polygon.split(";") if p.strip()])
        home_m = tuple(float(v) for v in home.split(",")) if home else None
        if home_m is not None and len(home_m) == 2:
            home_m = (*home_m, 0.0)
        origin = GeoOrigin.parse(geo_origin) if geo_origin else None
        terrain = TerrainMap.load(map_path) if map_path is not None else None
        if fly_sim is not None and terrain is None:
            fail("--fly-sim needs --map MAP.npz: the simulated scout scans that map's ground")
        checked = None
        if terrain is not None:  # the checks a survey mission gets: crossing edges, off the map, the battery
            request = {"polygon": vertices.tolist(), "overlap": overlap, "altitude_m": altitude,
                       "line_spacing_m": spacing, "angle_deg": angle, "speed_mps": speed,
                       "home": list(home_m[:2]) if home_m else None, "raise_altitude": raise_altitude}  # fmt: skip
            checked = survey_request(terrain, request, default_platform_params("harp").energy)
        if origin is None and terrain is not None:
            origin = terrain.geo_origin
        if origin is None:
            fail("the survey needs a geo origin: --geo-origin LAT,LON[,ALT] or --map MAP.npz with one")
        export, figures = survey_file(
            vertices,
            origin,
            overlap=overlap,
            altitude_m=altitude,
            line_spacing_m=spacing,
            angle_deg=angle,
            home_m=home_m,  # type: ignore[arg-type]
            speed_mps=speed,
            fly_at_m=None if checked is None else checked["altitude_m"],
        )
        if checked is not None and "altitude_raised_from_m" in checked:
            figures["altitude_raised_from_m"] = checked["altitude_raised_from_m"]
    except (DomainError, InputError, ValueError) as exc:
        fail(str(getattr(exc, "message", exc)))
    _write([export], output, folder=False)
    if fly_sim is not None:
        assert terrain is not None and checked is not None
        figures |= _fly(terrain, checked, fly_sim, seed)
    if as_json:
        print_json({**figures, "output": str(output)})
    else:
        typer.echo(
            f"{output}: {figures['lines']} line(s) at {figures['altitude_m']} m, "
            f"spacing {figures['line_spacing_m']} m, swath {figures['swath_m']} m "
            f"({100 * figures['overlap']:.0f}% overlap), {figures['length_m']} m long"
        )
        if fly_sim is not None:
            typer.echo(
                f"{fly_sim}: {figures['points']:,} points from the simulated scout's {figures['flight_s']:.0f} s "
                f"flight ({figures['scout_energy_wh']:.2f} Wh); next: harp map {fly_sim}"
            )


def _fly(terrain: Any, survey: dict[str, Any], path: Path, seed: int) -> dict[str, Any]:
    """Fly the checked survey on the simulated scout and write its scan; the figures of the flight."""
    from backend.services.surveys import fly_simulated_survey
    from planner.ingest import write_point_cloud

    result, cloud = fly_simulated_survey(terrain, survey, seed=seed)
    if not result.ok:
        fail(f"the simulated scout did not finish the survey: {result.failure}")
    if cloud.shape[0] == 0:
        fail("the simulated scout's LiDAR saw no ground of the map: is the area over observed cells?")
    try:
        write_point_cloud(cloud, path)
    except (InputError, OSError, ValueError) as exc:
        fail(str(exc))
    flight_s = result.ended_s - result.started_s
    return {"cloud": str(path), "points": int(cloud.shape[0]), "flight_s": round(flight_s, 2),
            "scout_energy_wh": round(result.energy_wh.get("scout", 0.0), 4)}  # fmt: skip
