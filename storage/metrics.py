"""Mission metrics from stored rows: autonomy ratio, interventions, docking, distance and energy by mode.

Pure functions first (intervals and figures in, numbers out), then :func:`compute_mission_metrics`, which
reads one mission's rows, and :func:`store_mission_metrics`, which keeps the result in ``mission_metrics``.

Units: times are mission seconds (``t_s``, the fleet's clock), distances metres, energies Wh.

The autonomy ratio (paper, after MOSAIC) is ``AR = 1 - T_h / T`` with ``T`` the mission time and ``T_h``
the time under human intervention: the union of the intervention intervals and of the spans in which the
team held for an operator (:func:`held_for_operator`: it asked for help, or was paused, and waited), clipped
to ``[0, T]``, an intervention still open counting up to ``T``. Waiting for an operator is not autonomy.
The team's AR counts every intervention (the team is not autonomous while a person controls any of its
modules); a module's AR counts its own interventions and the team interventions and holds (``module``
null), which govern every module.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from typing import Any, Protocol

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from fleet.commands import REPLANNED, commands_with_replans
from planner.route import Route, Segment, Transition
from storage.models import (
    DockingAttemptRecord,
    EventRecord,
    Intervention,
    MissionMetrics,
    MissionRecord,
    SegmentExecution,
    TelemetrySample,
)

Interval = tuple[float, float | None]
"""``(start_s, end_s)`` in mission seconds; ``end_s`` None while the interval is still open."""
ModuleInterval = tuple[str | None, float, float | None]
"""``(module, start_s, end_s)``; ``module`` None for a team intervention."""

PAYLOAD = "payload"
TEAM = "team"
TRANSITION = "transition"
"""Mode key of segments without a mobility mode (undock, dock...)."""


class MissionNotFound(LookupError):
    """No mission with that id."""


class SegmentLike(Protocol):
    """What the mode and energy totals read from a segment execution (a :class:`SegmentExecution` row)."""

    index: int
    attempt: int
    kind: str
    mode: str | None
    state: str
    started_t_s: float
    ended_t_s: float | None
    length_m: float
    planned_energy_wh: float
    energy_wh: dict[str, Any]


def _check_mission_time(mission_time_s: float) -> None:
    if not math.isfinite(mission_time_s) or mission_time_s < 0:
        raise ValueError(f"mission_time_s must be a finite number >= 0, got {mission_time_s!r}")


def _clip(start_s: float, end_s: float | None, mission_time_s: float) -> tuple[float, float] | None:
    if not math.isfinite(start_s) or (end_s is not None and not math.isfinite(end_s)):
        raise ValueError(f"interventions must have finite times, got ({start_s!r}, {end_s!r})")
    if end_s is not None and end_s < start_s:
        raise ValueError(f"an intervention ends ({end_s} s) before it starts ({start_s} s)")
    begin = max(start_s, 0.0)
    stop = mission_time_s if end_s is None else min(end_s, mission_time_s)
    return (begin, stop) if stop > begin else None


def merge_intervals(intervals: Iterable[Interval], mission_time_s: float) -> list[tuple[float, float]]:
    """The union of ``intervals`` within ``[0, mission_time_s]`` as sorted, disjoint ``(start_s, end_s)``.

    An open interval (``end_s`` None) runs to ``mission_time_s``; intervals that overlap or touch merge;
    intervals left empty by the clipping are dropped. Raises ``ValueError`` for an interval that ends before
    it starts or for non-finite times.
    """
    _check_mission_time(mission_time_s)
    clipped = sorted(span for start, end in intervals if (span := _clip(start, end, mission_time_s)))
    merged: list[tuple[float, float]] = []
    for begin, stop in clipped:
        if merged and begin <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], stop))
        else:
            merged.append((begin, stop))
    return merged


def intervention_time_s(mission_time_s: float, intervals: Iterable[Interval]) -> float:
    """Time under human intervention ``T_h`` (s): the length of the union of ``intervals`` in ``[0, T]``."""
    return sum(stop - begin for begin, stop in merge_intervals(intervals, mission_time_s))


def autonomy_ratio(mission_time_s: float, intervals: Iterable[Interval]) -> float:
    """``AR = 1 - T_h / T`` in ``[0, 1]``; 1.0 for a mission that has not run yet (``T = 0``).

    >>> autonomy_ratio(100.0, [(10.0, 20.0), (15.0, 30.0)])
    0.8
    """
    spent = intervention_time_s(mission_time_s, intervals)
    return 1.0 if mission_time_s == 0 else 1.0 - spent / mission_time_s


def autonomy_ratio_by_module(
    mission_time_s: float, interventions: Iterable[ModuleInterval], modules: Iterable[str]
) -> dict[str, float]:
    """AR of each module: its own interventions and every team intervention (``module`` None) count.

    Returns one entry per name in ``modules`` plus any module that has an intervention, in that order.
    """
    rows = list(interventions)
    team = [(start, end) for module, start, end in rows if module is None]
    names = list(dict.fromkeys([*modules, *(module for module, _, _ in rows if module is not None)]))
    return {
        name: autonomy_ratio(mission_time_s, team + [(start, end) for module, start, end in rows if module == name])
        for name in names
    }


HELD_FOR_OPERATOR = frozenset({"intervention_requested", "paused_by_operator"})
"""Events after which the team holds until a person acts: it asked for help, or an operator paused it."""
OPERATOR_ACTED = frozenset({"intervention_begin", "resumed_by_operator", "abort_requested"})
"""Events that end such a hold (a take-over then counts as its own intervention)."""
HOLD_ENDED = OPERATOR_ACTED | {REPLANNED, "mission_resumed"}
"""...or the executor found its own way on (a docking site that failed, left out by a re-plan), or a mission
interrupted while it held was resumed (a resumed run starts afresh; it asks again if it must)."""


def held_for_operator(events: Iterable[tuple[float, str]]) -> list[Interval]:
    """Spans (s) in which the team held for a person: from an ``intervention_requested`` or
    ``paused_by_operator`` event to the next take-over, resume or abort (open, None, if none came).

    Waiting for an operator is not autonomy: these spans count in ``T_h`` as a take-over does (MOSAIC's AR
    counts the time a person's input governs the team, not only the time a person steers it).

    >>> held_for_operator([(5.0, "intervention_requested"), (8.0, "intervention_begin"), (20.0, "paused_by_operator")])
    [(5.0, 8.0), (20.0, None)]
    """
    spans: list[Interval] = []
    since: float | None = None

    # a request and an action at the same time: the request first, so the action ends it; a resume first of
    # all (it ends the first part's hold, and the resumed run's own request comes after it)
    def order(event: tuple[float, str]) -> tuple[float, int]:
        return event[0], 0 if event[1] == "mission_resumed" else 1 if event[1] in HELD_FOR_OPERATOR else 2

    for t_s, kind in sorted(events, key=order):
        if kind in HELD_FOR_OPERATOR and since is None:
            since = float(t_s)
        elif kind in HOLD_ENDED and since is not None:
            spans.append((since, float(t_s)))
            since = None
    return [*spans, (since, None)] if since is not None else spans


def mean_time_between_interventions(mission_time_s: float, intervals: Iterable[Interval]) -> float | None:
    """Autonomous time divided by the number of intervention spans (s); None when there was no intervention.

    Spans are the merged intervals: overlapping interventions interrupt autonomy once. Autonomous time is
    ``T - T_h``, so a 100 s mission with one 20 s span gives 80 s.
    """
    spans = merge_intervals(intervals, mission_time_s)
    if not spans:
        return None
    return (mission_time_s - sum(stop - begin for begin, stop in spans)) / len(spans)


def intervention_counts(modules: Iterable[str | None]) -> dict[str, int]:
    """Number of interventions per module name (``"team"`` for team interventions), from each one's module."""
    counts: dict[str, int] = {}
    for module in modules:
        key = TEAM if module is None else module
        counts[key] = counts.get(key, 0) + 1
    return counts


def docking_statistics(attempts: Iterable[tuple[float, bool]]) -> dict[str, Any]:
    """Docking success rate and touchdown error statistics from ``(touchdown_error_m, success)`` attempts.

    ``success_rate`` is successes / attempts (None without attempts). Touchdown error (m): mean, sample
    standard deviation (``n - 1``, as the paper's 0.11 +- 0.04 m; None below two attempts), min and max.
    """
    rows = list(attempts)
    errors = [float(error) for error, _ in rows]
    successes = sum(1 for _, success in rows if success)
    return {
        "attempts": len(rows),
        "successes": successes,
        "success_rate": successes / len(rows) if rows else None,
        "touchdown_error_m": {
            "mean": statistics.fmean(errors) if errors else None,
            "std": statistics.stdev(errors) if len(errors) > 1 else None,
            "min": min(errors) if errors else None,
            "max": max(errors) if errors else None,
        },
    }


def _mode_key(mode: str | None) -> str:
    return TRANSITION if mode is None else mode


def mode_totals(segments: Iterable[SegmentLike]) -> dict[str, dict[str, Any]]:
    """Distance, duration and energy per mobility mode, over every execution (retries included).

    Keys are the segments' modes (``"ground"`` and ``"air"`` always present) and ``"transition"`` for
    segments without a mode. Each entry: ``executions``, ``distance_m`` (sum of ``length_m``),
    ``duration_s`` (of ended executions), ``energy_wh`` (team: every module) and ``energy_wh_by_module``.
    """
    totals: dict[str, dict[str, Any]] = {}
    for mode in ("ground", "air"):
        totals[mode] = _empty_mode_total()
    for seg in segments:
        entry = totals.setdefault(_mode_key(seg.mode), _empty_mode_total())
        entry["executions"] += 1
        entry["distance_m"] += float(seg.length_m)
        if seg.ended_t_s is not None:
            entry["duration_s"] += float(seg.ended_t_s) - float(seg.started_t_s)
        for module, wh in (seg.energy_wh or {}).items():
            entry["energy_wh_by_module"][module] = entry["energy_wh_by_module"].get(module, 0.0) + float(wh)
            entry["energy_wh"] += float(wh)
    return totals


def _empty_mode_total() -> dict[str, Any]:
    return {"executions": 0, "distance_m": 0.0, "duration_s": 0.0, "energy_wh": 0.0, "energy_wh_by_module": {}}


def energy_totals(segments: Iterable[SegmentLike], *, planned_route: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Planned against executed energy (Wh).

    Executed energy sums every execution's ``energy_wh`` (failed attempts and retries used energy too).
    ``segments_planned_team_wh`` sums ``planned_energy_wh`` (the team's planned energy of a segment) over
    the segment indices that were executed, each once, so ``executed_over_planned`` compares like with like
    on a mission that stopped early. ``planned_team_wh`` / ``planned_payload_wh`` are the whole route's
    (``team_energy_wh`` / ``payload_energy_wh`` of ``planned_route``), falling back to the segment sum.
    """
    by_module: dict[str, float] = {}
    planned_by_index: dict[int, float] = {}
    for seg in sorted(segments, key=lambda s: (s.index, s.attempt)):
        planned_by_index[seg.index] = float(seg.planned_energy_wh)
        for module, wh in (seg.energy_wh or {}).items():
            by_module[module] = by_module.get(module, 0.0) + float(wh)
    executed = sum(by_module.values())
    segments_planned = sum(planned_by_index.values())
    route = planned_route or {}
    return {
        "planned_team_wh": float(route.get("team_energy_wh", segments_planned)),
        "planned_payload_wh": _float_or_none(route.get("payload_energy_wh")),
        "segments_planned_team_wh": segments_planned,
        "executed_team_wh": executed,
        "executed_payload_wh": by_module.get(PAYLOAD, 0.0),
        "executed_by_module_wh": by_module,
        "executed_over_planned": executed / segments_planned if segments_planned > 0 else None,
    }


PHASES: dict[str, str] = {"drive_assembled": "ground", "undock": "undock", "fly_formation": "flight", "dock": "dock"}
"""Phase of each route command: where an analyst looks when a mission spent more than its plan."""


def energy_by_phase(
    segments: Iterable[SegmentLike],
    planned_route: Mapping[str, Any] | None,
    dock_attempts: Mapping[int, int] | None = None,
    replans: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Executed against planned energy (Wh) per route command and per phase, team and payload.

    ``by_segment``: one entry per executed command index (retries summed), with ``phase``, ``planned_*`` and
    ``executed_*`` for ``team`` and ``payload``. A dock's plan is priced at its expected number of retries;
    with ``dock_attempts`` (``{command index: docking attempts flown}``) its row also has ``attempts`` and
    ``planned_at_attempts_team_wh`` / ``_payload_wh``, the price at the attempts it took, so a retry shows as
    a retry and not as a model error. ``by_phase``: those summed per phase (``ground``, ``undock``,
    ``flight``, ``dock``), with ``team_ratio`` and ``payload_ratio`` (executed over planned; None when
    nothing was planned). Commands are matched to the route's segments and transitions as the executor made
    them (:func:`fleet.commands.commands_with_replans`: after a re-plan in flight, from its ``replans``
    event data, the commands from its first one on are priced by the new route); without a route the
    planned figures are None.
    """
    parts = _planned_parts(planned_route, replans or [])
    rows: dict[int, dict[str, Any]] = {}
    for seg in sorted(segments, key=lambda s: (s.index, s.attempt)):
        row = rows.get(seg.index)
        if row is None:
            row = rows[seg.index] = _phase_row(seg.index, seg.kind, parts.get(seg.index), dock_attempts or {})
        row["executed_team_wh"] += sum(float(wh) for wh in (seg.energy_wh or {}).values())
        row["executed_payload_wh"] += float((seg.energy_wh or {}).get(PAYLOAD, 0.0))
    by_phase: dict[str, dict[str, Any]] = {}
    for row in rows.values():
        total = by_phase.setdefault(row["phase"], dict.fromkeys(_PHASE_FIGURES, 0.0) | {"commands": 0})
        total["commands"] += 1
        for key in _PHASE_FIGURES:
            total[key] += _figure(row, key)
    for total in by_phase.values():
        for who in ("team", "payload"):
            plan, at_attempts = total[f"planned_{who}_wh"], total[f"planned_at_attempts_{who}_wh"]
            total[f"{who}_ratio"] = total[f"executed_{who}_wh"] / plan if plan > 0 else None
            total[f"{who}_ratio_at_attempts"] = total[f"executed_{who}_wh"] / at_attempts if at_attempts > 0 else None
    return {"by_segment": list(rows.values()), "by_phase": by_phase}


_PHASE_FIGURES = (
    "planned_team_wh", "executed_team_wh", "planned_payload_wh", "executed_payload_wh",
    "planned_at_attempts_team_wh", "planned_at_attempts_payload_wh",
)  # fmt: skip
_PLANNED_AS = {"planned_at_attempts_team_wh": "planned_team_wh", "planned_at_attempts_payload_wh": "planned_payload_wh"}


def _figure(row: Mapping[str, Any], key: str) -> float:
    """A row's figure (0 when nothing was planned); a command that does not dock was planned at its
    attempts as it was planned."""
    return float(row.get(key, row.get(_PLANNED_AS.get(key, key))) or 0.0)


def _phase_row(
    index: int, kind: str, part: Segment | Transition | None, dock_attempts: Mapping[int, int]
) -> dict[str, Any]:
    row: dict[str, Any] = {
        "index": index, "kind": kind, "phase": PHASES.get(kind, "other"),
        "planned_team_wh": None if part is None else float(part.team_energy_wh),
        "planned_payload_wh": None if part is None else float(part.payload_energy_wh),
        "executed_team_wh": 0.0, "executed_payload_wh": 0.0,
    }  # fmt: skip
    if isinstance(part, Transition) and part.kind == "dock" and index in dock_attempts:
        team, payload = part.energy_at_attempts(dock_attempts[index])
        row |= {"attempts": dock_attempts[index], "planned_at_attempts_team_wh": team,
                "planned_at_attempts_payload_wh": payload}  # fmt: skip
    return row


def _planned_parts(
    planned_route: Mapping[str, Any] | None, replans: list[dict[str, Any]]
) -> dict[int, Segment | Transition]:
    """``{command index: the route segment or transition it flies}`` of a stored route and its re-plans
    (empty if it has none)."""
    if not planned_route:
        return {}
    try:
        commands, pieces = commands_with_replans(Route.from_dict(dict(planned_route)), replans)
    except (KeyError, TypeError, ValueError):
        return {}
    out: dict[int, Segment | Transition] = {}
    for k, command in enumerate(commands):
        route = next(r for start, r in reversed(pieces) if start <= k)
        if command.segment_index is not None:
            out[k] = route.segments[command.segment_index]
        elif command.transition_index is not None:
            out[k] = route.transitions[command.transition_index]
    return out


def _float_or_none(value: Any) -> float | None:
    return None if value is None else float(value)


def _planned_route(mission: MissionRecord) -> Mapping[str, Any] | None:
    routes = mission.plan.routes if mission.plan is not None else []
    if 0 <= mission.route_index < len(routes) and isinstance(routes[mission.route_index], Mapping):
        return routes[mission.route_index]  # type: ignore[no-any-return]
    return None


def _mission_modules(session: Session, mission_id: int) -> list[str]:
    stmt = select(TelemetrySample.module).where(TelemetrySample.mission_id == mission_id).distinct()
    return sorted(session.scalars(stmt))


def stored_charge(session: Session, mission_id: int) -> dict[str, float]:
    """Each module's state of charge (0..1) in the mission's last stored telemetry: where a resumed mission's
    batteries stand."""
    last = (
        select(TelemetrySample.module, func.max(TelemetrySample.t_s).label("t_s"))
        .where(TelemetrySample.mission_id == mission_id)
        .group_by(TelemetrySample.module)
        .subquery()
    )
    stmt = select(TelemetrySample.module, TelemetrySample.battery_fraction).join(
        last, (TelemetrySample.module == last.c.module) & (TelemetrySample.t_s == last.c.t_s)
    )
    return {module: float(soc) for module, soc in session.execute(stmt.where(TelemetrySample.mission_id == mission_id))}


def stored_end_t(session: Session, mission_id: int) -> float:
    """The latest mission time (s) anything of the mission was stored at: where a resumed mission's clock goes
    on from."""
    mission = session.get(MissionRecord, mission_id)
    times = [
        float(mission.mission_time_s) if mission is not None else 0.0,
        session.scalar(select(func.max(TelemetrySample.t_s)).where(TelemetrySample.mission_id == mission_id)),
        session.scalar(select(func.max(EventRecord.t_s)).where(EventRecord.mission_id == mission_id)),
    ]
    return max(float(t) for t in times if t is not None)


def stored_replans(session: Session, mission_id: int, *, with_time: bool = False) -> list[dict[str, Any]]:
    """The data of a mission's ``replanned`` events, in order (see :mod:`backend.missions.replan`); with
    ``with_time``, each with its event's ``t_s``."""
    stmt = (
        select(EventRecord.t_s, EventRecord.data)
        .where(EventRecord.mission_id == mission_id, EventRecord.kind == REPLANNED)
        .order_by(EventRecord.t_s, EventRecord.id)
    )
    return [{**data, "t_s": t_s} if with_time else dict(data) for t_s, data in session.execute(stmt)]


def _dock_attempts(session: Session, mission_id: int) -> dict[int, int]:
    """``{command index: docking attempts}`` of a mission's docks."""
    stmt = (
        select(DockingAttemptRecord.segment_index, func.count())
        .where(DockingAttemptRecord.mission_id == mission_id)
        .group_by(DockingAttemptRecord.segment_index)
    )
    return {int(index): int(n) for index, n in session.execute(stmt).all()}


def stored_holds(session: Session, mission_id: int) -> list[Interval]:
    """:func:`held_for_operator` of a mission's stored events; a stored take-over ends a hold as its
    ``intervention_begin`` event does (rows written without that event count too)."""
    stmt = (
        select(EventRecord.t_s, EventRecord.kind)
        .where(EventRecord.mission_id == mission_id, EventRecord.kind.in_(sorted(HELD_FOR_OPERATOR | HOLD_ENDED)))
        .order_by(EventRecord.t_s, EventRecord.id)
    )
    events = [(float(t_s), str(kind)) for t_s, kind in session.execute(stmt).all()]
    starts = session.scalars(select(Intervention.started_t_s).where(Intervention.mission_id == mission_id)).all()
    return held_for_operator([*events, *((float(t_s), "intervention_begin") for t_s in starts)])


def _count_events(session: Session, mission_id: int, kind: str) -> int:
    stmt = (
        select(func.count())
        .select_from(EventRecord)
        .where(EventRecord.mission_id == mission_id, EventRecord.kind == kind)
    )
    return int(session.scalar(stmt) or 0)


def _world_events(session: Session, mission_id: int, kind: str) -> list[dict[str, Any]]:
    """A mission's collisions or fence breaches: when, which module, where (and what it met, or why)."""
    rows = session.execute(
        select(EventRecord.t_s, EventRecord.module, EventRecord.data)
        .where(EventRecord.mission_id == mission_id, EventRecord.kind == kind)
        .order_by(EventRecord.t_s, EventRecord.id)
    ).all()
    keep = ("position", "obstacle", "position_m", "reason")
    return [
        {"t_s": row.t_s, "module": row.module, **{k: v for k, v in (row.data or {}).items() if k in keep}}
        for row in rows
    ]


def compute_mission_metrics(session: Session, mission_id: int) -> dict[str, Any]:
    """Every metric of one mission from its stored rows, as a JSON-ready dict (see the module docstring).

    Keys: ``mission_time_s``, ``autonomy_ratio``, ``autonomy_ratio_by_module`` (modules seen in telemetry,
    segment energies or interventions), ``intervention_time_s`` (take-overs), ``held_for_operator_s`` (the team
    held for an operator, :func:`held_for_operator`; both count in the AR), ``interventions``,
    ``interventions_by_module``, ``interventions_requested_by_system`` (take-overs that answered a request),
    ``interventions_requested`` (the times the team asked for an operator, answered or not),
    ``mean_time_between_interventions_s``, ``docking`` (:func:`docking_statistics`), ``by_mode``
    (:func:`mode_totals`), ``energy`` (:func:`energy_totals`, against the route as planned), ``energy_by_phase``
    (:func:`energy_by_phase`, each command against the route it came from), ``replans`` (re-plans in flight),
    ``collisions`` and ``fence_breaches`` (each: ``t_s``, ``module``, where, and what it met or why) and
    ``segments`` (executions per state).
    Raises :class:`MissionNotFound`.
    """
    mission = session.get(MissionRecord, mission_id)
    if mission is None:
        raise MissionNotFound(f"mission {mission_id} not found")
    mission_time_s = float(mission.mission_time_s)
    interventions = session.execute(
        select(Intervention.module, Intervention.started_t_s, Intervention.ended_t_s, Intervention.requested_by_system)
        .where(Intervention.mission_id == mission_id)
        .order_by(Intervention.started_t_s, Intervention.id)
    ).all()
    spans: list[ModuleInterval] = [(row.module, row.started_t_s, row.ended_t_s) for row in interventions]
    intervals = [(start, end) for _, start, end in spans]
    held = stored_holds(session, mission_id)
    replans = stored_replans(session, mission_id)
    human = [*intervals, *held]  # T_h: take-overs and holds for an operator
    attempts = session.execute(
        select(DockingAttemptRecord.touchdown_error_m, DockingAttemptRecord.success)
        .where(DockingAttemptRecord.mission_id == mission_id)
        .order_by(DockingAttemptRecord.t_s, DockingAttemptRecord.id)
    ).all()
    segments = session.scalars(
        select(SegmentExecution)
        .where(SegmentExecution.mission_id == mission_id)
        .order_by(SegmentExecution.index, SegmentExecution.attempt, SegmentExecution.id)
    ).all()
    modules = _mission_modules(session, mission_id)
    modules += sorted({m for seg in segments for m in (seg.energy_wh or {})} - set(modules))
    segment_states: dict[str, int] = {}
    for seg in segments:
        segment_states[seg.state] = segment_states.get(seg.state, 0) + 1
    return {
        "mission_time_s": mission_time_s,
        "autonomy_ratio": autonomy_ratio(mission_time_s, human),
        "autonomy_ratio_by_module": autonomy_ratio_by_module(
            mission_time_s, [*spans, *((None, start, end) for start, end in held)], modules
        ),
        "intervention_time_s": intervention_time_s(mission_time_s, intervals),
        "held_for_operator_s": intervention_time_s(mission_time_s, held),
        "interventions": len(spans),
        "interventions_by_module": intervention_counts(module for module, _, _ in spans),
        "interventions_requested_by_system": sum(1 for row in interventions if row.requested_by_system),
        "interventions_requested": _count_events(session, mission_id, "intervention_requested"),
        "mean_time_between_interventions_s": mean_time_between_interventions(mission_time_s, intervals),
        "docking": docking_statistics((row.touchdown_error_m, row.success) for row in attempts),
        "by_mode": mode_totals(segments),
        "energy": energy_totals(segments, planned_route=_planned_route(mission)),
        "energy_by_phase": energy_by_phase(
            segments, _planned_route(mission), _dock_attempts(session, mission_id), replans
        ),
        "replans": len(replans),
        "collisions": _world_events(session, mission_id, "collision"),
        "fence_breaches": _world_events(session, mission_id, "fence_breach"),
        "segments": {"executions": len(segments), "by_state": segment_states},
    }


def store_mission_metrics(session: Session, mission_id: int) -> MissionMetrics:
    """Compute the mission's metrics and insert or update its ``mission_metrics`` row (flushed, not committed)."""
    metrics = compute_mission_metrics(session, mission_id)
    row = session.get(MissionMetrics, mission_id)
    if row is None:
        row = MissionMetrics(mission_id=mission_id, metrics=metrics, computed_at=datetime.now(UTC))
        session.add(row)
    else:
        row.metrics = metrics
        row.computed_at = datetime.now(UTC)
    session.flush()
    return row
