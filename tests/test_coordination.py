"""Mission leases and forwarded commands between server processes, checked inside one process by playing the
other process's part in the database (SQLite and PostgreSQL). The two-process run is test_multi_worker.py."""

from __future__ import annotations

import asyncio
import os
import socket
import threading
import time
from datetime import timedelta

import pytest
from sqlalchemy import select, update

from backend.coordination import HEARTBEAT_S, Coordinator, owner_is_gone
from backend.errors import Conflict
from backend.missions.manager import MissionManager
from storage.models import EventRecord, Intervention, MissionCommand, MissionMetrics, MissionRecord, utcnow
from tests.mission_fixtures import create, seed_plan, wait_for

ELSEWHERE = "another-host:4242:0badc0de"
"""An owner on another host: only its lease tells whether it lives."""


def owned_elsewhere(ctx, mission_id: int, seen_s_ago: float, owner: str = ELSEWHERE) -> None:
    """Play a paused mission's owner in another process, last heard of ``seen_s_ago`` seconds ago."""
    with ctx.sessions() as session, session.begin():
        session.execute(
            update(MissionRecord)
            .where(MissionRecord.id == mission_id)
            .values(state="paused", owner=owner, owner_seen_at=utcnow() - timedelta(seconds=seen_s_ago))
        )


def with_open_intervention(ctx, mission_id: int) -> None:
    with ctx.sessions() as session, session.begin():
        session.add(Intervention(mission_id=mission_id, started_t_s=3.0, reason="r", operator="ana"))
        session.add(EventRecord(mission_id=mission_id, t_s=7.5, kind="paused_by_operator", data={}))


def probe(ctx, lease_s: float) -> Coordinator:
    """A coordinator on the app's database without a background loop: its steps run when the test says."""
    manager = MissionManager(ctx.sessions, telemetry_rate_hz=5.0, docking_retries=0)
    return Coordinator(manager, lease_s=lease_s, command_timeout_s=1.0)


def test_a_fresh_lease_is_respected_and_a_stale_one_is_taken(api_factory):
    client, ctx = api_factory(owner_lease_s=600)  # the app's own reaper stays out of the way
    mid = create(client, seed_plan(ctx), start=False)["id"]
    with_open_intervention(ctx, mid)
    other = probe(ctx, lease_s=5)
    owned_elsewhere(ctx, mid, seen_s_ago=1.0)
    assert other.reap() == []
    assert client.get(f"/api/v1/missions/{mid}").json()["state"] == "paused"

    owned_elsewhere(ctx, mid, seen_s_ago=6.0)
    with pytest.raises(Conflict, match="stopped answering"):
        asyncio.run(other.command(mid, "resume", {}))
    assert other.reap() == [mid]
    assert other.reap() == []  # once
    body = client.get(f"/api/v1/missions/{mid}").json()
    assert body["state"] == "interrupted" and body["open_intervention"] is None
    with ctx.sessions() as session:
        assert session.get(MissionRecord, mid).owner is None
        newest_first = select(EventRecord).where(EventRecord.mission_id == mid).order_by(EventRecord.id.desc())
        last = session.scalars(newest_first).first()
        assert last.kind == "mission_interrupted" and last.t_s == 7.5 and last.data["owner"] == ELSEWHERE
        (iv,) = session.scalars(select(Intervention).where(Intervention.mission_id == mid))
        assert iv.ended_t_s == 7.5  # closed at the last thing the mission recorded


def test_an_owner_of_this_host_that_is_gone_is_taken_at_once(api_factory):
    client, ctx = api_factory(owner_lease_s=600)
    mid = create(client, seed_plan(ctx), start=False)["id"]
    gone = f"{socket.gethostname()}:{2**22 + 12345}:deadbeef"  # above Linux's default pid_max: no such process
    alive = f"{socket.gethostname()}:{os.getppid()}:cafef00d"
    assert owner_is_gone(gone) and not owner_is_gone(alive) and not owner_is_gone(ctx.coordinator.owner)
    assert owner_is_gone(f"{socket.gethostname()}:{os.getpid()}:00000000")  # an earlier app of this process
    owned_elsewhere(ctx, mid, seen_s_ago=0.0, owner=alive)
    time.sleep(2.5 * HEARTBEAT_S)
    assert client.get(f"/api/v1/missions/{mid}").json()["state"] == "paused"
    owned_elsewhere(ctx, mid, seen_s_ago=0.0, owner=gone)
    wait_for(client, mid, ("interrupted",), timeout_s=5 * HEARTBEAT_S)  # not after the 600-s lease
    with ctx.sessions() as session:
        kinds = list(session.scalars(select(EventRecord.kind).where(EventRecord.mission_id == mid)))
        assert kinds.count("mission_interrupted") == 1


