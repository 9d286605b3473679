"""The 3-D view through the API: what it shows, the /viser bridge, picks to the page, live modules."""

from __future__ import annotations

import logging
import time

import msgspec
import numpy as np
import pytest
import viser

from backend.viewer.glb import read_glb
from storage.metrics import stored_replans
from tests.mission_fixtures import seed_plan
from tests.viewer_helpers import CAMERA, GOAL, STARTS, click_terrain, wait_until


@pytest.fixture
def demo(api_factory):
    """An app with the synthetic field course as map 1."""
    client, ctx = api_factory(demo_map=True)
    return client, ctx, client.get("/api/v1/maps").json()["maps"][0]["id"]


def test_the_view_shows_a_map_then_a_plan_and_a_new_start_from_the_same_cost_to_go(demo):
    client, ctx, map_id = demo
    scene = ctx.extras["viewer"].scene
    body = client.put("/api/v1/viewer", json={"map_id": map_id}).json()
    assert body["map_id"] == map_id and body["plan_id"] is None
    assert {"/map/cloud", "/map/terrain"} <= set(scene.nodes)
    plan = client.post("/api/v1/plans", json={"map_id": map_id, "goal": GOAL, "starts": STARTS}).json()
    body = client.put("/api/v1/viewer", json={"plan_id": plan["id"]}).json()
    assert body["plan_id"] == plan["id"] and body["routes"] == 2
    assert body["layers"]["cloud"] is False  # the layers, as in Fig. 4's lower row
    ground_layer = scene.nodes["/cost_to_go/ground"]
    v = read_glb(ground_layer.glb_data)
    assert v["colors"].shape[0] == 80 * 180  # every cell of the 80 x 180 map
    assert {"/plan/goal", "/plan/routes/0/ground", "/plan/routes/0/air", "/plan/routes/1/transitions"} <= set(
        scene.nodes
    )
    route = client.post(f"/api/v1/plans/{plan['id']}/starts", json={"start": [2.0, 3.0]}).json()
    body = client.put("/api/v1/viewer", json={"plan_id": plan["id"]}).json()
    assert body["routes"] == 3 and route["feasible"]
    assert scene.nodes["/cost_to_go/ground"] is ground_layer  # the layers were not rebuilt
    assert "/plan/routes/2/ground" in scene.nodes
    pts = scene.frame.to_map(scene.nodes["/plan/routes/2/ground"].points)
    assert pts[0, 0, :2] == pytest.approx(route["segments"][0]["points"][0][:2], abs=1e-3)


def test_viewer_requests_that_name_nothing_or_the_wrong_thing_are_refused(demo):
    client, ctx, map_id = demo
    assert client.put("/api/v1/viewer", json={}).status_code == 200  # nothing to change
    assert client.put("/api/v1/viewer", json={"plan_id": 999}).json() == {"error": "plan 999 not found"}
    assert client.put("/api/v1/viewer", json={"mission_id": 5}).status_code == 404
    assert client.put("/api/v1/viewer", json={"map_id": 42}).status_code == 404
    plan_id = seed_plan(ctx)  # on a second map
    response = client.put("/api/v1/viewer", json={"map_id": map_id, "plan_id": plan_id})
    assert response.status_code == 422 and "not map" in response.json()["error"]
    assert client.put("/api/v1/viewer", json={"layers": {"sky": True}}).status_code == 422
    assert client.post("/api/v1/viewer/pick", json={"target": "moon"}).status_code == 422
    body = client.put("/api/v1/viewer", json={"layers": {"trails": False}}).json()
    assert body["layers"]["trails"] is False


