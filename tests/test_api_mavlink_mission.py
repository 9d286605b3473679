"""A mission through the API on the MAVLink fleet: the executor drives the simulated vehicles over loopback UDP."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from backend.services.maps import record_map
from backend.services.surveys import simulated_scan
from fleet.mavlink import adapter_connections
from fleet.sim.team import SimTeam, StartPose, start_pose_for_route
from planner.ingest import write_point_cloud
from planner.synthetic import field_course, scene_map
from storage.models import SegmentExecution, TelemetrySample
from tests.mavlink_fixtures import SPEED, mavlink_threads, sim_vehicles
from tests.mission_fixtures import FIELD_ROUTE, create, seed_plan, wait_for


@pytest.mark.slow
@pytest.mark.parametrize("empty_database_url", ["sqlite"], indirect=True)  # the MAVLink path, not the database
def test_field_mission_through_the_mavlink_adapter(api):
    client, ctx = api
    plan_id = seed_plan(ctx)
    # Compile the simulation's kernels now: on a fresh checkout that takes seconds, and a vehicle thread busy
    # compiling would miss its heartbeats and be (rightly) reported as a lost link.
    SimTeam(seed=0).advance(0.5)
    with sim_vehicles(start=start_pose_for_route(FIELD_ROUTE), terrain=scene_map(field_course())) as (_, base):
        options = {
            "connections": adapter_connections(base_port=base),
            "time_scale": SPEED,
            "link_timeout_s": 3.0,
            "connect_timeout_s": 5.0,
        }
        created = client.post(
            "/api/v1/missions", json={"plan_id": plan_id, "fleet": "mavlink", "fleet_options": options, "start": True}
        )
        assert created.status_code == 201, created.text
        body = wait_for(client, created.json()["id"], {"completed", "failed", "paused", "aborted"}, timeout_s=120)
        if body["state"] != "completed":  # say why: the segment that failed and what the team asked for
            with ctx.sessions() as session:
                failed = session.scalars(select(SegmentExecution.failure).where(SegmentExecution.state == "failed"))
                raise AssertionError(f"mission {body['state']}: {body.get('failure')}; failed segments: {list(failed)}")
    with ctx.sessions() as session:
        kinds = session.scalars(select(SegmentExecution.kind).where(SegmentExecution.state == "succeeded")).all()
        samples = session.scalars(select(TelemetrySample).where(TelemetrySample.module == "payload")).all()
    assert len(samples) > 50 and all(s.lat_deg is not None for s in samples)  # from GLOBAL_POSITION_INT
    assert kinds == ["drive_assembled", "undock", "fly_formation", "dock", "drive_assembled"]
    assert mavlink_threads() == []


@pytest.mark.slow
@pytest.mark.parametrize("empty_database_url", ["sqlite"], indirect=True)
def test_a_survey_on_the_mavlink_fleet_flies_px4s_mission_and_its_uploaded_cloud_becomes_its_map(api, tmp_path):
    client, ctx = api
    scene = field_course()
    terrain = scene_map(scene)
    with ctx.sessions() as session, session.begin():
        map_id = record_map(session, ctx.store, terrain, None, name="field", source_filename="f").id
    team_mission = create(client, seed_plan(ctx), start=False)["id"]
    SimTeam(seed=0).advance(0.5)  # compile the kernels before the vehicles' threads need them
    with sim_vehicles(start=StartPose(3.5, 1.0, 0.0), terrain=terrain) as (vehicles, base):  # the scout at (1, 1)
        options = {"connections": adapter_connections(base_port=base), "time_scale": SPEED, "link_timeout_s": 3.0,
                   "connect_timeout_s": 5.0}  # fmt: skip
        body = {"kind": "survey", "map_id": map_id, "polygon": [[1, 1], [17, 1], [17, 7], [1, 7]], "altitude_m": 3.0,
                "home": [1.0, 1.0], "fleet": "mavlink", "fleet_options": options, "start": True}  # fmt: skip
        created = client.post("/api/v1/missions", json=body)
        assert created.status_code == 201, created.text
        survey_id = created.json()["id"]
        done = wait_for(client, survey_id, {"completed", "failed", "paused", "aborted"}, timeout_s=120)
        assert done["state"] == "completed", done["failure"]
        scan = vehicles.call(lambda t: [p.to_list() for p in t.scan])
    assert done["result_map_id"] is None  # a real scout keeps its cloud: the map waits for its upload
    events = client.get(f"/api/v1/missions/{survey_id}/events").json()["events"]
    awaited = [e for e in events if e["kind"] == "survey_cloud_awaited"]
    assert awaited and f"survey_mission_id={survey_id}" in awaited[0]["data"]["message"]

    cloud = write_point_cloud(simulated_scan(terrain, scene.points, scan, seed=1), tmp_path / "scout.ply")

    def upload(mission_id: int):
        with cloud.open("rb") as f:
            files = {"file": ("scout.ply", f, "application/octet-stream")}
            return client.post("/api/v1/maps", files=files, data={"survey_mission_id": str(mission_id)})

    made = upload(survey_id)
    assert made.status_code == 201, made.text
    assert made.json()["survey_mission_id"] == survey_id and made.json()["observed_fraction"] > 0.9
    assert client.get(f"/api/v1/missions/{survey_id}").json()["result_map_id"] == made.json()["id"]
    again = upload(survey_id)
    assert again.status_code == 409 and f"already made map {made.json()['id']}" in again.json()["error"]
    wrong = upload(team_mission)
    assert wrong.status_code == 422 and "not a survey" in wrong.json()["error"]
    assert len(client.get("/api/v1/maps").json()["maps"]) == 3  # the field, the plan's field, the survey's


@pytest.mark.slow
@pytest.mark.parametrize("empty_database_url", ["sqlite"], indirect=True)
def test_a_pause_while_the_vehicles_connect_holds_the_mission_until_resumed(api):
    """The adapter takes a while to connect to real vehicles; a Pause sent meanwhile must hold the team when it
    has connected (before, the executor set the mission running again and flew its first command)."""
    import time

    client, ctx = api
    plan_id = seed_plan(ctx)
    SimTeam(seed=0).advance(0.5)  # compile the kernels before the vehicles' threads need them
    with sim_vehicles(start=start_pose_for_route(FIELD_ROUTE), terrain=scene_map(field_course())) as (_, base):
        options = {"connections": adapter_connections(base_port=base), "time_scale": SPEED, "link_timeout_s": 3.0,
                   "connect_timeout_s": 5.0}  # fmt: skip
        body = {"plan_id": plan_id, "fleet": "mavlink", "fleet_options": options, "start": True}
        mid = client.post("/api/v1/missions", json=body).json()["id"]
        paused = client.post(f"/api/v1/missions/{mid}/pause")
        assert paused.status_code == 200 and paused.json()["state"] == "paused", paused.text
        deadline = time.monotonic() + 30
        while not client.get(f"/api/v1/missions/{mid}").json()["modules"] and time.monotonic() < deadline:
            time.sleep(0.1)  # connected once the team reports
        time.sleep(1.5)
        mission = client.get(f"/api/v1/missions/{mid}").json()
        with ctx.sessions() as session:
            started = session.scalars(select(SegmentExecution.kind).where(SegmentExecution.mission_id == mid)).all()
        assert mission["modules"] and mission["state"] == "paused" and started == [], (mission["state"], started)
        assert client.post(f"/api/v1/missions/{mid}/resume").json()["state"] == "running"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with ctx.sessions() as session:
                if session.scalar(select(SegmentExecution.id).where(SegmentExecution.mission_id == mid)):
                    break
            time.sleep(0.1)
        else:
            raise AssertionError("no command was sent after the resume")
        client.post(f"/api/v1/missions/{mid}/abort")
        assert wait_for(client, mid, {"aborted", "failed"}, timeout_s=60)["state"] == "aborted"
    assert mavlink_threads() == []
