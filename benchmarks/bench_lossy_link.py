"""Commands and link counts through a bad radio link: ``harp sim-vehicles`` (its own process) talks to the
fleet adapter through ``harp link-relay``; the adapter sends ``--commands`` DO_GRIPPER commands to one rover
with the default retries and counts the link.

The baseline is the same through a clean relay (no loss, no delay), in the same process before it. Printed for
each: commands acknowledged, their p50/p95 latency, and the rover link's counts (handed on, late, lost) beside
what the relay says it lost, so the adapter's loss figure can be judged against the truth.

    .venv/bin/python benchmarks/bench_lossy_link.py [--commands 40] [--loss 0.2] [--delay-ms 200] [--jitter-ms 50]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.errors import ModuleUnresponsive  # noqa: E402
from fleet.mavlink import MavlinkFleetAdapter, adapter_connections  # noqa: E402
from fleet.mavlink.protocol import MAV  # noqa: E402
from planner.synthetic import DEMO_GEO_ORIGIN  # noqa: E402
from tests.mavlink_fixtures import free_udp_base  # noqa: E402

SPEED = 3.0


def harp(*args: str, out: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with out.open("wb") as log:
        return subprocess.Popen([sys.executable, "-m", "backend.cli", *args], env=env, stdout=log, stderr=log)


async def commands(adapter_base: int, n: int) -> dict:
    adapter = MavlinkFleetAdapter(
        connections=adapter_connections(base_port=adapter_base), time_scale=SPEED, link_timeout_s=3.0,
        connect_timeout_s=30.0, geo_origin=DEMO_GEO_ORIGIN,
    )  # fmt: skip
    latencies, failed = [], 0
    async with adapter:
        rover = adapter.clients["rover3"]
        for _ in range(n):
            t0 = time.perf_counter()
            try:
                await rover.command(MAV.MAV_CMD_DO_GRIPPER, (2, 1.0))
                latencies.append(1000 * (time.perf_counter() - t0))
            except ModuleUnresponsive:
                failed += 1
        stats = rover.stats.to_dict()
    return {"ok": len(latencies), "failed": failed, "latencies_ms": latencies, "link": stats}


def run(args: argparse.Namespace, profile: list[str], scratch: Path) -> dict:
    vehicles_base, adapter_base = free_udp_base(), free_udp_base()
    relay = harp(
        "link-relay", "--listen-base", str(vehicles_base), "--forward-base", str(adapter_base), *profile,
        out=scratch / "relay.log",
    )  # fmt: skip
    vehicles = harp(
        "sim-vehicles", "--base-port", str(vehicles_base), "--heartbeat-hz", "5", "--speed", str(SPEED),
        out=scratch / "vehicles.log",
    )  # fmt: skip
    try:
        result = asyncio.run(commands(adapter_base, args.commands))
    finally:
        for process in (vehicles, relay):
            process.send_signal(signal.SIGINT)
        for process in (vehicles, relay):
            process.wait(timeout=30)
    reports = [line for line in (scratch / "relay.log").read_text().splitlines() if line.startswith("{")]
    result["relay"] = json.loads(reports[-1])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--commands", type=int, default=40)
    parser.add_argument("--loss", type=float, default=0.2)
    parser.add_argument("--delay-ms", type=float, default=200.0)
    parser.add_argument("--jitter-ms", type=float, default=50.0)
    args = parser.parse_args()
    bad = ["--loss", str(args.loss), "--delay-ms", str(args.delay_ms), "--jitter-ms", str(args.jitter_ms)]
    runs = {}
    for label, profile in (("clean", []), ("bad", bad)):
        with tempfile.TemporaryDirectory() as scratch:
            runs[label] = run(args, profile, Path(scratch))
    print(f"{args.commands} DO_GRIPPER commands to rover3, default retries; bad link: {' '.join(bad)} each way")
    for label, r in runs.items():
        link, relay = r["link"], r["relay"]
        p50, p95 = (np.percentile(r["latencies_ms"], q) if r["latencies_ms"] else float("nan") for q in (50, 95))
        counted = link["lost"] / max(1, link["received"] + link["lost"])
        truth = relay.get("up_lost", 0) / max(1, relay["up_received"])
        print(
            f"  {label:5s} acknowledged {r['ok']:3d}/{args.commands} (p50 {p50:6.0f} ms, p95 {p95:6.0f} ms); rover3 "
            f"link: {link['received']} handed on, {link['out_of_order']} late, {link['dropped']} dropped, "
            f"{link['lost']} lost = {100 * counted:.1f} % (the relay lost {100 * truth:.1f} % of all it was given)"
        )
    clean, bad_run = runs["clean"], runs["bad"]
    print(
        f"  ratios bad/clean: acknowledged {bad_run['ok'] / max(1, clean['ok']):.2f}, p50 latency "
        f"{np.median(bad_run['latencies_ms']) / np.median(clean['latencies_ms']):.1f}"
    )


if __name__ == "__main__":
    main()
