"""Logs and metrics for analysts: per mission and across missions, streamed in CSV, JSON Lines and MCAP."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query
from fastapi.responses import StreamingResponse
from sqlalchemy import select

from backend.auth import access
from backend.deps import ContextDep, PathId, QueryId, SessionDep
from backend.errors import InvalidInput, NotFound
from backend.schemas import ErrorBody, MissionMetricsRead, MissionState
from backend.services.missions import get_mission, list_missions
from storage import exports
from storage.metrics import MissionNotFound, compute_mission_metrics
from storage.models import MissionMetrics

router = APIRouter(tags=["logs"], dependencies=[access("analyst", "analyst")])
ERRORS = {404: {"model": ErrorBody}, 422: {"model": ErrorBody}}
TableName = Literal[
    "maps",
    "plans",
    "missions",
    "segment_executions",
    "events",
    "telemetry",
    "interventions",
    "docking_attempts",
    "mission_metrics",
]
STREAM_DOC = {
    200: {
        "content": {"text/csv": {}, "application/x-ndjson": {}, "application/octet-stream": {}},
        "description": "the export, streamed",
    }
}


@router.get(
    "/missions/{mission_id}/export",
    responses={**ERRORS, **STREAM_DOC},
    response_class=StreamingResponse,
    summary="Everything recorded of one mission: csv (a ZIP of one CSV per table), jsonl or mcap",
)
def export_mission(
    mission_id: PathId,
    ctx: ContextDep,
    format: Literal["csv", "jsonl", "mcap"] = "jsonl",
) -> StreamingResponse:
    try:
        chunks = exports.export_mission(ctx.sessions, mission_id, format)
    except MissionNotFound as exc:
        raise NotFound(str(exc)) from None
    filename = exports.mission_export_filename(mission_id, format)
    return StreamingResponse(
        chunks,
        media_type=exports.mission_export_media_type(format),
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


@router.get(
    "/exports/{table}",
    responses={**ERRORS, **STREAM_DOC},
    response_class=StreamingResponse,
    summary="One table across missions, filtered by time, map and mission state",
)
def export_table(
    table: TableName,
    ctx: ContextDep,
    format: Literal["csv", "jsonl"] = "csv",
    since: Annotated[datetime | None, Query(description="at or after (ISO 8601)")] = None,
    until: Annotated[datetime | None, Query(description="before (ISO 8601)")] = None,
    map_id: QueryId = None,
    state: MissionState | None = None,
    mission_id: QueryId = None,
) -> StreamingResponse:
    try:
        filters = exports.ExportFilter(since=since, until=until, map_id=map_id, state=state, mission_id=mission_id)
        chunks = exports.export_table(ctx.sessions, table, format, filters)
    except ValueError as exc:
        raise InvalidInput(str(exc)) from None
    filename = exports.table_export_filename(table, format)
    media = "text/csv" if format == "csv" else "application/x-ndjson"
    return StreamingResponse(
        chunks, media_type=media, headers={"Content-Disposition": f'attachment; filename="{filename}"'}
    )


@router.get(
    "/missions/{mission_id}/metrics",
    response_model=MissionMetricsRead,
    responses=ERRORS,
    summary="Autonomy ratio (team and per module), interventions, docking, distance and energy by mode",
)
def mission_metrics(mission_id: PathId, session: SessionDep) -> MissionMetricsRead:
    get_mission(session, mission_id)
    return MissionMetricsRead(mission_id=mission_id, metrics=compute_mission_metrics(session, mission_id))


@router.get(
    "/metrics",
    response_model=list[MissionMetricsRead],
    summary="Stored metrics of finished missions, filtered like the missions list",
)
def metrics_across_missions(
    session: SessionDep,
    state: MissionState | None = None,
    map_id: QueryId = None,
    since: datetime | None = None,
    until: datetime | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[MissionMetricsRead]:
    missions = list_missions(session, state=state, map_id=map_id, since=since, until=until, limit=limit)
    ids = [m.id for m in missions]
    rows: dict[int, Any] = {
        r.mission_id: r.metrics
        for r in session.scalars(select(MissionMetrics).where(MissionMetrics.mission_id.in_(ids)))
    }
    return [MissionMetricsRead(mission_id=i, metrics=rows[i]) for i in ids if i in rows]
