"""PostgreSQL goes away under a real `harp serve` in the middle of a mission, for ten seconds, and comes back.

The team flies on (the live stream carries it), the API answers 503 with Retry-After meanwhile, and once
the database is back the mission completes with every row stored once: no hole in the telemetry, every fleet
event in sequence, nothing committed before the outage lost, and the outage itself in the record."""

from __future__ import annotations

import itertools
import json
import signal
import threading
import time

import httpx
import pytest
from sqlalchemy import select
from websockets.sync.client import connect

from backend.context import AppContext
from backend.services.files import ContentStore
from backend.settings import Settings
from storage.db import make_engine, migrate, session_factory
from storage.models import EventRecord, TelemetrySample
from tests.mission_fixtures import seed_plan
from tests.server_process import AUTH, free_port, poll, server_log, start_server

# Beside the browser walks, never at the same time: a server, its own PostgreSQL (or link relay and vehicles)
# and a mission take a core or more, and the walks' pages read a starved server as lost.
pytestmark = pytest.mark.xdist_group("browser")
OUTAGE_S = 10.0
TELEMETRY_HZ = 5.0


class Stream:
    """The mission's live stream as a page reads it: every message with the monotonic time it came."""

    def __init__(self, url: str) -> None:
        self.messages: list[tuple[float, dict]] = []
        self._socket = connect(url, additional_headers=AUTH, open_timeout=10)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for text in self._socket:
                self.messages.append((time.monotonic(), json.loads(text)))
        except Exception:  # closed
            pass

    def telemetry_between(self, start: float, end: float) -> int:
        return sum(1 for t, m in self.messages if start <= t <= end and m["type"] == "telemetry")

    def close(self) -> None:
        self._socket.close()
        self._thread.join(5)


@pytest.mark.slow
def test_a_mission_flies_through_a_postgresql_outage_and_loses_nothing(tmp_path, private_postgres):
    cluster = private_postgres
    data = tmp_path / "data"
    engine = make_engine(cluster.url)
    migrate(engine)
    settings = Settings(data_dir=data, database_url=cluster.url, demo_map=False)
    ctx = AppContext(settings=settings, engine=engine, sessions=session_factory(engine), store=ContentStore(data))
    plan_id = seed_plan(ctx)
    port = free_port()
    env = {"HARP_DATABASE_URL": cluster.url, "HARP_TELEMETRY_RATE_HZ": str(TELEMETRY_HZ)}
    server = start_server(data, port, env=env)
    base = f"http://127.0.0.1:{port}/api/v1"
    stream = None
    try:
        options = {"speed": 4, "seed": 1}
        created = httpx.post(f"{base}/missions", json={"plan_id": plan_id, "fleet_options": options}, headers=AUTH)
        assert created.status_code == 201, created.text
        mid = created.json()["id"]
        assert httpx.post(f"{base}/missions/{mid}/start", headers=AUTH).status_code == 200
        stream = Stream(f"ws://127.0.0.1:{port}/api/v1/missions/{mid}/stream")
        poll(f"{base}/missions/{mid}", lambda b: b["last_completed_segment"] >= 0)
        with ctx.sessions() as session:
            before = set(session.scalars(select(EventRecord.id).where(EventRecord.mission_id == mid)))

        cluster.stop()
        away = time.monotonic()
        time.sleep(1.0)
        late = Stream(f"ws://127.0.0.1:{port}/api/v1/missions/{mid}/stream")  # a page reconnecting meanwhile
        answers = []
        while time.monotonic() - away < OUTAGE_S:
            answers.append(httpx.get(f"{base}/missions/{mid}", headers=AUTH, timeout=15))
            answers.append(httpx.post(f"{base}/missions/{mid}/pause", headers=AUTH, timeout=15))
            time.sleep(1.0)
        health = httpx.get(f"{base}/health", timeout=15)
        cluster.start()
        back = time.monotonic()

        assert health.status_code == 503 and health.json()["status"] == "down"
        assert answers and all(a.status_code == 503 for a in answers), [(a.status_code, a.text) for a in answers]
        assert all(int(a.headers["Retry-After"]) > 0 and "database" in a.json()["error"] for a in answers)
        assert stream.telemetry_between(away + 1, back - 1) > 0  # the page still saw the team fly
        late.close()
        snapshot = late.messages[0][1]
        assert snapshot["type"] == "snapshot" and snapshot["state"] == "running" and "mission" not in snapshot
        assert late.telemetry_between(away + 1, back - 1) > 0  # and so did the page that joined in the outage
        final = poll(f"{base}/missions/{mid}", lambda b: b["state"] in ("completed", "failed", "paused"), 120)
        assert final["state"] == "completed", final
    finally:
        if stream is not None:
            stream.close()
        server.send_signal(signal.SIGINT)
        server.wait(timeout=30)
    log = server_log(data, port).read_text()
    assert "Traceback" not in log, log[-3000:]

    with ctx.sessions() as session:
        events = session.scalars(select(EventRecord).where(EventRecord.mission_id == mid)).all()
        samples = session.execute(
            select(TelemetrySample.module, TelemetrySample.t_s).where(TelemetrySample.mission_id == mid)
        ).all()
    engine.dispose()
    assert before <= {e.id for e in events}  # nothing committed before the outage is lost
    seqs = sorted(e.data["seq"] for e in events if e.data.get("seq") is not None)
    assert seqs == list(range(1, len(seqs) + 1))  # every fleet event, once
    kinds = [e.kind for e in events]
    assert "paused_by_operator" not in kinds  # the refused pause did nothing
    (gone,) = [e for e in events if e.kind == "database_away"]
    (returned,) = [e for e in events if e.kind == "database_back"]
    assert returned.data["away_s"] >= OUTAGE_S - 1 and gone.t_s <= returned.t_s
    assert len(samples) == len(set(samples))  # no sample twice
    for module in {m for m, _ in samples}:
        times = sorted(t for m, t in samples if m == module)
        gaps = [b - a for a, b in itertools.pairwise(times)]
        assert max(gaps) <= 1.5 / TELEMETRY_HZ, (module, max(gaps))  # no hole, outage or not
