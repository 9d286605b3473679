"""Sustained telemetry ingest and concurrent planning.

1. Telemetry rows committed per second through the executor's recorder (batches of frames for the 6 modules,
   one transaction per batch, as the executor writes them), on SQLite (WAL) and on PostgreSQL when
   HARP_TEST_DATABASE_URL is set (`source scripts/postgres.sh`); baseline: the same rows with one bulk
   Core INSERT in the same process (ratio = baseline time / recorder time).
2. Concurrent plan requests against a `harp serve` subprocess: N clients posting plans on the demo map;
   plans per second and p95 latency, against the same requests made one at a time.
3. With PostgreSQL: the same N clients against `harp serve --workers 1` and `--workers 2` on a fresh schema
   (ratio = 2-worker throughput / 1-worker throughput; the search holds the GIL, so one process plans on one
   core).

    .venv/bin/python benchmarks/bench_ingest.py [--seconds 5] [--clients 8]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
from bench_exports import empty_mission  # the script's own folder is on sys.path
from bench_server import AUTH, free_port, postgres_schema, serve
from sqlalchemy import insert

from backend.missions.recorder import Recorder
from fleet.geometry import MODULES
from fleet.telemetry import ModuleTelemetry, TeamTelemetry
from planner.synthetic import field_course
from storage.db import make_engine, migrate, session_factory, sqlite_url
from storage.models import TelemetrySample


def frames(n: int, hz: float) -> list[TeamTelemetry]:
    out = []
    for k in range(n):
        t = k / hz
        modules = tuple(
            ModuleTelemetry(
                m, t, (t, 1.0, 0.5), 0.0, (1.0, 0.0, 0.0), "flying", (True,), 0.9, 0.1 * t, "ok", (36.0, -78.9, 120.0)
            )
            for m in MODULES
        )
        out.append(TeamTelemetry(t, modules))
    return out


def bench_ingest(url: str, label: str, seconds: float) -> None:
    engine = make_engine(url)
    migrate(engine)
    sessions = session_factory(engine)
    hz = 20.0
    batch = frames(10, hz)  # the executor persists about 10 frames per 20 ms pump at high speed factors
    recorder = Recorder(sessions, empty_mission(sessions, "running"), telemetry_rate_hz=hz, owner="bench")
    rows, t0, k = 0, time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds:
        shifted = [
            TeamTelemetry(f.t_s + k, tuple(ModuleTelemetry(**{**m.__dict__, "t_s": m.t_s + k}) for m in f.modules))
            for f in batch
        ]
        recorder.telemetry(shifted)
        rows += len(batch) * len(MODULES)
        k += len(batch) / hz
    queued_s = time.perf_counter() - t0
    recorder.close()  # the writer thread has stored every row
    recorder_s = time.perf_counter() - t0
    plain = [
        {
            "mission_id": recorder.mission_id,
            "t_s": float(i),
            "module": "rover1",
            "x_m": 0.0,
            "y_m": 0.0,
            "z_m": 0.0,
            "yaw_deg": 0.0,
            "mode": "flying",
            "battery_fraction": 0.9,
            "energy_used_wh": 0.0,
        }
        for i in range(rows)
    ]
    t0 = time.perf_counter()
    with engine.begin() as connection:
        connection.execute(insert(TelemetrySample), plain)
    bulk_s = time.perf_counter() - t0
    print(
        f"{label:<11} recorder {rows / recorder_s:>9,.0f} rows/s committed ({rows:,} rows in batches of "
        f"{len(batch) * len(MODULES)}; the event loop's share {queued_s / recorder_s:.0%})   "
        f"one bulk insert {rows / bulk_s:>9,.0f} rows/s   "
        f"ratio {bulk_s / recorder_s:.2f}"
    )
    engine.dispose()


def plan_bodies(client: httpx.Client, requests: int) -> list[dict]:
    scene = field_course()
    map_id = client.get("/maps").json()["maps"][0]["id"]
    rng = np.random.default_rng(0)
    starts = [[float(rng.uniform(0.5, 3.5)), float(rng.uniform(0.8, 7.2))] for _ in range(requests)]
    return [{"map_id": map_id, "goal": list(scene.goal), "starts": [start]} for start in starts]


def timed_plans(base: str, requests: int, clients: int) -> tuple[float, list[float]]:
    """(wall seconds, per-request seconds) of ``requests`` plans posted by ``clients`` threads."""
    client = httpx.Client(base_url=base, timeout=120, headers=AUTH, limits=httpx.Limits(max_keepalive_connections=0))
    bodies = plan_bodies(client, requests)

    def post(body: dict) -> float:
        t0 = time.perf_counter()
        response = client.post("/plans", json=body)
        assert response.status_code in (201, 422), response.text
        return time.perf_counter() - t0

    with ThreadPoolExecutor(clients) as pool:
        list(pool.map(post, bodies[: 4 * clients]))  # every worker compiles its kernels before timing
    t0 = time.perf_counter()
    with ThreadPoolExecutor(clients) as pool:
        latencies = list(pool.map(post, bodies))
    return time.perf_counter() - t0, latencies


def with_server(workers: int, database_url: str | None, run):
    with tempfile.TemporaryDirectory() as folder:
        port = free_port()
        server = serve(Path(folder), port, workers=workers, database_url=database_url)
        try:
            return run(f"http://127.0.0.1:{port}/api/v1")
        finally:
            server.terminate()
            server.wait(timeout=60)


def bench_plans(clients: int, requests: int) -> None:
    serial_s, serial = with_server(1, None, lambda base: timed_plans(base, requests, 1))
    parallel_s, parallel = with_server(1, None, lambda base: timed_plans(base, requests, clients))
    print(f"plans, 1 client   {requests / serial_s:6.1f} plans/s   p95 {1000 * np.percentile(serial, 95):7.1f} ms")
    print(
        f"plans, {clients} clients  {requests / parallel_s:6.1f} plans/s   "
        f"p95 {1000 * np.percentile(parallel, 95):7.1f} ms   throughput ratio {serial_s / parallel_s:.2f}"
    )


def bench_workers(base_url: str, clients: int, requests: int) -> None:
    results = {}
    for workers in (1, 2):
        with postgres_schema(base_url) as url:
            results[workers] = with_server(workers, url, lambda b: timed_plans(b, requests, clients))
        wall_s, latencies = results[workers]
        print(
            f"plans, {clients} clients, PostgreSQL, {workers} worker{'s' if workers > 1 else ' '} "
            f"{requests / wall_s:6.1f} plans/s   p95 {1000 * np.percentile(latencies, 95):7.1f} ms"
        )
    print(f"workers: 2-worker / 1-worker throughput {results[1][0] / results[2][0]:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--requests", type=int, default=40)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        bench_ingest(sqlite_url(Path(folder) / "ingest.db"), "SQLite", args.seconds)
    if os.environ.get("HARP_TEST_DATABASE_URL"):
        bench_ingest(os.environ["HARP_TEST_DATABASE_URL"], "PostgreSQL", args.seconds)
    else:
        print("PostgreSQL  skipped: set HARP_TEST_DATABASE_URL (source scripts/postgres.sh)")
    bench_plans(args.clients, args.requests)
    if os.environ.get("HARP_TEST_DATABASE_URL"):
        bench_workers(os.environ["HARP_TEST_DATABASE_URL"], args.clients, args.requests)


if __name__ == "__main__":
    main()