def test_the_viser_page_and_bridge_go_through_the_api_port(api):
    client, ctx = api
    viewer = ctx.extras["viewer"]
    assert viewer.server.get_host() == "127.0.0.1"  # viser itself listens on loopback only
    page = client.get("/viser")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    protocol = f"viser-v{viser.__version__}"
    with client.websocket_connect("/viser", subprotocols=[protocol]) as ws:
        assert ws.accepted_subprotocol == protocol
        first = ws.receive_bytes()
        assert len(first) > 100  # viser's scene backlog, relayed as is
        assert client.get("/api/v1/health").status_code == 200  # the relay does not hold the event loop
        ws.send_bytes(CAMERA)  # browser -> viser: viser counts a client once it reports its camera
        wait_until(lambda: client.get("/api/v1/viewer").json()["clients"] == 1, what="viser to count the client")
    wait_until(lambda: client.get("/api/v1/viewer").json()["clients"] == 0, what="the bridge to close upstream")


@pytest.mark.parametrize("frame", [b"\xc1junk", msgspec.msgpack.encode({"type": "NoSuchMessage"}), "text"])
def test_a_malformed_frame_closes_its_connection_with_one_line_in_the_log(api, caplog, frame):
    from starlette.websockets import WebSocketDisconnect

    client, _ = api
    protocol = f"viser-v{viser.__version__}"
    with caplog.at_level(logging.WARNING), client.websocket_connect("/viser", subprotocols=[protocol]) as ws:
        ws.receive_bytes()
        ws.send_bytes(frame) if isinstance(frame, bytes) else ws.send_text(frame)
        with pytest.raises(WebSocketDisconnect) as closed:
            while True:
                ws.receive_bytes()
    assert closed.value.code == 1007
    said = [r for r in caplog.records if "malformed frame" in r.getMessage()]
    assert len(said) == 1 and said[0].exc_info is None  # one line, no traceback
    assert not [r for r in caplog.records if r.exc_info]  # and viser wrote none either: it never saw the frame
    with client.websocket_connect("/viser", subprotocols=[protocol]) as ws:  # the view serves the next browser
        assert len(ws.receive_bytes()) > 100


def test_a_pick_on_the_terrain_reaches_the_page(demo):
    client, ctx, map_id = demo
    client.put("/api/v1/viewer", json={"map_id": map_id})
    scene = ctx.extras["viewer"].scene
    with client.websocket_connect("/api/v1/viewer/events") as ws:
        assert ws.receive_json()["type"] == "view"
        assert client.post("/api/v1/viewer/pick", json={"target": "start"}).json()["pick_target"] == "start"
        assert ws.receive_json()["pick_target"] == "start"
        click_terrain(client, scene, (3.0, 2.0))
        message = ws.receive_json()
        while message["type"] != "pick":
            message = ws.receive_json()
    assert message["target"] == "start" and message["by_token_id"] == admin_token_id(client)
    assert (message["x"], message["y"]) == pytest.approx((3.0, 2.0), abs=0.01)
    state = client.get("/api/v1/viewer").json()
    assert state["pick_target"] is None and state["last_pick"]["x"] == pytest.approx(3.0, abs=0.01)


def test_a_pick_goes_to_the_page_of_the_operator_who_clicked_alone(demo):
    """Two operators share the view: one's click on the terrain is not added to the other's plan."""
    client, ctx, map_id = demo
    client.put("/api/v1/viewer", json={"map_id": map_id})
    scene = ctx.extras["viewer"].scene
    other = client.post("/api/v1/tokens", json={"name": "second operator", "role": "operator"}).json()["token"]
    theirs = {"Authorization": f"Bearer {other}"}
    with client.websocket_connect("/api/v1/viewer/events") as mine:
        assert mine.receive_json()["type"] == "view"
        client.post("/api/v1/viewer/pick", json={"target": "start"})
        click_terrain(client, scene, (3.0, 2.0), headers=theirs)  # the other operator clicks
        client.post("/api/v1/viewer/pick", json={"target": "goal"})
        click_terrain(client, scene, (4.0, 3.0))  # then I do
        picks = []
        while len(picks) < 1:
            message = mine.receive_json()
            if message["type"] == "pick":
                picks.append(message)
    assert picks[0]["target"] == "goal" and picks[0]["x"] == pytest.approx(4.0, abs=0.01)


