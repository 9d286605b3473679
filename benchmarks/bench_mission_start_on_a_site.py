"""``/health`` latency while missions start on a site-sized map, against the same server idle.

Starting a mission reads its map's terrain and source cloud from the data folder and indexes the cloud for
the simulated team to fly against. On a site-sized scan that takes seconds; done on the event loop, every
live page, stream and command waits for it. A real ``harp serve`` process gets a flat field of ``--points``
returns (a LAS file, uploaded as an operator would), a plan across it, then ``--starts`` missions started
one after another (each aborted once it runs), while a client asks for ``/health`` every 50 ms.

Printed: the start requests' durations, and ``/health`` p50, p99 and max idle and while missions start.

    .venv/bin/python benchmarks/bench_mission_start_on_a_site.py [--points 4000000] [--starts 5]
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import httpx
import laspy
import numpy as np
from bench_health_under_load import figures, health_latencies, p99  # the script's own folder is on sys.path
from bench_server import AUTH, free_port, serve

from planner.synthetic import flat_field

DENSITY_PER_M2 = 400.0  # a scout's scan, mapped at 0.1 m


def site_las(path: Path, points: int) -> float:
    """A flat field of about ``points`` returns as a LAS file; returns its side (m)."""
    side = float(np.sqrt(points / DENSITY_PER_M2))
    xyz = flat_field(DENSITY_PER_M2, side, seed=3)
    header = laspy.LasHeader(point_format=1, version="1.2")
    header.scales, header.offsets = np.array([0.001] * 3), np.zeros(3)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.write(path)
    return side


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=4_000_000)
    parser.add_argument("--starts", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        side = site_las(Path(scratch) / "site.las", args.points)
        port = free_port()
        server = serve(Path(scratch) / "data", port)
        base = f"http://127.0.0.1:{port}/api/v1"
        try:
            with httpx.Client(base_url=base, headers=AUTH, timeout=600) as http:
                with open(Path(scratch) / "site.las", "rb") as f:
                    made = http.post("/maps", files={"file": ("site.las", f)}, data={"resolution": "0.1"})
                made.raise_for_status()
                site = made.json()
                print(f"site: {site['points_used']:,} returns, {site['shape'][0]} x {site['shape'][1]} cells")
                goal, start = [side - 3.0, side - 3.0], [3.0, 3.0]
                plan = http.post("/plans", json={"map_id": site["id"], "goal": goal, "starts": [start]})
                plan.raise_for_status()
                idle = health_latencies(base, 5.0)
                durations: list[float] = []
                stop = threading.Event()

                def start_missions() -> None:
                    body = {"plan_id": plan.json()["id"], "fleet_options": {"speed": 10}, "start": True}
                    try:
                        for _ in range(args.starts):
                            t0 = time.perf_counter()
                            mission = http.post("/missions", json=body)
                            mission.raise_for_status()
                            durations.append(time.perf_counter() - t0)
                            http.post(f"/missions/{mission.json()['id']}/abort").raise_for_status()
                            time.sleep(0.5)
                    finally:
                        stop.set()  # a refused start ends the measuring too

                starter = threading.Thread(target=start_missions)
                starter.start()
                busy = health_latencies(base, float("inf"), stop)
                starter.join()
        finally:
            server.terminate()
            server.wait(timeout=60)
    print(f"mission starts on the site: median {np.median(durations):.2f} s, max {max(durations):.2f} s")
    print(figures("idle", idle))
    print(figures("starting", busy))
    print(f"  /health max while starting / idle p99: {max(busy) / p99(idle):.0f}x")


if __name__ == "__main__":
    main()
