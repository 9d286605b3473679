"""Missions through the API on the simulated team: stream, persistence, operator actions, faults."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
from sqlalchemy import func, select

from storage.models import DockingAttemptRecord, EventRecord, SegmentExecution, TelemetrySample
from tests.mission_fixtures import FIELD_ROUTE, create, seed_plan, wait_for


def count(ctx, model, mission_id):
    with ctx.sessions() as session:
        return session.scalar(select(func.count()).select_from(model).where(model.mission_id == mission_id))


def test_whole_mission_with_a_websocket_watching(api):
    client, ctx = api
    mission = create(client, seed_plan(ctx))
    seen = {"telemetry": 0, "event": []}
    with client.websocket_connect(f"/api/v1/missions/{mission['id']}/stream") as ws:
        first = ws.receive_json()
        assert first["type"] == "snapshot" and first["segments"] == 5
        while True:
            message = ws.receive_json()
            if message["type"] == "telemetry":
                seen["telemetry"] += 1
                assert {m["module"] for m in message["data"]["modules"]} == {
                    "scout",
                    "rover1",
                    "rover2",
                    "rover3",
                    "rover4",
                    "payload",
                }
            elif message["type"] == "event":
                seen["event"].append(message["data"]["kind"])
            elif message["type"] == "state" and message["state"] in ("completed", "failed", "aborted"):
                assert message["state"] == "completed"
                break
    body = wait_for(client, mission["id"], {"completed"})
    assert body["last_completed_segment"] == 4 and body["autonomy_ratio"] == 1.0 and body["mission_time_s"] > 30
    assert seen["telemetry"] > 100
    assert seen["event"].count("segment_completed") == 5 and "docking_attempt" in seen["event"]
    with ctx.sessions() as session:
        kinds = [r.kind for r in session.scalars(select(SegmentExecution).order_by(SegmentExecution.id))]
        assert kinds == ["drive_assembled", "undock", "fly_formation", "dock", "drive_assembled"]
        stored = session.scalars(select(EventRecord.kind).where(EventRecord.mission_id == mission["id"])).all()
    assert stored.count("segment_completed") == 5  # every streamed event is in the database
    assert count(ctx, DockingAttemptRecord, mission["id"]) >= 1
    assert count(ctx, TelemetrySample, mission["id"]) > 6 * 100  # 5 Hz of mission time, 6 modules


def test_intervention_lowers_autonomy_ratio_by_its_share(api):
    client, ctx = api
    mission = create(client, seed_plan(ctx), speed=200)
    wait_for(client, mission["id"], {"running"})
    begin = client.post(
        f"/api/v1/missions/{mission['id']}/interventions",
        json={"action": "begin", "reason": "adjust formation", "operator": "ana"},
    )
    assert begin.status_code == 200, begin.text
    assert client.get(f"/api/v1/missions/{mission['id']}").json()["state"] == "paused"
    time.sleep(0.05)
    end = client.post(f"/api/v1/missions/{mission['id']}/interventions", json={"action": "end", "operator": "ana"})
    assert end.status_code == 200, end.text
    span = end.json()["ended_t_s"] - end.json()["started_t_s"]
    assert span > 0 and end.json()["operator"] == "ana" and end.json()["reason"] == "adjust formation"
    body = wait_for(client, mission["id"], {"completed"})
    assert body["autonomy_ratio"] == pytest.approx(1.0 - span / body["mission_time_s"], abs=1e-9)
    assert body["autonomy_ratio"] < 1.0


def test_pause_resume_abort_and_conflicts(api):
    client, ctx = api
    plan_id = seed_plan(ctx)
    mission = create(client, plan_id, speed=50)
    mid = mission["id"]
    assert client.post(f"/api/v1/missions/{mid}/resume").status_code == 409
    assert client.post(f"/api/v1/missions/{mid}/pause").json()["state"] == "paused"
    assert client.post(f"/api/v1/missions/{mid}/pause").status_code == 409
    assert client.post(f"/api/v1/missions/{mid}/resume").json()["state"] == "running"
    assert client.post(f"/api/v1/missions/{mid}/start").status_code == 409
    client.post(f"/api/v1/missions/{mid}/abort")
    body = wait_for(client, mid, {"aborted"})
    assert body["ended_at"] is not None
    assert client.post(f"/api/v1/missions/{mid}/abort").status_code == 409
    end = client.post(f"/api/v1/missions/{mid}/interventions", json={"action": "end"})
    assert end.status_code == 409


def test_docking_failure_is_retried_replanned_then_handed_to_an_operator(api):
    client, ctx = api
    faults = [{"kind": "lock_failure", "module": "rover3", "attempts": 6}]  # two sites' attempts: retries are 2
    mission = create(client, seed_plan(ctx), faults=faults)
    body = wait_for(client, mission["id"], {"paused", "completed", "failed"})
    assert body["state"] == "paused" and body["awaiting_operator"], body
    with ctx.sessions() as session:
        events = session.scalars(select(EventRecord).where(EventRecord.mission_id == mission["id"])).all()
    kinds = [e.kind for e in events]
    assert kinds.count("docking_attempt") == 6 and kinds.count("intervention_requested") == 1  # asked once
    (replan,) = [e.data for e in events if e.kind == "replanned"]  # the first site, left out: on to the next
    assert replan["reason"] == "docking_failed" and replan["failure"]["code"] == "lock_failure"
    assert replan["from_state"]["mode"] == "air" and len(replan["excluded_sites"]) == 1
    (first_site,) = replan["excluded_sites"]
    second = next(t for t in replan["route"]["transitions"] if t["kind"] == "dock")
    assert math.dist(first_site, (second["x"], second["y"])) > 2.0  # another footprint of ground
    mid = mission["id"]
    begin = client.post(f"/api/v1/missions/{mid}/interventions", json={"action": "begin", "reason": "re-align by hand"})
    assert begin.json()["operator"] == "bootstrap admin"  # who holds control: the token's name when none is given
    held = client.get(f"/api/v1/missions/{mid}").json()
    assert held["control"] == {"operator": "bootstrap admin", "module": None, "reason": "re-align by hand",
                               "since_t_s": begin.json()["started_t_s"]}  # fmt: skip
    assert set(held["battery_wh"]) == {"scout", "rover1", "rover2", "rover3", "rover4", "payload"}
    assert all(wh > 0 for wh in held["battery_wh"].values())
    client.post(f"/api/v1/missions/{mid}/interventions", json={"action": "end"})
    assert client.get(f"/api/v1/missions/{mid}").json()["control"] is None
    body = wait_for(client, mid, {"completed", "failed"})
    assert body["state"] == "completed" and body["autonomy_ratio"] < 1.0
    with ctx.sessions() as session:
        replans = session.scalars(
            select(EventRecord.data).where(EventRecord.mission_id == mid, EventRecord.kind == "replanned")
        ).all()
    assert [r["reason"] for r in replans] == ["docking_failed", "operator_hand_back"]
    assert replans[1]["from_state"]["mode"] == "air"  # on from where the team stood: over the second site
    metrics = client.get(f"/api/v1/missions/{mid}/metrics").json()["metrics"]
    assert metrics["interventions"] == 1 and metrics["interventions_requested_by_system"] == 1
    assert metrics["replans"] == 2
    assert metrics["held_for_operator_s"] > 0  # it waited from its request to the take-over, and that counts
    assert metrics["autonomy_ratio"] < 1 - metrics["intervention_time_s"] / metrics["mission_time_s"]
    rows = metrics["energy_by_phase"]["by_segment"]
    assert all(row["planned_team_wh"] is not None for row in rows)  # every command priced by its own route


def test_link_loss_holds_and_asks_for_help(api):
    client, ctx = api
    mission = create(
        client,
        seed_plan(ctx),
        faults=[{"kind": "link_loss", "module": "rover2", "during": "fly_formation", "after_s": 1.0}],
    )
    body = wait_for(client, mission["id"], {"paused", "failed", "completed"})
    assert body["state"] == "paused" and body["awaiting_operator"]
    client.post(f"/api/v1/missions/{mission['id']}/abort")
    assert wait_for(client, mission["id"], {"aborted"})["state"] == "aborted"


@pytest.mark.parametrize(
    ("body", "status", "message"),
    [
        ({"plan_id": 999}, 404, "plan 999 not found"),
        ({"plan_id": "x"}, 422, "plan_id"),
        ({}, 422, "plan_id"),
        ({"plan_id": 1, "fleet": "warp"}, 422, "fleet"),
        ({"plan_id": 1, "route_index": 5}, 422, "route_index 5 does not exist"),
        ({"plan_id": 1, "fleet_options": {"speed": -1}}, 422, "speed"),
        ({"plan_id": 1, "fleet_options": {"speed": float("inf")}}, 422, ""),
        ({"plan_id": 1, "fleet_options": {"faults": [{"kind": "gremlin"}]}}, 422, "unknown fault kind"),
        ({"plan_id": 1, "fleet_options": {"warp": 9}}, 422, "unknown simulated-fleet option"),
        (
            {"plan_id": 1, "fleet": "mavlink", "fleet_options": {"warp": 9}},
            422,
            "unknown mavlink fleet option(s): warp",
        ),
        ({"plan_id": 1, "fleet": "mavlink", "fleet_options": {"energy": {}}}, 422, "unknown mavlink fleet option"),
        ({"plan_id": 1, "extra": True}, 422, "extra"),
    ],
)
def test_bad_mission_requests(api, body, status, message):
    client, ctx = api
    seed_plan(ctx)
    if body.get("fleet_options", {}).get("speed") == float("inf"):
        response = client.post(
            "/api/v1/missions",
            content=b'{"plan_id": 1, "fleet_options": {"speed": Infinity}}',
            headers={"content-type": "application/json"},
        )
    else:
        response = client.post("/api/v1/missions", json=body)
    assert response.status_code == status, response.text
    assert message in response.json()["error"]


def test_unknown_missions(api):
    client, _ = api
    for method, path in [
        ("get", "/api/v1/missions/42"),
        ("post", "/api/v1/missions/42/start"),
        ("post", "/api/v1/missions/42/pause"),
        ("post", "/api/v1/missions/42/abort"),
    ]:
        response = getattr(client, method)(path)
        assert response.status_code == 404 and response.json()["error"] == "mission 42 not found"
    with client.websocket_connect("/api/v1/missions/42/stream") as ws:
        assert ws.receive_json() == {"type": "error", "error": "mission 42 not found"}


def test_metrics_and_exports_of_a_finished_mission(api):
    import io
    import json
    import zipfile

    from mcap.reader import make_reader

    client, ctx = api
    mission = create(client, seed_plan(ctx))
    mid = mission["id"]
    wait_for(client, mid, {"completed"})
    metrics = client.get(f"/api/v1/missions/{mid}/metrics").json()["metrics"]
    assert metrics["autonomy_ratio"] == 1.0 and metrics["interventions"] == 0
    assert metrics["interventions_requested"] == 0
    assert metrics["docking"]["attempts"] >= 1
    assert metrics["by_mode"]["air"]["distance_m"] > 5 and metrics["by_mode"]["ground"]["distance_m"] > 3
    stored = client.get("/api/v1/metrics", params={"state": "completed"}).json()
    assert [m["mission_id"] for m in stored] == [mid]

    jsonl = client.get(f"/api/v1/missions/{mid}/export", params={"format": "jsonl"})
    assert jsonl.status_code == 200
    lines = [json.loads(line) for line in jsonl.text.splitlines()]
    tables = {line["table"] for line in lines}
    assert {"missions", "events", "telemetry", "segment_executions", "docking_attempts"} <= tables
    rows = [line["row"] for line in lines if line["table"] == "segment_executions"]
    dock = next(row for row in rows if row["kind"] == "dock")
    docked = [line["row"] for line in lines if line["table"] == "docking_attempts"]
    assert {row["segment_index"] for row in docked} == {dock["index"]}  # the dock command, not -1

    archive = client.get(f"/api/v1/missions/{mid}/export", params={"format": "csv"})
    with zipfile.ZipFile(io.BytesIO(archive.content)) as zf:
        assert "telemetry.csv" in zf.namelist()
        header = zf.read("telemetry.csv").decode().splitlines()[0]
        assert "battery_fraction" in header

    mcap = client.get(f"/api/v1/missions/{mid}/export", params={"format": "mcap"})
    reader = make_reader(io.BytesIO(mcap.content))
    topics = {channel.topic for channel in reader.get_summary().channels.values()}
    assert "/harp/events" in topics and "/harp/pose/payload" in topics
    schemas = {schema.name for schema in reader.get_summary().schemas.values()}
    assert "foxglove.PoseInFrame" in schemas

    table = client.get("/api/v1/exports/events", params={"format": "csv", "mission_id": mid})
    assert table.status_code == 200 and table.text.splitlines()[0].startswith("id,")
    assert client.get("/api/v1/exports/nope").status_code == 422
    assert client.get(f"/api/v1/missions/{mid}/export", params={"format": "pdf"}).status_code == 422
    assert client.get("/api/v1/missions/999/export").status_code == 404
    assert client.get("/api/v1/exports/maps", params={"state": "completed"}).status_code == 422


def test_openapi_describes_every_body(api):
    client, _ = api
    schema = client.get("/openapi.json").json()
    paths = schema["paths"]
    for path in (
        "/api/v1/maps",
        "/api/v1/plans",
        "/api/v1/plans/compare",
        "/api/v1/missions",
        "/api/v1/missions/{mission_id}/interventions",
        "/api/v1/missions/{mission_id}/export",
    ):
        assert path in paths
    for name in ("PlanCreate", "MissionCreate", "InterventionAction", "PlanRead", "MissionRead", "RouteBody"):
        assert name in schema["components"]["schemas"]
    for path, methods in paths.items():
        for method, operation in methods.items():
            assert operation.get("summary"), f"{method} {path} has no summary"
            if "requestBody" in operation:
                content = operation["requestBody"]["content"]
                assert any("schema" in c for c in content.values()), f"{method} {path} body has no model"


def test_every_command_is_recorded_with_the_energy_the_route_priced_it_at(api):
    client, ctx = api
    priced = dataclasses.replace(
        FIELD_ROUTE,
        transitions=[
            dataclasses.replace(FIELD_ROUTE.transitions[0], team_energy_wh=1.25, payload_energy_wh=0.25),
            dataclasses.replace(FIELD_ROUTE.transitions[1], team_energy_wh=4.0, payload_energy_wh=1.75),
        ],
    )
    total = sum(s.team_energy_wh for s in priced.segments) + 1.25 + 4.0
    priced = dataclasses.replace(priced, team_energy_wh=total)
    mid = create(client, seed_plan(ctx, priced))["id"]
    wait_for(client, mid, ("completed",))
    with ctx.sessions() as session:
        rows = session.scalars(select(SegmentExecution).where(SegmentExecution.mission_id == mid)).all()
    planned = {(r.index, r.kind): r.planned_energy_wh for r in rows}
    seg = [s.team_energy_wh for s in priced.segments]
    assert planned == {
        (0, "drive_assembled"): seg[0],
        (1, "undock"): 1.25,
        (2, "fly_formation"): seg[1],
        (3, "dock"): 4.0,
        (4, "drive_assembled"): seg[2],
    }
    energy = client.get(f"/api/v1/missions/{mid}/metrics").json()["metrics"]["energy"]
    assert energy["segments_planned_team_wh"] == pytest.approx(total)  # like with like: transitions included
    assert energy["executed_over_planned"] == pytest.approx(energy["executed_team_wh"] / total)


def test_mavlink_connections_are_limited_to_the_allowlist(api):
    from fleet.mavlink import adapter_connections

    client, ctx = api
    plan_id = seed_plan(ctx)

    def create_with(connections):
        body = {"plan_id": plan_id, "fleet": "mavlink", "fleet_options": {"connections": connections}}
        return client.post("/api/v1/missions", json=body)

    assert create_with(adapter_connections()).status_code == 201  # loopback UDP, the default allowlist
    for target in ("tcp:10.0.0.7:5760", "udpout:192.168.1.9:14550", "serial:/dev/ttyUSB0:921600", "udpin:0.0.0.0:1"):
        refused = create_with({**adapter_connections(), "rover2": target})
        assert refused.status_code == 403 and "HARP_MAVLINK_ALLOW" in refused.json()["error"], target
    garbled = create_with({**adapter_connections(), "payload": "carrier-pigeon"})
    assert garbled.status_code == 422 and "fleet_options.connections.payload" in garbled.json()["error"]


def test_a_new_goal_in_flight_is_taken_and_reached(api):
    """The operator moves the goal while the team drives: a new search; from the end of that command the team
    goes to the new goal. A goal that cannot be used or reached leaves the route as it was, and says why."""
    client, ctx = api
    mission = create(client, seed_plan(ctx), speed=40.0)
    mid = mission["id"]
    deadline = time.monotonic() + 30
    while client.get(f"/api/v1/missions/{mid}").json()["current_segment"] is None and time.monotonic() < deadline:
        time.sleep(0.02)
    bad = client.post(f"/api/v1/missions/{mid}/goal", json={"goal": [9.0, 4.0]})
    assert bad.status_code == 422 and "obstacle" in bad.json()["error"] and "not changed" in bad.json()["error"]
    assert client.post(f"/api/v1/missions/{mid}/goal", json={"goal": [99.0, 4.0]}).status_code == 422
    assert client.post(f"/api/v1/missions/{mid}/goal", json={"goal": [1.0]}).status_code == 422
    changed = client.post(f"/api/v1/missions/{mid}/goal", json={"goal": [14.5, 6.5]})
    assert changed.status_code == 200, changed.text
    assert changed.json()["team_energy_wh"] > 0
    body = wait_for(client, mid, {"completed", "failed", "paused"}, timeout_s=120.0)
    assert body["state"] == "completed", body
    (replan,) = [r for r in body["replans"] if r["reason"] == "goal_changed"]
    assert replan["route"]["segments"][-1]["points"][-1][:2] == pytest.approx([14.5, 6.5], abs=0.071)  # its cell
    with ctx.sessions() as session:
        last = session.scalars(
            select(TelemetrySample)
            .where(TelemetrySample.mission_id == mid, TelemetrySample.module == "payload")
            .order_by(TelemetrySample.t_s.desc())
            .limit(1)
        ).one()
    assert math.dist((last.x_m, last.y_m), (14.5, 6.5)) < 0.3  # it drove to the new goal, not the old one
    assert client.post(f"/api/v1/missions/{mid}/goal", json={"goal": [14.5, 6.5]}).status_code == 409  # over


def test_the_simulated_team_drives_into_what_the_stored_cloud_holds_and_the_map_missed(api):
    """The world of a mission on the simulated team is the map's source cloud, not the map: a parked vehicle in
    the cloud that the map does not know of is hit on the drive, and the mission fails with a collision."""
    from backend.services.maps import record_map
    from planner.synthetic import field_course, scene_map
    from storage.models import PlanRecord

    client, ctx = api
    scene = field_course()
    xs, ys = np.meshgrid(np.arange(1.8, 2.4, 0.05), np.arange(1.0, 2.0, 0.05))
    parked = np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, 0.35)])  # on the drive to the undock
    cloud = np.vstack([scene.points, parked]).astype("float32")
    with ctx.sessions() as session, session.begin():
        record = record_map(session, ctx.store, scene_map(scene), cloud, name="field", source_filename="f")
        plan = PlanRecord(map_id=record.id, platform="harp", goal=[16.5, 6.0], starts=[[1.0, 1.5]], params={},
                          routes=[FIELD_ROUTE.to_dict()])  # fmt: skip
        session.add(plan)
        session.flush()
        plan_id = plan.id
    mission = create(client, plan_id)
    body = wait_for(client, mission["id"], {"paused", "completed", "failed"})
    assert body["state"] == "failed" and body["failure"]["code"] == "collision", body
    with ctx.sessions() as session:
        events = session.scalars(select(EventRecord).where(EventRecord.mission_id == mission["id"])).all()
    (hit,) = [e for e in events if e.kind == "collision"]
    x, y, z = hit.data["obstacle"]
    assert 1.8 <= x <= 2.4 and 1.0 <= y <= 2.0 and z == pytest.approx(0.35, abs=1e-3)
    # counted in the metrics, in the analysts' event log and in the replay
    (counted,) = client.get(f"/api/v1/missions/{mission['id']}/metrics").json()["metrics"]["collisions"]
    assert counted["module"] == hit.module and counted["obstacle"] == hit.data["obstacle"]
    log = client.get("/api/v1/exports/events", params={"format": "jsonl", "mission_id": mission["id"]}).text
    assert '"collision"' in log
    replay = client.get(f"/api/v1/missions/{mission['id']}/replay").json()
    assert "collision" in [e["kind"] for e in replay["events"]]


OBJECT = [14.4, 5.0, 15.0, 6.4]
"""A parked vehicle on the last drive of FIELD_ROUTE ((13, 5) to the goal at (16.5, 6)), 0.45 m high."""


@pytest.mark.parametrize("reported", [False, True], ids=["unreported", "reported"])
def test_an_object_that_appeared_after_the_map_is_hit_unless_reported_and_then_gone_round(api, reported):
    client, ctx = api
    fault = {"kind": "new_object", "box": OBJECT, "height_m": 0.45}
    mission = create(client, seed_plan(ctx), speed=40.0, faults=[fault])
    mid = mission["id"]
    if reported:  # an operator sees it on the camera while the team drives its first leg, pauses, reports it
        deadline = time.monotonic() + 30
        while client.get(f"/api/v1/missions/{mid}").json()["current_segment"] is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert client.post(f"/api/v1/missions/{mid}/pause").status_code == 200
        # The running command is flown to its end before the new route: paused before the last drive (into the
        # object), as a slow machine at 40x could otherwise pass it while the report is searched.
        held_at = client.get(f"/api/v1/missions/{mid}").json()["current_segment"]
        assert held_at < 4, f"the team was already on the last drive (command {held_at}) when paused"
        answer = client.post(f"/api/v1/missions/{mid}/objects", json={"box": OBJECT, "height_m": 0.45})
        assert answer.status_code == 200, answer.text
        assert answer.json()["applies_from_command"] >= 1
        assert client.post(f"/api/v1/missions/{mid}/resume").status_code == 200
    body = wait_for(client, mid, {"completed", "failed", "paused"}, timeout_s=120.0)
    with ctx.sessions() as session:
        kinds = [e.kind for e in session.scalars(select(EventRecord).where(EventRecord.mission_id == mid))]
    if not reported:
        assert body["state"] == "failed" and body["failure"]["code"] == "collision", body
        return
    assert body["state"] == "completed", body
    assert "collision" not in kinds and "object_reported" in kinds
    (replan,) = [r for r in body["replans"] if r["reason"] == "object_reported"]
    points = np.array([p for s in replan["route"]["segments"] if s["mode"] == "ground" for p in s["points"]])
    x0, y0, x1, y1 = OBJECT
    dx = np.maximum(np.maximum(x0 - points[:, 0], points[:, 0] - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - points[:, 1], points[:, 1] - y1), 0.0)
    assert np.hypot(dx, dy).min() > 0.6  # the vehicle's centre keeps about half its 1.37 m width from it
    assert client.post(f"/api/v1/missions/{mid}/objects", json={"box": [1, 1, 0, 2], "height_m": 1}).status_code == 422


def test_a_map_in_use_by_a_mission_is_not_deleted(api):
    """Deleting the map a mission flies on answers 409 and keeps everything; once the mission ended, 204."""
    client, ctx = api
    mission = create(client, seed_plan(ctx), speed=5.0)
    mid, map_id = mission["id"], mission["map_id"]
    refused = client.delete(f"/api/v1/maps/{map_id}")
    assert refused.status_code == 409 and f"#{mid}" in refused.json()["error"], refused.text
    assert client.get(f"/api/v1/missions/{mid}").status_code == 200
    client.post(f"/api/v1/missions/{mid}/abort")
    wait_for(client, mid, {"aborted"})
    assert client.delete(f"/api/v1/maps/{map_id}").status_code == 204
    assert client.get(f"/api/v1/missions/{mid}").status_code == 404


def test_a_command_done_while_the_database_goes_away_says_it_was_done(api):
    """The database stops answering reads after the pause reached the team: the answer must not say "nothing
    was changed", or the operator sends it again into a 409."""
    import sqlite3

    from sqlalchemy import event
    from sqlalchemy.exc import OperationalError

    client, ctx = api
    mid = create(client, seed_plan(ctx), speed=50)["id"]
    wait_for(client, mid, {"running"})
    failing = {"on": False}

    def after_pause(conn, cursor, statement, parameters, context, executemany):
        text = statement.lstrip().upper()
        if text.startswith("UPDATE MISSIONS") and "paused" in str(parameters):
            failing["on"] = True  # the pause is recorded: from now on the database is gone
        elif failing["on"] and text.startswith("SELECT") and "FROM MISSIONS" in text:
            raise OperationalError(statement, parameters, sqlite3.OperationalError("disk I/O error"))

    event.listen(ctx.engine, "before_cursor_execute", after_pause)
    try:
        answer = client.post(f"/api/v1/missions/{mid}/pause")
    finally:
        event.remove(ctx.engine, "before_cursor_execute", after_pause)
    assert answer.status_code == 503 and int(answer.headers["Retry-After"]) > 0
    assert "pause was done" in answer.json()["error"] and "nothing was changed" not in answer.json()["error"]
    assert client.get(f"/api/v1/missions/{mid}").json()["state"] == "paused"
    client.post(f"/api/v1/missions/{mid}/abort")
