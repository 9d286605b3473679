"""A mission's live state and stream as read from the database, for processes that do not execute it.

With several API workers, a client may reach a worker other than the mission's owner
(:mod:`backend.coordination`). That worker reads what the owner commits: the mission row (state, phase,
segment, lease-renewed mission time), the latest telemetry samples and the events, and streams them in
the owner's message format. Telemetry arrives at the recorded rate (``HARP_TELEMETRY_RATE_HZ``) instead
of the fleet's, and a client that falls behind skips to the newest frames; events are never skipped.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator, Sequence
from itertools import groupby
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from backend.missions.state import ACTIVE
from fleet.telemetry import ModuleTelemetry, TeamTelemetry
from storage.models import EventRecord, Intervention, MissionRecord, TelemetrySample

TAIL_POLL_S = 0.1
"""How often a stream of a mission executed elsewhere looks for new rows."""
TAIL_TELEMETRY_ROWS = 600
"""Most telemetry rows sent per poll (100 frames of 6 modules); older unsent rows are skipped."""
TAIL_EVENTS = 1000
"""Most events read per poll (the rest follow at the next)."""


def sample_to_module(row: TelemetrySample) -> ModuleTelemetry:
    """A stored sample as the fleet reported it."""
    return ModuleTelemetry(
        module=row.module,
        t_s=row.t_s,
        position_m=(row.x_m, row.y_m, row.z_m),
        yaw_deg=row.yaw_deg,
        velocity_mps=(row.vx_mps, row.vy_mps, row.vz_mps),
        mode=row.mode,  # type: ignore[arg-type]
        locks=tuple(bool(v) for v in row.locks or ()),
        battery_soc=row.battery_fraction,
        energy_used_wh=row.energy_used_wh,
        link="ok" if row.link_ok else "lost",
        geo=None if row.lat_deg is None else (row.lat_deg, row.lon_deg or 0.0, row.alt_m or 0.0),
    )


def module_dict(row: TelemetrySample) -> dict[str, Any]:
    """A stored sample in the shape of :meth:`fleet.telemetry.ModuleTelemetry.to_dict`."""
    return sample_to_module(row).to_dict()


def frames_of(rows: Sequence[TelemetrySample]) -> list[TeamTelemetry]:
    """Stored samples (in id order) as team frames: the modules recorded at one instant form one frame."""
    instants = groupby(rows, key=lambda r: r.t_s)
    return [TeamTelemetry(t_s, tuple(sample_to_module(r) for r in group)) for t_s, group in instants]


def samples_after(session: Session, mission_id: int, after_id: int, limit: int) -> list[TelemetrySample]:
    """The newest ``limit`` samples of a mission with ids above ``after_id``, in id order (older are skipped)."""
    query = (
        select(TelemetrySample)
        .where(TelemetrySample.mission_id == mission_id, TelemetrySample.id > after_id)
        .order_by(TelemetrySample.id.desc())
        .limit(limit)
    )
    return list(session.scalars(query))[::-1]


def latest_modules(session: Session, mission_id: int) -> list[dict[str, Any]]:
    """Each module's latest recorded sample."""
    newest = (
        select(func.max(TelemetrySample.id))
        .where(TelemetrySample.mission_id == mission_id)
        .group_by(TelemetrySample.module)
        .scalar_subquery()
    )
    rows = session.scalars(select(TelemetrySample).where(TelemetrySample.id.in_(newest)).order_by(TelemetrySample.id))
    return [module_dict(r) for r in rows]


def open_intervention(session: Session, mission_id: int) -> int | None:
    query = select(Intervention.id).where(Intervention.mission_id == mission_id, Intervention.ended_t_s.is_(None))
    return session.scalar(query.order_by(Intervention.id.desc()).limit(1))


def event_message(row: EventRecord) -> dict[str, Any]:
    """A stored event in the owner's stream format (a fleet event carries its sequence number)."""
    data = dict(row.data or {})
    if "seq" in data:
        seq, command_id = data.pop("seq"), data.pop("command_id", None)
        body = {"seq": seq, "t_s": round(row.t_s, 3), "kind": row.kind, "command_id": command_id, "module": row.module}
        return {"type": "event", "data": {**body, "data": data}}
    return {"type": "event", "data": {"kind": row.kind, "t_s": row.t_s, "module": row.module, **data}}


async def tail(sessions: sessionmaker[Session], mission_id: int) -> AsyncIterator[str]:
    """The messages of a mission executed by another process, from now until it is no longer active."""
    with sessions() as session:
        last_event = session.scalar(select(func.max(EventRecord.id)).where(EventRecord.mission_id == mission_id)) or 0
        last_sample = (
            session.scalar(select(func.max(TelemetrySample.id)).where(TelemetrySample.mission_id == mission_id)) or 0
        )
        mission = session.get(MissionRecord, mission_id)
        seen = (mission.state, mission.current_segment) if mission is not None else (None, None)
    final_polls = 0  # after the mission ends, one more poll collects what its owner committed last
    while final_polls < 2:
        final_polls += seen[0] not in ACTIVE
        await asyncio.sleep(TAIL_POLL_S)
        with sessions() as session:
            # The row first: its owner (or the reaper) commits a state change with its events, and on PostgreSQL
            # each statement sees what was committed when it began, so events read after the row include the
            # ones that came with its new state (read before it, they could arrive after the state message).
            mission = session.get(MissionRecord, mission_id)
            events = list(
                session.scalars(
                    select(EventRecord)
                    .where(EventRecord.mission_id == mission_id, EventRecord.id > last_event)
                    .order_by(EventRecord.id)
                    .limit(TAIL_EVENTS)
                )
            )
            samples = samples_after(session, mission_id, last_sample, TAIL_TELEMETRY_ROWS)
        messages: list[dict[str, Any]] = [event_message(e) for e in events]
        messages += [{"type": "telemetry", "data": frame.to_dict()} for frame in frames_of(samples)]
        now = (mission.state, mission.current_segment) if mission is not None else ("deleted", None)
        if mission is not None and now[1] != seen[1] and now[1] is not None:
            messages.append({"type": "segment", "index": now[1], "phase": mission.phase})
        if now[0] != seen[0]:
            state = {"type": "state", "state": now[0], "t_s": mission.mission_time_s if mission else None}
            messages.append({**state, "failure": mission.failure} if mission is not None and mission.failure else state)
        last_event = events[-1].id if events else last_event
        last_sample = samples[-1].id if samples else last_sample
        seen = now
        for message in messages:
            message["wall_time"] = time.time()
            yield json.dumps(message, separators=(",", ":"))
