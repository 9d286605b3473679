"""``/health`` latency while 8 clients plan on a 1000 x 1000 map, against the same server idle.

A real ``harp serve`` process on SQLite, started as ``bench_server.py`` starts it; the map is uploaded through
the API (a flat 100 x 100 m field at 400 returns/m², 0.1 m cells). Each of 8 clients posts plans in a loop for
``--seconds``; a ninth asks for ``/health`` every 50 ms. Printed: ``/health`` p50, p99 and max idle and under
load, plans answered, and 503s (the bounded pool refusing work beyond its queue).

    .venv/bin/python benchmarks/bench_health_under_load.py [--seconds 20] [--clients 8]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
from bench_server import AUTH, free_port, serve  # the script's own folder is on sys.path


def health_latencies(base: str, seconds: float, stop: threading.Event | None = None) -> list[float]:
    out: list[float] = []
    deadline = time.monotonic() + seconds
    with httpx.Client(timeout=30) as http:
        while time.monotonic() < deadline and not (stop and stop.is_set()):
            t0 = time.perf_counter()
            http.get(f"{base}/health")
            out.append(time.perf_counter() - t0)
            time.sleep(0.05)
    return out


def p99(samples: list[float]) -> float:
    """The 99th percentile of ``samples`` (the sample at that rank)."""
    ordered = sorted(samples)
    return ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]


def figures(name: str, samples: list[float]) -> str:
    ms = sorted(1000 * s for s in samples)
    p50 = statistics.median(ms)
    return f"  {name:<12} n={len(ms):4d}  p50 {p50:7.1f} ms  p99 {p99(ms):7.1f} ms  max {ms[-1]:7.1f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--clients", type=int, default=8)
    args = parser.parse_args()
    from planner.ingest import write_point_cloud
    from planner.synthetic import flat_field

    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        cloud = folder / "field.ply"
        write_point_cloud(flat_field(400.0, 100.0, seed=5), cloud)
        port = free_port()
        server = serve(folder / "data", port)
        base = f"http://127.0.0.1:{port}/api/v1"
        try:
            with cloud.open("rb") as fh:
                made = httpx.post(f"{base}/maps", files={"file": ("field.ply", fh)}, headers=AUTH, timeout=600)
            made.raise_for_status()
            map_id, shape = made.json()["id"], made.json()["shape"]
            idle = health_latencies(base, 5.0)
            counts = {"201": 0, "503": 0, "other": 0}
            lock, stop = threading.Lock(), threading.Event()

            def planner_client(k: int) -> None:
                rng = np.random.default_rng(k)
                with httpx.Client(timeout=600, headers=AUTH) as http:
                    while not stop.is_set():
                        start = [float(v) for v in rng.uniform(5, 95, 2)]
                        body = {"map_id": map_id, "goal": [90.0, 90.0], "starts": [start]}
                        code = str(http.post(f"{base}/plans", json=body).status_code)
                        with lock:
                            counts[code if code in counts else "other"] += 1
                        if code == "503":
                            time.sleep(1.0)

            clients = [threading.Thread(target=planner_client, args=(k,)) for k in range(args.clients)]
            for c in clients:
                c.start()
            loaded = health_latencies(base, args.seconds)
            stop.set()
            for c in clients:
                c.join()
        finally:
            server.terminate()
            server.wait(timeout=60)
    print(f"/health with {args.clients} clients planning on a {shape[0]} x {shape[1]} map ({args.seconds:g} s)")
    print(figures("idle", idle))
    print(figures("under load", loaded))
    ratio = p99(loaded) / p99(idle)
    print(
        f"  p99 under load / idle: {ratio:.1f}x; plans answered {counts['201']}, refused 503 {counts['503']}, "
        f"other {counts['other']}"
    )


if __name__ == "__main__":
    main()
