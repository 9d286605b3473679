"""Alerts: one per root cause of a mission's trouble, stored, streamed and acknowledged for every console."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from sqlalchemy import select, update

from backend.auth import CallerDep, access
from backend.deps import PathId, QueryId, SessionDep
from backend.errors import NotFound
from backend.missions.alerts import alert_dict
from backend.schemas import AlertList, AlertRead, ErrorBody
from storage.models import AlertRecord, utcnow

router = APIRouter(prefix="/alerts", tags=["alerts"], dependencies=[access("viewer", "operator")])


@router.get("", response_model=AlertList, summary="Alerts, newest first: of one mission, or of all")
def list_alerts(
    session: SessionDep,
    mission_id: QueryId = None,
    unacknowledged: Annotated[bool, Query(description="only those nobody has acknowledged")] = False,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
) -> AlertList:
    query = select(AlertRecord).order_by(AlertRecord.id.desc()).limit(limit)
    if mission_id is not None:
        query = query.where(AlertRecord.mission_id == mission_id)
    if unacknowledged:
        query = query.where(AlertRecord.acked_by.is_(None))
    return AlertList(alerts=[AlertRead.model_validate(alert_dict(r)) for r in session.scalars(query)])


@router.post(
    "/{alert_id}/ack",
    response_model=AlertRead,
    responses={404: {"model": ErrorBody}},
    summary="Acknowledge an alert, for every console; a second acknowledgement keeps the first one's name and time",
)
def acknowledge(alert_id: PathId, session: SessionDep, caller: CallerDep) -> AlertRead:
    # compare-and-set: of two consoles acknowledging at once, the first one's name stays
    session.execute(
        update(AlertRecord)
        .where(AlertRecord.id == alert_id, AlertRecord.acked_by.is_(None))
        .values(acked_by=caller.person, acked_at=utcnow())
    )
    row = session.get(AlertRecord, alert_id, populate_existing=True)
    if row is None:
        raise NotFound(f"alert {alert_id} not found")
    return AlertRead.model_validate(alert_dict(row))
