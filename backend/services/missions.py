"""Missions: create from a plan, read state (with the autonomy ratio so far), list with filters."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend import mission_feed as feed
from backend.auth import Forbidden
from backend.errors import InvalidInput, NotFound
from backend.missions.manager import MissionManager
from backend.missions.state import ACTIVE, MissionState
from backend.services import surveys
from backend.services.files import ContentStore
from backend.services.maps import get_map_record, load_terrain
from fleet.adapter import adapter_class
from fleet.commands import commands_with_replans
from planner.platforms import default_platform_params, recorded_params
from planner.route import Route
from storage.metrics import autonomy_ratio, stored_holds, stored_replans
from storage.models import EventRecord, Intervention, MissionRecord, PlanRecord, SegmentExecution

EXECUTABLE_PLATFORMS = ("harp", "ground")


def create_mission(
    session: Session,
    *,
    plan_id: int,
    route_index: int,
    fleet: str,
    fleet_options: dict[str, Any],
    mavlink_allow: tuple[str, ...] = (),
) -> MissionRecord:
    """A new mission on ``plan_id``'s route; ``mavlink_allow``: the connection patterns a ``mavlink`` fleet's
    ``connections`` may use (``HARP_MAVLINK_ALLOW``), so that an operator cannot make the server a proxy."""
    plan = session.get(PlanRecord, plan_id)
    if plan is None:
        raise NotFound(f"plan {plan_id} not found")
    if route_index >= len(plan.routes):
        raise InvalidInput(f"plan {plan_id} has {len(plan.routes)} route(s); route_index {route_index} does not exist")
    if plan.platform not in EXECUTABLE_PLATFORMS:
        raise InvalidInput(
            f"plan {plan_id} is a {plan.platform} baseline, made for comparison; the HARP team executes harp and "
            "ground plans"
        )
    route = Route.from_dict(plan.routes[route_index])
    if not route.feasible:
        raise InvalidInput(f"route {route_index} of plan {plan_id} is infeasible ({route.reason})")
    _check_fleet(fleet, fleet_options, mavlink_allow)
    mission = MissionRecord(
        plan_id=plan_id,
        map_id=plan.map_id,
        route_index=route_index,
        fleet=fleet,
        fleet_options=fleet_options,
        state=MissionState.CREATED,
    )
    session.add(mission)
    session.flush()
    return mission


def create_survey_mission(
    session: Session,
    store: ContentStore,
    request: dict[str, Any],
    *,
    fleet: str,
    fleet_options: dict[str, Any],
    mavlink_allow: tuple[str, ...] = (),
) -> MissionRecord:
    """A new survey mission over an area of map ``request["map_id"]`` (the :class:`~backend.schemas.
    SurveyCreate` fields); :class:`InvalidInput` naming why an area cannot be flown."""
    record = get_map_record(session, request["map_id"])
    terrain = load_terrain(store, record)
    survey = surveys.survey_request(terrain, request, default_platform_params("harp").energy)
    _check_fleet(fleet, fleet_options, mavlink_allow)
    if fleet == "mavlink" and terrain.geo_origin is None and "geo_origin" not in fleet_options:
        raise InvalidInput(
            f"map {record.id} has no geo origin: a MAVLink scout flies in WGS84 (give fleet_options.geo_origin)"
        )
    mission = MissionRecord(
        kind="survey", map_id=record.id, survey=survey, fleet=fleet, fleet_options=fleet_options,
        state=MissionState.CREATED,
    )  # fmt: skip
    session.add(mission)
    session.flush()
    return mission


def _check_fleet(fleet: str, fleet_options: dict[str, Any], mavlink_allow: tuple[str, ...]) -> None:
    try:
        adapter_class(fleet).check_options(fleet_options)
    except ValueError as exc:
        raise InvalidInput(str(exc)) from None
    if fleet == "mavlink":  # a server policy, not the backend's: which links an operator may make it open
        _check_connections(fleet_options.get("connections"), mavlink_allow)


def _check_connections(connections: Any, allow: tuple[str, ...]) -> None:
    from fleet.mavlink.transport import connection_allowed

    if connections is None:
        return  # the adapter's defaults: loopback UDP
    if not isinstance(connections, dict) or not all(isinstance(v, str) for v in connections.values()):
        raise InvalidInput("fleet_options.connections must map module names to connection strings")
    for module, url in connections.items():
        try:
            allowed = connection_allowed(url, allow)
        except ValueError as exc:
            raise InvalidInput(f"fleet_options.connections.{module}: {exc}") from None
        if not allowed:
            raise Forbidden(
                f"fleet_options.connections.{module}: {url!r} is not in HARP_MAVLINK_ALLOW ({', '.join(allow)})"
            )


def get_mission(session: Session, mission_id: int) -> MissionRecord:
    mission = session.get(MissionRecord, mission_id)
    if mission is None:
        raise NotFound(f"mission {mission_id} not found")
    return mission


def list_missions(
    session: Session,
    *,
    state: str | None = None,
    map_id: int | None = None,
    since: datetime | None = None,
    until: datetime | None = None,
    limit: int = 100,
) -> list[MissionRecord]:
    query = select(MissionRecord).order_by(MissionRecord.id.desc()).limit(limit)
    if state:
        query = query.where(MissionRecord.state == state)
    if map_id is not None:
        query = query.where(MissionRecord.map_id == map_id)
    if since is not None:
        query = query.where(MissionRecord.created_at >= since)
    if until is not None:
        query = query.where(MissionRecord.created_at < until)
    return list(session.scalars(query))


def intervals(session: Session, mission_id: int) -> list[Intervention]:
    return list(
        session.scalars(select(Intervention).where(Intervention.mission_id == mission_id).order_by(Intervention.id))
    )


def mission_read(
    session: Session, mission: MissionRecord, manager: MissionManager, *, final_modules: bool = False
) -> dict[str, Any]:
    """A mission as the API reads it; ``final_modules``: an ended mission's modules as last recorded (one
    mission's read, not a list's)."""
    run = manager.get(mission.id)
    live = run.snapshot() if run is not None else None
    mission_time = run.t_s if run is not None else mission.mission_time_s
    taken = intervals(session, mission.id)
    spans = [(iv.started_t_s, iv.ended_t_s) for iv in taken]
    spans += stored_holds(session, mission.id)  # waiting for an operator is not autonomy
    plan = session.get(PlanRecord, mission.plan_id) if mission.plan_id is not None else None
    replans = stored_replans(session, mission.id, with_time=True)
    planned = Route.from_dict(plan.routes[mission.route_index]) if plan else None
    segments = len(commands_with_replans(planned, replans)[0]) if planned is not None else 0
    if mission.kind == "survey":
        segments = 1
    if live is not None and mission.ended_at is None:  # a run's last moments: its final row is the truth
        assert run is not None
        now = {k: live[k] for k in ("state", "phase", "current_segment", "awaiting_operator")}
        now |= {"modules": (live["telemetry"] or {}).get("modules", []), "open_intervention": run.open_intervention}
    elif mission.state in ACTIVE:  # executed by another worker process: as it committed it
        now = {
            "state": mission.state,
            "phase": mission.phase,
            "current_segment": mission.current_segment,
            "awaiting_operator": mission.awaiting_operator,
            "modules": feed.latest_modules(session, mission.id),
            "open_intervention": feed.open_intervention(session, mission.id),
        }
    else:
        now = {"state": mission.state, "phase": None, "current_segment": mission.current_segment}
        modules = feed.latest_modules(session, mission.id) if final_modules else []
        now |= {"awaiting_operator": False, "modules": modules, "open_intervention": None}
    survey = {k: v for k, v in mission.survey.items() if k != "command"} if mission.survey else None
    return {
        "id": mission.id,
        "kind": mission.kind,
        "plan_id": mission.plan_id,
        "map_id": mission.map_id,
        "survey": survey,
        "result_map_id": mission.result_map_id,
        "route_index": mission.route_index,
        "fleet": mission.fleet,
        "fleet_options": mission.fleet_options,
        "created_at": mission.created_at,
        "started_at": mission.started_at,
        "ended_at": mission.ended_at,
        "mission_time_s": mission_time,
        "last_completed_segment": mission.last_completed_segment,
        "segments": segments,
        "autonomy_ratio": autonomy_ratio(mission_time, spans) if mission_time > 0 else None,
        "failure": mission.failure,
        **now,
        "control": _control(taken, now["open_intervention"]),
        "paused_by": _paused_by(session, mission.id) if now["state"] == MissionState.PAUSED else None,
        "battery_wh": _battery_wh(plan),
        "replans": replans,
    }


def mission_time(session: Session, manager: MissionManager, mission_id: int) -> float:
    """The mission's clock now: its run's, or as last stored."""
    run = manager.get(mission_id)
    if run is not None:
        return float(run.t_s)
    return float(session.scalar(select(MissionRecord.mission_time_s).where(MissionRecord.id == mission_id)) or 0.0)


def _paused_by(session: Session, mission_id: int) -> str | None:
    """Who paused a paused mission (its latest pause), or None when the team holds by itself."""
    kinds = ("paused_by_operator", "resumed_by_operator")
    last = session.scalar(
        select(EventRecord)
        .where(EventRecord.mission_id == mission_id, EventRecord.kind.in_(kinds))
        .order_by(EventRecord.id.desc())
        .limit(1)
    )
    if last is None or last.kind != "paused_by_operator":
        return None
    return str(last.data.get("operator") or "an operator")


def _control(taken: list[Intervention], open_id: int | None) -> dict[str, Any] | None:
    """Who holds control now (the open intervention: operator, module, reason, since when), None: autonomy."""
    row = next((iv for iv in taken if iv.id == open_id), None)
    if row is None:
        return None
    return {"operator": row.operator, "module": row.module, "reason": row.reason, "since_t_s": row.started_t_s}


def _battery_wh(plan: PlanRecord | None) -> dict[str, float]:
    """Each module's battery capacity (Wh) as the plan was made with (its energy parameters; a survey's: the
    defaults it was priced with)."""
    energy = recorded_params(plan.params or {}).energy if plan else default_platform_params("harp").energy
    kinds = {"scout": "scout", "payload": "payload", **{f"rover{k}": "rover" for k in range(1, 5)}}
    return {name: round(energy.module(kind).battery_wh, 3) for name, kind in kinds.items()}


def segment_rows(session: Session, mission_id: int) -> list[SegmentExecution]:
    query = select(SegmentExecution).where(SegmentExecution.mission_id == mission_id).order_by(SegmentExecution.id)
    return list(session.scalars(query))