def test_a_change_of_the_shared_view_says_who_made_it_and_the_palette_is_the_views(demo):
    """A second operator's page learns who changed the view (to say so); the page draws in the view's colours."""
    client, _, map_id = demo
    other = client.post("/api/v1/tokens", json={"name": "second operator", "role": "operator"}).json()["token"]
    with client.websocket_connect("/api/v1/viewer/events") as mine:
        assert mine.receive_json()["type"] == "view"
        client.put("/api/v1/viewer", json={"map_id": map_id}, headers={"Authorization": f"Bearer {other}"})
        change = mine.receive_json()
    assert change["type"] == "view" and change["map_id"] == map_id and change["by"]["name"] == "second operator"
    assert change["by"]["token_id"] != admin_token_id(client)
    palette = client.get("/api/v1/viewer/palette").json()
    assert palette["routes"][:3] == ["#e61e1e", "#00ffff", "#ff8c00"] and palette["infeasible"] == "#969696"


def admin_token_id(client):
    return next(t["id"] for t in client.get("/api/v1/tokens").json() if t["role"] == "admin")


def test_a_running_mission_moves_the_modules_in_the_view(api):
    client, ctx = api
    scene = ctx.extras["viewer"].scene
    plan_id = seed_plan(ctx)
    mission = client.post(
        "/api/v1/missions", json={"plan_id": plan_id, "fleet_options": {"speed": 40, "seed": 2}, "start": True}
    ).json()
    wait_until(lambda: client.get("/api/v1/viewer").json()["mission_id"] == mission["id"], what="the view to follow")
    wait_until(lambda: scene.live_updates >= 10, timeout_s=60.0, what="live module updates")
    # the part being executed (moving from one part to the next, the highlight is redrawn: wait for it)
    wait_until(lambda: "/plan/highlight" in scene.nodes, what="the executed part highlighted")
    client.post(f"/api/v1/missions/{mission['id']}/abort")
    wait_until(lambda: client.get(f"/api/v1/missions/{mission['id']}").json()["state"] == "aborted", what="abort")
    payload = scene.frame.to_map(scene.nodes["/modules/payload"].position)
    trail = np.concatenate(
        [scene.frame.to_map(scene.nodes[n].points) for n in scene.nodes if n.startswith("/trails/payload/")]
    )
    assert np.linalg.norm(payload[:2] - np.array([1.0, 1.5])) > 0.2  # it moved away from the start
    # The trail runs from near the start (the first 20 ms batch is 0.2 m of driving at 40x) to where it is.
    assert trail[0, 0, :2] == pytest.approx([1.0, 1.5], abs=0.5)
    assert np.linalg.norm(trail[-1, 1] - payload) < 0.06


def test_the_page_is_served_at_the_root(api):
    client, _ = api
    page = client.get("/")
    assert page.status_code == 200 and 'id="intervention-button"' in page.text and 'src="/viser"' in page.text
    assert '<script type="module" src="js/main.js">' in page.text
    modules = {"api", "state", "maps", "plan", "mission", "analysis", "alerts", "fleet", "status", "main"}
    for name in modules:  # the page's ES modules, served as JavaScript (browsers refuse a module of another type)
        script = client.get(f"/js/{name}.js")
        assert script.status_code == 200 and "javascript" in script.headers["content-type"], name
    assert 'export const API = "/api/v1"' in client.get("/js/api.js").text
    assert client.get("/style.css").status_code == 200


