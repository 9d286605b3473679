"""One 3-D view across worker processes: two apps on one database and data folder stand for two workers
(each with its own viser view), as `harp serve --workers 2` runs them."""

from __future__ import annotations

import pytest

from tests.mission_fixtures import seed_plan
from tests.viewer_helpers import GOAL, STARTS, click_terrain, wait_until


@pytest.fixture
def two_workers(api_factory, tmp_path):
    data = tmp_path / "shared-data"
    first = api_factory(data_dir=data, demo_map=True)
    second = api_factory(data_dir=data, demo_map=True)  # finds the map: no second demo map
    assert len(second[0].get("/api/v1/maps").json()["maps"]) == 1
    return first, second


def viewer_state(client):
    return client.get("/api/v1/viewer").json()


def test_what_one_worker_shows_every_worker_shows(two_workers):
    (a, _), (b, ctx_b) = two_workers
    map_id = a.get("/api/v1/maps").json()["maps"][0]["id"]
    plan = a.post("/api/v1/plans", json={"map_id": map_id, "goal": GOAL, "starts": STARTS}).json()
    assert a.put("/api/v1/viewer", json={"plan_id": plan["id"]}).json()["routes"] == 2
    wait_until(lambda: viewer_state(b)["plan_id"] == plan["id"], what="the other worker to show the plan")
    assert viewer_state(b)["routes"] == 2 and "/plan/routes/1/ground" in ctx_b.extras["viewer"].scene.nodes

    b.post(f"/api/v1/plans/{plan['id']}/starts", json={"start": [2.0, 3.0]})
    b.put("/api/v1/viewer", json={"plan_id": plan["id"], "layers": {"labels": False, "cloud": True}})
    wait_until(lambda: viewer_state(a)["routes"] == 3, what="the new start's route on the first worker")
    assert viewer_state(a)["layers"]["labels"] is False and viewer_state(a)["layers"]["cloud"] is True

    assert b.post("/api/v1/viewer/pick", json={"target": "goal"}).status_code == 200
    wait_until(lambda: viewer_state(a)["pick_target"] == "goal", what="the pick target on the first worker")


def test_a_click_in_one_workers_view_reaches_the_page_through_another(two_workers):
    (a, ctx_a), (b, _) = two_workers
    map_id = a.get("/api/v1/maps").json()["maps"][0]["id"]
    a.put("/api/v1/viewer", json={"map_id": map_id})
    wait_until(lambda: viewer_state(b)["map_id"] == map_id, what="the map on the second worker")
    with b.websocket_connect("/api/v1/viewer/events") as ws:  # the page's events: on the second worker
        assert ws.receive_json()["type"] == "view"
        a.post("/api/v1/viewer/pick", json={"target": "start"})
        scene = ctx_a.extras["viewer"].scene  # the browser's 3-D view: bridged to the first worker
        click_terrain(a, scene, (3.0, 2.0))
        message = ws.receive_json()
        while message["type"] != "pick":
            message = ws.receive_json()
    assert message["target"] == "start" and (message["x"], message["y"]) == pytest.approx((3.0, 2.0), abs=0.01)


def test_a_mission_run_by_one_worker_moves_in_the_other_workers_view(two_workers):
    (a, ctx_a), (b, ctx_b) = two_workers
    plan_id = seed_plan(ctx_a)
    body = {"plan_id": plan_id, "fleet_options": {"speed": 5, "seed": 2}, "start": True}
    mission = a.post("/api/v1/missions", json=body).json()
    assert ctx_b.missions.get(mission["id"]) is None  # executed by the first worker only
    wait_until(lambda: viewer_state(b)["mission_id"] == mission["id"], what="the second view to follow")
    scene = ctx_b.extras["viewer"].scene
    wait_until(lambda: scene.live_updates >= 10, what="modules moved from the committed telemetry")
    # The highlight follows each batch of frames, drawn on the event loop while this thread looks: wait for it.
    drawn = {"/modules/payload", "/modules/rover1", "/plan/highlight"}
    wait_until(lambda: drawn <= set(scene.nodes), what="the modules and the segment highlight")
    a.post(f"/api/v1/missions/{mission['id']}/abort")
