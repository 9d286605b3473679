"""The fault matrix on the simulated team, through the executor: every injected fault ends in a defined safe
state (the team holds and the mission waits for an operator), with its events recorded, and an operator can
hand back (the segment is tried again) or abort."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from storage.models import EventRecord, Intervention
from tests.mission_fixtures import create, seed_plan, wait_for

# one rover stands for the four (their watchdogs and holds are the same code, by index) and the payload for itself
FAULTS = (
    [{"kind": "link_loss", "module": m, "during": "fly_formation", "after_s": 1.0} for m in ("rover2", "payload")]
    + [{"kind": "unresponsive", "module": m, "during": "fly_formation", "after_s": 1.0} for m in ("rover3", "payload")]
    + [
        {"kind": "low_battery", "module": m, "during": "drive_assembled", "after_s": 1.0, "soc": 0.05}
        for m in ("rover1", "payload")
    ]
    + [{"kind": "docking_miss", "module": "payload", "attempts": None}]
    + [{"kind": "lock_failure", "module": "rover4", "attempts": None}]
)


@pytest.mark.parametrize("fault", FAULTS, ids=[f"{f['kind']}-{f['module']}" for f in FAULTS])
def test_each_fault_ends_safe_and_recorded(api, fault):
    client, ctx = api
    mission = create(client, seed_plan(ctx), faults=[fault])
    mid = mission["id"]
    body = wait_for(client, mid, {"paused", "failed", "completed", "aborted"})
    assert body["state"] == "paused" and body["awaiting_operator"], body  # the team holds; a person decides
    with ctx.sessions() as session:
        events = session.scalars(select(EventRecord).where(EventRecord.mission_id == mid)).all()
    requested = [e for e in events if e.kind == "intervention_requested"]
    assert len(requested) == 1 and "failure" in requested[0].data  # one request, recorded once
    assert any(e.kind in ("fault_raised", "segment_failed") for e in events)
    # The operator takes over, then gives up on this mission: it ends aborted, the intervention closed.
    client.post(f"/api/v1/missions/{mid}/interventions", json={"action": "begin", "reason": "inspect the fault"})
    client.post(f"/api/v1/missions/{mid}/abort")
    body = wait_for(client, mid, {"aborted"})
    with ctx.sessions() as session:
        (intervention,) = session.scalars(select(Intervention).where(Intervention.mission_id == mid)).all()
    assert intervention.requested_by_system and intervention.ended_t_s is not None
    assert body["autonomy_ratio"] < 1.0
    metrics = client.get(f"/api/v1/missions/{mid}/metrics").json()["metrics"]
    assert metrics["interventions_requested"] == 1 and metrics["interventions_requested_by_system"] == 1


@pytest.mark.parametrize("kind", ["docking_miss", "lock_failure"])
def test_a_site_that_fails_docking_is_left_and_the_mission_completes_through_another(api, kind):
    """Docking fails at the first site after its retries: the executor leaves that site out, re-plans
    through the next best one (recorded), and the team completes without anyone asked."""
    client, ctx = api
    mission = create(client, seed_plan(ctx), faults=[{"kind": kind, "module": "rover4", "attempts": 3}])
    mid = mission["id"]
    body = wait_for(client, mid, {"paused", "failed", "completed", "aborted"})
    assert body["state"] == "completed", body
    with ctx.sessions() as session:
        events = session.scalars(select(EventRecord).where(EventRecord.mission_id == mid)).all()
    kinds = [e.kind for e in events]
    assert "intervention_requested" not in kinds  # the re-plan answered it
    (replan,) = [e.data for e in events if e.kind == "replanned"]
    assert replan["reason"] == "docking_failed" and replan["failure"]["code"] == kind
    assert replan["new_remaining_team_wh"] > 0 and replan["old_remaining_team_wh"] > 0
    attempts = [a["success"] for a in (e.data for e in events if e.kind == "docking_attempt")]
    # the first site's three attempts fail (the fault); the next site docks, at once or after a retry of its own
    # (the simulated touchdown scatters, and at 1000x the moment each command starts depends on the machine)
    assert attempts[:3] == [False] * 3 and attempts[-1] is True and attempts[3:-1] == [False] * (len(attempts) - 4)
    docks = [e.data for e in events if e.kind == "segment_completed" and e.data.get("command") == "dock"]
    assert docks, [e.data for e in events if e.kind == "segment_completed"]
    metrics = client.get(f"/api/v1/missions/{mid}/metrics").json()["metrics"]
    assert metrics["replans"] == 1 and metrics["held_for_operator_s"] == 0 and metrics["autonomy_ratio"] == 1.0


def test_after_a_hand_back_mid_flight_the_route_goes_on_from_where_the_team_hovers(api):
    client, ctx = api
    fault = {"kind": "link_loss", "module": "rover2", "during": "fly_formation", "after_s": 1.0, "duration_s": 2.0}
    mission = create(client, seed_plan(ctx), faults=[fault])
    mid = mission["id"]
    assert wait_for(client, mid, {"paused", "failed", "completed"})["state"] == "paused"
    client.post(f"/api/v1/missions/{mid}/interventions", json={"action": "begin", "reason": "link back: check it"})
    client.post(f"/api/v1/missions/{mid}/interventions", json={"action": "end"})
    body = wait_for(client, mid, {"failed", "completed"}, timeout_s=60.0)
    with ctx.sessions() as session:
        events = session.scalars(select(EventRecord).where(EventRecord.mission_id == mid)).all()
    assert body["state"] == "completed", [
        (e.t_s, e.kind, e.data.get("reason") or e.data.get("command")) for e in events
    ]
    (replan,) = [e.data for e in events if e.kind == "replanned"]
    assert replan["reason"] == "operator_hand_back" and replan["from_state"]["mode"] == "air"
    modes = [s["mode"] for s in replan["route"]["segments"]]
    assert modes[0] == "air" and modes[-1] == "ground"  # on in the air from where it hovers, then docks
    assert replan["route"]["start"] == pytest.approx(
        [replan["from_state"]["x_m"], replan["from_state"]["y_m"]], abs=1e-3
    )
    metrics = client.get(f"/api/v1/missions/{mid}/metrics").json()["metrics"]
    assert metrics["replans"] == 1
    assert all(row["planned_team_wh"] is not None for row in metrics["energy_by_phase"]["by_segment"])


def test_energy_ahead_of_plan_with_a_module_short_of_its_reserve_asks_an_operator(api):
    """The seed route prices its undock at 0 Wh, so energy runs far ahead of it; with the payload's pack at
    27 % (reserve 25 %) the rest of the route would take it below its reserve: the team holds and asks."""
    client, ctx = api
    mission = create(
        client, seed_plan(ctx), faults=[{"kind": "low_battery", "module": "payload", "after_s": 0.0, "soc": 0.27}]
    )
    mid = mission["id"]
    body = wait_for(client, mid, {"paused", "failed", "completed"})
    assert body["state"] == "paused" and body["awaiting_operator"], body
    with ctx.sessions() as session:
        events = session.scalars(select(EventRecord).where(EventRecord.mission_id == mid)).all()
    (asked,) = [e.data for e in events if e.kind == "intervention_requested"]
    assert asked["reason"] == "battery_reserve" and asked["overrun"] > 1.25
    assert [m["module"] for m in asked["modules"]] == ["payload"] and "payload needs" in asked["message"]
    assert not any(e.kind == "segment_failed" for e in events)  # asked before the pack ran into its reserve
    client.post(f"/api/v1/missions/{mid}/abort")
    assert wait_for(client, mid, {"aborted"})["state"] == "aborted"