def test_a_viewer_token_watches_the_view_but_cannot_change_it(api):
    from backend.routers.viewer import watcher_may_send

    client, ctx = api
    scene = ctx.extras["viewer"].scene
    viewer_token = client.post("/api/v1/tokens", json={"name": "watcher", "role": "viewer"}).json()["token"]
    box = scene.toggles["trails"]
    untick = msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": box._impl.uuid, "updates": {"value": False}})
    assert watcher_may_send(CAMERA) and not watcher_may_send(untick) and not watcher_may_send(b"\xc1junk")
    protocol = f"viser-v{viser.__version__}"
    headers = {"Authorization": f"Bearer {viewer_token}"}
    with client.websocket_connect("/viser", subprotocols=[protocol], headers=headers) as ws:
        ws.receive_bytes()
        ws.send_bytes(CAMERA)  # the camera passes: viser counts the watcher
        wait_until(lambda: client.get("/api/v1/viewer").json()["clients"] == 1, what="viser to count the watcher")
        ws.send_bytes(untick)  # a GUI change does not
        time.sleep(0.3)
        assert scene.visible["trails"] is True
    wait_until(lambda: client.get("/api/v1/viewer").json()["clients"] == 0, what="the bridge to close")
    with client.websocket_connect("/viser", subprotocols=[protocol]) as ws:  # the operator's (admin) token
        ws.receive_bytes()
        ws.send_bytes(CAMERA)
        ws.send_bytes(untick)
        wait_until(lambda: scene.visible["trails"] is False, what="the operator's change to reach the view")


def test_a_local_process_that_skips_the_bridge_is_shut_out_of_viser(api):
    """viser's loopback port is reachable by every local process: without the bridge's secret it sees and
    changes nothing (closed 1008 before the scene is sent; a GUI change sent at once is dropped)."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    client, ctx = api
    viewer = ctx.extras["viewer"]
    box = viewer.scene.toggles["trails"]
    untick = msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": box._impl.uuid, "updates": {"value": False}})
    protocol = f"viser-v{viser.__version__}"
    for headers in ({}, {"X-Harp-Viewer-Secret": "guessed"}):
        ws = connect(f"ws://127.0.0.1:{viewer.port}/", subprotocols=[protocol], additional_headers=headers)
        received = []
        with pytest.raises(ConnectionClosed) as closed:
            ws.send(CAMERA)
            ws.send(untick)
            while True:
                received.append(ws.recv(timeout=10))
        ws.close()
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
        assert received == []  # not even the scene's backlog
    time.sleep(0.3)
    assert viewer.scene.visible["trails"] is True
    wait_until(lambda: client.get("/api/v1/viewer").json()["clients"] == 0, what="viser to forget the refused")
    with client.websocket_connect("/viser", subprotocols=[protocol]) as ws:  # the bridge still gets in
        assert len(ws.receive_bytes()) > 100


def test_a_mission_replanned_in_flight_shows_its_new_route(api):
    """Docking fails at the first site: the view draws the re-plan (green) and highlights along it."""
    client, ctx = api
    scene = ctx.extras["viewer"].scene
    faults = [{"kind": "docking_miss", "attempts": 3}]
    mission = client.post(
        "/api/v1/missions",
        json={"plan_id": seed_plan(ctx), "fleet_options": {"speed": 40, "seed": 2, "faults": faults}, "start": True},
    ).json()
    wait_until(lambda: client.get("/api/v1/viewer").json()["mission_id"] == mission["id"], what="the view to follow")
    wait_until(
        lambda: "/plan/replan/label" in scene.nodes, timeout_s=90.0, what="the re-planned route drawn"
    )  # added last
    with ctx.sessions() as session:
        (replan,) = stored_replans(session, mission["id"])
    drawn = scene.frame.to_map(scene.nodes["/plan/replan/ground"].points)
    last = replan["route"]["segments"][-1]["points"][-1]
    assert drawn[-1, 1, :2] == pytest.approx(last[:2], abs=1e-3)  # the re-plan's own route, to the goal
    assert scene.nodes["/plan/replan/label"].text == "re-plan 1"
    client.post(f"/api/v1/missions/{mission['id']}/abort")
