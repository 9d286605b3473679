"""Maps: upload a point cloud, list, read, layers, delete."""

from __future__ import annotations

import io
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, File, Form, Query, Response, UploadFile, status
from fastapi.concurrency import run_in_threadpool

from backend.auth import MAP_WRITE_ROLE, access
from backend.context import AppContext
from backend.deps import MAX_ID, ContextDep, PathId, SessionDep
from backend.errors import InvalidInput, TooLarge
from backend.schemas import ErrorBody, FenceBody, FenceRead, LayerName, LayerRead, MapList, MapRead
from backend.services import maps as service
from backend.services import surveys
from planner.errors import InputError
from planner.fence import Fence
from planner.geo import GeoOrigin
from planner.ingest import CloudFilters
from planner.terrain import TerrainParams, parse_resolution
from storage.models import PlanRecord

router = APIRouter(prefix="/maps", tags=["maps"], dependencies=[access("viewer", MAP_WRITE_ROLE)])
ERRORS = {code: {"model": ErrorBody} for code in (404, 409, 413, 422, 503)}
_T = TerrainParams()
"""The form's defaults."""
MAX_JSON_LAYER_CELLS = 1_000_000
"""Largest layer served as JSON (about 10 MB of text); a larger one is refused, pointing to format=npy."""


@router.post(
    "",
    response_model=MapRead,
    status_code=status.HTTP_201_CREATED,
    responses=ERRORS,
    summary="Upload a scout point cloud and build its terrain map",
)
async def upload_map(
    ctx: ContextDep,
    file: Annotated[UploadFile, File(description="Point cloud: .pcd .ply .xyz .pts .las .laz")],
    resolution: Annotated[
        str,
        Form(
            max_length=32,
            description="Cell side (m), or 'auto': the finest cell holding target_returns_per_cell ground returns",
            examples=["0.1", "auto"],
        ),
    ] = str(_T.resolution_m),
    name: Annotated[str | None, Form(max_length=200, description="Display name; default: the file name")] = None,
    min_returns: Annotated[
        int, Form(ge=1, le=1000, description="ground returns that make a cell observed")
    ] = _T.min_returns,
    target_returns_per_cell: Annotated[float, Form(gt=0, le=1000)] = _T.target_returns_per_cell,
    smoothing_radius_m: Annotated[
        float, Form(ge=0, le=1000, description="elevation smoothing radius")
    ] = _T.smoothing_radius_m,
    max_hole_cells: Annotated[
        int, Form(ge=0, le=10_000, description="largest hole filled as inferred")
    ] = _T.max_hole_cells,
    max_landing_hole_m2: Annotated[
        float,
        Form(ge=0, le=100, description="largest gap without ground returns (m²) to land over; 0: measured cells only"),
    ] = _T.max_landing_hole_m2,
    max_ground_gap_m: Annotated[
        float,
        Form(ge=0, le=1000, description="interpolate ground this far (m) from ground returns (sparse ground, a TIN)"),
    ] = _T.max_ground_gap_m,
    ground_filter: Annotated[
        bool, Form(description="without ground classes, pick ground returns with SMRF (else canopy lifts h)")
    ] = _T.ground_filter,
    ground_cell_m: Annotated[float, Form(gt=0, le=100, description="SMRF minimum-surface cell (m)")] = _T.ground_cell_m,
    ground_slope: Annotated[float, Form(gt=0, le=10, description="SMRF slope (rise over run)")] = _T.ground_slope,
    ground_window_m: Annotated[float, Form(gt=0, le=1000, description="SMRF widest object (m)")] = _T.ground_window_m,
    ground_threshold_m: Annotated[
        float, Form(gt=0, le=100, description="SMRF height band (m)")
    ] = _T.ground_threshold_m,
    ground_scalar: Annotated[
        float, Form(ge=0, le=100, description="SMRF band widening per unit grade")
    ] = _T.ground_scalar,
    max_step_m: Annotated[float, Form(gt=0)] = _T.max_step_m,
    max_slope_deg: Annotated[float, Form(gt=0, lt=90)] = _T.max_slope_deg,
    max_landing_roughness_m: Annotated[float, Form(ge=0)] = _T.max_landing_roughness_m,
    max_landing_slope_deg: Annotated[
        float, Form(gt=0, lt=90, description="steepest ground (deg) a module lands or docks on")
    ] = _T.max_landing_slope_deg,
    voxel_size_m: Annotated[float | None, Form(gt=0)] = None,
    remove_outliers: Annotated[bool, Form()] = False,
    use_classes: Annotated[
        bool, Form(description="LAS/LAZ classes: ground (2) alone gives the elevation, water (9) is an obstacle")
    ] = True,
    geo_origin: Annotated[str | None, Form(description="LAT,LON[,ALT] of the map frame's origin")] = None,
    survey_mission_id: Annotated[
        int | None,
        Form(ge=1, le=MAX_ID, description="the survey mission whose scout recorded this cloud (the map is linked)"),
    ] = None,
) -> MapRead:
    filename = file.filename or ""
    if survey_mission_id is not None:
        with ctx.sessions() as session:
            surveys.check_awaits_cloud(session, survey_mission_id)
    try:
        params = TerrainParams(
            resolution_m=parse_resolution(resolution),
            min_returns=min_returns,
            target_returns_per_cell=target_returns_per_cell,
            smoothing_radius_m=smoothing_radius_m,
            max_hole_cells=max_hole_cells,
            max_landing_hole_m2=max_landing_hole_m2,
            max_ground_gap_m=max_ground_gap_m,
            ground_filter=ground_filter,
            ground_cell_m=ground_cell_m,
            ground_slope=ground_slope,
            ground_window_m=ground_window_m,
            ground_threshold_m=ground_threshold_m,
            ground_scalar=ground_scalar,
            max_step_m=max_step_m,
            max_slope_deg=max_slope_deg,
            max_landing_roughness_m=max_landing_roughness_m,
            max_landing_slope_deg=max_landing_slope_deg,
            max_cells=ctx.settings.max_cells,
            use_classes=use_classes,
        )
        filters = CloudFilters(voxel_size_m=voxel_size_m, remove_outliers=remove_outliers)
        origin = GeoOrigin.parse(geo_origin) if geo_origin else None
    except InputError as exc:
        raise InvalidInput(str(exc)) from None
    max_bytes = int(ctx.settings.max_upload_mb * 2**20)
    spooled = await run_in_threadpool(service.spool_upload, file.file, filename, ctx.store.root / "uploads", max_bytes)
    try:
        terrain, display = await ctx.heavy.run(
            service.build_map,
            spooled,
            source_filename=filename,
            params=params,
            filters=filters,
            geo_origin=origin,
            max_points=ctx.settings.max_points,
        )
    finally:
        spooled.unlink(missing_ok=True)
    with ctx.sessions() as session, session.begin():
        record = service.record_map(
            session, ctx.store, terrain, display, name=name or filename, source_filename=filename
        )
        if survey_mission_id is not None:
            surveys.link_uploaded_map(session, survey_mission_id, record)
        return MapRead.model_validate(service.map_read(record))


