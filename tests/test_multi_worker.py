"""Several server processes on one PostgreSQL database: each mission is executed by exactly one of them, and
any of them serves its reads, its live stream and its operator commands.

Two `harp serve` processes on their own ports make the routing deterministic (which process a request
reaches); `harp serve --workers 2` is then checked as users run it, one port for both workers."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from sqlalchemy import select
from websockets.sync.client import connect

from backend.context import AppContext
from backend.services.files import ContentStore
from backend.settings import Settings
from storage.db import make_engine, session_factory
from storage.models import EventRecord, Intervention, MissionCommand, MissionRecord, SegmentExecution
from tests.mission_fixtures import seed_plan
from tests.server_process import AUTH, free_port, poll, server_log, start_server

on_postgresql = pytest.mark.parametrize("empty_database_url", ["postgresql"], indirect=True)


@pytest.fixture
def shared(tmp_path, database_url) -> Iterator[AppContext]:
    """The database and data folder the server processes share, for seeding and checking."""
    data_dir = tmp_path / "data"
    settings = Settings(data_dir=data_dir, database_url=database_url, demo_map=False)
    engine = make_engine(database_url)
    yield AppContext(settings=settings, engine=engine, sessions=session_factory(engine), store=ContentStore(data_dir))
    engine.dispose()


def read_stream(url: str, messages: list[dict], until_closed: bool, seconds: float = 2.0) -> None:
    with connect(url, additional_headers=AUTH, open_timeout=10) as ws:
        deadline = time.monotonic() + seconds
        while until_closed or time.monotonic() < deadline:
            try:
                messages.append(json.loads(ws.recv(timeout=60 if until_closed else 0.5)))
            except TimeoutError:
                continue
            except Exception:  # closed by the server
                return


@pytest.mark.slow
@on_postgresql
def test_a_mission_is_served_and_commanded_by_a_worker_that_does_not_own_it(shared, database_url):
    ctx, data = shared, shared.settings.data_dir
    plan_id = seed_plan(ctx)
    env = {"HARP_DATABASE_URL": database_url}
    port_a, port_b = free_port(), free_port()
    owner, other = start_server(data, port_a, env=env), start_server(data, port_b, env=env)
    a, b = f"http://127.0.0.1:{port_a}/api/v1", f"http://127.0.0.1:{port_b}/api/v1"
    try:
        body = {"plan_id": plan_id, "fleet_options": {"speed": 3, "seed": 2}, "start": True}
        created = httpx.post(f"{a}/missions", json=body, headers=AUTH, timeout=30)
        assert created.status_code == 201, created.text
        mid = created.json()["id"]

        # Reads on the other worker: what the owner committed, modules included.
        seen = poll(f"{b}/missions/{mid}", lambda m: m["state"] == "running" and len(m["modules"]) == 6)
        assert seen["phase"] is not None and seen["mission_time_s"] >= 0
        assert httpx.post(f"{b}/missions/{mid}/start", headers=AUTH).status_code == 409  # owned by one process

        live: list[dict] = []
        read_stream(f"ws://127.0.0.1:{port_b}/api/v1/missions/{mid}/stream", live, until_closed=False)
        assert live[0]["type"] == "snapshot" and live[0]["state"] == "running"
        frames = [m for m in live if m["type"] == "telemetry"]
        assert frames and {m["module"] for m in frames[-1]["data"]["modules"]} >= {"rover1", "payload"}
        assert [f["data"]["t_s"] for f in frames] == sorted(f["data"]["t_s"] for f in frames)

        # Operator commands on the other worker are carried out by the owner, with the owner's answers.
        paused = httpx.post(f"{b}/missions/{mid}/pause", headers=AUTH, timeout=30)
        assert paused.status_code == 200, paused.text
        assert paused.json()["state"] == "paused"
        assert httpx.get(f"{a}/missions/{mid}", headers=AUTH).json()["state"] == "paused"
        again = httpx.post(f"{b}/missions/{mid}/pause", headers=AUTH, timeout=30)
        assert again.status_code == 409 and "only a running mission" in again.json()["error"]
        take = {"action": "begin", "reason": "inspect the drill site", "operator": "bob"}
        begun = httpx.post(f"{b}/missions/{mid}/interventions", json=take, headers=AUTH, timeout=30)
        assert begun.status_code == 200, begun.text
        assert httpx.get(f"{a}/missions/{mid}", headers=AUTH).json()["open_intervention"] == begun.json()["id"]
        assert httpx.get(f"{b}/missions/{mid}", headers=AUTH).json()["open_intervention"] == begun.json()["id"]
        ended = httpx.post(f"{b}/missions/{mid}/interventions", json={"action": "end", "operator": "bob"}, headers=AUTH)
        assert ended.status_code == 200 and ended.json()["ended_t_s"] is not None
        assert poll(f"{b}/missions/{mid}", lambda m: m["state"] == "running")["open_intervention"] is None

        # The owner dies mid-mission: a stream on the other worker says so, and the other worker takes over.
        poll(f"{b}/missions/{mid}", lambda m: m["last_completed_segment"] >= 1)
        watched: list[dict] = []
        watcher = threading.Thread(
            target=read_stream, args=(f"ws://127.0.0.1:{port_b}/api/v1/missions/{mid}/stream", watched, True)
        )
        watcher.start()
        time.sleep(0.5)
        os.kill(owner.pid, signal.SIGKILL)
        owner.wait()
        interrupted = poll(f"{b}/missions/{mid}", lambda m: m["state"] == "interrupted", 20)
        watcher.join(timeout=30)
        assert not watcher.is_alive()
        assert watched[-1]["type"] == "state" and watched[-1]["state"] == "interrupted"
        resumed = httpx.post(f"{b}/missions/{mid}/start", headers=AUTH, timeout=30)
        assert resumed.status_code == 200, resumed.text
        final = poll(f"{b}/missions/{mid}", lambda m: m["state"] in ("completed", "failed", "aborted"), 120)
        assert final["state"] == "completed"
        assert final["last_completed_segment"] == 4 and interrupted["last_completed_segment"] >= 1
    finally:
        for process in (owner, other):
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
                process.wait(timeout=30)

    with ctx.sessions() as session:
        commands = session.execute(select(MissionCommand.action, MissionCommand.state).order_by(MissionCommand.id))
        assert list(commands) == [
            ("pause", "done"),
            ("pause", "failed"),
            ("intervention_begin", "done"),
            ("intervention_end", "done"),
        ]
        kinds = list(session.scalars(select(EventRecord.kind).where(EventRecord.mission_id == mid)))
        assert {"paused_by_operator", "intervention_begin", "intervention_end", "mission_interrupted"} <= set(kinds)
        assert kinds.count("mission_resumed") == 1 and kinds[-1] == "mission_completed"
        succeeded = session.scalars(
            select(SegmentExecution.index)
            .where(SegmentExecution.mission_id == mid, SegmentExecution.state == "succeeded")
            .order_by(SegmentExecution.id)
        )
        assert list(succeeded) == [0, 1, 2, 3, 4]  # each once, in order, across the change of owner
        (iv,) = session.scalars(select(Intervention).where(Intervention.mission_id == mid))
        assert iv.operator == "bob" and iv.ended_t_s is not None
        assert session.get(MissionRecord, mid).owner is None


@pytest.mark.slow
@on_postgresql
def test_harp_serve_with_two_workers_on_one_port(shared, database_url):
    ctx, data = shared, shared.settings.data_dir
    plan_id = seed_plan(ctx)
    port = free_port()
    env = {"HARP_DATABASE_URL": database_url, "HARP_BOOTSTRAP_TOKEN": None}
    server = start_server(data, port, env=env, args=("--workers", "2"))
    base = f"http://127.0.0.1:{port}/api/v1"
    try:
        log = server_log(data, port).read_text()
        assert log.count("first admin token") == 1  # made and printed once, not once per worker
        token = (data / "admin-token").read_text().strip()
        assert token not in log  # the log names the file; the token stays out of it
        auth = {"Authorization": f"Bearer {token}"}

        with ThreadPoolExecutor(8) as pool:  # a new connection per request: the kernel spreads them
            pids = set(pool.map(lambda _: httpx.get(f"{base}/health", headers=auth).json()["worker_pid"], range(200)))
        assert len(pids) == 2 and server.pid not in pids

        body = {"plan_id": plan_id, "fleet_options": {"speed": 3, "seed": 3}, "start": True}
        mid = httpx.post(f"{base}/missions", json=body, headers=auth, timeout=30).json()["id"]
        for _ in range(3):  # each command may reach either worker; every one is carried out by the owner
            paused = httpx.post(f"{base}/missions/{mid}/pause", headers=auth, timeout=30)
            assert paused.status_code == 200 and paused.json()["state"] == "paused", paused.text
            resumed = httpx.post(f"{base}/missions/{mid}/resume", headers=auth, timeout=30)
            assert resumed.status_code == 200 and resumed.json()["state"] == "running", resumed.text
        aborted = httpx.post(f"{base}/missions/{mid}/abort", headers=auth, timeout=30)
        assert aborted.status_code == 200, aborted.text
        final = poll(f"{base}/missions/{mid}", lambda m: m["state"] not in ("running", "paused"), 60, auth)
        assert final["state"] == "aborted"
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(timeout=60)
    with ctx.sessions() as session:
        assert session.scalars(select(MissionRecord.state)).all() == ["aborted"]
        pauses = session.execute(select(EventRecord.kind).where(EventRecord.kind == "paused_by_operator")).all()
        assert len(pauses) == 3
    assert token not in server_log(data, port).read_text()  # named by its file at the first start; never logged


def test_several_workers_refuse_sqlite(tmp_path):
    import subprocess
    import sys

    from tests.server_process import ROOT

    result = subprocess.run(
        [sys.executable, "-m", "backend.cli", "serve", "--workers", "2", "--data-dir", str(tmp_path / "d")],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2  # bad usage, like every refused option of the harp command
    assert "several workers need a shared PostgreSQL database" in result.stderr and "Traceback" not in result.stderr


def test_serve_names_a_database_it_cannot_use_in_one_line(tmp_path):
    import subprocess
    import sys

    from tests.server_process import ROOT, free_port

    unreachable = f"postgresql+psycopg://harp:hunter2@127.0.0.1:{free_port()}/harp"
    result = subprocess.run(
        [sys.executable, "-m", "backend.cli", "serve", "--data-dir", str(tmp_path / "d"), "--port", str(free_port())],
        env={**os.environ, "PYTHONPATH": str(ROOT), "HARP_DATABASE_URL": unreachable},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "cannot be used" in result.stderr and "Connection refused" in result.stderr
    assert "hunter2" not in result.stderr  # the password stays out of the message
