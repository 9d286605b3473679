"""A mission's alerts, one per root cause, from its events.

A link lost on rover2 makes the running command fail, and the team then holds and asks for an operator: one
incident, one alert ("Link lost to rover2") with what followed listed as its consequences, not four alerts
raised at once. The rules, in order:

- A **cause** (a fault, a collision, a fence breach, a failed docking attempt, the energy check, a lost survey
  map) opens an alert of its own, unless an alert with its key is open already.
- A **consequence** (a failed command, a request for an operator, a re-plan, a mission failure) is added to the
  latest open alert; with none open it opens one itself. A critical consequence makes its alert critical.
- An operator's **own action** (pause, abort, take over) raises nothing; an abort's failed command neither.
- An incident **ends** when an operator resumes or hands back, and when the mission ends: its open alerts are
  cleared. An alert stays until acknowledged, cleared or not; acknowledgements are per alert and recorded.

:func:`judge` is the pure part: an event and the open alerts in, what to do out; :func:`apply` writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from storage.models import AlertRecord

Level = Literal["critical", "warning"]

ENDS_INCIDENT = ("resumed_by_operator", "intervention_end", "mission_completed", "mission_aborted", "mission_failed")
"""Events after which the open alerts are cleared (the mission failure is added to its alert first)."""


@dataclass(frozen=True)
class OpenAlert:
    """What the rules need to know of an alert not yet cleared."""

    id: int
    key: str
    level: Level


@dataclass(frozen=True)
class Raise:
    """Open a new alert."""

    key: str
    level: Level
    text: str
    module: str | None = None


@dataclass(frozen=True)
class Follow:
    """Add a consequence to an open alert (``level`` critical makes the alert critical)."""

    alert_id: int
    text: str
    level: Level


@dataclass(frozen=True)
class Verdict:
    actions: list[Raise | Follow] = field(default_factory=list)
    clear: bool = False
    """Clear every open alert after the actions."""


def judge(kind: str, module: str | None, data: dict[str, Any], open_alerts: list[OpenAlert]) -> Verdict:
    """What event ``kind`` (of ``module``, with ``data``) does to a mission's alerts, ``open_alerts`` oldest
    first."""
    clear = kind in ENDS_INCIDENT
    cause = _cause(kind, module, data)
    if cause is not None:
        same = [a for a in open_alerts if a.key == cause.key]
        if not same:
            return Verdict([cause], clear)
        if kind == "docking_attempt":  # each further failed attempt is listed on the docking alert
            return Verdict([Follow(same[-1].id, _attempt_text(data), "warning")], clear)
        return Verdict([], clear)
    consequence = _consequence(kind, data)
    if consequence is None:
        return Verdict([], clear)
    level, text = consequence
    if open_alerts:
        return Verdict([Follow(open_alerts[-1].id, text, level)], clear)
    return Verdict([Raise(f"{kind}:{module or 'team'}", level, _capital(text), module)], clear)


def _cause(kind: str, module: str | None, data: dict[str, Any]) -> Raise | None:
    who = module or "the team"
    if kind == "fault_raised":
        code = str(data.get("code") or "fault")
        return Raise(f"fault:{who}:{code}", "critical", _fault_text(code, who, data), module)
    if kind == "collision":
        x, y, height = (float(v) for v in data.get("obstacle", (0.0, 0.0, 0.0))[:3])
        text = f"{who} hit something standing at {x:.1f}, {y:.1f} m ({height:.1f} m high): it is lost, the team stops"
        return Raise(f"collision:{who}", "critical", text, module)
    if kind == "fence_breach":
        return Raise(f"fence:{who}", "critical", f"{who} {data.get('reason', 'left the geofence')}", module)
    if kind == "docking_attempt" and not data.get("success", False):
        return Raise("docking", "warning", f"Docking is failing: {_attempt_text(data)}", "payload")
    if kind == "intervention_requested" and data.get("reason") == "battery_reserve":
        return Raise("energy", "critical", f"Battery reserve at risk: {data.get('message', '')}", module)
    if kind == "survey_map_failed":
        return Raise("survey_map", "critical", f"The survey made no map: {data.get('message', '')}", module)
    return None


def _fault_text(code: str, who: str, data: dict[str, Any]) -> str:
    texts = {
        "link_lost": f"Link lost to {who}",
        "low_battery": f"{who} battery below its reserve",
        "module_unresponsive": f"{who} does not answer its setpoints",
        "left_offboard": f"{who} left offboard control: its autopilot took over",
    }
    return texts.get(code, f"Fault on {who}: {data.get('message') or code}")


def _consequence(kind: str, data: dict[str, Any]) -> tuple[Level, str] | None:
    if kind == "segment_failed":
        failure = data.get("failure") or {}
        if failure.get("code") == "aborted":
            return None  # the operator's own abort
        command = str(data.get("command") or "command").replace("_", " ")
        return "critical", f"{command} failed: {failure.get('message', '')}"
    if kind == "intervention_requested":
        return "critical", f"the team holds and asks for an operator ({data.get('reason', 'a command failed')})"
    if kind == "replanned":
        return "warning", f"re-planned ({data.get('reason', '')}): {_wh(data, 'old')} → {_wh(data, 'new')} Wh to go"
    if kind == "replan_failed":
        return "warning", f"no re-plan ({data.get('reason', '')}): {data.get('why', '')}"
    if kind == "mission_failed":
        failure = data.get("failure") or {}
        return "critical", f"mission failed: {failure.get('message', '')}"
    return None


def _attempt_text(data: dict[str, Any]) -> str:
    error = float(data.get("touchdown_error_m", float("nan")))
    return f"attempt {data.get('attempt', '?')} touched down {error:.3f} m off"


def _wh(data: dict[str, Any], which: str) -> str:
    value = data.get(f"{which}_remaining_team_wh")
    return "?" if value is None else f"{float(value):.1f}"


def _capital(text: str) -> str:
    return text[:1].upper() + text[1:]


def apply(
    session: Session, mission_id: int, t_s: float, kind: str, module: str | None, data: dict[str, Any]
) -> list[AlertRecord]:
    """Judge one event of a mission against its open alerts, in the caller's transaction; the alerts changed."""
    rows = list(
        session.scalars(
            select(AlertRecord)
            .where(AlertRecord.mission_id == mission_id, AlertRecord.cleared_t_s.is_(None))
            .order_by(AlertRecord.id)
        )
    )
    verdict = judge(kind, module, data, [OpenAlert(r.id, r.key, r.level) for r in rows])  # type: ignore[arg-type]
    changed: dict[int, AlertRecord] = {}
    by_id = {r.id: r for r in rows}
    for action in verdict.actions:
        if isinstance(action, Raise):
            row = AlertRecord(
                mission_id=mission_id, key=action.key, level=action.level, module=action.module, text=action.text,
                consequences=[], raised_t_s=t_s,
            )  # fmt: skip
            session.add(row)
            session.flush()
            rows.append(row)
            by_id[row.id] = row
        else:
            row = by_id[action.alert_id]
            row.consequences = [*row.consequences, {"t_s": t_s, "text": action.text}]
            if action.level == "critical":
                row.level = "critical"
        changed[row.id] = row
    if verdict.clear:
        for row in rows:
            row.cleared_t_s = t_s
            changed[row.id] = row
    return list(changed.values())


def alert_dict(row: AlertRecord) -> dict[str, Any]:
    """An alert as the API and the stream send it."""
    return {
        "id": row.id,
        "mission_id": row.mission_id,
        "key": row.key,
        "level": row.level,
        "module": row.module,
        "text": row.text,
        "consequences": list(row.consequences or []),
        "raised_t_s": row.raised_t_s,
        "raised_at": row.raised_at.isoformat() if row.raised_at else None,
        "cleared_t_s": row.cleared_t_s,
        "acked_by": row.acked_by,
        "acked_at": row.acked_at.isoformat() if row.acked_at else None,
    }
