"""The site's geofence through REST: set, read, plan inside it, and bad fences refused with nothing stored."""

from __future__ import annotations

import numpy as np
import pytest

from planner.synthetic import field_course

GOAL = list(field_course().goal)
START = list(field_course().starts[0])


def _polygon(zone, ring, ceiling=None, name=None):
    closed = [*ring, ring[0]]
    props = {"zone": zone, "ceiling_m": ceiling, **({"name": name} if name else {})}
    return {"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [closed]}}


def _fence(*features):
    return {"type": "FeatureCollection", "frame": "map", "features": list(features)}


KEEP_IN = _polygon("keep_in", [[-1.0, -1.0], [19.0, -1.0], [19.0, 9.0], [-1.0, 9.0]], 20.0, "course")


@pytest.fixture
def demo(api_factory):
    client, ctx = api_factory(demo_map=True)
    return client, ctx, client.get("/api/v1/maps").json()["maps"][0]["id"]


def _air_points(route):
    return np.array([p for s in route["segments"] if s["mode"] == "air" for p in s["points"]])


def test_a_plan_stays_inside_the_map_s_fence_and_keeps_it(demo):
    client, ctx, map_id = demo
    free = client.post("/api/v1/plans", json={"map_id": map_id, "goal": GOAL, "starts": [START]}).json()
    air = _air_points(free["routes"][0])
    x_mid = float(np.median(air[:, 0]))
    # a keep-out band across the course where the free route flies, with no way over it, and a gap at the top
    band = [[x_mid - 1.0, -1.0], [x_mid + 1.0, -1.0], [x_mid + 1.0, 2.5], [x_mid - 1.0, 2.5]]
    response = client.put(
        f"/api/v1/maps/{map_id}/fence", json=_fence(KEEP_IN, _polygon("keep_out", band, None, "mast"))
    )
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["map_id"] == map_id and [f["properties"]["zone"] for f in body["features"]] == ["keep_in", "keep_out"]
    assert client.get(f"/api/v1/maps/{map_id}/fence", params={"frame": "map"}).json() == body
    wgs84 = client.get(f"/api/v1/maps/{map_id}/fence").json()  # the demo map is geo-referenced
    assert wgs84["frame"] == "wgs84" and client.put(f"/api/v1/maps/{map_id}/fence", json=wgs84).status_code == 200
    fenced = client.post("/api/v1/plans", json={"map_id": map_id, "goal": GOAL, "starts": [START]})
    assert fenced.status_code == 201, fenced.text
    plan = fenced.json()
    (route,) = plan["routes"]
    assert route["feasible"] and plan["fence"]["features"][1]["properties"]["name"] == "mast"
    points = np.array([p for s in route["segments"] for p in s["points"]])
    in_band = (np.abs(points[:, 0] - x_mid) <= 1.0) & (points[:, 1] <= 2.5)
    assert not in_band.any() and route["team_energy_wh"] > free["routes"][0]["team_energy_wh"]
    # the plan keeps its fence: cleared from the map, a new start (planned again after a restart) stays inside
    assert client.delete(f"/api/v1/maps/{map_id}/fence").status_code == 204
    assert client.get(f"/api/v1/maps/{map_id}/fence").status_code == 404
    ctx.planners._items.clear()
    again = client.post(f"/api/v1/plans/{plan['id']}/starts", json={"start": START}).json()
    assert again == route


@pytest.mark.parametrize(
    ("fence", "message"),
    [
        (_fence(_polygon("keep_out", [[1, 1], [5, 5], [5, 1], [1, 5]])), "crosses itself"),
        (_fence(_polygon("keep_out", [[-5, -5], [40, -5], [40, 20], [-5, 20]], None, "all")), "whole map"),
        (_fence(KEEP_IN, KEEP_IN), "at most one keep-in"),
        ({**_fence(KEEP_IN), "frame": "wgs84"}, "holds no cell of the map"),
    ],
)
def test_bad_fences_get_422_and_nothing_is_stored(demo, fence, message):
    client, _, map_id = demo
    assert client.put(f"/api/v1/maps/{map_id}/fence", json=_fence(KEEP_IN)).status_code == 200
    response = client.put(f"/api/v1/maps/{map_id}/fence", json=fence)
    assert response.status_code == 422 and message in response.json()["error"], response.text
    stored = client.get(f"/api/v1/maps/{map_id}/fence", params={"frame": "map"}).json()
    assert stored["features"] == _fence(KEEP_IN)["features"]


def test_a_start_outside_the_fence_is_refused_at_plan_time(demo):
    client, _, map_id = demo
    west = _polygon("keep_in", [[0.2, 0.2], [9.0, 0.2], [9.0, 7.8], [0.2, 7.8]], None, "west")
    assert client.put(f"/api/v1/maps/{map_id}/fence", json=_fence(west)).status_code == 200
    response = client.post("/api/v1/plans", json={"map_id": map_id, "goal": GOAL, "starts": [START]})
    assert response.status_code == 422 and "outside the fence's keep-in 'west'" in response.json()["error"]


def test_geojson_schema_refuses_what_is_not_a_fence(demo):
    client, _, map_id = demo
    point = {
        "type": "Feature",
        "properties": {"zone": "keep_out"},
        "geometry": {"type": "Point", "coordinates": [1, 2]},
    }
    assert client.put(f"/api/v1/maps/{map_id}/fence", json=_fence(point)).status_code == 422
    huge = _polygon("keep_out", [[float(k), float(k % 2)] for k in range(3000)])
    assert client.put(f"/api/v1/maps/{map_id}/fence", json=_fence(huge)).status_code == 422
    assert client.get(f"/api/v1/maps/{map_id}/fence").status_code == 404


def test_a_mission_that_leaves_the_site_s_fence_holds_and_asks_for_an_operator(demo):
    from sqlalchemy import select

    from storage.models import EventRecord
    from tests.mission_fixtures import create, wait_for

    client, ctx, map_id = demo
    plan = client.post("/api/v1/plans", json={"map_id": map_id, "goal": GOAL, "starts": [START]}).json()
    air = _air_points(plan["routes"][0])
    x_mid = float(np.median(air[:, 0]))
    # the site's fence is drawn after the plan: a keep-out across the course where the route flies
    band = [[x_mid - 0.5, -1.0], [x_mid + 0.5, -1.0], [x_mid + 0.5, 9.0], [x_mid - 0.5, 9.0]]
    assert client.put(f"/api/v1/maps/{map_id}/fence", json=_fence(_polygon("keep_out", band, 10.0, "tower"))).is_success
    mission = create(client, plan["id"])
    body = wait_for(client, mission["id"], {"paused", "completed", "failed"})
    assert body["state"] == "paused" and body["awaiting_operator"], body
    with ctx.sessions() as session:
        events = session.scalars(select(EventRecord).where(EventRecord.mission_id == mission["id"])).all()
    kinds = [e.kind for e in events]
    assert "fence_breach" in kinds and kinds.count("intervention_requested") == 1
    breach = next(e for e in events if e.kind == "fence_breach")
    assert "keep-out 'tower'" in breach.data["reason"]
    counted = client.get(f"/api/v1/missions/{mission['id']}/metrics").json()["metrics"]["fence_breaches"]
    (counted,) = counted  # one excursion, however the holding team wanders on the edge
    assert counted["module"] == breach.module and "keep-out 'tower'" in counted["reason"]
