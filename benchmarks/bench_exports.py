"""Export throughput: one mission with N telemetry rows (6 modules at 20 Hz, with geo) in every format.

Prints rows per second and output size per format, the ratio of each export's time to a floor measured in the
same run (fetching the same rows with ``yield_per`` and doing nothing with them), and the process's peak RSS
growth (streaming keeps it flat; loading the rows would add hundreds of MB at 200 k rows).

    .venv/bin/python benchmarks/bench_exports.py [--rows 200000] [--url postgresql+psycopg://...]
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import Float, case, cast, insert, literal, select, text

from storage.db import make_engine, migrate, session_factory, sqlite_url, transaction
from storage.log_exports import BATCH_ROWS, export_mission, export_table
from storage.models import MapRecord, MissionRecord, PlanRecord, TelemetrySample

MODULES = ("scout", "rover1", "rover2", "rover3", "rover4", "payload")


def empty_mission(factory, state: str = "completed") -> int:
    """A mission row (on a one-cell map and an empty plan) for benchmarks to fill."""
    with transaction(factory) as session:
        terrain = MapRecord(
            name="bench",
            source_filename="bench.ply",
            content_hash="0" * 64,
            rows=1,
            cols=1,
            resolution_m=1.0,
            origin_x=0.0,
            origin_y=0.0,
            summary={},
            meta={},
        )
        session.add(terrain)
        session.flush()
        plan = PlanRecord(map_id=terrain.id, platform="harp", goal=[0, 0], starts=[], params={}, routes=[])
        session.add(plan)
        session.flush()
        mission = MissionRecord(
            plan_id=plan.id, map_id=plan.map_id, fleet="sim", state=state, started_at=datetime.now(UTC)
        )
        session.add(mission)
        session.flush()
        return mission.id


def seed(factory, engine, rows: int) -> int:
    mission_id = empty_mission(factory)
    seq = select(literal(0).label("n")).cte("seq", recursive=True)
    seq = seq.union_all(select(seq.c.n + 1).where(seq.c.n < rows - 1))
    k = seq.c.n
    values = {
        "mission_id": literal(mission_id),
        "t_s": cast(k / 6, Float) * 0.05,
        "module": case(*((k % 6 == i, m) for i, m in enumerate(MODULES[:-1])), else_=MODULES[-1]),
        "x_m": cast(k, Float) * 0.001,
        "y_m": literal(1.0),
        "z_m": literal(2.0),
        "yaw_deg": literal(45.0),
        "mode": literal("flying"),
        "battery_fraction": literal(0.5),
        "energy_used_wh": cast(k, Float) * 1e-4,
        "link_ok": literal(True),
        "lat_deg": literal(47.0),
        "lon_deg": literal(8.0),
        "alt_m": literal(400.0),
    }
    with engine.begin() as connection:
        connection.execute(insert(TelemetrySample.__table__).from_select(list(values), select(*values.values())))
    return mission_id


def floor_s(engine, mission_id: int) -> float:
    t0 = time.perf_counter()
    with engine.connect() as connection:
        stmt = select(TelemetrySample.__table__).where(TelemetrySample.mission_id == mission_id)
        for _ in connection.execute(stmt, execution_options={"yield_per": BATCH_ROWS}):
            pass
    return time.perf_counter() - t0


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", type=int, default=200_000)
    parser.add_argument("--url", default=None, help="database URL (default: a temporary SQLite file)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        engine = make_engine(args.url or sqlite_url(Path(folder) / "bench.db"))
        if engine.dialect.name == "postgresql":
            with engine.begin() as connection:
                connection.execute(text("DROP SCHEMA IF EXISTS bench_exports CASCADE; CREATE SCHEMA bench_exports"))
            engine.dispose()
            engine = make_engine(args.url, connect_args={"options": "-csearch_path=bench_exports"})
        migrate(engine)
        factory = session_factory(engine)
        mission_id = seed(factory, engine, args.rows)
        floor = floor_s(engine, mission_id)
        print(f"{engine.dialect.name}, {args.rows} telemetry rows; floor (fetch only) {floor:.2f} s")
        rss_before = peak_rss_mb()
        runs = {
            "table csv": lambda: export_table(factory, "telemetry", "csv"),
            "table jsonl": lambda: export_table(factory, "telemetry", "jsonl"),
            "mission csv (zip)": lambda: export_mission(factory, mission_id, "csv"),
            "mission jsonl": lambda: export_mission(factory, mission_id, "jsonl"),
            "mission mcap": lambda: export_mission(factory, mission_id, "mcap"),
        }
        for name, run in runs.items():
            t0 = time.perf_counter()
            size = sum(len(chunk) for chunk in run())
            seconds = time.perf_counter() - t0
            print(
                f"{name:18s} {args.rows / seconds:>10,.0f} rows/s  {seconds:6.2f} s  {size / 1e6:8.1f} MB"
                f"  {seconds / floor:5.1f}x floor"
            )
        print(f"peak RSS growth during the exports: {peak_rss_mb() - rss_before:.1f} MB")
        if engine.dialect.name == "postgresql":
            with engine.begin() as connection:
                connection.execute(text("DROP SCHEMA bench_exports CASCADE"))
        engine.dispose()


if __name__ == "__main__":
    main()
