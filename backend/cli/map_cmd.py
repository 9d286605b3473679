"""``harp map``: a scout point cloud to a 2.5-D terrain map; ``harp demo-cloud``: synthetic scout clouds."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from tqdm import tqdm

from backend.cli.common import app, fail, print_json
from planner.errors import InputError
from planner.terrain import TerrainParams

_T = TerrainParams()
"""The defaults of every option below."""


def _crop(text: str | None) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        fail(f"--crop must be six numbers XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX, got {text!r}")
    if len(values) != 6:
        fail(f"--crop must be six numbers XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX, got {text!r}")
    return values


@app.command("map")
def map_command(
    input_path: Annotated[Path, typer.Argument(metavar="INPUT", help="Point cloud: .pcd .ply .xyz .pts .las .laz")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Terrain map to write (.npz).")],
    resolution: Annotated[
        str,
        typer.Option(
            help="Cell side in metres, or 'auto': the finest cell that holds --target-returns ground returns "
            "(median over the scanned area)."
        ),
    ] = str(_T.resolution_m),
    target_returns: Annotated[
        float, typer.Option(help="Ground returns per cell that --resolution auto aims for.")
    ] = _T.target_returns_per_cell,
    min_returns: Annotated[
        int, typer.Option(help="Fewest ground returns for a cell to count as observed.")
    ] = _T.min_returns,
    smoothing_radius: Annotated[
        float, typer.Option(help="Radius (m) of the neighbour mean that smooths the elevation; 0 for none.")
    ] = _T.smoothing_radius_m,
    max_hole_cells: Annotated[
        int, typer.Option(help="Largest hole in planar ground filled and marked inferred (cells); 0 for none.")
    ] = _T.max_hole_cells,
    max_landing_hole: Annotated[
        float,
        typer.Option(
            help="Largest gap without ground returns (m²) a module may land over, in well-covered gentle ground; "
            "0 lands on measured cells only."
        ),
    ] = _T.max_landing_hole_m2,
    max_ground_gap: Annotated[
        float,
        typer.Option(
            help="Interpolate ground (a TIN) up to this far (m) from ground returns: drive there; land only in a "
            "small gap of well-covered ground."
        ),
    ] = _T.max_ground_gap_m,
    max_step: Annotated[float, typer.Option(help="Abrupt height step (m) the tracks climb.")] = _T.max_step_m,
    max_slope: Annotated[float, typer.Option(help="Steepest drivable slope (deg).")] = _T.max_slope_deg,
    max_roughness: Annotated[
        float, typer.Option(help="Roughest safe landing cell: IQR of z (m).")
    ] = _T.max_landing_roughness_m,
    max_landing_slope: Annotated[
        float, typer.Option(help="Steepest ground (deg) a module lands or docks on.")
    ] = _T.max_landing_slope_deg,
    voxel: Annotated[float | None, typer.Option(help="Voxel down-sampling size (m); off by default.")] = None,
    remove_outliers: Annotated[
        bool,
        typer.Option("--remove-outliers", help="Statistical outlier removal (open3d) before rasterizing."),
    ] = False,
    crop: Annotated[
        str | None, typer.Option(help="Keep points inside XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX (m, map frame).")
    ] = None,
    geo_origin: Annotated[
        str | None,
        typer.Option(help="LAT,LON[,ALT] of the map frame's origin (WGS84); LAS/LAZ with a CRS set their own."),
    ] = None,
    max_cells: Annotated[int, typer.Option(help="Largest grid accepted (cells).")] = _T.max_cells,
    ignore_classes: Annotated[
        bool,
        typer.Option(
            "--ignore-classes",
            help="Treat a classified LAS/LAZ as unclassified (by default ground class 2 alone gives the "
            "elevation and water class 9 is an obstacle).",
        ),
    ] = False,
    ground_filter: Annotated[
        bool,
        typer.Option(
            "--ground-filter/--no-ground-filter",
            help="Without ground classes, pick the ground returns with SMRF first (else canopy lifts the ground).",
        ),
    ] = True,
    smrf_cell: Annotated[float, typer.Option(help="SMRF minimum-surface cell (m).")] = _T.ground_cell_m,
    smrf_slope: Annotated[
        float, typer.Option(help="SMRF slope: rise over run an object may not exceed.")
    ] = _T.ground_slope,
    smrf_window: Annotated[float, typer.Option(help="SMRF widest object to remove (m).")] = _T.ground_window_m,
    smrf_threshold: Annotated[
        float, typer.Option(help="SMRF height band above the ground on flat terrain (m).")
    ] = _T.ground_threshold_m,
    smrf_scalar: Annotated[
        float, typer.Option(help="SMRF widening of that band per unit grade (m per m/m).")
    ] = _T.ground_scalar,
    preview: Annotated[
        Path | None, typer.Option(help="Also write a PNG preview of the layers (elevation, classes...).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON summary on stdout.")] = False,
) -> None:
    """Rasterize a scout point cloud into a terrain map: elevation, roughness, slope, obstacles, unsafe landing."""
    from planner.geo import GeoOrigin
    from planner.ingest import CloudFilters, map_from_file
    from planner.terrain import TerrainParams, parse_resolution

    try:
        params = TerrainParams(
            resolution_m=parse_resolution(resolution),
            target_returns_per_cell=target_returns,
            min_returns=min_returns,
            smoothing_radius_m=smoothing_radius,
            max_hole_cells=max_hole_cells,
            max_landing_hole_m2=max_landing_hole,
            max_ground_gap_m=max_ground_gap,
            ground_filter=ground_filter,
            ground_cell_m=smrf_cell,
            ground_slope=smrf_slope,
            ground_window_m=smrf_window,
            ground_threshold_m=smrf_threshold,
            ground_scalar=smrf_scalar,
            max_step_m=max_step,
            max_slope_deg=max_slope,
            max_landing_roughness_m=max_roughness,
            max_landing_slope_deg=max_landing_slope,
            max_cells=max_cells,
            use_classes=not ignore_classes,
        )
        filters = CloudFilters(voxel_size_m=voxel, remove_outliers=remove_outliers, crop_box=_crop(crop))
        origin = GeoOrigin.parse(geo_origin) if geo_origin else None
        with tqdm(total=3, desc="harp map", unit="stage", disable=None, leave=False) as bar:

            def progress(stage: str) -> None:
                bar.set_postfix_str(stage)
                bar.update(1)

            terrain = map_from_file(input_path, params, filters=filters, geo_origin=origin, progress=progress)
        written = terrain.save(output)
        if preview is not None:
            from backend.plots import save_map_preview

            save_map_preview(terrain, preview)
    except InputError as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"cannot write {output}: {exc.strerror or exc}")
    summary = {**terrain.summary(), "output": str(written), "preview": str(preview) if preview else None}
    for warning in summary["quality"]["warnings"]:
        typer.echo(f"harp: warning: {warning}", err=True)
    if as_json:
        print_json(summary)
        return
    rows, cols = summary["shape"]
    elev, quality = summary["elevation"], summary["quality"]
    typer.echo(
        f"{written}: {rows} x {cols} cells at {summary['resolution']} m, "
        f"{summary['points_used']:,} of {summary['points_in']:,} points used\n"
        f"  observed {summary['observed_fraction']:.1%}, obstacle {summary['obstacle_fraction']:.1%}, "
        f"unsafe landing {summary['unsafe_landing_fraction']:.1%}\n"
        f"  elevation {elev['min']:.2f} .. {elev['max']:.2f} m\n"
        f"  ground from {quality['ground_source']}: {quality['returns_per_cell']['median']:g} returns per cell "
        f"(median), coverage {quality['coverage']:.1%}, inferred {quality['inferred_fraction']:.1%}"
        if elev["min"] is not None
        else f"{written}: {rows} x {cols} cells, nothing observed"
    )


@app.command("demo-cloud")
def demo_cloud_command(
    output: Annotated[Path, typer.Argument(help="Cloud to write: .ply or .pcd (binary) or .xyz (text).")],
    scene: Annotated[
        str, typer.Option(help="field-course, case1, case2, case3, wall (a 4 m wall) or forest (9-12 m conifers).")
    ] = "field-course",
    seed: Annotated[int, typer.Option(help="Random seed of the simulated scan.")] = 0,
) -> None:
    """Write a synthetic scout scan: the paper's field course or one of its three planner cases."""
    from planner.synthetic import SCENES

    if scene not in SCENES:
        fail(f"unknown scene {scene!r}; choose one of {', '.join(SCENES)}")
    if output.suffix.lower() not in (".ply", ".pcd", ".xyz"):
        fail(f"{output.name}: write a .ply, .pcd or .xyz cloud")
    made = SCENES[scene](seed)
    from planner.ingest import write_point_cloud

    try:
        write_point_cloud(made.points, output)
    except OSError as exc:
        fail(f"cannot write {output}: {exc.strerror or exc}")
    typer.echo(
        f"{output}: {made.points.shape[0]:,} points, scene {made.name} ({made.description}); "
        f"goal {made.goal}, starts {made.starts}",
        err=True,
    )