def test_a_command_nobody_takes_times_out_and_is_never_run_later(api_factory):
    client, ctx = api_factory(command_timeout_s=0.3)
    mid = create(client, seed_plan(ctx), start=False)["id"]
    owned_elsewhere(ctx, mid, seen_s_ago=0.0)  # alive, by its lease, but never answering
    response = client.post(f"/api/v1/missions/{mid}/abort")
    assert response.status_code == 503
    assert "did not take the command" in response.json()["error"] and "nothing was done" in response.json()["error"]
    with ctx.sessions() as session:
        (command,) = session.scalars(select(MissionCommand).where(MissionCommand.mission_id == mid))
        assert (command.action, command.state) == ("abort", "expired")
        assert session.get(MissionRecord, mid).state == "paused"


def test_commands_are_refused_for_a_mission_no_one_runs(api):
    client, ctx = api
    mid = create(client, seed_plan(ctx), start=False)["id"]
    for path in ("pause", "resume", "abort"):
        response = client.post(f"/api/v1/missions/{mid}/{path}")
        assert response.status_code == 409 and "created" in response.json()["error"]
    assert client.post("/api/v1/missions/999999/pause").status_code == 404
    with ctx.sessions() as session:
        assert session.scalars(select(MissionCommand)).all() == []  # nothing queued for no one


def test_a_run_whose_mission_was_taken_over_stops_and_writes_nothing_more(api):
    client, ctx = api
    mid = create(client, seed_plan(ctx), speed=1)["id"]
    wait_for(client, mid, ("running",))
    with ctx.sessions() as session, session.begin():
        session.execute(update(MissionRecord).where(MissionRecord.id == mid).values(owner=ELSEWHERE))
    deadline = time.monotonic() + 10
    while ctx.missions.get(mid) is not None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert ctx.missions.get(mid) is None  # this process stopped its run at the next heartbeat
    with ctx.sessions() as session:
        record = session.get(MissionRecord, mid)
        assert (record.state, record.owner) == ("running", ELSEWHERE)  # the new owner's row, untouched
        assert session.scalars(select(MissionMetrics).where(MissionMetrics.mission_id == mid)).all() == []


def test_a_command_for_a_mission_that_ends_before_its_owner_takes_it_is_refused(api_factory):
    client, ctx = api_factory(command_timeout_s=60)
    mid = create(client, seed_plan(ctx), start=False)["id"]
    owned_elsewhere(ctx, mid, seen_s_ago=0.0)

    def owner_finishes() -> None:
        with ctx.sessions() as session, session.begin():
            session.execute(update(MissionRecord).where(MissionRecord.id == mid).values(state="completed", owner=None))

    timer = threading.Timer(0.3, owner_finishes)
    timer.start()
    response = client.post(f"/api/v1/missions/{mid}/pause")  # answered when the mission ends, not after 60 s
    timer.join()
    assert response.status_code == 409 and response.json()["error"] == f"mission {mid} is completed; nothing was done"
    with ctx.sessions() as session:
        (command,) = session.scalars(select(MissionCommand).where(MissionCommand.mission_id == mid))
        assert command.state == "expired"


def test_a_run_writing_its_own_end_is_not_taken_for_a_takeover(api):
    """A run's final write clears the mission's owner; a heartbeat that renews in between finds no owner. That
    is the run ending, not another process: cancelling it there left it in the manager forever (the soak test
    found a completed mission 1 still held)."""
    from types import SimpleNamespace

    client, ctx = api
    mid = create(client, seed_plan(ctx), speed=1)["id"]
    wait_for(client, mid, ("running",))
    ctx.missions.get(mid).task.cancel()  # the real run out of the way: the test plays its last moments
    deadline = time.monotonic() + 10
    while ctx.missions.get(mid) is not None and time.monotonic() < deadline:
        time.sleep(0.05)
    with ctx.sessions() as session, session.begin():
        session.execute(update(MissionRecord).where(MissionRecord.id == mid).values(state="completed", owner=None))
    coordinator = probe(ctx, lease_s=30.0)

    async def heartbeat(finishing: bool) -> SimpleNamespace:
        never = asyncio.get_running_loop().create_future()
        run = SimpleNamespace(mission_id=mid, t_s=1.0, finishing=finishing, lease_lost=False)
        run.task = asyncio.ensure_future(never)
        coordinator.manager.runs[mid] = run
        await coordinator.heartbeat()
        run.cancelled = run.task.cancelled() or never.cancelled()
        run.task.cancel()
        return run

    ending = asyncio.run(heartbeat(finishing=True))
    assert not ending.lease_lost and not ending.cancelled
    stalled = asyncio.run(heartbeat(finishing=False))  # a run that is not ending, whose owner is gone: stopped
    assert stalled.lease_lost
