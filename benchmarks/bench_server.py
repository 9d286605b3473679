"""Server latency and telemetry fan-out, against a real `harp serve`-equivalent uvicorn server on loopback.

1. Plan requests on the demo field-course map: the first plan, then new starts on it (p50/p95 over N
   requests), with the same planner calls made in-process as the baseline (ratio = HTTP / direct).
2. Telemetry fan-out: one mission on the simulated team in real time with telemetry at 20 Hz for the 6
   modules, watched by 50 WebSocket clients for a few seconds; delivered rate per client, samples dropped
   and p95 delay (receive time - publish time), against the same with 1 client.

Goals: p95 of a new start under 50 ms; fan-out with no dropped samples and p95 delay under 100 ms.

    .venv/bin/python benchmarks/bench_server.py [--clients 50] [--seconds 6] [--starts 50]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import secrets
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import websockets

from planner.plan import Planner
from planner.synthetic import field_course, scene_map

TOKEN = "harp_" + secrets.token_urlsafe(32)
"""The benchmark server's admin token (HARP_BOOTSTRAP_TOKEN)."""
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@contextlib.contextmanager
def postgres_schema(base_url: str) -> Iterator[str]:
    """A fresh, empty schema on the PostgreSQL server of ``base_url``: the URL of a database that uses it.
    Dropped afterwards."""
    from sqlalchemy import text
    from sqlalchemy.engine import make_url

    from storage.db import make_engine

    schema = f"bench_{uuid.uuid4().hex[:12]}"
    admin = make_engine(base_url)
    with admin.begin() as connection:
        connection.execute(text(f'CREATE SCHEMA "{schema}"'))
    try:
        yield make_url(base_url).update_query_dict({"options": f"-csearch_path={schema}"}).render_as_string(False)
    finally:
        with admin.begin() as connection:
            connection.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(data_dir: Path, port: int, *, workers: int = 1, database_url: str | None = None) -> subprocess.Popen[bytes]:
    """`harp serve` in its own process, as operators run it (the clients here must not share its GIL)."""
    env = {**os.environ, "HARP_TELEMETRY_RATE_HZ": "20", "HARP_BOOTSTRAP_TOKEN": TOKEN}
    if database_url:
        env["HARP_DATABASE_URL"] = database_url
    command = [sys.executable, "-m", "backend.cli", "serve", "--port", str(port), "--data-dir", str(data_dir)]
    command += ["--workers", str(workers)]
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=1).status_code == 200:
                return process
        except httpx.HTTPError:
            time.sleep(0.1)
    process.kill()
    raise SystemExit("the server did not start")


def percentiles(values: list[float]) -> tuple[float, float]:
    return float(np.percentile(values, 50)), float(np.percentile(values, 95))


def bench_plans(base: str, n_starts: int) -> None:
    scene = field_course()
    client = httpx.Client(base_url=base, timeout=60, headers=AUTH)
    map_id = client.get("/maps").json()["maps"][0]["id"]
    t0 = time.perf_counter()
    plan = client.post("/plans", json={"map_id": map_id, "goal": list(scene.goal), "starts": [list(scene.starts[0])]})
    first_s = time.perf_counter() - t0
    plan_id = plan.json()["id"]
    rng = np.random.default_rng(0)
    starts = [[float(rng.uniform(0.5, 3.5)), float(rng.uniform(0.8, 7.2))] for _ in range(n_starts)]
    http_ms = []
    for start in starts:
        t0 = time.perf_counter()
        response = client.post(f"/plans/{plan_id}/starts", json={"start": start})
        http_ms.append(1000 * (time.perf_counter() - t0))
        assert response.status_code in (201, 422), response.text
    terrain = scene_map(scene)
    t0 = time.perf_counter()
    planner = Planner(terrain, scene.goal)
    direct_first_s = time.perf_counter() - t0
    direct_ms = []
    for start in starts:
        t0 = time.perf_counter()
        with contextlib.suppress(ValueError):
            planner.route((start[0], start[1]))
        direct_ms.append(1000 * (time.perf_counter() - t0))
    p50, p95 = percentiles(http_ms)
    _, d95 = percentiles(direct_ms)
    print(
        f"first plan (HTTP)          {1000 * first_s:8.1f} ms   in-process {1000 * direct_first_s:8.1f} ms   "
        f"ratio {first_s / direct_first_s:.2f}"
    )
    print(
        f"new start (HTTP), n={n_starts:<4}  p50 {p50:6.1f} ms  p95 {p95:6.1f} ms (goal < 50)   "
        f"in-process p95 {d95:6.2f} ms   ratio p95 {p95 / d95:.1f}"
    )


