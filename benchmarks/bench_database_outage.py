"""What a PostgreSQL outage in the middle of a mission costs: a real ``harp serve`` on a PostgreSQL server of
its own flies the demo field course, the server is stopped for ``--outage`` seconds while the team flies,
and started again.

The baseline is the same mission without an outage, in the same process before it. Printed for each: the
mission's end state and wall time, the stored telemetry (rows; the widest gap between two samples of a module,
in mission seconds), the fleet events (stored, and whether their sequence numbers run 1..N once each), and
for the outage what the API answered meanwhile and how long the team held at a command's end.

    .venv/bin/python benchmarks/bench_database_outage.py [--outage 10] [--speed 4]
"""

from __future__ import annotations

import argparse
import collections
import itertools
import shutil
import sys
import tempfile
import time
from pathlib import Path

import httpx
from bench_server import AUTH, free_port, serve  # the script's own folder is on sys.path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sqlalchemy import select  # noqa: E402

from planner.synthetic import field_course  # noqa: E402
from storage.db import make_engine  # noqa: E402
from storage.models import EventRecord, TelemetrySample  # noqa: E402
from tests.pg_cluster import Cluster, server_binaries  # noqa: E402

TELEMETRY_HZ = 20.0  # bench_server's HARP_TELEMETRY_RATE_HZ


def fly(cluster: Cluster, scratch: Path, speed: float, outage_s: float) -> dict:
    port = free_port()
    server = serve(scratch, port, database_url=cluster.url)
    base = f"http://127.0.0.1:{port}/api/v1"
    answers: collections.Counter[int] = collections.Counter()
    try:
        with httpx.Client(base_url=base, timeout=30, headers=AUTH) as client:
            scene = field_course()
            map_id = client.get("/maps").json()["maps"][0]["id"]
            body = {"map_id": map_id, "goal": list(scene.goal), "starts": [list(scene.starts[0])]}
            plan = client.post("/plans", json=body).json()["id"]
            body = {"plan_id": plan, "fleet_options": {"speed": speed, "seed": 1}, "start": True}
            mission = client.post("/missions", json=body).json()["id"]
            started = time.monotonic()
            while client.get(f"/missions/{mission}").json()["last_completed_segment"] < 0:
                time.sleep(0.1)
            if outage_s > 0:
                cluster.stop()
                away = time.monotonic()
                while time.monotonic() - away < outage_s:
                    answers[httpx.get(f"{base}/missions/{mission}", headers=AUTH, timeout=30).status_code] += 1
                    time.sleep(0.25)
                cluster.start()
            while True:
                try:
                    state = client.get(f"/missions/{mission}").json()["state"]
                except httpx.HTTPError:
                    state = "?"
                if state in ("completed", "failed", "aborted", "paused", "interrupted"):
                    break
                time.sleep(0.2)
            wall_s = time.monotonic() - started
    finally:
        server.terminate()
        server.wait(timeout=30)
    engine = make_engine(cluster.url)
    with engine.connect() as connection:
        samples = connection.execute(
            select(TelemetrySample.module, TelemetrySample.t_s).where(TelemetrySample.mission_id == mission)
        ).all()
        events = connection.execute(
            select(EventRecord.kind, EventRecord.data).where(EventRecord.mission_id == mission)
        ).all()
    engine.dispose()
    gaps = [
        max((b - a for a, b in itertools.pairwise(sorted(t for m, t in samples if m == module))), default=0.0)
        for module in {m for m, _ in samples}
    ]
    seqs = sorted(d["seq"] for _, d in events if d.get("seq") is not None)
    back = [d for k, d in events if k == "database_back"]
    return {
        "state": state,
        "wall_s": wall_s,
        "rows": len(samples),
        "widest_gap_s": max(gaps, default=0.0),
        "events": len(events),
        "seq_1_to_n_once": seqs == list(range(1, len(seqs) + 1)),
        "answers": dict(answers),
        "away_s": back[0]["away_s"] if back else 0.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--outage", type=float, default=10.0, help="seconds PostgreSQL is stopped")
    parser.add_argument("--speed", type=float, default=4.0, help="the simulated team's speed factor")
    args = parser.parse_args()
    binaries = server_binaries()
    if binaries is None:
        raise SystemExit("no PostgreSQL server binaries: run scripts/postgres.sh once to install them")
    runs = {}
    for label, outage in (("baseline", 0.0), ("outage", args.outage)):
        folder = Path(tempfile.mkdtemp(prefix="harp-pg-bench-"))
        try:
            cluster = Cluster(folder, binaries)
            cluster.start()
            try:
                runs[label] = fly(cluster, folder / "data", args.speed, outage)
            finally:
                cluster.stop("immediate")
        finally:
            shutil.rmtree(folder, ignore_errors=True)
    base, hit = runs["baseline"], runs["outage"]
    period = 1 / TELEMETRY_HZ
    print(f"PostgreSQL stopped {args.outage:.0f} s under a mission at {args.speed:g}x (telemetry {TELEMETRY_HZ:g} Hz)")
    for label, run in runs.items():
        print(
            f"  {label:8s} {run['state']:9s} wall {run['wall_s']:5.1f} s  telemetry {run['rows']:6d} rows, widest gap "
            f"{run['widest_gap_s']:.3f} s ({run['widest_gap_s'] / period:.2f} periods)  events {run['events']:4d}, "
            f"seq 1..N once: {run['seq_1_to_n_once']}"
        )
    print(f"  API during the outage: {hit['answers']}; the journal waited {hit['away_s']:.1f} s")
    print(
        f"  ratios outage/baseline: wall {hit['wall_s'] / base['wall_s']:.2f}, telemetry rows "
        f"{hit['rows'] / base['rows']:.2f}, widest gap {hit['widest_gap_s'] / base['widest_gap_s']:.2f}"
    )


if __name__ == "__main__":
    main()
