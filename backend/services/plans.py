"""Plans: one cost-to-go per (map, goal, platform, parameters), kept, and read again for every new start."""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any

import numpy as np
from sqlalchemy import Row, func, select
from sqlalchemy.orm import Session

from backend.errors import InvalidInput, NotFound
from backend.services.files import ContentStore
from backend.services.maps import get_map_record, load_terrain, map_fence

__all__ = ["get_map_record"]
from planner.errors import InputError
from planner.fence import Fence, fence_from_geojson
from planner.plan import Plan, Planner, compare_platforms, compile_kernels, plan
from planner.route import Route
from storage.models import MapRecord, PlanRecord, PlanRoute

_kernels_ready = threading.Event()
_kernels_lock = threading.Lock()


def prepare_planner_kernels() -> None:
    """Blocking, once per process: :func:`planner.plan.compile_kernels` before any mission runs."""
    with _kernels_lock:
        if not _kernels_ready.is_set():
            compile_kernels()
            _kernels_ready.set()


class PlannerCache:
    """The last few :class:`Planner` objects by plan id: a new start costs milliseconds, not a new search.

    A plan whose planner was evicted (or made by an earlier server) is planned again from its stored inputs;
    the search is deterministic, so the routes are the same.
    """

    def __init__(self, size: int = 8) -> None:
        self.size = size
        self._items: OrderedDict[int, Planner] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, plan_id: int) -> Planner | None:
        with self._lock:
            planner = self._items.get(plan_id)
            if planner is not None:
                self._items.move_to_end(plan_id)
            return planner

    def put(self, plan_id: int, planner: Planner) -> None:
        with self._lock:
            self._items[plan_id] = planner
            self._items.move_to_end(plan_id)
            while len(self._items) > self.size:
                self._items.popitem(last=False)


def compute_plan(
    terrain: Any, goal: list[float], starts: list[list[float]], platform: str, params: dict, fence: Fence | None
) -> Plan:
    """Blocking: the search (run it in a worker thread), inside the map's ``fence``."""
    xy = [(s[0], s[1]) for s in starts]
    try:
        return plan(terrain, (goal[0], goal[1]), xy, platform=platform, overrides=params, fence=fence)
    except InputError as exc:
        raise InvalidInput(str(exc)) from None


def compute_comparison(
    terrain: Any, goal: list[float], starts: list[list[float]], params: dict, fence: Fence | None
) -> dict[str, Plan]:
    xy = [(s[0], s[1]) for s in starts]
    try:
        return compare_platforms(terrain, (goal[0], goal[1]), xy, overrides=params, fence=fence)
    except InputError as exc:
        raise InvalidInput(str(exc)) from None


def record_plan(session: Session, store: ContentStore, map_id: int, result: Plan) -> PlanRecord:
    layers = {
        "cost_to_go_ground": result.planner.ground_layer(),
        "cost_to_go_air": result.planner.air_layer(),
    }
    record = PlanRecord(
        map_id=map_id,
        platform=result.platform,
        goal=[result.goal[0], result.goal[1]],
        starts=[[r.start[0], r.start[1]] for r in result.routes],
        params=result.params.to_dict(),
        fence=None if result.planner.fence is None else result.planner.fence.to_geojson(),
        routes=[r.to_dict() for r in result.routes],
        cost_to_go_hash=store.put_arrays("cost_to_go", layers),
    )
    session.add(record)
    session.flush()
    return record


def get_plan_record(session: Session, plan_id: int) -> PlanRecord:
    record = session.get(PlanRecord, plan_id)
    if record is None:
        raise NotFound(f"plan {plan_id} not found")
    return record


def plan_read(record: PlanRecord) -> dict[str, Any]:
    feasible = [r for r in record.routes if r["feasible"]]

    def mean(key: str) -> float | None:
        return float(np.mean([r[key] for r in feasible])) if feasible else None

    return {
        "id": record.id,
        "map_id": record.map_id,
        "created_at": record.created_at,
        "platform": record.platform,
        "goal": record.goal,
        "starts": [r["start"] for r in record.routes],  # those the plan was made with, then those added
        "params": record.params,
        "fence": record.fence,
        "routes": record.routes,
        "mean_payload_energy_wh": mean("payload_energy_wh"),
        "mean_team_energy_wh": mean("team_energy_wh"),
    }


def plan_inputs(session: Session, plan_id: int) -> Row[Any]:
    """What a plan was made from (map, goal, platform, parameters), without loading its routes."""
    query = select(
        PlanRecord.id, PlanRecord.map_id, PlanRecord.goal, PlanRecord.platform, PlanRecord.params, PlanRecord.fence
    )
    inputs = session.execute(query.where(PlanRecord.id == plan_id)).one_or_none()
    if inputs is None:
        raise NotFound(f"plan {plan_id} not found")
    return inputs


def rebuild_planner(inputs: Row[Any], map_record: MapRecord, store: ContentStore, cache: PlannerCache) -> Planner:
    """Plan again from a plan's stored inputs (blocking), and cache it."""
    terrain = load_terrain(store, map_record)
    used = {k: v for k, v in inputs.params.items() if k != "platform"}  # the full set the plan recorded
    fence = fence_from_geojson(inputs.fence) if inputs.fence else None
    goal = (inputs.goal[0], inputs.goal[1])
    planner = Planner(terrain, goal, platform=inputs.platform, overrides=used, fence=fence)
    cache.put(inputs.id, planner)
    return planner


def planner_of(sessions: Any, store: ContentStore, cache: PlannerCache, plan_id: int) -> Planner:
    """Blocking: the :class:`Planner` of a stored plan, cached or planned again from its inputs (seconds on a
    large map: run it in a worker thread)."""
    planner = cache.get(plan_id)
    if planner is not None:
        return planner
    with sessions() as session:
        inputs = plan_inputs(session, plan_id)
        map_record = get_map_record(session, inputs.map_id)
    return rebuild_planner(inputs, map_record, store, cache)


def append_route(session: Session, plan_id: int, route: Route) -> PlanRoute:
    """One more start's route on a plan: a new row; the plan's other routes are neither read nor rewritten."""
    count = session.scalar(select(func.count()).select_from(PlanRoute).where(PlanRoute.plan_id == plan_id)) or 0
    row = PlanRoute(plan_id=plan_id, index=count, start=list(route.start), route=route.to_dict())
    session.add(row)
    return row


def route_for_start(planner: Planner, start: list[float]) -> Route:
    try:
        return planner.route((start[0], start[1]), "start")
    except InputError as exc:
        raise InvalidInput(str(exc)) from None


def load_map_terrain(session: Session, store: ContentStore, map_id: int) -> tuple[MapRecord, Any, Fence | None]:
    """A map's record, its terrain and its site fence (the fence plans on it stay inside)."""
    record = get_map_record(session, map_id)
    return record, load_terrain(store, record), map_fence(record)
