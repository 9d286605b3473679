"""Operator commands with an Idempotency-Key: a page that retries after a timeout commands the team once."""

from __future__ import annotations

import threading
import time
import uuid

import pytest
from sqlalchemy import func, select

from storage.models import CommandReceipt, EventRecord, Intervention
from tests.mission_fixtures import create, seed_plan, wait_for


def events(ctx, mission_id, kind):
    with ctx.sessions() as session:
        query = select(func.count()).select_from(EventRecord)
        return session.scalar(query.where(EventRecord.mission_id == mission_id, EventRecord.kind == kind))


def command(client, mission_id, action, key, **kwargs):
    return client.post(f"/api/v1/missions/{mission_id}/{action}", headers={"Idempotency-Key": key}, **kwargs)


def test_a_repeated_pause_is_one_pause_with_the_first_answer_and_says_who_paused(api):
    client, ctx = api
    mid = create(client, seed_plan(ctx), speed=20)["id"]
    key = str(uuid.uuid4())
    first = command(client, mid, "pause", key)
    again = command(client, mid, "pause", key)
    assert first.status_code == again.status_code == 200, (first.text, again.text)
    assert again.json() == first.json() and again.headers["Idempotent-Replayed"] == "true"
    assert "Idempotent-Replayed" not in first.headers
    assert events(ctx, mid, "paused_by_operator") == 1
    assert first.json()["state"] == "paused" and first.json()["paused_by"] == "bootstrap admin"
    # Without a key a second pause is a second request, refused as before.
    assert client.post(f"/api/v1/missions/{mid}/pause").status_code == 409
    resumed = command(client, mid, "resume", str(uuid.uuid4()))
    assert resumed.json()["state"] == "running" and resumed.json()["paused_by"] is None
    client.post(f"/api/v1/missions/{mid}/abort")
    wait_for(client, mid, {"aborted"})


def test_a_refusal_is_answered_again_and_a_key_is_one_request(api):
    client, ctx = api
    mid = create(client, seed_plan(ctx), speed=20)["id"]
    key = str(uuid.uuid4())
    refused = command(client, mid, "resume", key)
    assert refused.status_code == 409
    assert command(client, mid, "pause", str(uuid.uuid4())).status_code == 200
    # The same key later is still that first request (a refused resume), not a resume of the paused mission.
    again = command(client, mid, "resume", key)
    assert again.status_code == 409 and again.json() == refused.json()
    assert client.get(f"/api/v1/missions/{mid}").json()["state"] == "paused"
    # The key of a resume sent as a pause: another request, refused.
    reused = command(client, mid, "pause", key)
    assert reused.status_code == 422 and "another request" in reused.json()["error"]
    client.post(f"/api/v1/missions/{mid}/abort")
    wait_for(client, mid, {"aborted"})


def test_one_take_over_from_two_requests_at_once(api):
    client, ctx = api
    mid = create(client, seed_plan(ctx), speed=20)["id"]
    key = str(uuid.uuid4())
    body = {"action": "begin", "reason": "a rover drifts", "module": "rover2"}
    answers = []

    def send():
        answers.append(command(client, mid, "interventions", key, json=body))

    threads = [threading.Thread(target=send) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert [a.status_code for a in answers] == [200, 200], [a.text for a in answers]
    assert answers[0].json() == answers[1].json()
    assert sorted(a.headers.get("Idempotent-Replayed", "") for a in answers) == ["", "true"]
    with ctx.sessions() as session:
        assert session.scalar(select(func.count()).select_from(Intervention).where(Intervention.mission_id == mid)) == 1
    end = command(client, mid, "interventions", str(uuid.uuid4()), json={"action": "end"})
    assert end.status_code == 200 and end.json()["ended_t_s"] is not None
    client.post(f"/api/v1/missions/{mid}/abort")
    wait_for(client, mid, {"aborted"})


def test_bad_keys_and_unknown_missions(api):
    client, ctx = api
    mid = create(client, seed_plan(ctx), start=False)["id"]
    for bad in [b"", b"x" * 65, b"spaces are not allowed", "é".encode("latin-1")]:
        response = client.post(f"/api/v1/missions/{mid}/pause", headers={"Idempotency-Key": bad})
        assert response.status_code == 422, (bad, response.text)
    unknown = command(client, 4242, "pause", str(uuid.uuid4()))
    assert unknown.status_code == 404 and unknown.json()["error"] == "mission 4242 not found"
    with ctx.sessions() as session:
        assert session.scalar(select(func.count()).select_from(CommandReceipt)) == 0


def test_a_take_over_without_a_reason_gets_its_reason_after(api):
    client, ctx = api
    mid = create(client, seed_plan(ctx), speed=20)["id"]
    taken = command(client, mid, "interventions", str(uuid.uuid4()), json={"action": "begin"})
    assert taken.status_code == 200 and taken.json()["reason"] == ""
    iid = taken.json()["id"]
    given = client.patch(f"/api/v1/missions/{mid}/interventions/{iid}", json={"reason": "rover2 drifted"})
    assert given.status_code == 200 and given.json()["reason"] == "rover2 drifted"
    assert events(ctx, mid, "intervention_reason") == 1
    viewer = client.post("/api/v1/tokens", json={"name": "watcher", "role": "viewer"}).json()["token"]
    for path, body, headers, status in [
        (f"/api/v1/missions/{mid}/interventions/{iid}", {"reason": ""}, {}, 422),
        (f"/api/v1/missions/{mid}/interventions/{iid}", {"reason": "x", "extra": 1}, {}, 422),
        (f"/api/v1/missions/{mid}/interventions/999999", {"reason": "x"}, {}, 404),
        (f"/api/v1/missions/{mid + 1}/interventions/{iid}", {"reason": "x"}, {}, 404),
        (f"/api/v1/missions/{mid}/interventions/{iid}", {"reason": "x"}, {"Authorization": f"Bearer {viewer}"}, 403),
    ]:
        assert client.patch(path, json=body, headers=headers).status_code == status, (path, body)
    with ctx.sessions() as session:
        assert session.get(Intervention, iid).reason == "rover2 drifted"  # nothing refused was written
    client.post(f"/api/v1/missions/{mid}/abort")
    wait_for(client, mid, {"aborted"})


@pytest.mark.parametrize("at", ["at once", "in flight"])
def test_a_paused_team_runs_no_command_until_resumed(api, at):
    """Paused right after the start or in flight, the mission makes no progress until an operator resumes, then
    flies on to its end (the window of the fleet connecting is tested on MAVLink, where it lasts)."""
    client, ctx = api
    mid = create(client, seed_plan(ctx), speed=200)["id"]
    if at == "in flight":
        wait_for(client, mid, {"running"})
        time.sleep(0.3)
    assert command(client, mid, "pause", str(uuid.uuid4())).json()["state"] == "paused"
    held = client.get(f"/api/v1/missions/{mid}").json()
    time.sleep(1.5)  # at 200x a command of the field route is done in well under a second
    now = client.get(f"/api/v1/missions/{mid}").json()
    assert now["state"] == "paused", now["state"]
    assert now["last_completed_segment"] == held["last_completed_segment"]
    assert command(client, mid, "resume", str(uuid.uuid4())).status_code == 200
    assert wait_for(client, mid, {"completed"}, timeout_s=60.0)["state"] == "completed"
