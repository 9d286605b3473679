"""Mission replay: how long a finished 10-minute mission recorded at 20 Hz takes to start replaying, and to
scrub to any moment, against the floor of reading its rows in the same process.

A mission of ``--minutes`` (default 10) at ``--hz`` (default 20) frames per second, six modules each frame
(12,000 frames, 72,000 telemetry rows), 300 events and five commands, is written into a fresh SQLite file of
a real app (TestClient, the whole ASGI stack). Then:

- start: ``GET /missions/{id}/replay`` (read, arrange in columns, encode) and the client's JSON decode,
  against the floor of one ``SELECT`` of the mission's telemetry rows with the stdlib ``sqlite3`` module;
- scrub: ``PUT /viewer/replay`` at ``--scrubs`` random moments (the 3-D view's modules and trails redrawn
  there; the page's own part is a binary search), median, 95th percentile and worst, against ``GET /viewer``
  (the same stack, nothing drawn).

Run: ``.venv/bin/python benchmarks/bench_replay.py [--minutes 10] [--hz 20] [--scrubs 40]``. Not a test.
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fastapi.testclient import TestClient  # noqa: E402

from backend.app import create_app  # noqa: E402
from backend.services.maps import record_map  # noqa: E402
from backend.settings import Settings  # noqa: E402
from fleet.geometry import MODULES  # noqa: E402
from planner.synthetic import field_course, scene_map  # noqa: E402
from storage.models import EventRecord, MissionRecord, PlanRecord, SegmentExecution, TelemetrySample  # noqa: E402

TOKEN = "harp_bench-admin-token-0123456789abcdef"


def _mission(ctx, minutes: float, hz: float) -> int:
    """A finished mission of ``minutes`` at ``hz``: the team drives, flies and drives along the field course."""
    frames = int(minutes * 60 * hz)
    t = np.arange(frames) / hz
    with ctx.sessions() as session, session.begin():
        terrain = record_map(session, ctx.store, scene_map(field_course()), None, name="field", source_filename="f")
        plan = PlanRecord(map_id=terrain.id, platform="harp", goal=[16.5, 6.0], starts=[[1.0, 1.5]], params={},
                          routes=[])  # fmt: skip
        session.add(plan)
        session.flush()
        mission = MissionRecord(plan_id=plan.id, map_id=terrain.id, fleet="sim", state="completed",
                                mission_time_s=float(t[-1]))  # fmt: skip
        session.add(mission)
        session.flush()
        mission_id = mission.id
        phase = np.minimum(4, (5 * t / t[-1]).astype(int))
        for k, name in enumerate(MODULES):
            x = 1.0 + 15.5 * t / t[-1] + 0.3 * k
            z = np.where((phase >= 1) & (phase <= 3), 2.0, 0.0)
            session.bulk_insert_mappings(TelemetrySample, [  # type: ignore[arg-type]
                {"mission_id": mission_id, "t_s": float(tt), "module": name, "x_m": float(xx), "y_m": 1.5 + 0.1 * k,
                 "z_m": float(zz), "yaw_deg": 0.0, "mode": "flying" if zz > 0 else "assembled",
                 "battery_fraction": 1.0 - 0.3 * float(tt) / float(t[-1]), "energy_used_wh": 0.01 * float(tt),
                 "link_ok": True, "locks": [True] * (4 if name == "payload" else 1)}
                for tt, xx, zz in zip(t, x, z, strict=True)
            ])  # fmt: skip
        bounds = np.linspace(0, t[-1], 6)
        kinds = ["drive_assembled", "undock", "fly_formation", "dock", "drive_assembled"]
        session.add_all([SegmentExecution(mission_id=mission_id, index=i, kind=kind, state="succeeded",
                                          started_t_s=float(bounds[i]), ended_t_s=float(bounds[i + 1]))
                         for i, kind in enumerate(kinds)])  # fmt: skip
        session.add_all([EventRecord(mission_id=mission_id, t_s=float(tt), kind="segment_progress", data={"k": i})
                         for i, tt in enumerate(np.linspace(0, t[-1], 300))])  # fmt: skip
    return mission_id


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--hz", type=float, default=20.0)
    parser.add_argument("--scrubs", type=int, default=40)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(data_dir=Path(tmp), demo_map=False, bootstrap_token=TOKEN)
        with TestClient(create_app(settings), headers={"Authorization": f"Bearer {TOKEN}"}) as client:
            ctx = client.app.state.ctx
            t0 = time.perf_counter()
            mission_id = _mission(ctx, args.minutes, args.hz)
            print(f"wrote a {args.minutes:g}-minute mission at {args.hz:g} Hz in {time.perf_counter() - t0:.1f} s")
            database = ctx.settings.resolved_database_url.removeprefix("sqlite:///")
            floors, starts = [], []
            for _ in range(3):
                t0 = time.perf_counter()
                with sqlite3.connect(database) as db:
                    rows = db.execute("SELECT * FROM telemetry WHERE mission_id = ?", (mission_id,)).fetchall()
                floors.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                response = client.get(f"/api/v1/missions/{mission_id}/replay")
                replay = json.loads(response.content)
                starts.append(time.perf_counter() - t0)
            frames = len(replay["t_s"])
            print(f"replay: {frames:,} frames x {len(replay['modules'])} modules ({len(rows):,} rows), "
                  f"{len(response.content) / 2**20:.1f} MiB of JSON")  # fmt: skip
            start, floor = min(starts), min(floors)
            print(f"start:  {1000 * start:7.1f} ms (best of 3; target 1000 ms); floor, one SELECT of the rows: "
                  f"{1000 * floor:.1f} ms; ratio {start / floor:.1f}x")  # fmt: skip
            moments = np.random.default_rng(0).uniform(0, replay["duration_s"], args.scrubs)
            client.put("/api/v1/viewer/replay", json={"mission_id": mission_id, "t_s": 0.0})  # reads it once
            scrubs, bare = [], []
            for moment in moments:
                t0 = time.perf_counter()
                assert client.put(
                    "/api/v1/viewer/replay", json={"mission_id": mission_id, "t_s": float(moment)}
                ).is_success
                scrubs.append(1000 * (time.perf_counter() - t0))
                t0 = time.perf_counter()
                client.get("/api/v1/viewer")
                bare.append(1000 * (time.perf_counter() - t0))
            p95, median, base = float(np.percentile(scrubs, 95)), statistics.median(scrubs), statistics.median(bare)
            print(f"scrub:  median {median:.1f} ms, 95th percentile {p95:.1f} ms, worst {max(scrubs):.1f} ms over "
                  f"{args.scrubs} moments (target 200 ms); GET /viewer {base:.1f} ms; "
                  f"ratio {median / base:.1f}x")  # fmt: skip


if __name__ == "__main__":
    main()
