"""Alerts, one per root cause: the rules on hand-made events, then a link loss through the API."""

from __future__ import annotations

from backend.missions.alerts import Follow, OpenAlert, Raise, judge
from tests.api_fixtures import ADMIN_TOKEN
from tests.mission_fixtures import create, seed_plan, wait_for

LINK_LOST = {"code": "link_lost", "message": "no heartbeat from rover2 for 1.5 s"}
FAILED = {"command": "fly_formation", "failure": LINK_LOST}


def test_a_cause_opens_an_alert_and_what_follows_is_listed_on_it():
    first = judge("fault_raised", "rover2", LINK_LOST, [])
    assert first.actions == [Raise("fault:rover2:link_lost", "critical", "Link lost to rover2", "rover2")]
    link = OpenAlert(7, "fault:rover2:link_lost", "critical")
    assert judge("fault_raised", "rover2", LINK_LOST, [link]).actions == []  # the same cause: nothing new
    failed = judge("segment_failed", "rover2", FAILED, [link])
    assert failed.actions == [Follow(7, "fly formation failed: no heartbeat from rover2 for 1.5 s", "critical")]
    asked = judge("intervention_requested", None, {"reason": "link_lost"}, [link])
    assert asked.actions == [Follow(7, "the team holds and asks for an operator (link_lost)", "critical")]
    assert not asked.clear and judge("intervention_end", None, {}, [link]).clear


def test_an_operators_own_actions_raise_nothing():
    aborted = {"command": "drive_assembled", "failure": {"code": "aborted", "message": "aborted by the operator"}}
    for kind, data in [
        ("abort_requested", {}),
        ("paused_by_operator", {"operator": "ana"}),
        ("intervention_begin", {"operator": "ana"}),
        ("segment_failed", aborted),
    ]:
        assert judge(kind, None, data, []).actions == [], kind
    assert judge("mission_aborted", None, {}, [OpenAlert(1, "x", "warning")]).clear


def test_docking_failures_are_one_alert_that_turns_critical_when_the_team_asks_for_help():
    miss = {"attempt": 1, "touchdown_error_m": 0.21, "success": False}
    assert judge("docking_attempt", "payload", miss, []).actions == [
        Raise("docking", "warning", "Docking is failing: attempt 1 touched down 0.210 m off", "payload")
    ]
    docking = OpenAlert(3, "docking", "warning")
    again = judge("docking_attempt", "payload", {**miss, "attempt": 2}, [docking])
    assert again.actions == [Follow(3, "attempt 2 touched down 0.210 m off", "warning")]
    assert judge("docking_attempt", "payload", {**miss, "success": True}, [docking]).actions == []
    replanned = {"reason": "docking_failed", "old_remaining_team_wh": 12.0, "new_remaining_team_wh": 14.5}
    assert judge("replanned", None, replanned, [docking]).actions == [
        Follow(3, "re-planned (docking_failed): 12.0 → 14.5 Wh to go", "warning")
    ]
    help_ = judge("intervention_requested", None, {"reason": "docking_failed"}, [docking])
    assert help_.actions[0] == Follow(3, "the team holds and asks for an operator (docking_failed)", "critical")


def test_a_consequence_with_no_open_alert_opens_one():
    verdict = judge("segment_failed", None, {"command": "dock", "failure": {"code": "timeout", "message": "late"}}, [])
    assert verdict.actions == [Raise("segment_failed:team", "critical", "Dock failed: late", None)]


def test_one_link_loss_is_one_critical_alert_acknowledged_once_for_every_console(api):
    client, ctx = api
    fault = {"kind": "link_loss", "module": "rover2", "after_s": 0.5}
    mid = create(client, seed_plan(ctx), speed=50, faults=[fault])["id"]
    wait_for(client, mid, {"paused"})
    alerts = client.get(f"/api/v1/alerts?mission_id={mid}").json()["alerts"]
    assert [(a["level"], a["text"]) for a in alerts] == [("critical", "Link lost to rover2")], alerts
    texts = [c["text"] for c in alerts[0]["consequences"]]
    assert any("failed" in t for t in texts) and any("asks for an operator" in t for t in texts), texts
    alert_id = alerts[0]["id"]
    viewer = client.post("/api/v1/tokens", json={"name": "watcher", "role": "viewer"}).json()["token"]
    forged = client.post(f"/api/v1/alerts/{alert_id}/ack", headers={"Authorization": f"Bearer {viewer}"})
    assert forged.status_code == 403
    ana = client.post("/api/v1/tokens", json={"name": "ana", "role": "operator"}).json()["token"]
    acked = client.post(f"/api/v1/alerts/{alert_id}/ack", headers={"Authorization": f"Bearer {ana}"})
    assert acked.status_code == 200 and acked.json()["acked_by"] == "ana"
    again = client.post(f"/api/v1/alerts/{alert_id}/ack", headers={"Authorization": f"Bearer {ADMIN_TOKEN}"})
    assert again.json()["acked_by"] == "ana" and again.json()["acked_at"] == acked.json()["acked_at"]
    seen = client.get(f"/api/v1/alerts?mission_id={mid}", headers={"Authorization": f"Bearer {viewer}"}).json()
    assert seen["alerts"][0]["acked_by"] == "ana"
    assert client.get(f"/api/v1/alerts?mission_id={mid}&unacknowledged=true").json()["alerts"] == []
    assert client.post("/api/v1/alerts/999999/ack").status_code == 404
    client.post(f"/api/v1/missions/{mid}/abort")
    wait_for(client, mid, {"aborted"})
    ended = client.get(f"/api/v1/alerts?mission_id={mid}").json()["alerts"]
    assert len(ended) == 1 and ended[0]["cleared_t_s"] is not None
    assert [c["text"] for c in ended[0]["consequences"]] == texts  # the operator's abort added nothing
    replay = client.get(f"/api/v1/missions/{mid}/replay").json()
    assert [(a["text"], a["acked_by"]) for a in replay["alerts"]] == [("Link lost to rover2", "ana")]
    exported = client.get(f"/api/v1/exports/alerts?format=jsonl&mission_id={mid}")
    assert exported.status_code == 200 and "Link lost to rover2" in exported.text


def test_an_operators_abort_of_a_running_mission_raises_no_alert(api):
    client, ctx = api
    mid = create(client, seed_plan(ctx), speed=20)["id"]
    wait_for(client, mid, {"running"})
    client.post(f"/api/v1/missions/{mid}/abort")
    wait_for(client, mid, {"aborted"})
    events = [e["kind"] for e in client.get(f"/api/v1/missions/{mid}/events").json()["events"]]
    assert "abort_requested" in events
    assert client.get(f"/api/v1/alerts?mission_id={mid}").json()["alerts"] == []
