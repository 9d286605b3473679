"""A mission through the API on the MAVLink fleet: the executor drives the simulated vehicles over loopback UDP."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from fleet.mavlink import adapter_connections
from fleet.sim.team import SimTeam, start_pose_for_route
from planner.synthetic import field_course, scene_map
from storage.models import SegmentExecution, TelemetrySample
from tests.mavlink_fixtures import SPEED, mavlink_threads, sim_vehicles
from tests.mission_fixtures import FIELD_ROUTE, seed_plan, wait_for


@pytest.mark.slow
@pytest.mark.parametrize("empty_database_url", ["sqlite"], indirect=True)  # the MAVLink path, not the database
def test_field_mission_through_the_mavlink_adapter(api):
    client, ctx = api
    plan_id = seed_plan(ctx)
    # Compile the simulation's kernels now: on a fresh checkout that takes seconds, and a vehicle thread busy
    # compiling would miss its heartbeats and be (rightly) reported as a lost link.
    SimTeam(seed=0).advance(0.5)
    with sim_vehicles(start=start_pose_for_route(FIELD_ROUTE), terrain=scene_map(field_course())) as (_, base):
        options = {
            "connections": adapter_connections(base_port=base),
            "time_scale": SPEED,
            "link_timeout_s": 3.0,
            "connect_timeout_s": 5.0,
        }
        created = client.post(
            "/api/v1/missions", json={"plan_id": plan_id, "fleet": "mavlink", "fleet_options": options, "start": True}
        )
        assert created.status_code == 201, created.text
        body = wait_for(client, created.json()["id"], {"completed", "failed", "paused", "aborted"}, timeout_s=120)
        if body["state"] != "completed":  # say why: the segment that failed and what the team asked for
            with ctx.sessions() as session:
                failed = session.scalars(select(SegmentExecution.failure).where(SegmentExecution.state == "failed"))
                raise AssertionError(f"mission {body['state']}: {body.get('failure')}; failed segments: {list(failed)}")
    with ctx.sessions() as session:
        kinds = session.scalars(select(SegmentExecution.kind).where(SegmentExecution.state == "succeeded")).all()
        samples = session.scalars(select(TelemetrySample).where(TelemetrySample.module == "payload")).all()
    assert len(samples) > 50 and all(s.lat_deg is not None for s in samples)  # from GLOBAL_POSITION_INT
    assert kinds == ["drive_assembled", "undock", "fly_formation", "dock", "drive_assembled"]
    assert mavlink_threads() == []
