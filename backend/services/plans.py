"""Plans: one cost-to-go per (map, goal, platform, parameters), kept, and read again for every new start."""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from backend.errors import InvalidInput, NotFound
from backend.services.files import ContentStore
from backend.services.maps import get_map_record, load_terrain
from planner.errors import InputError
from planner.plan import Plan, Planner, compare_platforms, plan
from planner.route import Route
from storage.models import MapRecord, PlanRecord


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


def compute_plan(terrain: Any, goal: list[float], starts: list[list[float]], platform: str, params: dict) -> Plan:
    """Blocking: the search (run it in a worker thread)."""
    try:
        return plan(terrain, (goal[0], goal[1]), [(s[0], s[1]) for s in starts], platform=platform, overrides=params)
    except InputError as exc:
        raise InvalidInput(str(exc)) from None


def compute_comparison(terrain: Any, goal: list[float], starts: list[list[float]], params: dict) -> dict[str, Plan]:
    try:
        return compare_platforms(terrain, (goal[0], goal[1]), [(s[0], s[1]) for s in starts], overrides=params)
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
        "starts": record.starts,
        "params": record.params,
        "routes": record.routes,
        "mean_payload_energy_wh": mean("payload_energy_wh"),
        "mean_team_energy_wh": mean("team_energy_wh"),
    }


def planner_for(record: PlanRecord, map_record: MapRecord, store: ContentStore, cache: PlannerCache) -> Planner:
    """The plan's planner from the cache, or rebuilt from the plan's stored inputs (blocking)."""
    planner = cache.get(record.id)
    if planner is None:
        terrain = load_terrain(store, map_record)
        used = {k: v for k, v in record.params.items() if k != "platform"}  # the full set the plan recorded
        planner = Planner(terrain, (record.goal[0], record.goal[1]), platform=record.platform, overrides=used)
        cache.put(record.id, planner)
    return planner


def route_for_start(planner: Planner, start: list[float]) -> Route:
    try:
        return planner.route((start[0], start[1]), "start")
    except InputError as exc:
        raise InvalidInput(str(exc)) from None


def load_map_terrain(session: Session, store: ContentStore, map_id: int) -> tuple[MapRecord, Any]:
    record = get_map_record(session, map_id)
    return record, load_terrain(store, record)
