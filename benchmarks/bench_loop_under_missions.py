"""``/health`` latency while simulated missions run flat out, against the same server idle.

A real ``harp serve`` process on SQLite (telemetry recorded at 20 Hz of mission time, as ``bench_server.py``
starts it). After an idle baseline, ``--missions`` missions of the demo field course fly at ``--speed`` times
real time, each started again when it ends, for ``--seconds``; a client asks for ``/health`` every 50 ms
meanwhile. Every mission records its telemetry (thousands of rows a second at speed 1000): the figures show
whether that recording holds up the event loop, which answers ``/health``, aborts and every other request.

Printed: ``/health`` p50, p99 and max idle and while missions run, their ratio, missions completed and
telemetry rows stored.

    .venv/bin/python benchmarks/bench_loop_under_missions.py [--seconds 20] [--missions 3] [--speed 1000]
"""

from __future__ import annotations

import argparse
import sqlite3
import tempfile
import threading
from pathlib import Path

import httpx
from bench_health_under_load import figures, health_latencies, p99  # the script's own folder is on sys.path
from bench_server import AUTH, free_port, serve

from planner.synthetic import field_course


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--missions", type=int, default=3)
    parser.add_argument("--speed", type=float, default=1000.0)
    args = parser.parse_args()
    scene = field_course()
    with tempfile.TemporaryDirectory() as scratch:
        data = Path(scratch) / "data"
        port = free_port()
        server = serve(data, port)
        base = f"http://127.0.0.1:{port}/api/v1"
        completed = 0
        try:
            with httpx.Client(base_url=base, headers=AUTH, timeout=120) as http:
                map_id = http.get("/maps").json()["maps"][0]["id"]
                plan = http.post(
                    "/plans", json={"map_id": map_id, "goal": list(scene.goal), "starts": [scene.starts[0]]}
                )
                plan.raise_for_status()
                plan_id = plan.json()["id"]
            idle = health_latencies(base, 5.0)
            stop, lock = threading.Event(), threading.Lock()

            def fly(k: int) -> None:
                nonlocal completed
                with httpx.Client(base_url=base, headers=AUTH, timeout=120) as http:
                    seed = k
                    while not stop.is_set():
                        options = {"speed": args.speed, "seed": seed}
                        body = {"plan_id": plan_id, "fleet_options": options, "start": True}
                        mission = http.post("/missions", json=body).json()
                        while not stop.is_set():
                            state = http.get(f"/missions/{mission['id']}").json()["state"]
                            if state in ("completed", "failed", "aborted"):
                                with lock:
                                    completed += state == "completed"
                                break
                            stop.wait(0.2)
                        seed += args.missions

            flyers = [threading.Thread(target=fly, args=(k,)) for k in range(args.missions)]
            for f in flyers:
                f.start()
            busy = health_latencies(base, args.seconds)
            stop.set()
            for f in flyers:
                f.join()
        finally:
            server.terminate()
            server.wait(timeout=60)
        rows = sqlite3.connect(data / "harp.db").execute("select count(*) from telemetry").fetchone()[0]
    print(f"/health while {args.missions} missions fly at {args.speed:g}x ({args.seconds:g} s)")
    print(figures("idle", idle))
    print(figures("missions", busy))
    print(f"  p99 with missions / idle: {p99(busy) / p99(idle):.1f}x; missions completed {completed}, "
          f"telemetry rows stored {rows:,}")  # fmt: skip


if __name__ == "__main__":
    main()
