"""Metrics across missions, for analysts: the stored measures of finished missions, filtered like the missions list."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Query
from sqlalchemy import select

from backend.auth import access
from backend.deps import QueryId, SessionDep
from backend.schemas import MissionMetricsRead, MissionState
from backend.services.missions import list_missions
from storage.models import MissionMetrics

router = APIRouter(prefix="/metrics", tags=["logs"], dependencies=[access("analyst", "analyst")])


@router.get(
    "",
    response_model=list[MissionMetricsRead],
    summary="Stored metrics of finished missions, filtered like the missions list",
)
def metrics_across_missions(
    session: SessionDep,
    state: MissionState | None = None,
    map_id: QueryId = None,
    since: datetime | None = None,
    until: datetime | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[MissionMetricsRead]:
    missions = list_missions(session, state=state, map_id=map_id, since=since, until=until, limit=limit)
    ids = [m.id for m in missions]
    rows: dict[int, Any] = {
        r.mission_id: r.metrics
        for r in session.scalars(select(MissionMetrics).where(MissionMetrics.mission_id.in_(ids)))
    }
    return [MissionMetricsRead(mission_id=i, metrics=rows[i]) for i in ids if i in rows]
