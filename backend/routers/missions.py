"""Missions: create, start, pause, resume, abort, interventions, state, live stream."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import AsyncIterator
from typing import Annotated, Any, Literal

import msgspec
from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response, StreamingResponse
from sqlalchemy import select
from sqlalchemy.exc import SQLAlchemyError

from backend import mission_feed
from backend.auth import CallerDep, access
from backend.deps import ContextDep, PathId, QueryId, SessionDep
from backend.errors import NotFound, database_error, streamed
from backend.idempotency import IdempotencyKey
from backend.missions.run import STREAM_QUEUE, is_telemetry_message
from backend.missions.state import ACTIVE, describe
from backend.replay import load_replay
from backend.schemas import (
    STREAM_DOC,
    ErrorBody,
    EventList,
    EventRead,
    GoalChange,
    GoalChanged,
    InterventionAction,
    InterventionRead,
    InterventionReason,
    IsoTime,
    MissionList,
    MissionMetricsRead,
    MissionRead,
    MissionRequest,
    MissionState,
    MissionStates,
    ObjectReport,
    ObjectReported,
    ReplayRead,
    SurveyCreate,
)
from backend.services import missions as service
from storage import log_exports
from storage.metrics import MissionNotFound, compute_mission_metrics
from storage.models import EventRecord, Intervention

router = APIRouter(prefix="/missions", tags=["missions"], dependencies=[access("viewer", "operator")])
ERRORS = {404: {"model": ErrorBody}, 409: {"model": ErrorBody}, 422: {"model": ErrorBody}}
READ_ERRORS = {404: {"model": ErrorBody}, 422: {"model": ErrorBody}}
COMMAND_ERRORS = {
    **ERRORS,
    503: {"model": ErrorBody, "description": "the worker process executing the mission did not take the command"},
}


def _read(ctx: ContextDep, mission_id: PathId) -> MissionRead:
    with ctx.sessions() as session:
        mission = service.get_mission(session, mission_id)
        return MissionRead.model_validate(service.mission_read(session, mission, ctx.missions, final_modules=True))


@router.post(
    "",
    response_model=MissionRead,
    status_code=status.HTTP_201_CREATED,
    responses=ERRORS,
    summary="Create a mission: a plan's route for the team, or the scout's survey of an area (kind survey)",
)
async def create_mission(body: MissionRequest, ctx: ContextDep) -> MissionRead:
    options = body.fleet_options.model_dump(exclude_none=True, exclude_defaults=True)
    allow = tuple(ctx.settings.mavlink_allow)
    with ctx.sessions() as session, session.begin():
        if isinstance(body, SurveyCreate):
            request = body.model_dump(exclude={"kind", "fleet", "fleet_options", "start"})
            mission = await run_in_threadpool(
                service.create_survey_mission, session, ctx.store, request, fleet=body.fleet, fleet_options=options,
                mavlink_allow=allow,
            )  # fmt: skip
        else:
            mission = service.create_mission(
                session, plan_id=body.plan_id, route_index=body.route_index, fleet=body.fleet, fleet_options=options,
                mavlink_allow=allow,
            )  # fmt: skip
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
    since: Annotated[IsoTime | None, Query(description="created at or after (ISO 8601)")] = None,
    until: Annotated[IsoTime | None, Query(description="created before (ISO 8601)")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> MissionList:
    records = service.list_missions(session, state=state, map_id=map_id, since=since, until=until, limit=limit)
    return MissionList(
        missions=[MissionRead.model_validate(service.mission_read(session, m, ctx.missions)) for m in records]
    )


@router.get(
    "/states",
    response_model=MissionStates,
    summary="The mission state machine: every state, which are active, final or startable, and the moves",
)
def mission_states() -> MissionStates:
    return MissionStates.model_validate(describe())


@router.get(
    "/{mission_id}",
    response_model=MissionRead,
    responses=ERRORS,
    summary="A mission's state: segment, phase, modules, autonomy ratio so far",
)
def get_mission(mission_id: PathId, ctx: ContextDep) -> MissionRead:
    return _read(ctx, mission_id)


@router.get(
    "/{mission_id}/replay",
    response_model=ReplayRead,
    responses=READ_ERRORS | {409: {"model": ErrorBody, "description": "the mission has not ended, or sent nothing"}},
    summary="A finished mission as it happened: the team frame by frame, its events, commands and curves",
)
async def get_replay(mission_id: PathId, ctx: ContextDep) -> Response:
    def read() -> bytes:
        with ctx.sessions() as session:
            return msgspec.json.encode(load_replay(session, mission_id).to_dict())

    return Response(await run_in_threadpool(read), media_type="application/json")  # 12,000 frames: no re-validation


COMMAND_KEY_DOC = (
    " Send an `Idempotency-Key` header (a UUID) to make a retry safe: a repeat is answered as the first request."
)


@router.post(
    "/{mission_id}/start",
    response_model=MissionRead,
    responses=ERRORS,
    summary="Start a new mission, or resume an interrupted one from its last completed segment",
    description=COMMAND_KEY_DOC.strip(),
)
async def start_mission(
    mission_id: PathId, ctx: ContextDep, caller: CallerDep, response: Response, key: IdempotencyKey = None
) -> MissionRead:
    async def run() -> MissionRead:
        await ctx.missions.start(mission_id)
        return _read(ctx, mission_id)

    return await ctx.receipts.once(
        mission_id, key, action="start", caller=caller.person, body={}, model=MissionRead, response=response, run=run
    )


async def _command(
    ctx: ContextDep, mission_id: int, action: str, params: dict[str, Any], *, caller: str, key: str | None,
    response: Response,
) -> MissionRead:  # fmt: skip
    """A command whose answer is the mission as it stands after it."""

    async def run() -> MissionRead:
        await ctx.coordinator.command(mission_id, action, params)
        try:
            return await run_in_threadpool(_read, ctx, mission_id)
        except SQLAlchemyError as exc:  # the database went away while the command ran: it was still done
            if (away := database_error(exc)) is None:
                raise
            done = f"the {action.replace('_', ' ')} was done, but the server cannot read the mission back from its "
            raise type(away)(
                done + "database: read the mission again shortly rather than sending the command again",
                headers=away.headers,
            ) from None

    return await ctx.receipts.once(
        mission_id, key, action=action, caller=caller, body=params, model=MissionRead, response=response, run=run
    )


@router.post(
    "/{mission_id}/pause",
    response_model=MissionRead,
    responses=COMMAND_ERRORS,
    summary="Hold the team",
    description=COMMAND_KEY_DOC.strip(),
)
async def pause_mission(
    mission_id: PathId, ctx: ContextDep, caller: CallerDep, response: Response, key: IdempotencyKey = None
) -> MissionRead:
    params = {"operator": caller.person}
    return await _command(ctx, mission_id, "pause", params, caller=caller.person, key=key, response=response)


@router.post(
    "/{mission_id}/resume",
    response_model=MissionRead,
    responses=COMMAND_ERRORS,
    summary="Continue a paused mission",
    description=COMMAND_KEY_DOC.strip(),
)
async def resume_mission(
    mission_id: PathId, ctx: ContextDep, caller: CallerDep, response: Response, key: IdempotencyKey = None
) -> MissionRead:
    return await _command(ctx, mission_id, "resume", {}, caller=caller.person, key=key, response=response)


@router.post(
    "/{mission_id}/abort",
    response_model=MissionRead,
    responses=COMMAND_ERRORS,
    summary="Stop the running command and bring the team to a safe stop",
    description=COMMAND_KEY_DOC.strip(),
)
async def abort_mission(
    mission_id: PathId, ctx: ContextDep, caller: CallerDep, response: Response, key: IdempotencyKey = None
) -> MissionRead:
    return await _command(ctx, mission_id, "abort", {}, caller=caller.person, key=key, response=response)


@router.post(
    "/{mission_id}/goal",
    response_model=GoalChanged,
    responses=COMMAND_ERRORS,
    summary="Change the goal in flight: a new search, taken at the end of the running command",
    description=COMMAND_KEY_DOC.strip(),
)
async def change_goal(
    mission_id: PathId, body: GoalChange, ctx: ContextDep, caller: CallerDep, response: Response,
    key: IdempotencyKey = None,
) -> GoalChanged:  # fmt: skip
    params = {"goal": list(body.goal)}

    async def run() -> GoalChanged:
        return GoalChanged.model_validate(await ctx.coordinator.command(mission_id, "goal", params))

    return await ctx.receipts.once(
        mission_id, key, action="goal", caller=caller.person, body=params, model=GoalChanged, response=response,
        run=run,
    )  # fmt: skip


@router.post(
    "/{mission_id}/objects",
    response_model=ObjectReported,
    responses=COMMAND_ERRORS,
    summary="Report an object the map does not hold: the team goes round it from the end of the running command",
    description=COMMAND_KEY_DOC.strip(),
)
async def report_object(
    mission_id: PathId, body: ObjectReport, ctx: ContextDep, caller: CallerDep, response: Response,
    key: IdempotencyKey = None,
) -> ObjectReported:  # fmt: skip
    params = {"box": body.box, "height_m": body.height_m}

    async def run() -> ObjectReported:
        return ObjectReported.model_validate(await ctx.coordinator.command(mission_id, "object", params))

    return await ctx.receipts.once(
        mission_id, key, action="object", caller=caller.person, body=params, model=ObjectReported,
        response=response, run=run,
    )  # fmt: skip


@router.post(
    "/{mission_id}/interventions",
    response_model=InterventionRead,
    responses=COMMAND_ERRORS,
    summary="Take over (begin) or hand back (end): autonomy pauses while an intervention is open",
    description=COMMAND_KEY_DOC.strip(),
)
async def intervention(
    mission_id: PathId, body: InterventionAction, ctx: ContextDep, caller: CallerDep, response: Response,
    key: IdempotencyKey = None,
) -> InterventionRead:  # fmt: skip
    params = {"operator": body.operator or caller.person}
    if body.action == "begin":
        params |= {"reason": body.reason, "module": body.module}

    async def run() -> InterventionRead:
        result = await ctx.coordinator.command(mission_id, f"intervention_{body.action}", params)
        with ctx.sessions() as session:
            row = session.get(Intervention, result["intervention_id"])
            assert row is not None
            return InterventionRead.model_validate(row, from_attributes=True)

    return await ctx.receipts.once(
        mission_id, key, action=f"intervention_{body.action}", caller=caller.person, body=params,
        model=InterventionRead, response=response, run=run,
    )  # fmt: skip


@router.patch(
    "/{mission_id}/interventions/{intervention_id}",
    response_model=InterventionRead,
    responses=READ_ERRORS,
    summary="Give the reason of a take-over after it: recorded on the intervention, and as an event with who gave it",
)
def give_reason(
    mission_id: PathId, intervention_id: PathId, body: InterventionReason, ctx: ContextDep, caller: CallerDep
) -> InterventionRead:
    with ctx.sessions() as session, session.begin():
        row = session.get(Intervention, intervention_id)
        if row is None or row.mission_id != mission_id:
            raise NotFound(f"intervention {intervention_id} of mission {mission_id} not found")
        row.reason = body.reason
        t = row.ended_t_s if row.ended_t_s is not None else service.mission_time(session, ctx.missions, mission_id)
        session.add(
            EventRecord(
                mission_id=mission_id,
                t_s=t,
                kind="intervention_reason",
                module=row.module,
                data={"intervention_id": row.id, "reason": body.reason, "by": caller.person},
            )
        )
        session.flush()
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


@router.get(
    "/{mission_id}/events",
    response_model=EventList,
    responses=READ_ERRORS,
    summary="A mission's latest stored events (fleet and executor), oldest first: what a page shows of a past mission",
)
def list_events(
    mission_id: PathId, session: SessionDep, limit: Annotated[int, Query(ge=1, le=5000)] = 500
) -> EventList:
    service.get_mission(session, mission_id)
    newest = session.scalars(
        select(EventRecord)
        .where(EventRecord.mission_id == mission_id)
        .order_by(EventRecord.t_s.desc(), EventRecord.id.desc())
        .limit(limit + 1)
    ).all()
    rows = list(reversed(newest[:limit]))
    events = [EventRead(t_s=r.t_s, kind=r.kind, module=r.module, data=dict(r.data or {})) for r in rows]
    return EventList(events=events, more=len(newest) > limit)


@router.websocket("/{mission_id}/stream")
async def stream(websocket: WebSocket, mission_id: PathId) -> None:
    """First the current snapshot, then every telemetry frame, event and state change until the mission ends."""
    ctx = websocket.app.state.ctx
    await websocket.accept()
    mission: MissionRead | None = None
    try:
        mission = await run_in_threadpool(_read, ctx, mission_id)  # off the loop: the database may be slow
    except NotFound as exc:
        await websocket.send_json({"type": "error", "error": exc.message})
        await websocket.close(code=4404)
        return
    except SQLAlchemyError as exc:
        if (away := database_error(exc)) is None:
            raise
        if ctx.missions.get(mission_id) is None:  # nothing to show but what the database holds
            await websocket.send_json({"type": "error", "error": away.message})
            await websocket.close(code=1013)  # try again later
            return
    run = ctx.missions.get(mission_id)
    if run is not None:
        # a page that reconnects while the database is away still follows the team this process flies: the
        # snapshot then carries the run's own state, without the stored mission record
        subscription = run.stream.subscribe(maxsize=STREAM_QUEUE, droppable=is_telemetry_message)
        stored = {"mission": mission.model_dump(mode="json")} if mission is not None else {}
        try:
            await _relay(websocket, {**run.snapshot(), **stored}, subscription)
        finally:
            subscription.close()
    elif mission is None:
        await websocket.close(code=1013)  # the run ended while the database was being asked
    elif mission.state in ACTIVE:  # executed by another worker process: follow what it commits
        tail = mission_feed.tail(ctx.sessions, mission_id)
        try:
            await _relay(websocket, {**_snapshot_of(mission), "mission": mission.model_dump(mode="json")}, tail)
        finally:
            await tail.aclose()
    else:
        await websocket.send_json({"type": "snapshot", **mission.model_dump(mode="json")})
        await websocket.close()


STREAM_HEARTBEAT_S = 2.0
"""A stream silent this long sends ``{"type": "heartbeat"}``: a page tells a quiet mission from a dead link."""
HEARTBEAT = json.dumps({"type": "heartbeat"})


async def _relay(websocket: WebSocket, snapshot: dict[str, Any], messages: AsyncIterator[str]) -> None:
    sending = asyncio.Lock()
    last_sent = time.monotonic()

    async def send(text: str) -> None:
        nonlocal last_sent
        async with sending:
            await websocket.send_text(text)
            last_sent = time.monotonic()

    async def beat() -> None:
        while True:
            await asyncio.sleep(STREAM_HEARTBEAT_S / 4)
            if time.monotonic() - last_sent >= STREAM_HEARTBEAT_S:
                await send(HEARTBEAT)

    beating = asyncio.create_task(beat())
    try:
        await send(json.dumps(snapshot, default=str))
        async for message in messages:
            await send(message)
        beating.cancel()
        await websocket.close()
    except WebSocketDisconnect:
        pass
    finally:
        beating.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):  # a heartbeat into a closed socket
            await beating


def _snapshot_of(mission: MissionRead) -> dict[str, Any]:
    """The owner's snapshot fields, from a mission read back from the database."""
    return {
        "type": "snapshot",
        "mission_id": mission.id,
        "state": mission.state,
        "phase": mission.phase,
        "current_segment": mission.current_segment,
        "segments": mission.segments,
        "awaiting_operator": mission.awaiting_operator,
        "telemetry": {"t_s": mission.mission_time_s, "modules": mission.modules} if mission.modules else None,
    }


