"""A resumed mission goes on with the charge its batteries had when it was interrupted, not full ones, and with
its clock where the first part's stopped (its records continue theirs); and it asks an operator before it flies
on when a module cannot cover the rest of the route above its reserve.

The interruption is played in the database, as a server that died mid-mission leaves it (the process-level
kill and restart is ``test_server_restart.py``): the mission interrupted after its undock, with each module's
charge in its last telemetry."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select, update

from fleet.geometry import MODULES
from fleet.sim.team import SimTeam
from storage.models import EventRecord, MissionRecord, SegmentExecution, TelemetrySample
from tests.mission_fixtures import create, field_map_with_scan, post_survey, seed_plan, wait_for


def _interrupted(client, ctx, soc: dict[str, float], mid: int | None = None, completed: int = 1) -> tuple[int, int]:
    """A mission (by default a new one on the seed plan) interrupted after command ``completed`` (1: its drive
    and undock), its last frame at ``soc``; returns its id and the last telemetry row id written for it here."""
    mid = mid if mid is not None else create(client, seed_plan(ctx), start=False)["id"]
    with ctx.sessions() as session, session.begin():
        interrupt = {"state": "interrupted", "last_completed_segment": completed}
        session.execute(update(MissionRecord).where(MissionRecord.id == mid).values(**interrupt))
        for t_s in (1.0, 2.0):
            for module in MODULES:
                session.add(
                    TelemetrySample(
                        mission_id=mid, t_s=t_s, module=module, x_m=3.0, y_m=1.5, z_m=0.0, yaw_deg=0.0,
                        mode="landed", battery_fraction=1.0 if t_s == 1.0 else soc.get(module, 0.9),
                        energy_used_wh=0.0,
                    )
                )  # fmt: skip
    with ctx.sessions() as session:
        last = session.scalar(select(func.max(TelemetrySample.id)).where(TelemetrySample.mission_id == mid))
    return mid, int(last)


def _events(ctx, mid):
    with ctx.sessions() as session:
        return session.scalars(select(EventRecord).where(EventRecord.mission_id == mid).order_by(EventRecord.id)).all()


def test_a_resumed_mission_flies_on_with_the_charge_it_had(api):
    client, ctx = api
    mid, last_row = _interrupted(client, ctx, {"payload": 0.6, "rover3": 0.7})
    assert client.post(f"/api/v1/missions/{mid}/start").status_code == 200
    body = wait_for(client, mid, {"completed", "failed", "paused"})
    assert body["state"] == "completed", body
    (resumed,) = [e for e in _events(ctx, mid) if e.kind == "mission_resumed"]
    assert resumed.data["from_segment"] == 2 and resumed.data["battery_soc"]["payload"] == 0.6
    assert resumed.t_s == 2.0  # the last stored frame's time: the clock goes on from there
    with ctx.sessions() as session:
        after = (TelemetrySample.mission_id == mid) & (TelemetrySample.id > last_row)
        rows = session.execute(
            select(TelemetrySample.module, func.max(TelemetrySample.battery_fraction))
            .where(after)
            .group_by(TelemetrySample.module)
        ).all()
        first_t = session.scalar(select(func.min(TelemetrySample.t_s)).where(after))
        mission = session.get(MissionRecord, mid)
        segments = session.scalars(select(SegmentExecution).where(SegmentExecution.mission_id == mid)).all()
    assert first_t >= 2.0 and mission.mission_time_s > 2.0  # the records continue the first part's
    assert min(s.index for s in segments) == 2 and min(s.started_t_s for s in segments) >= 2.0
    charge = dict(rows)
    assert 0.55 < charge["payload"] <= 0.6 and 0.65 < charge["rover3"] <= 0.7  # drained on from there
    assert 0.85 < charge["rover1"] <= 0.9 and charge["scout"] <= 0.9
    assert not any(e.kind == "intervention_requested" for e in _events(ctx, mid))


def test_a_resumed_mission_short_of_a_reserve_asks_before_it_flies_on(api):
    """The payload resumes at 25.2 % (reserve 25 %): 0.23 Wh above it, where the flight, dock and last drive
    price its share at 0.7 Wh. The team holds before the flight and asks; the operator aborts."""
    client, ctx = api
    mid, _ = _interrupted(client, ctx, {"payload": 0.252})
    assert client.post(f"/api/v1/missions/{mid}/start").status_code == 200
    body = wait_for(client, mid, {"paused", "failed", "completed"})
    assert body["state"] == "paused" and body["awaiting_operator"], body
    events = _events(ctx, mid)
    (asked,) = [e.data for e in events if e.kind == "intervention_requested"]
    assert asked["reason"] == "battery_reserve" and asked["overrun"] == 1.0
    assert asked["message"].startswith("resumed: payload needs") and "above its reserve" in asked["message"]
    assert [m["module"] for m in asked["modules"]] == ["payload"]
    with ctx.sessions() as session:  # asked before anything flew
        assert session.scalars(select(SegmentExecution).where(SegmentExecution.mission_id == mid)).all() == []
    client.post(f"/api/v1/missions/{mid}/abort")
    assert wait_for(client, mid, {"aborted"})["state"] == "aborted"


def test_a_resumed_survey_whose_scout_cannot_fly_it_again_asks_first(api):
    """A survey is flown again from its start; the scout resumes at 26 %: 1.2 Wh above its reserve, where the
    survey is priced at about 2 Wh."""
    client, ctx = api
    created = post_survey(client, field_map_with_scan(ctx), start=False)
    assert created.status_code == 201, created.text
    mid, _ = _interrupted(client, ctx, {"scout": 0.26}, mid=created.json()["id"], completed=-1)
    assert client.post(f"/api/v1/missions/{mid}/start").status_code == 200
    body = wait_for(client, mid, {"paused", "failed", "completed"})
    assert body["state"] == "paused" and body["awaiting_operator"], body
    events = _events(ctx, mid)
    (asked,) = [e.data for e in events if e.kind == "intervention_requested"]
    assert asked["message"].startswith("resumed: scout needs") and "for the rest of the survey" in asked["message"]
    assert asked["modules"][0]["energy_wh"] == pytest.approx(created.json()["survey"]["energy_wh"], abs=0.01)
    (resumed,) = [e.data for e in events if e.kind == "mission_resumed"]  # not a second start
    assert resumed["battery_soc"]["scout"] == 0.26 and not any(e.kind == "mission_started" for e in events)
    client.post(f"/api/v1/missions/{mid}/abort")
    assert wait_for(client, mid, {"aborted"})["state"] == "aborted"


def test_the_simulated_team_starts_with_the_charge_it_is_given():
    team = SimTeam(seed=1, battery_soc={"rover2": 0.4, "scout": 0.55})
    soc = {m.module: m.battery_soc for m in team.telemetry().modules}
    assert soc == {"scout": 0.55, "rover1": 1.0, "rover2": 0.4, "rover3": 1.0, "rover4": 1.0, "payload": 1.0}


def test_a_charge_for_no_module_or_out_of_range_is_refused():
    with pytest.raises(ValueError, match="unknown module 'rover9'"):
        SimTeam(battery_soc={"rover9": 0.5})
    with pytest.raises(ValueError, match=r"payload's state of charge must be in \[0, 1\]"):
        SimTeam(battery_soc={"payload": 1.5})


def test_the_simulated_clock_starts_where_it_is_told_and_faults_count_from_there():
    from fleet.sim.faults import Fault

    team = SimTeam(seed=1, start_t_s=100.0, faults=[Fault("low_battery", "payload", after_s=1.0, soc=0.3)])
    assert team.t == 100.0 and team.telemetry().t_s == 100.0
    while team.t < 100.5:
        team.step()
    payload = next(m for m in team.telemetry().modules if m.module == "payload")
    assert payload.battery_soc > 0.99 and payload.link == "ok"  # no watchdog counted from 0
    while team.t < 101.5:
        team.step()
    team.step()
    payload = next(m for m in team.telemetry().modules if m.module == "payload")
    assert payload.battery_soc == pytest.approx(0.3, abs=1e-3)
    with pytest.raises(ValueError, match="start_t_s"):
        SimTeam(start_t_s=-1.0)


def test_the_mavlink_adapters_clock_goes_on_from_the_resumed_time():
    from fleet.mavlink import MavlinkFleetAdapter
    from planner.geo import GeoOrigin

    scout = {"connections": {"scout": "udpin:127.0.0.1:14999"}, "team": False, "geo_origin": GeoOrigin(47.0, 8.0)}
    fresh, resumed = MavlinkFleetAdapter(**scout), MavlinkFleetAdapter(**scout, start_t_s=50.0)
    assert resumed.t_s >= 50.0 > fresh.t_s
    with pytest.raises(ValueError, match="start_t_s must be a finite number of seconds >= 0"):
        MavlinkFleetAdapter(**scout, start_t_s=-1.0)
