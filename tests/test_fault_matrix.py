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