@router.get(
    "/{mission_id}/export",
    dependencies=[access("analyst", "analyst")],
    tags=["logs"],
    responses={**READ_ERRORS, **STREAM_DOC},
    response_class=StreamingResponse,
    summary="Everything recorded of one mission: csv (a ZIP of one CSV per table), jsonl or mcap",
)
def export_mission(
    mission_id: PathId,
    ctx: ContextDep,
    format: Literal["csv", "jsonl", "mcap"] = "jsonl",
) -> StreamingResponse:
    try:
        chunks = streamed(log_exports.export_mission(ctx.sessions, mission_id, format))
    except MissionNotFound as exc:
        raise NotFound(str(exc)) from None
    filename = log_exports.mission_export_filename(mission_id, format)
    return StreamingResponse(
        chunks,
        media_type=log_exports.mission_export_media_type(format),
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


@router.get(
    "/{mission_id}/metrics",
    dependencies=[access("analyst", "analyst")],
    tags=["logs"],
    response_model=MissionMetricsRead,
    responses=READ_ERRORS,
    summary="Autonomy ratio (team and per module), interventions, docking, distance and energy by mode",
)
def mission_metrics(mission_id: PathId, session: SessionDep) -> MissionMetricsRead:
    service.get_mission(session, mission_id)
    return MissionMetricsRead(mission_id=mission_id, metrics=compute_mission_metrics(session, mission_id))
