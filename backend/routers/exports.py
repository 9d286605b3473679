"""Exports under ``/exports``: log tables across missions for analysts (CSV, JSON Lines), and files for field tools
(QGroundControl plans, QGC WPL waypoints, GeoJSON routes, GeoTIFF layers, the scout's survey)."""

from __future__ import annotations

import json
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, Query, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from backend.auth import access
from backend.deps import ContextDep, PathId, QueryId, SessionDep
from backend.errors import InvalidInput, streamed
from backend.schemas import STREAM_DOC, ErrorBody, IsoTime, MissionState, SurveyRequest, TableName
from backend.services import field_files as service
from backend.services.maps import get_map_record, load_terrain
from backend.services.surveys import survey_request
from planner.geo import GeoOrigin, geodetic_to_local
from planner.platforms import default_platform_params
from storage import log_exports

router = APIRouter(prefix="/exports", tags=["exports"], dependencies=[access("analyst", "analyst")])
ERRORS = {404: {"model": ErrorBody}, 422: {"model": ErrorBody}, 503: {"model": ErrorBody}}
LayersQuery = Annotated[
    str | None, Query(description="Comma-separated layers (default: all), e.g. elevation,cost_to_go_ground")
]


def _file(export: service.ExportFile) -> Response:
    headers = {"Content-Disposition": f'attachment; filename="{export.filename}"'}
    return Response(export.content, media_type=export.media_type, headers=headers)


def _layers(text: str | None) -> list[str] | None:
    return [n.strip() for n in text.split(",") if n.strip()] if text else None


@router.get(
    "/{table}",
    responses={**ERRORS, **STREAM_DOC},
    response_class=StreamingResponse,
    summary="One table across missions, filtered by time, map and mission state",
)
def export_table(
    table: TableName,
    ctx: ContextDep,
    format: Literal["csv", "jsonl"] = "csv",
    since: Annotated[IsoTime | None, Query(description="at or after (ISO 8601)")] = None,
    until: Annotated[IsoTime | None, Query(description="before (ISO 8601)")] = None,
    map_id: QueryId = None,
    state: MissionState | None = None,
    mission_id: QueryId = None,
) -> StreamingResponse:
    try:
        filters = log_exports.ExportFilter(since=since, until=until, map_id=map_id, state=state, mission_id=mission_id)
        chunks = streamed(log_exports.export_table(ctx.sessions, table, format, filters))
    except ValueError as exc:
        raise InvalidInput(str(exc)) from None
    filename = log_exports.table_export_filename(table, format)
    media = "text/csv" if format == "csv" else "application/x-ndjson"
    return StreamingResponse(
        chunks, media_type=media, headers={"Content-Disposition": f'attachment; filename="{filename}"'}
    )


@router.get(
    "/plans/{plan_id}/{fmt}",
    responses={**ERRORS, 200: {"content": {"application/json": {}, "text/plain": {}, "image/tiff": {}}}},
    summary="A stored plan as a QGC .plan, QGC WPL .waypoints, GeoJSON or GeoTIFF",
)
async def export_plan(
    ctx: ContextDep,
    session: SessionDep,
    plan_id: PathId,
    fmt: Literal["qgc", "wpl", "geojson", "geotiff"],
    route_index: Annotated[int, Query(ge=0, description="Which route of the plan (qgc, wpl).")] = 0,
    module: Annotated[str, Query(description="Whose aerial leg (qgc, wpl): payload or rover1..4.")] = "payload",
    leg: Annotated[int, Query(ge=1, description="Which aerial leg, 1 for the first (qgc, wpl).")] = 1,
    layers: LayersQuery = None,
) -> Response:
    exports = await ctx.heavy.run(
        service.stored_plan_export,
        session,
        ctx.store,
        plan_id,
        fmt,
        route_index=route_index,
        modules=service.check_modules([module]) if fmt in ("qgc", "wpl") else None,
        layers=_layers(layers),
    )
    if fmt in ("qgc", "wpl"):
        if leg > len(exports):
            raise InvalidInput(f"{module} flies {len(exports)} aerial leg(s) on route {route_index}, not {leg}")
        return _file(exports[leg - 1])
    return _file(exports[0])


@router.get(
    "/maps/{map_id}/geotiff",
    responses={**ERRORS, 200: {"content": {"image/tiff": {}}}},
    summary="A map's terrain layers as one GeoTIFF (one band per layer) in the map's CRS",
)
async def export_map_geotiff(
    ctx: ContextDep, session: SessionDep, map_id: PathId, layers: LayersQuery = None
) -> Response:
    export = await ctx.heavy.run(service.stored_map_geotiff, session, ctx.store, map_id, _layers(layers))
    return _file(export)


@router.post(
    "/survey",
    responses={**ERRORS, 200: {"content": {"application/json": {}}}},
    summary="The scout's lawn-mower survey over a polygon as a QGC .plan (figures in the X-HARP-Survey header)",
)
async def export_survey(ctx: ContextDep, session: SessionDep, body: SurveyRequest) -> Response:
    if body.map_id is not None:
        terrain = await run_in_threadpool(load_terrain, ctx.store, get_map_record(session, body.map_id))
        if terrain.geo_origin is None:
            raise InvalidInput(f"map {body.map_id} has no geo origin: a survey plan needs WGS84 positions")
        origin = terrain.geo_origin
    if body.polygon_lonlat is not None:
        lonlat = np.asarray(body.polygon_lonlat, dtype=np.float64)
        if body.map_id is None:
            origin = GeoOrigin(float(lonlat[:, 1].mean()), float(lonlat[:, 0].mean()), 0.0)
        x, y, _ = geodetic_to_local(lonlat[:, 1], lonlat[:, 0], np.full(len(lonlat), origin.alt_m), origin)
        polygon = np.column_stack([x, y])
    else:
        polygon = np.asarray(body.polygon_m, dtype=np.float64)
    checked = None
    if body.map_id is not None:  # the checks a survey mission gets: off the map, the battery, what stands there
        request = {
            **body.model_dump(include={"overlap", "altitude_m", "line_spacing_m", "angle_deg", "speed_mps"}),
            "polygon": polygon.tolist(),
            "home": list(body.home_m[:2]) if body.home_m else None,
            "raise_altitude": body.raise_altitude,
        }
        checked = await ctx.heavy.run(survey_request, terrain, request, default_platform_params("harp").energy)
    export, figures = await ctx.heavy.run(  # off the event loop: other requests go on meanwhile
        service.survey_file,
        polygon,
        origin,
        overlap=body.overlap,
        altitude_m=body.altitude_m,
        line_spacing_m=body.line_spacing_m,
        angle_deg=body.angle_deg,
        home_m=body.home_m,
        speed_mps=body.speed_mps,
        fly_at_m=None if checked is None else checked["altitude_m"],
    )
    if checked is not None and "altitude_raised_from_m" in checked:
        figures["altitude_raised_from_m"] = checked["altitude_raised_from_m"]
    response = _file(export)
    summary = {k: v for k, v in figures.items() if k != "waypoints"}
    response.headers["X-HARP-Survey"] = json.dumps(summary, separators=(",", ":"))
    return response