@router.get("", response_model=MapList, summary="List maps")
def list_maps(session: SessionDep) -> MapList:
    return MapList(maps=[MapRead.model_validate(service.map_read(r)) for r in service.list_map_records(session)])


@router.get("/{map_id}", response_model=MapRead, responses=ERRORS, summary="A map's metadata and summary")
def get_map(map_id: PathId, session: SessionDep) -> MapRead:
    return MapRead.model_validate(service.map_read(service.get_map_record(session, map_id)))


NPY = "application/x-npy"


@router.get(
    "/{map_id}/layers/{name}",
    response_model=LayerRead,
    responses={
        **ERRORS,
        200: {
            "description": "The layer: JSON rows (format=json), or a float32 NumPy .npy array (format=npy) with "
            "the map's frame in the X-Harp-Resolution-M and X-Harp-Origin-M headers",
            "content": {NPY: {"schema": {"type": "string", "format": "binary"}}},
        },
    },
    summary="One layer of a map (or a plan's cost-to-go on it) as rows of values, or as a float32 array",
)
async def get_layer(
    map_id: PathId,
    name: LayerName,
    ctx: ContextDep,
    plan_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="for cost_to_go_ground / cost_to_go_air")] = None,
    layer_format: Annotated[
        Literal["json", "npy"],
        Query(
            alias="format",
            description=f"json: rows of values, up to {MAX_JSON_LAYER_CELLS:,} cells; npy: float32, any size",
        ),
    ] = "json",
) -> LayerRead | Response:
    # A large map's layer is megabytes, read and encoded in the bounded pool of heavy work, off the event loop
    return await ctx.heavy.run(_layer, ctx, map_id, name, plan_id, layer_format)


