"""A bad radio link, played by `harp link-relay` between the MAVLink vehicles and the fleet adapter.

The link's profile is pure and tested exactly; then the simulated team, as `harp sim-vehicles` in a process
of its own (as real vehicles are: a busy test process cannot starve them), flies a whole mission through the
API across a relay that loses a fifth of the datagrams each way, delays them 200 +- 50 ms, duplicates and
reorders some; and through a 10 s outage, which holds the team and asks for an operator until the link is
back and the operator hands back."""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import select

from fleet.mavlink import adapter_connections
from fleet.mavlink.link_relay import LinkProfile
from fleet.sim.team import start_pose_for_route
from storage.models import EventRecord, SegmentExecution
from tests.mavlink_fixtures import free_udp_base
from tests.mission_fixtures import FIELD_ROUTE, seed_plan, wait_for
from tests.server_process import ROOT

# Beside the browser walks, never at the same time: a server, its own PostgreSQL (or link relay and vehicles)
# and a mission take a core or more, and the walks' pages read a starved server as lost.
pytestmark = pytest.mark.xdist_group("browser")
SPEED = 3.0
"""Simulated seconds per wall second: the link's delays are wall time, so they are 0.6 s of the team's time."""


def test_a_profile_loses_delays_duplicates_and_reorders_as_it_says():
    rng = random.Random(1)
    assert LinkProfile().fate(rng, 0.0) == [0.0]
    assert LinkProfile(loss=1.0).fate(rng, 0.0) == []
    assert LinkProfile(delay_s=0.2).fate(rng, 5.0) == [0.2]
    assert LinkProfile(delay_s=0.2, duplicate=1.0).fate(rng, 5.0) == [0.2, pytest.approx(0.201)]
    assert LinkProfile(delay_s=0.2, reorder=1.0).fate(rng, 5.0) == [0.0]  # overtakes what is in flight
    outage = LinkProfile(outages=((10.0, 5.0),))
    assert [bool(outage.fate(rng, t)) for t in (9.99, 10.0, 14.99, 15.0)] == [True, False, False, True]
    jittery = LinkProfile(delay_s=0.2, jitter_s=0.05)
    delays = [jittery.fate(rng, 0.0)[0] for _ in range(2000)]
    assert 0.15 <= min(delays) < 0.16 and 0.24 < max(delays) <= 0.25
    lossy = LinkProfile(loss=0.2)
    lost = sum(not lossy.fate(random.Random(k), 0.0) for k in range(4000))
    assert 700 < lost < 900  # 800 expected; 4.5 standard deviations either way


@pytest.mark.parametrize(
    "field", [{"loss": 1.5}, {"delay_s": -1.0}, {"delay_s": 0.1, "jitter_s": 0.2}, {"outages": ((5.0, 0.0),)}]
)
def test_a_profile_that_cannot_be_is_refused(field):
    with pytest.raises(ValueError):
        LinkProfile(**field)


