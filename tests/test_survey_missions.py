"""Survey missions: the scout flies an area of a map, its scan becomes a new map linked to the mission, and
the new map plans like the map it was flown over; and what an unflyable area gets."""

from __future__ import annotations

import pytest

from backend.services.maps import record_map
from planner.survey import survey_pattern
from planner.synthetic import field_course, scene_map
from tests.mission_fixtures import field_map_with_scan, post_survey, wait_for


def _plan(client, map_id: int) -> dict:
    scene = field_course()
    response = client.post(
        "/api/v1/plans", json={"map_id": map_id, "goal": list(scene.goal), "starts": [list(scene.starts[0])]}
    )
    assert response.status_code == 201, response.text
    return response.json()["routes"][0]


@pytest.mark.slow
def test_a_survey_flies_and_its_scan_becomes_a_map_that_plans_like_the_map_it_surveyed(api):
    """One seed of the scout's noise; benchmarks/bench_survey.py gives the spread over seeds (near-equal routes
    2.4 m apart, 0.15 % of energy, trade places on some)."""
    client, ctx = api
    map_id = field_map_with_scan(ctx)
    response = post_survey(client, map_id)
    assert response.status_code == 201, response.text
    created = response.json()
    assert created["kind"] == "survey" and created["plan_id"] is None and created["map_id"] == map_id
    survey = created["survey"]
    assert survey["lines"] >= 1 and survey["coverage"] == 1.0 and survey["energy_wh"] < survey["budget_wh"]
    done = wait_for(client, created["id"], {"completed", "failed"}, timeout_s=120)
    assert done["state"] == "completed", done["failure"]
    new_map = done["result_map_id"]
    assert new_map is not None and new_map != map_id
    read = client.get(f"/api/v1/maps/{new_map}").json()
    assert read["survey_mission_id"] == created["id"] and read["name"] == f"survey {created['id']}"
    assert read["quality"]["coverage"] > 0.95 and read["geo_origin"] is not None
    kinds = [e["kind"] for e in client.get(f"/api/v1/missions/{created['id']}/events").json()["events"]]
    assert "survey_map_ready" in kinds and kinds[-1] == "mission_completed"
    heights = [m["position_m"][2] for m in done["modules"] if m["module"] == "scout"]
    assert heights and abs(heights[0]) < 0.3  # it landed back
    shown = client.put("/api/v1/viewer", json={"mission_id": created["id"]})  # the 3-D view: map and survey lines
    assert shown.status_code == 200 and shown.json()["map_id"] == map_id
    shown = client.put("/api/v1/viewer", json={"mission_id": created["id"]})  # asked again (a page following it)
    assert shown.json()["mission_id"] == created["id"]
    assert "/modules/scout" in ctx.extras["viewer"].scene.nodes  # the modules it drew stay
    lines = ctx.extras["viewer"].scene.frame.to_map(ctx.extras["viewer"].scene.nodes["/plan/survey"].points)
    assert lines[1, 0, :2] == pytest.approx(survey["waypoints"][0], abs=1e-3)  # home, then the first line
    assert lines[1, 0, 2] == pytest.approx(survey["altitude_m"], abs=0.1)

    ours, theirs = _plan(client, new_map), _plan(client, map_id)
    assert ours["feasible"] and theirs["feasible"]
    assert [s["mode"] for s in ours["segments"]] == [s["mode"] for s in theirs["segments"]]
    for a, b in zip(ours["transitions"], theirs["transitions"], strict=True):
        assert a["kind"] == b["kind"] and ((a["x"] - b["x"]) ** 2 + (a["y"] - b["y"]) ** 2) ** 0.5 <= 1.0


@pytest.mark.parametrize(
    ("fields", "expected"),
    [
        ({"polygon": [[1, 1], [5, 1], [9, 1]]}, "is empty"),
        ({"polygon": [[1, 1], [9, 7], [9, 1], [1, 7]]}, "crosses itself: edges 0 and 2"),
        ({"polygon": [[1, 1], [30, 1], [30, 7], [1, 7]]}, "vertex 1 (30.00, 1.00) m lies outside the map"),
        ({"home": [40.0, 1.0]}, "home (40.00, 1.00) m lies outside the map"),
        ({"speed_mps": 0.02, "altitude_m": 2.5, "overlap": 0.9}, "too large for the scout's battery"),
    ],
)
def test_an_area_the_scout_cannot_fly_gets_422_naming_why_and_no_mission(api, fields, expected):
    client, ctx = api
    map_id = field_map_with_scan(ctx)
    response = post_survey(client, map_id, **fields)
    assert response.status_code == 422, response.text
    assert expected in response.json()["error"]
    assert client.get("/api/v1/missions").json()["missions"] == []


