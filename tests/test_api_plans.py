"""Plans API: plan on the demo field course, compare platforms, new starts from the stored cost-to-go."""

from __future__ import annotations

import pytest

from planner.synthetic import field_course

GOAL = list(field_course().goal)
START = list(field_course().starts[0])


@pytest.fixture
def demo(api_factory):
    client, ctx = api_factory(demo_map=True)
    return client, ctx, client.get("/api/v1/maps").json()["maps"][0]["id"]


def test_plan_get_and_layers(demo):
    client, _, map_id = demo
    response = client.post("/api/v1/plans", json={"map_id": map_id, "goal": GOAL, "starts": [START]})
    assert response.status_code == 201, response.text
    plan = response.json()
    assert plan["platform"] == "harp" and plan["goal"] == GOAL and plan["starts"] == [START]
    assert plan["params"]["energy"]["rover_mass_kg"] == 3.7  # every parameter used is recorded
    (route,) = plan["routes"]
    assert route["feasible"] and [s["mode"] for s in route["segments"]] == ["ground", "air", "ground"]
    assert [t["kind"] for t in route["transitions"]] == ["undock", "dock"]
    assert route["payload_energy_wh"] == pytest.approx(plan["mean_payload_energy_wh"])
    assert client.get(f"/api/v1/plans/{plan['id']}").json() == plan
    ground = client.get(f"/api/v1/maps/{map_id}/layers/cost_to_go_ground", params={"plan_id": plan["id"]}).json()
    i, j = int(START[1] / 0.1), int(START[0] / 0.1)
    assert ground["values"][i][j] == pytest.approx(route["team_energy_wh"], rel=1e-4)
    assert client.get(f"/api/v1/maps/{map_id}/layers/cost_to_go_air").status_code == 422  # needs plan_id


def test_new_start_reuses_the_cost_to_go_and_is_stored(demo):
    client, ctx, map_id = demo
    plan = client.post("/api/v1/plans", json={"map_id": map_id, "goal": GOAL, "starts": [START]}).json()
    added = client.post(f"/api/v1/plans/{plan['id']}/starts", json={"start": [2.0, 6.0]})
    assert added.status_code == 201, added.text
    assert added.json()["feasible"] and added.json()["start"] == [2.0, 6.0]
    stored = client.get(f"/api/v1/plans/{plan['id']}").json()
    assert stored["starts"] == [START, [2.0, 6.0]] and stored["routes"][1] == added.json()
    # After a restart (no cached planner) the same start gets the same route, planned again from the inputs.
    ctx.planners._items.clear()
    again = client.post(f"/api/v1/plans/{plan['id']}/starts", json={"start": [2.0, 6.0]}).json()
    assert again == added.json()


def test_compare_platforms(demo):
    client, _, map_id = demo
    response = client.post("/api/v1/plans/compare", json={"map_id": map_id, "goal": GOAL, "starts": [START]})
    assert response.status_code == 201, response.text
    by_platform = {p["platform"]: p for p in response.json()["platforms"]}
    assert set(by_platform) == {"harp", "monolithic", "aerial", "ground"}
    assert not by_platform["ground"]["routes"][0]["feasible"] and by_platform["ground"]["routes"][0]["reason"]
    for name in ("harp", "monolithic", "aerial"):
        (route,) = by_platform[name]["routes"]
        assert route["feasible"] and by_platform[name]["mean_payload_energy_wh"] == route["payload_energy_wh"]
    # which platform wins depends on the map (the paper's case 1 is tested in test_planner_cases)
    report = response.json()["report"]
    assert report["platforms"]["ground"]["feasible"] == "0 of 1" and report["paper"] is None
    assert set(report["reductions_pct"]) == {"monolithic", "aerial"} and report["preset"] == "default"
    paper = client.post(
        "/api/v1/plans/compare", json={"map_id": map_id, "goal": GOAL, "starts": [START], "params": {"preset": "paper"}}
    )
    assert paper.status_code == 201 and paper.json()["report"]["preset"] == "paper"
    for params, named in (({"preset": "fast"}, "unknown preset"), ({"flight": {"settle_s": -1}}, "settle_s")):
        bad = client.post(
            "/api/v1/plans/compare", json={"map_id": map_id, "goal": GOAL, "starts": [START], "params": params}
        )
        assert bad.status_code == 422 and named in bad.json()["error"]
    # Baselines are for comparison: the team does not fly them.
    aerial_id = by_platform["aerial"]["id"]
    refused = client.post("/api/v1/missions", json={"plan_id": aerial_id})
    assert refused.status_code == 422 and "baseline" in refused.json()["error"]


@pytest.mark.parametrize(
    ("body", "status", "message"),
    [
        ({"goal": [16.5, 60.0]}, 422, "goal (16.5, 60) is outside the map"),
        ({"starts": [[-5.0, 1.0]]}, 422, "start (-5, 1) is outside the map"),
        ({"goal": [16.5]}, 422, "goal"),
        ({"goal": "north"}, 422, "goal"),
        ({"starts": []}, 422, "starts"),
        ({"platform": "hovercraft"}, 422, "platform"),
        ({"map_id": 999}, 404, "map 999 not found"),
        ({"params": {"energy": {"rover_mass_kg": -3}}}, 422, "rover_mass_kg"),
        ({"params": {"warp": 1}}, 422, "warp"),
        ({"goal": [1e308, 1e308]}, 422, "outside the map"),
        (
            {"params": {"lattice": {"max_flight_legs": 10**6}}},
            422,
            "max_flight_legs must be null or an integer in 0..16",
        ),
        ({"params": {"lattice": {"vehicle_length_m": 1e6}}}, 422, "vehicle_length_m must be at most 20"),
    ],
)
def test_bad_plan_requests(demo, body, status, message):
    client, _, map_id = demo
    payload = {"map_id": map_id, "goal": GOAL, "starts": [START], **body}
    response = client.post("/api/v1/plans", json=payload)
    assert response.status_code == status, response.text
    assert message in response.json()["error"]


def test_nan_goal_and_unknown_plan(demo):
    client, _, map_id = demo
    response = client.post(
        "/api/v1/plans",
        content=f'{{"map_id": {map_id}, "goal": [NaN, 1], "starts": [[1, 1]]}}',
        headers={"content-type": "application/json"},
    )
    assert response.status_code == 422
    assert client.get("/api/v1/plans/77").json() == {"error": "plan 77 not found"}
    assert client.post("/api/v1/plans/77/starts", json={"start": [1, 1]}).status_code == 404