def _layer(ctx: AppContext, map_id: int, name: str, plan_id: int | None, layer_format: str) -> LayerRead | Response:
    with ctx.sessions() as session:
        record = service.get_map_record(session, map_id)
        plan = None
        if plan_id is not None:
            plan = session.get(PlanRecord, plan_id)
            if plan is None:
                raise service.NotFound(f"plan {plan_id} not found")
        values = service.layer_values(ctx.store, record, name, plan)
        frame = {"resolution": record.resolution_m, "origin": [record.origin_x, record.origin_y]}
    if layer_format == "npy":
        buffer = io.BytesIO()
        np.save(buffer, values.astype(np.float32), allow_pickle=False)
        headers = {
            "X-Harp-Resolution-M": repr(frame["resolution"]),
            "X-Harp-Origin-M": ",".join(repr(float(v)) for v in frame["origin"]),
            "Content-Disposition": f'attachment; filename="map-{map_id}-{name}.npy"',
        }
        return Response(buffer.getvalue(), media_type=NPY, headers=headers)
    if values.size > MAX_JSON_LAYER_CELLS:
        raise TooLarge(
            f"layer {name} has {values.size:,} cells, more than {MAX_JSON_LAYER_CELLS:,} as JSON: "
            "ask for format=npy (float32), or the map's GeoTIFF"
        )
    rows = np.where(np.isfinite(values), np.round(values, 5), np.nan).tolist()
    cleaned = [[None if v != v else v for v in row] for row in rows]  # NaN -> null
    return LayerRead(map_id=map_id, name=name, shape=list(values.shape), values=cleaned, **frame)  # type: ignore[arg-type]


FenceFrame = Annotated[
    Literal["map", "wgs84"] | None,
    Query(
        description="positions as [lon, lat] (wgs84) or map-frame metres (map); default wgs84 on a geo-referenced map"
    ),
]


@router.get(
    "/{map_id}/fence",
    response_model=FenceRead,
    responses=ERRORS,
    summary="The site's geofence as GeoJSON: one keep-in and any keep-outs, with their ceilings",
)
def get_fence(map_id: PathId, session: SessionDep, frame: FenceFrame = None) -> FenceRead:
    record = service.get_map_record(session, map_id)
    fence = service.map_fence(record)
    if fence is None:
        raise service.NotFound(f"map {map_id} has no fence")
    return FenceRead.model_validate(service.fence_geojson(record, fence, frame))


@router.put(
    "/{map_id}/fence",
    response_model=FenceRead,
    responses=ERRORS,
    summary="Set the site's geofence (GeoJSON); plans made from now on stay inside it",
)
def put_fence(map_id: PathId, body: FenceBody, ctx: ContextDep) -> FenceRead:
    with ctx.sessions() as session, session.begin():
        record = service.get_map_record(session, map_id)
        fence = service.set_fence(session, record, body.model_dump(mode="json", exclude_none=False))
        read = FenceRead.model_validate(service.fence_geojson(record, fence, body.frame))
    _redraw_fence(ctx, map_id, fence)
    return read


@router.delete(
    "/{map_id}/fence",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=ERRORS,
    summary="Remove the site's geofence (plans made inside it keep it)",
)
def delete_fence(map_id: PathId, ctx: ContextDep) -> None:
    with ctx.sessions() as session, session.begin():
        record = service.get_map_record(session, map_id)
        if record.fence is None:
            raise service.NotFound(f"map {map_id} has no fence")
        record.fence = None
    _redraw_fence(ctx, map_id, None)


def _redraw_fence(ctx: AppContext, map_id: int, fence: Fence | None) -> None:
    """The 3-D view draws the fence it shows again (when this worker runs the view and shows that map)."""
    viewer = ctx.extras.get("viewer")
    if viewer is not None:
        viewer.fence_changed(map_id, fence)


@router.delete(
    "/{map_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=ERRORS,
    summary="Delete a map, its plans and their missions",
)
def delete_map(map_id: PathId, ctx: ContextDep) -> None:
    with ctx.sessions() as session:
        with session.begin():
            service.delete_map(session, map_id)
        service.remove_unreferenced_files(session, ctx.store)
