"""Two server processes on one PostgreSQL database: what it costs to reach a mission through the worker that
does not execute it.

Two `harp serve` processes (A executes the mission, B does not) on a fresh schema of HARP_TEST_DATABASE_URL
(`source scripts/postgres.sh`), one simulated mission in real time with telemetry at 20 Hz:

1. Operator commands: pause/resume pairs sent to A (run in place; the baseline) and to B (queued for A and
   answered with A's reply); p50/p95 latency and the ratio B / A.
2. Live stream: A's stream (from the run) and B's stream (from the rows A commits) watched together; frames
   per second on each, and how much later B delivers the frames both delivered (matched by mission time).

    .venv/bin/python benchmarks/bench_workers.py [--pairs 20] [--seconds 5]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import tempfile
import time
from pathlib import Path

import httpx
import websockets
from bench_server import AUTH, free_port, percentiles, postgres_schema, serve  # the script's own folder is on sys.path

from planner.synthetic import field_course


def start_mission(base: str) -> int:
    client = httpx.Client(base_url=base, timeout=60, headers=AUTH)
    scene = field_course()
    map_id = client.get("/maps").json()["maps"][0]["id"]
    plan = client.post("/plans", json={"map_id": map_id, "goal": list(scene.goal), "starts": [list(scene.starts[0])]})
    body = {"plan_id": plan.json()["id"], "fleet_options": {"speed": 1.0, "seed": 1, "telemetry_hz": 20.0}}
    return int(client.post("/missions", json={**body, "start": True}).json()["id"])


def command_latencies(base: str, mission_id: int, pairs: int) -> list[float]:
    client = httpx.Client(base_url=base, timeout=60, headers=AUTH)
    latencies = []
    for _ in range(pairs):
        for action in ("pause", "resume"):
            t0 = time.perf_counter()
            response = client.post(f"/missions/{mission_id}/{action}")
            latencies.append(time.perf_counter() - t0)
            assert response.status_code == 200, response.text
    return latencies


async def frame_arrivals(url: str, seconds: float) -> dict[float, float]:
    """Mission time of each telemetry frame -> wall time it arrived."""
    arrivals: dict[float, float] = {}
    async with websockets.connect(url, max_size=None, additional_headers=AUTH) as ws:
        deadline = time.time() + seconds
        while time.time() < deadline:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.01, deadline - time.time()))
            except TimeoutError:
                break
            message = json.loads(raw)
            if message.get("type") == "telemetry":
                arrivals.setdefault(round(message["data"]["t_s"], 3), time.time())
    return arrivals


async def both_streams(ws_a: str, ws_b: str, mission_id: int, seconds: float) -> tuple[dict, dict]:
    path = f"/missions/{mission_id}/stream"
    a, b = await asyncio.gather(frame_arrivals(ws_a + path, seconds), frame_arrivals(ws_b + path, seconds))
    return a, b


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args()
    base_url = os.environ.get("HARP_TEST_DATABASE_URL")
    if not base_url:
        print("skipped: set HARP_TEST_DATABASE_URL (source scripts/postgres.sh)")
        return
    servers = []
    with postgres_schema(base_url) as url, tempfile.TemporaryDirectory() as folder:
        try:
            ports = [free_port(), free_port()]
            servers = [serve(Path(folder), port, database_url=url) for port in ports]
            http_a, http_b = (f"http://127.0.0.1:{p}/api/v1" for p in ports)
            mission_id = start_mission(http_a)
            time.sleep(1.0)
            local = command_latencies(http_a, mission_id, args.pairs)
            forwarded = command_latencies(http_b, mission_id, args.pairs)
            ws_a, ws_b = (f"ws://127.0.0.1:{p}/api/v1" for p in ports)
            a, b = asyncio.run(both_streams(ws_a, ws_b, mission_id, args.seconds))
            httpx.post(f"{http_a}/missions/{mission_id}/abort", headers=AUTH, timeout=60)
        finally:
            for server in servers:
                server.terminate()
                server.wait(timeout=60)
    (l50, l95), (f50, f95) = percentiles(local), percentiles(forwarded)
    print(f"commands via the owner      p50 {1000 * l50:6.1f} ms   p95 {1000 * l95:6.1f} ms   ({len(local)} requests)")
    print(
        f"commands via the other one  p50 {1000 * f50:6.1f} ms   p95 {1000 * f95:6.1f} ms   "
        f"ratio p50 {f50 / l50:.1f}   p95 {f95 / l95:.1f}"
    )
    common = sorted(set(a) & set(b))
    lag_ms = [1000 * (b[t] - a[t]) for t in common]
    lag50, lag95 = percentiles(lag_ms) if lag_ms else (float("nan"), float("nan"))
    print(
        f"stream from the owner       {len(a) / args.seconds:5.1f} frames/s\n"
        f"stream from the other one   {len(b) / args.seconds:5.1f} frames/s   later by p50 {lag50:6.1f} ms   "
        f"p95 {lag95:6.1f} ms   ({len(common)} frames in both)"
    )
    print(f"frames on both / frames from the owner: {len(common) / max(1, len(a)):.2f}")


if __name__ == "__main__":
    main()
