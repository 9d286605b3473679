"""Replaying a finished mission: the team at any moment from its stored frames, trails up to it, the
command running, the autonomy-ratio curve; through the API and the 3-D view."""

from __future__ import annotations

import numpy as np
import pytest

from backend.errors import Conflict
from backend.replay import load_replay
from storage.metrics import compute_mission_metrics
from storage.models import EventRecord, Intervention, SegmentExecution, TelemetrySample
from tests.mission_fixtures import create, seed_plan, wait_for


def _row(mission_id: int, t: float, module: str, x: float, **fields) -> TelemetrySample:
    values = {"mission_id": mission_id, "t_s": t, "module": module, "x_m": x, "y_m": 0.0, "z_m": 0.0, "yaw_deg": 0.0,
              "mode": "assembled", "battery_fraction": 1 - t / 100, "energy_used_wh": t, "link_ok": True}  # fmt: skip
    values |= fields
    return TelemetrySample(**values)


@pytest.fixture
def stored(db_session_factory, add_mission):
    """A 10 s mission by hand: the payload at x = t, rover1 silent at t = 4 (its link down), the team held for
    an operator from 1 s and taken over from 2 s to 4 s, two commands (the second from 5 s)."""
    with db_session_factory() as session, session.begin():
        m = add_mission(session, mission_time_s=10.0)
        rows = []
        for t in (0.0, 2.0, 4.0, 6.0, 10.0):
            rows.append(_row(m.id, t, "payload", t, locks=[True, True, False, True]))
            if t != 4.0:
                rows.append(_row(m.id, t, "rover1", 10 + t, link_ok=t != 6.0, mode="flying" if t >= 6 else "assembled"))
        session.add_all(rows)
        session.add(Intervention(mission_id=m.id, started_t_s=2.0, ended_t_s=4.0, reason="r", operator="ana"))
        session.add_all([
            SegmentExecution(mission_id=m.id, index=0, kind="drive_assembled", state="succeeded", started_t_s=0.0,
                             ended_t_s=5.0),
            SegmentExecution(mission_id=m.id, index=1, kind="undock", state="succeeded", started_t_s=5.0,
                             ended_t_s=10.0),
            EventRecord(mission_id=m.id, t_s=1.0, kind="intervention_requested", data={"reason": "r"}),
            EventRecord(mission_id=m.id, t_s=2.0, kind="intervention_begin", data={"operator": "ana"}),
            EventRecord(mission_id=m.id, t_s=10.0, kind="mission_completed", data={}),
        ])  # fmt: skip
        return m.id


def test_a_moment_is_the_last_frame_at_or_before_it_and_a_silent_module_keeps_its_last_report(
    db_session_factory, stored
):
    with db_session_factory() as session:
        replay = load_replay(session, stored)
    assert replay.t_s.tolist() == [0.0, 2.0, 4.0, 6.0, 10.0] and replay.modules == ("rover1", "payload")
    assert [replay.index_at(t) for t in (-1.0, 0.0, 3.9, 4.0, 9.99, 99.0)] == [0, 0, 1, 2, 3, 4]
    at = replay.frame_at(4.5)
    assert at.t_s == 4.0
    assert at.module("payload").position_m == (4.0, 0.0, 0.0)
    assert at.module("rover1").position_m == (12.0, 0.0, 0.0)  # silent at 4 s: where it last said it was
    assert at.module("payload").locks == (True, True, False, True)
    later = replay.frame_at(6.0)
    assert later.module("rover1").mode == "flying" and later.module("rover1").link == "lost"
    assert replay.paths_until(4.0)["payload"][:, 0].tolist() == [0.0, 2.0, 4.0]
    assert [replay.command_at(t) for t in (0.0, 4.9, 5.0, 10.0)] == [0, 0, 1, 1]
    # AR(t) = 1 - (held or taken over so far) / t, the hold (1-2 s) and the take-over (2-4 s) as one span
    assert replay.held == [(1.0, 4.0)]
    assert replay.autonomy_ratio().tolist() == pytest.approx([1.0, 0.5, 0.25, 0.5, 0.7])
    with db_session_factory() as session:  # at the end, the mission's own AR
        assert compute_mission_metrics(session, stored)["autonomy_ratio"] == pytest.approx(0.7)
    body = replay.to_dict()
    assert body["modules"]["payload"]["locks"] == [11] * 5 and body["team_energy_wh"] == [0.0, 4.0, 6.0, 12.0, 20.0]
    assert body["events"][-1]["kind"] == "mission_completed" and body["held"] == [[1.0, 4.0]]


