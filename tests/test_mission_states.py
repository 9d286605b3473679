"""The mission state machine: the moves it has, the ones it refuses, and the copy the API serves the page."""

from __future__ import annotations

import pytest

from backend.missions.state import ACTIVE, FINAL, TRANSITIONS, IllegalTransition, MissionState, checked

S = MissionState


def test_every_state_has_its_moves_and_final_states_have_none():
    assert set(TRANSITIONS) == set(MissionState)
    assert all(not TRANSITIONS[s] for s in FINAL)
    assert TRANSITIONS[S.CREATED] == {S.RUNNING}
    assert TRANSITIONS[S.INTERRUPTED] == {S.RUNNING}
    assert TRANSITIONS[S.RUNNING] == {S.PAUSED, S.COMPLETED, S.FAILED, S.ABORTED, S.INTERRUPTED}
    assert TRANSITIONS[S.PAUSED] == {S.RUNNING, S.COMPLETED, S.FAILED, S.ABORTED, S.INTERRUPTED}
    assert {S.RUNNING, S.PAUSED} == ACTIVE and S.PAUSED.active and not S.INTERRUPTED.active
    assert S.ABORTED.final and not S.INTERRUPTED.final


@pytest.mark.parametrize(
    ("old", "new"),
    [(S.CREATED, S.COMPLETED), (S.COMPLETED, S.RUNNING), (S.ABORTED, S.INTERRUPTED), (S.INTERRUPTED, S.PAUSED)],
)
def test_a_move_the_machine_lacks_is_refused(old, new):
    with pytest.raises(IllegalTransition, match=f"from {old} to {new}"):
        checked(old, new)


def test_the_api_serves_the_machine_the_page_reads(api):
    client, _ = api
    body = client.get("/api/v1/missions/states").json()
    assert body["states"] == [s.value for s in MissionState]
    assert body["active"] == ["paused", "running"]
    assert body["final"] == ["aborted", "completed", "failed"]
    assert body["startable"] == ["created", "interrupted"]
    assert body["transitions"]["created"] == ["running"]
    assert body["transitions"]["completed"] == []
    listed = client.get("/api/v1/missions", params={"state": "paused"})
    assert listed.status_code == 200 and listed.json()["missions"] == []
    assert client.get("/api/v1/missions", params={"state": "flying"}).status_code == 422
