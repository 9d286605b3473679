"""What an ``Idempotency-Key`` costs an operator command: Pause/Resume latency with a key, without one, and a
repeat answered from its receipt, on a real ``harp serve`` (SQLite) flying the demo field course slowly.

The baseline is the same commands without a key, interleaved with the keyed ones in the same process, so the
machine's load falls on both alike. Printed: p50 and p95 of each, and the ratios to the baseline.

    .venv/bin/python benchmarks/bench_command_receipts.py [--pairs 60]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import uuid
from pathlib import Path

import httpx
from bench_server import AUTH, free_port, percentiles, serve  # the script's own folder is on sys.path

from planner.synthetic import field_course


def timed(client: httpx.Client, path: str, key: str | None) -> float:
    headers = {"Idempotency-Key": key} if key else {}
    t0 = time.perf_counter()
    response = client.post(path, headers=headers)
    elapsed = 1000 * (time.perf_counter() - t0)
    assert response.status_code == 200, (path, key, response.text)
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=60, help="pause/resume pairs of each kind")
    args = parser.parse_args()
    scene = field_course()
    with tempfile.TemporaryDirectory() as scratch:
        port = free_port()
        server = serve(Path(scratch), port)
        try:
            base = f"http://127.0.0.1:{port}/api/v1"
            with httpx.Client(base_url=base, timeout=60, headers=AUTH) as client:
                map_id = client.get("/maps").json()["maps"][0]["id"]
                plan = client.post(
                    "/plans", json={"map_id": map_id, "goal": list(scene.goal), "starts": [list(scene.starts[0])]}
                )
                body = {"plan_id": plan.json()["id"], "fleet_options": {"speed": 0.2, "seed": 1}, "start": True}
                mission = client.post("/missions", json=body).json()["id"]
                deadline = time.monotonic() + 30  # commands to a team that flies, not one still connecting
                while not client.get(f"/missions/{mission}").json()["modules"] and time.monotonic() < deadline:
                    time.sleep(0.1)
                plain: list[float] = []
                keyed: list[float] = []
                repeats: list[float] = []
                for _ in range(args.pairs):
                    for action in ("pause", "resume"):
                        plain.append(timed(client, f"/missions/{mission}/{action}", None))
                    for action in ("pause", "resume"):
                        key = str(uuid.uuid4())
                        keyed.append(timed(client, f"/missions/{mission}/{action}", key))
                        if action == "pause":
                            repeats.append(timed(client, f"/missions/{mission}/{action}", key))
                client.post(f"/missions/{mission}/abort")
        finally:
            server.terminate()
            server.wait(timeout=30)
    base50, base95 = percentiles(plain)
    print(f"operator commands on a flying mission, {len(plain)} of each kind (ms):")
    for name, values in (("no key", plain), ("with a key", keyed), ("a repeat", repeats)):
        p50, p95 = percentiles(values)
        print(f"  {name:<11} p50 {p50:6.1f}  p95 {p95:6.1f}   x{p50 / base50:4.2f} / x{p95 / base95:4.2f} of no key")


if __name__ == "__main__":
    main()
