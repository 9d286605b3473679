"""Several missions at once, clients planning meanwhile, WebSocket watchers: nothing lost, nothing stuck."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import pytest
from sqlalchemy import func, select

from planner.synthetic import field_course
from storage.models import EventRecord
from tests.mission_fixtures import create, seed_plan, wait_for


def watch(client, mission_id):
    """Messages of one WebSocket client until the mission's final state."""
    kinds = []
    with client.websocket_connect(f"/api/v1/missions/{mission_id}/stream") as ws:
        snapshot = ws.receive_json()
        while True:
            message = json.loads(ws.receive_text())
            kinds.append(message.get("data", {}).get("kind") if message["type"] == "event" else message["type"])
            if message["type"] == "state" and message["state"] in ("completed", "failed", "aborted"):
                return snapshot, kinds, message["state"]


@pytest.mark.slow
def test_missions_planners_and_watchers_at_once(api):
    client, ctx = api
    plan_id = seed_plan(ctx)
    map_id = client.get(f"/api/v1/plans/{plan_id}").json()["map_id"]
    scene = field_course()
    missions = [create(client, plan_id, speed=50, seed=seed)["id"] for seed in (1, 2, 3)]  # about 2 s each

    def plan_once(k):
        start = [1.0 + 0.2 * k, 1.5 + 0.3 * k]
        return client.post("/api/v1/plans", json={"map_id": map_id, "goal": list(scene.goal), "starts": [start]})

    with ThreadPoolExecutor(max_workers=8) as pool:
        watchers = [pool.submit(watch, client, missions[k % 3]) for k in range(6)]
        plans = [pool.submit(plan_once, k) for k in range(6)]
        results = [w.result(timeout=120) for w in watchers]
        statuses = [p.result(timeout=120).status_code for p in plans]
    assert statuses == [201] * 6
    for snapshot, kinds, state in results:
        assert state == "completed"
        # Every segment that had not completed when the watcher joined reaches it: no event is lost.
        assert kinds.count("segment_completed") == 5 - (snapshot["current_segment"] or 0)
    for mission_id in missions:
        body = wait_for(client, mission_id, {"completed"})
        assert body["last_completed_segment"] == 4
        with ctx.sessions() as session:
            stored = session.scalar(
                select(func.count())
                .select_from(EventRecord)
                .where(EventRecord.mission_id == mission_id, EventRecord.kind == "segment_completed")
            )
        assert stored == 5