def test_a_survey_in_wgs84_is_flown_over_the_same_area_in_the_map_frame(api):
    client, ctx = api
    map_id = field_map_with_scan(ctx)
    origin = client.get(f"/api/v1/maps/{map_id}").json()["geo_origin"]
    lat, lon = origin["lat_deg"], origin["lon_deg"]
    d_lat, d_lon = 7.0 / 111_000.0, 16.0 / (111_000.0 * 0.809)  # about 7 m north, 16 m east at 36 deg N
    body = {"polygon": None, "polygon_wgs84": [[lat, lon], [lat, lon + d_lon], [lat + d_lat, lon + d_lon],
                                               [lat + d_lat, lon]], "start": False}  # fmt: skip
    response = post_survey(client, map_id, **body)
    assert response.status_code == 201, response.text
    polygon = response.json()["survey"]["polygon"]
    assert polygon[0] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert polygon[2] == pytest.approx([16.0, 7.0], abs=0.2)


def test_a_survey_request_must_say_its_area_once(api):
    client, ctx = api
    map_id = field_map_with_scan(ctx)
    both = post_survey(client, map_id, polygon_wgs84=[[36.0, -78.9], [36.0, -78.8], [36.1, -78.8]])
    assert both.status_code == 422 and "exactly one" in both.text
    neither = post_survey(client, map_id, polygon=None)
    assert neither.status_code == 422 and "exactly one" in neither.text
    unknown = post_survey(client, 9999)
    assert unknown.status_code == 404


def test_a_mavlink_survey_over_a_map_without_a_geo_origin_is_refused(api):
    client, ctx = api
    terrain = scene_map(field_course())
    terrain.metadata.pop("geo_origin", None)
    with ctx.sessions() as session, session.begin():
        map_id = record_map(session, ctx.store, terrain, None, name="local", source_filename="f").id
    response = post_survey(client, map_id, fleet="mavlink", fleet_options={}, start=False)
    assert response.status_code == 422 and "has no geo origin" in response.json()["error"]


def _forest_map(ctx) -> int:  # the conifer band as the demo would store it
    from backend.services.maps import record_map
    from planner.synthetic import conifer_band, scene_map

    scene = conifer_band()
    with ctx.sessions() as session, session.begin():
        record = record_map(
            session, ctx.store, scene_map(scene), scene.points.astype("float32"), name="forest", source_filename="f"
        )
        return int(record.id)


FOREST_AREA = [[1.0, 1.0], [29.0, 1.0], [29.0, 11.0], [1.0, 11.0]]


def test_a_survey_below_the_canopy_is_refused_naming_the_tallest_tree_or_flown_higher_on_request(api):
    client, ctx = api
    map_id = _forest_map(ctx)
    body = {"kind": "survey", "map_id": map_id, "polygon": FOREST_AREA, "altitude_m": 4.0, "home": [2.0, 6.0]}
    low = client.post("/api/v1/missions", json=body)
    assert low.status_code == 422, low.text
    message = low.json()["error"]
    assert "the survey at 4 m above its home is too low for what stands at" in message and "raise_altitude" in message
    top = float(message.split("m above the home's ground")[0].rsplit(", ", 1)[1])
    assert 9.0 < top <= 12.5  # the conifers, 9 to 12 m
    assert client.get("/api/v1/missions").json()["missions"] == []  # nothing stored
    raised = client.post("/api/v1/missions", json={**body, "raise_altitude": True})
    assert raised.status_code == 201, raised.text
    survey = raised.json()["survey"]
    assert survey["altitude_raised_from_m"] == 4.0 and survey["altitude_m"] >= top + 1.5
    # the same lines as asked for, flown higher: the wider swath overlaps more
    asked = survey_pattern(FOREST_AREA, overlap=0.3, altitude_m=4.0)
    assert survey["lines"] == asked.lines and survey["line_spacing_m"] == pytest.approx(asked.line_spacing_m, abs=1e-3)
    assert survey["overlap"] > 0.3