async def watch(url: str, seconds: float, results: list[dict]) -> None:
    delays, frames, seqs = [], 0, []
    async with websockets.connect(url, max_size=None, additional_headers=AUTH) as ws:
        deadline = time.time() + seconds
        while time.time() < deadline:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.01, deadline - time.time()))
            except TimeoutError:
                break
            message = json.loads(raw)
            if message.get("type") == "telemetry":
                frames += 1
                delays.append(1000 * (time.time() - message["wall_time"]))
                seqs.append(message["data"]["t_s"])
    results.append({"frames": frames, "delays": delays, "t": seqs})


async def fan_out(base: str, ws_base: str, clients: int, seconds: float) -> dict:
    async with httpx.AsyncClient(base_url=base, timeout=60, headers=AUTH) as client:
        map_id = (await client.get("/maps")).json()["maps"][0]["id"]
        scene = field_course()
        plan = (
            await client.post(
                "/plans", json={"map_id": map_id, "goal": list(scene.goal), "starts": [list(scene.starts[0])]}
            )
        ).json()
        mission = (
            await client.post(
                "/missions",
                json={
                    "plan_id": plan["id"],
                    "fleet_options": {"speed": 1.0, "seed": 1, "telemetry_hz": 20.0},
                    "start": True,
                },
            )
        ).json()
        results: list[dict] = []
        url = f"{ws_base}/missions/{mission['id']}/stream"
        await asyncio.gather(*(watch(url, seconds, results) for _ in range(clients)))
        await client.post(f"/missions/{mission['id']}/abort")
    # Frames every client should have had: those published while all were connected (the common t range).
    start = max(min(r["t"]) for r in results)
    end = min(max(r["t"]) for r in results)
    expected = max(len([t for t in r["t"] if start <= t <= end]) for r in results)
    dropped = sum(expected - len([t for t in r["t"] if start <= t <= end]) for r in results)
    delays = [d for r in results for d in r["delays"]]
    return {
        "rate_hz": float(np.mean([r["frames"] for r in results])) / seconds,
        "dropped": dropped,
        "p50": percentiles(delays)[0],
        "p95": percentiles(delays)[1],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--starts", type=int, default=50)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        port = free_port()
        server = serve(Path(folder), port)
        base, ws_base = f"http://127.0.0.1:{port}/api/v1", f"ws://127.0.0.1:{port}/api/v1"
        try:
            bench_plans(base, args.starts)
            one = asyncio.run(fan_out(base, ws_base, 1, args.seconds))
            many = asyncio.run(fan_out(base, ws_base, args.clients, args.seconds))
        finally:
            server.terminate()
            server.wait(timeout=30)
    print(
        f"fan-out, 1 client           {one['rate_hz']:5.1f} frames/s   dropped {one['dropped']}   "
        f"delay p50 {one['p50']:5.1f} ms  p95 {one['p95']:5.1f} ms"
    )
    print(
        f"fan-out, {args.clients} clients         {many['rate_hz']:5.1f} frames/s   dropped {many['dropped']}   "
        f"delay p50 {many['p50']:5.1f} ms  p95 {many['p95']:5.1f} ms (goal < 100)   "
        f"ratio p95 {many['p95'] / max(one['p95'], 1e-9):.1f}"
    )


if __name__ == "__main__":
    main()