def test_a_mission_in_progress_or_without_telemetry_has_no_replay(db_session_factory, add_mission):
    with db_session_factory() as session, session.begin():
        running, silent = add_mission(session, state="running").id, add_mission(session).id
    with db_session_factory() as session:
        with pytest.raises(Conflict, match="running: a replay is of a mission that has ended"):
            load_replay(session, running)
        with pytest.raises(Conflict, match="recorded no telemetry"):
            load_replay(session, silent)


@pytest.mark.slow
def test_a_finished_missions_replay_through_the_api_and_the_3d_view(api):
    client, ctx = api
    mission = create(client, seed_plan(ctx))
    assert client.get(f"/api/v1/missions/{mission['id']}/replay").status_code in (200, 409)  # 409 while it runs
    done = wait_for(client, mission["id"], {"completed"}, timeout_s=120)
    body = client.get(f"/api/v1/missions/{mission['id']}/replay")
    assert body.status_code == 200
    replay = body.json()
    t = np.array(replay["t_s"])
    assert np.all(np.diff(t) > 0)  # frames in mission order, one per stored instant
    payload = replay["modules"]["payload"]
    assert len(payload["x_m"]) == len(t) and replay["modes"][payload["mode"][0]] == "assembled"
    final = next(m for m in done["modules"] if m["module"] == "payload")
    assert [payload["x_m"][-1], payload["y_m"][-1]] == pytest.approx(final["position_m"][:2], abs=1e-3)
    assert np.all(np.diff(replay["team_energy_wh"]) >= -1e-9) and replay["autonomy_ratio"][-1] == 1.0
    assert [s["kind"] for s in replay["segments"]][:2] == ["drive_assembled", "undock"]
    assert replay["events"][-1]["kind"] == "mission_completed"
    assert client.get("/api/v1/missions/999/replay").status_code == 404

    # the 3-D view at a moment mid-flight, then back at the start: modules where they were, trails up to then
    scene = ctx.extras["viewer"].scene
    flight = next(s for s in replay["segments"] if s["kind"] == "fly_formation")
    moment = 0.5 * (flight["started_t_s"] + flight["ended_t_s"])
    shown = client.put("/api/v1/viewer/replay", json={"mission_id": mission["id"], "t_s": moment})
    assert shown.status_code == 200, shown.text
    assert shown.json()["mission_id"] == mission["id"] and shown.json()["follow_missions"] is False
    k = int(np.searchsorted(t, moment, side="right")) - 1
    assert shown.json()["replay_t_s"] == pytest.approx(t[k])
    where = scene.frame.to_map(scene.modules["payload"].frame.position)
    assert where == pytest.approx([payload["x_m"][k], payload["y_m"][k], payload["z_m"][k]], abs=1e-3)
    assert payload["z_m"][k] > payload["z_m"][0] + 0.5  # in the air then
    long_trail = len(scene.nodes["/trails/payload/0"].points)
    client.put("/api/v1/viewer/replay", json={"mission_id": mission["id"], "t_s": 0.0})
    where = scene.frame.to_map(scene.modules["payload"].frame.position)
    assert where[:2] == pytest.approx([payload["x_m"][0], payload["y_m"][0]], abs=1e-3)
    assert "/trails/payload/0" not in scene.nodes or len(scene.nodes["/trails/payload/0"].points) < long_trail
    assert client.put("/api/v1/viewer/replay", json={"mission_id": 999, "t_s": 1.0}).status_code == 404
    assert client.put("/api/v1/viewer/replay", json={"mission_id": mission["id"], "t_s": -1}).status_code == 422


@pytest.mark.slow
def test_a_replay_shows_the_replan_in_effect_at_its_moment(api):
    client, ctx = api
    mission = create(client, seed_plan(ctx), faults=[{"kind": "docking_miss", "module": "rover4", "attempts": 3}])
    assert wait_for(client, mission["id"], {"completed", "paused", "failed"}, timeout_s=120)["state"] == "completed"
    replay = client.get(f"/api/v1/missions/{mission['id']}/replay").json()
    (replan,) = replay["replans"]
    assert replan["reason"] == "docking_failed" and replay["t_s"][0] < replan["t_s"] < replay["t_s"][-1]
    scene = ctx.extras["viewer"].scene

    def at(t: float) -> set[str]:
        shown = client.put("/api/v1/viewer/replay", json={"mission_id": mission["id"], "t_s": t})
        assert shown.status_code == 200, shown.text
        return set(scene.nodes)

    assert "/plan/replan/label" in at(replan["t_s"] + 1.0)  # after it: the re-planned route, drawn green
    assert not any(n.startswith("/plan/replan") for n in at(replan["t_s"] - 1.0))  # before it: the plan alone
    assert "/plan/replan/label" in at(replay["t_s"][-1])
