"""Missions: create, start, pause, resume, abort, interventions, state, live stream."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect, status
from sqlalchemy import select

from backend.auth import access
from backend.deps import ContextDep, PathId, QueryId, SessionDep
from backend.errors import NotFound
from backend.executor import STREAM_QUEUE, is_telemetry_message
from backend.schemas import (
    ErrorBody,
    InterventionAction,
    InterventionRead,
    MissionCreate,
    MissionList,
    MissionRead,
    MissionState,
)
from backend.services import missions as service
from storage.models import Intervention

router = APIRouter(prefix="/missions", tags=["missions"], dependencies=[access("viewer", "operator")])
ERRORS = {404: {"model": ErrorBody}, 409: {"model": ErrorBody}, 422: {"model": ErrorBody}}


def _read(ctx: ContextDep, mission_id: PathId) -> MissionRead:
    with ctx.sessions() as session:
        mission = service.get_mission(session, mission_id)
        return MissionRead.model_validate(service.mission_read(session, mission, ctx.missions))


@router.post(
    "",
    response_model=MissionRead,
    status_code=status.HTTP_201_CREATED,
    responses=ERRORS,
    summary="Create a mission from a plan's route and a fleet backend",
)
async def create_mission(body: MissionCreate, ctx: ContextDep) -> MissionRead:
    with ctx.sessions() as session, session.begin():
        mission = service.create_mission(
            session,
            plan_id=body.plan_id,
            route_index=body.route_index,
            fleet=body.fleet,
            fleet_options=body.fleet_options.model_dump(exclude_none=True, exclude_defaults=True),
        )
        mission_id = mission.id
    if body.start:
        await ctx.missions.start(mission_id)
    return _read(ctx, mission_id)


@router.get("", response_model=MissionList, summary="List missions (newest first) with filters")
def list_missions(
    session: SessionDep,
    ctx: ContextDep,
    state: MissionState | None = None,
    map_id: QueryId = None,
    since: Annotated[datetime | None, Query(description="created at or after (ISO 8601)")] = None,
    until: Annotated[datetime | None, Query(description="created before (ISO 8601)")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> MissionList:
    records = service.list_missions(session, state=state, map_id=map_id, since=since, until=until, limit=limit)
    return MissionList(
        missions=[MissionRead.model_validate(service.mission_read(session, m, ctx.missions)) for m in records]
    )


@router.get(
    "/{mission_id}",
    response_model=MissionRead,
    responses=ERRORS,
    summary="A mission's state: segment, phase, modules, autonomy ratio so far",
)
def get_mission(mission_id: PathId, ctx: ContextDep) -> MissionRead:
    return _read(ctx, mission_id)


@router.post(
    "/{mission_id}/start",
    response_model=MissionRead,
    responses=ERRORS,
    summary="Start a new mission, or resume an interrupted one from its last completed segment",
)
async def start_mission(mission_id: PathId, ctx: ContextDep) -> MissionRead:
    await ctx.missions.start(mission_id)
    return _read(ctx, mission_id)


@router.post("/{mission_id}/pause", response_model=MissionRead, responses=ERRORS, summary="Hold the team")
async def pause_mission(mission_id: PathId, ctx: ContextDep) -> MissionRead:
    _read(ctx, mission_id)
    await ctx.missions.running(mission_id).pause()
    return _read(ctx, mission_id)


@router.post("/{mission_id}/resume", response_model=MissionRead, responses=ERRORS, summary="Continue a paused mission")
async def resume_mission(mission_id: PathId, ctx: ContextDep) -> MissionRead:
    _read(ctx, mission_id)
    await ctx.missions.running(mission_id).resume()
    return _read(ctx, mission_id)


@router.post(
    "/{mission_id}/abort",
    response_model=MissionRead,
    responses=ERRORS,
    summary="Stop the running command and bring the team to a safe stop",
)
async def abort_mission(mission_id: PathId, ctx: ContextDep) -> MissionRead:
    _read(ctx, mission_id)
    await ctx.missions.running(mission_id).abort()
    return _read(ctx, mission_id)


@router.post(
    "/{mission_id}/interventions",
    response_model=InterventionRead,
    responses=ERRORS,
    summary="Take over (begin) or hand back (end): autonomy pauses while an intervention is open",
)
async def intervention(mission_id: PathId, body: InterventionAction, ctx: ContextDep) -> InterventionRead:
    _read(ctx, mission_id)
    run = ctx.missions.running(mission_id)
    if body.action == "begin":
        row_id = await run.begin_intervention(body.reason, body.operator, body.module)
    else:
        row_id = await run.end_intervention(body.operator)
    with ctx.sessions() as session:
        row = session.get(Intervention, row_id)
        assert row is not None
        return InterventionRead.model_validate(row, from_attributes=True)


@router.get(
    "/{mission_id}/interventions",
    response_model=list[InterventionRead],
    responses=ERRORS,
    summary="A mission's interventions",
)
def list_interventions(mission_id: PathId, session: SessionDep) -> list[InterventionRead]:
    service.get_mission(session, mission_id)
    rows = session.scalars(select(Intervention).where(Intervention.mission_id == mission_id).order_by(Intervention.id))
    return [InterventionRead.model_validate(r, from_attributes=True) for r in rows]


@router.websocket("/{mission_id}/stream")
async def stream(websocket: WebSocket, mission_id: PathId) -> None:
    """First the current snapshot, then every telemetry frame, event and state change until the mission ends."""
    ctx = websocket.app.state.ctx
    await websocket.accept()
    try:
        mission = _read(ctx, mission_id)
    except NotFound as exc:
        await websocket.send_json({"type": "error", "error": exc.message})
        await websocket.close(code=4404)
        return
    run = ctx.missions.get(mission_id)
    if run is None:
        await websocket.send_json({"type": "snapshot", **mission.model_dump(mode="json")})
        await websocket.close()
        return
    subscription = run.stream.subscribe(maxsize=STREAM_QUEUE, droppable=is_telemetry_message)
    try:
        await websocket.send_json({**run.snapshot(), "mission": mission.model_dump(mode="json")})
        async for message in subscription:
            await websocket.send_text(message)
        await websocket.close()
    except WebSocketDisconnect:
        pass
    finally:
        subscription.close()