def harp_process(*args: str, log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with log.open("ab") as out:
        return subprocess.Popen([sys.executable, "-m", "backend.cli", *args], env=env, stdout=out, stderr=out)


@contextlib.contextmanager
def bad_link(tmp_path: Path, *relay_args: str) -> Iterator[tuple[int, Path]]:
    """`harp sim-vehicles` and `harp link-relay` running: the adapter's base port and the relay's log."""
    vehicles_base, adapter_base = free_udp_base(), free_udp_base()
    pose = start_pose_for_route(FIELD_ROUTE)
    start = f"{pose.x},{pose.y},{pose.z},{pose.heading_deg}"
    relay_log = tmp_path / "relay.log"
    relay = harp_process(
        "link-relay", "--listen-base", str(vehicles_base), "--forward-base", str(adapter_base), "--seed", "7",
        *relay_args, log=relay_log,
    )  # fmt: skip
    vehicles = harp_process(
        "sim-vehicles", "--scene", "field-course", "--seed", "0", "--start", start, "--base-port", str(vehicles_base),
        "--speed", str(SPEED), "--heartbeat-hz", "5", "--telemetry-hz", "20", log=tmp_path / "vehicles.log",
    )  # fmt: skip
    try:
        yield adapter_base, relay_log
    finally:
        for process in (vehicles, relay):
            process.send_signal(signal.SIGINT)
        for process in (vehicles, relay):
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()


def mission_on(client, plan_id: int, adapter_base: int, **more: object) -> int:
    options = {
        "connections": adapter_connections(base_port=adapter_base),
        "time_scale": SPEED,
        "link_timeout_s": 3.0,
        "connect_timeout_s": 20.0,
        # PX4's offboard-loss timeout is 1 s of its time; at 3x that is a third of a wall second, which a
        # busy test machine can leave without a setpoint: 1 s of wall time, as on real vehicles
        "parameters": {"COM_OBL_RC_ACT": 5, "COM_OF_LOSS_T": SPEED},
        **more,
    }
    body = {"plan_id": plan_id, "fleet": "mavlink", "fleet_options": options, "start": True}
    created = client.post("/api/v1/missions", json=body)
    assert created.status_code == 201, created.text
    return int(created.json()["id"])


def relay_report(log: Path) -> dict:
    lines = [line for line in log.read_text().splitlines() if line.startswith("{")]
    assert lines, log.read_text()[-2000:]
    return json.loads(lines[-1])


def why_not(ctx, mission_id: int, body: dict) -> str:
    with ctx.sessions() as session:
        failed = list(session.scalars(select(SegmentExecution.failure).where(SegmentExecution.state == "failed")))
    return f"mission {mission_id} {body['state']}: {body.get('failure')}; failed segments: {failed}"


@pytest.mark.slow
@pytest.mark.parametrize("empty_database_url", ["sqlite"], indirect=True)  # the link, not the database
def test_a_mission_completes_through_a_lossy_late_duplicating_reordering_link(api, tmp_path):
    client, ctx = api
    plan_id = seed_plan(ctx)
    profile = ("--loss", "0.2", "--delay-ms", "200", "--jitter-ms", "50", "--duplicate", "0.01", "--reorder", "0.01")
    with bad_link(tmp_path, *profile) as (adapter_base, relay_log):
        # A command and its acknowledgement both pass with p = 0.64 here: the default 3 retries leave one
        # command in 60 unanswered (a mission then holds and asks an operator); a bad link's setting is more.
        mission_id = mission_on(client, plan_id, adapter_base, command_retries=9)
        body = wait_for(client, mission_id, {"completed", "failed", "paused", "aborted"}, timeout_s=240)
        assert body["state"] == "completed", why_not(ctx, mission_id, body)
        stats = client.get(f"/api/v1/missions/{mission_id}").json()
    report = relay_report(relay_log)
    assert report["up_received"] > 1000 and report["down_received"] > 1000
    assert 0.17 < report["up_lost"] / report["up_received"] < 0.23  # the link it was given
    assert stats["state"] == "completed"
    with ctx.sessions() as session:
        kinds = list(session.scalars(select(SegmentExecution.kind).where(SegmentExecution.state == "succeeded")))
    assert kinds == ["drive_assembled", "undock", "fly_formation", "dock", "drive_assembled"]


@pytest.mark.slow
@pytest.mark.parametrize("empty_database_url", ["sqlite"], indirect=True)
def test_a_ten_second_outage_holds_the_team_asks_an_operator_and_the_mission_goes_on_after(api, tmp_path):
    client, ctx = api
    plan_id = seed_plan(ctx)
    with bad_link(tmp_path, "--outage", "25:10") as (adapter_base, relay_log):
        started = time.monotonic()
        mission_id = mission_on(client, plan_id, adapter_base)
        body = wait_for(client, mission_id, {"paused", "completed", "failed", "aborted"}, timeout_s=120)
        assert body["state"] == "paused" and body["awaiting_operator"], why_not(ctx, mission_id, body)
        time.sleep(max(0.0, started + 36 - time.monotonic()))  # the relay's outage is over
        linked = lambda: all(m["link"] == "ok" for m in client.get(f"/api/v1/missions/{mission_id}").json()["modules"])  # noqa: E731
        deadline = time.monotonic() + 60
        while not linked() and time.monotonic() < deadline:  # an operator hands back once every link is back
            time.sleep(0.2)
        time.sleep(1.0)
        handed = client.post(f"/api/v1/missions/{mission_id}/interventions", json={"action": "begin", "reason": "link"})
        assert handed.status_code == 200, handed.text
        back = client.post(f"/api/v1/missions/{mission_id}/interventions", json={"action": "end"})
        assert back.status_code == 200, back.text
        body = wait_for(client, mission_id, {"completed", "failed", "paused", "aborted"}, timeout_s=240)
        assert body["state"] == "completed", why_not(ctx, mission_id, body)
    report = relay_report(relay_log)
    assert report["up_outage"] > 0 and report["down_outage"] > 0
    with ctx.sessions() as session:
        events = list(session.scalars(select(EventRecord).where(EventRecord.mission_id == mission_id)))
    requested = [e for e in events if e.kind == "intervention_requested"]
    assert len(requested) == 1 and "link" in json.dumps(requested[0].data).lower()
    assert any(e.kind == "fault_raised" and e.module is not None for e in events)  # the event names the vehicle
