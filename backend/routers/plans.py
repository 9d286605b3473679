"""Plans: create on a map, compare the four platforms, read, and add a start on the stored cost-to-go."""

from __future__ import annotations

from fastapi import APIRouter, status

from backend.auth import access
from backend.context import AppContext
from backend.deps import ContextDep, PathId
from backend.schemas import (
    CompareRead,
    ComparisonReport,
    ErrorBody,
    PlanCompare,
    PlanCreate,
    PlanRead,
    RouteBody,
    StartAdd,
)
from backend.services import plans as service
from planner.report import comparison_report

router = APIRouter(prefix="/plans", tags=["plans"], dependencies=[access("viewer", "operator")])
ERRORS = {404: {"model": ErrorBody}, 422: {"model": ErrorBody}, 503: {"model": ErrorBody}}


@router.post(
    "",
    response_model=PlanRead,
    status_code=status.HTTP_201_CREATED,
    responses=ERRORS,
    summary="Plan minimum-energy routes (and mobility modes) from each start to the goal",
)
async def create_plan(body: PlanCreate, ctx: ContextDep) -> PlanRead:
    return await ctx.heavy.run(_create_plan, body, ctx)


def _create_plan(body: PlanCreate, ctx: AppContext) -> PlanRead:
    """Load the map, search, store the plan and its cost-to-go: all of it off the event loop."""
    with ctx.sessions() as session:
        _, terrain, fence = service.load_map_terrain(session, ctx.store, body.map_id)
    result = service.compute_plan(terrain, body.goal, body.starts, body.platform, body.params, fence)
    with ctx.sessions() as session, session.begin():
        record = service.record_plan(session, ctx.store, body.map_id, result)
        ctx.planners.put(record.id, result.planner)
        return PlanRead.model_validate(service.plan_read(record))


@router.post(
    "/compare",
    response_model=CompareRead,
    status_code=status.HTTP_201_CREATED,
    responses=ERRORS,
    summary="HARP against the monolithic, aerial-only and ground-only baselines on the same inputs",
)
async def compare(body: PlanCompare, ctx: ContextDep) -> CompareRead:
    return await ctx.heavy.run(_compare, body, ctx)


def _compare(body: PlanCompare, ctx: AppContext) -> CompareRead:
    with ctx.sessions() as session:
        _, terrain, fence = service.load_map_terrain(session, ctx.store, body.map_id)
    results = service.compute_comparison(terrain, body.goal, body.starts, body.params, fence)
    plans = []
    with ctx.sessions() as session, session.begin():
        for result in results.values():
            record = service.record_plan(session, ctx.store, body.map_id, result)
            ctx.planners.put(record.id, result.planner)
            plans.append(PlanRead.model_validate(service.plan_read(record)))
    goal, starts = (body.goal[0], body.goal[1]), [(s[0], s[1]) for s in body.starts]
    report = ComparisonReport.model_validate(comparison_report(results, goal, starts))
    return CompareRead(map_id=body.map_id, goal=body.goal, starts=body.starts, platforms=plans, report=report)


@router.get("/{plan_id}", response_model=PlanRead, responses=ERRORS, summary="A plan: inputs, parameters, routes")
def get_plan(plan_id: PathId, ctx: ContextDep) -> PlanRead:
    with ctx.sessions() as session:
        return PlanRead.model_validate(service.plan_read(service.get_plan_record(session, plan_id)))


@router.post(
    "/{plan_id}/starts",
    response_model=RouteBody,
    status_code=status.HTTP_201_CREATED,
    responses=ERRORS,
    summary="Add a start: its route is read from the plan's existing cost-to-go (no new search)",
)
async def add_start(plan_id: PathId, body: StartAdd, ctx: ContextDep) -> RouteBody:
    planner = ctx.planners.get(plan_id)
    if planner is None:
        planner = await ctx.heavy.run(service.planner_of, ctx.sessions, ctx.store, ctx.planners, plan_id)
    route = service.route_for_start(planner, body.start)
    with ctx.sessions() as session, session.begin():
        service.append_route(session, plan_id, route)
    return RouteBody.model_validate(route.to_dict())
