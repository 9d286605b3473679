"""A real `harp serve` process killed mid-mission loses nothing committed and resumes after a restart."""

from __future__ import annotations

import os
import signal

import httpx
import pytest
from sqlalchemy import func, select

from backend.context import AppContext
from backend.services.files import ContentStore
from backend.settings import Settings
from storage.db import make_engine, migrate, session_factory
from storage.models import EventRecord, MissionRecord, SegmentExecution
from tests.mission_fixtures import seed_plan
from tests.server_process import AUTH, free_port, poll, start_server


@pytest.mark.slow
def test_killed_server_loses_nothing_and_resumes(tmp_path):
    data = tmp_path / "data"
    settings = Settings(data_dir=data, demo_map=False)
    engine = make_engine(settings.resolved_database_url)
    migrate(engine)
    ctx = AppContext(settings=settings, engine=engine, sessions=session_factory(engine), store=ContentStore(data))
    plan_id = seed_plan(ctx)

    port = free_port()
    server = start_server(data, port)
    base = f"http://127.0.0.1:{port}/api/v1"
    try:
        created = httpx.post(
            f"{base}/missions",
            json={"plan_id": plan_id, "fleet_options": {"speed": 8, "seed": 1}, "start": True},
            headers=AUTH,
        ).json()
        mid = created["id"]
        poll(f"{base}/missions/{mid}", lambda b: b["last_completed_segment"] >= 1)
    finally:
        os.kill(server.pid, signal.SIGKILL)
        server.wait()

    with ctx.sessions() as session:
        before = session.scalar(select(func.count()).select_from(EventRecord).where(EventRecord.mission_id == mid))
        record = session.get(MissionRecord, mid)
        assert record.state == "running"  # nobody had the chance to say otherwise
        done = record.last_completed_segment
    assert before > 0 and done >= 1

    server = start_server(data, port)
    try:
        body = httpx.get(f"{base}/missions/{mid}", headers=AUTH).json()
        assert body["state"] == "interrupted" and body["last_completed_segment"] == done
        started = httpx.post(f"{base}/missions/{mid}/start", headers=AUTH)
        assert started.status_code == 200, started.text
        final = poll(f"{base}/missions/{mid}", lambda b: b["state"] in ("completed", "failed"), 120)
        assert final["state"] == "completed" and final["last_completed_segment"] == 4
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)

    with ctx.sessions() as session:
        after = session.scalar(select(func.count()).select_from(EventRecord).where(EventRecord.mission_id == mid))
        kinds = session.scalars(select(EventRecord.kind).where(EventRecord.mission_id == mid).order_by(EventRecord.id))
        kinds = list(kinds)
        segments = list(
            session.scalars(
                select(SegmentExecution.index)
                .where(SegmentExecution.mission_id == mid)
                .where(SegmentExecution.state == "succeeded")
                .order_by(SegmentExecution.id)
            )
        )
    assert after > before
    assert "mission_interrupted" in kinds and "mission_resumed" in kinds
    assert segments == [0, 1, 2, 3, 4]  # each segment command succeeded once, in order, across the restart
