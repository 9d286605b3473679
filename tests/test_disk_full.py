"""A full data disk, on a real small tmpfs under a real `harp serve` (SQLite in its data folder): an upload,
a mission's writes, an export, a file written by the command line and a migration each meet it. Every case
ends with a clear answer (507, or an exit code and one line), the database intact (SQLite's integrity check),
no partial file, the server alive, and a mission held rather than lost; once space is freed, all goes on.

Mounting needs root (skipped otherwise). The uploads' multipart spool stays on the system's temporary folder,
as a deployment's data volume usually is not where /tmp lives."""

from __future__ import annotations

import itertools
import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from sqlalchemy import select

from backend.context import AppContext
from backend.services.files import ContentStore
from backend.settings import Settings
from planner.ingest import write_point_cloud
from planner.synthetic import planner_case
from storage.db import downgrade, make_engine, migrate, session_factory
from storage.models import EventRecord, TelemetrySample
from tests.mission_fixtures import seed_plan
from tests.server_process import AUTH, ROOT, free_port, poll, server_log, start_server

# Beside the browser walks, never at the same time: a server, its own PostgreSQL (or link relay and vehicles)
# and a mission take a core or more, and the walks' pages read a starved server as lost.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("browser")]

TELEMETRY_HZ = 5.0


class Disk:
    """A mounted tmpfs of a few MiB that can be filled up to a margin and freed again."""

    def __init__(self, mount: Path) -> None:
        self.mount = mount
        self.filler = mount / "filler"

    def free_bytes(self) -> int:
        stat = os.statvfs(self.mount)
        return stat.f_bavail * stat.f_frsize

    def fill(self, leave_bytes: int = 0) -> None:
        """Take all the free space but about ``leave_bytes`` with one file (in steps: what statvfs reports
        free is not all allocatable)."""
        with self.filler.open("ab") as fh:
            for step in (1 << 20, 1 << 12):
                while self.free_bytes() - step >= leave_bytes:
                    try:
                        os.posix_fallocate(fh.fileno(), fh.seek(0, os.SEEK_END), step)
                    except OSError:
                        break

    def free(self) -> None:
        self.filler.unlink(missing_ok=True)


@pytest.fixture
def disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=48m", "tmpfs", str(mount)], capture_output=True)
    if mounted.returncode:
        pytest.skip(f"a small tmpfs cannot be mounted here: {mounted.stderr.decode().strip()}")
    try:
        yield Disk(mount)
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def intact(database: Path) -> None:
    with sqlite3.connect(database) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchall() == [("ok",)]


def leftovers(data: Path) -> list[str]:
    """Temporary files a failed write could leave: uploads being spooled, content arriving, maps being saved."""
    patterns = (".upload-*", ".incoming-*", ".*.tmp")
    return sorted(str(p) for pattern in patterns for p in data.rglob(pattern))


def seeded(data: Path) -> tuple[AppContext, int]:
    settings = Settings(data_dir=data, demo_map=False)
    engine = make_engine(settings.resolved_database_url)
    migrate(engine)
    ctx = AppContext(settings=settings, engine=engine, sessions=session_factory(engine), store=ContentStore(data))
    return ctx, seed_plan(ctx)


def test_an_upload_and_a_mission_meet_a_full_disk_and_go_on_once_it_is_freed(tmp_path, disk):
    data = disk.mount / "data"
    ctx, plan_id = seeded(data)
    cloud = tmp_path / "case2.ply"
    write_point_cloud(planner_case(2).points, cloud)
    port = free_port()
    server = start_server(data, port, env={"HARP_TELEMETRY_RATE_HZ": str(TELEMETRY_HZ)})
    base = f"http://127.0.0.1:{port}/api/v1"
    try:
        # -- an upload: refused whole, nothing of it left -----------------------------------------------------
        disk.fill(leave_bytes=64 * 1024)
        with cloud.open("rb") as fh:
            refused = httpx.post(
                f"{base}/maps", files={"file": (cloud.name, fh)}, data={"resolution": "0.25"}, headers=AUTH, timeout=60
            )
        assert refused.status_code == 507, refused.text
        assert "disk is full" in refused.json()["error"] and int(refused.headers["Retry-After"]) > 0
        assert leftovers(data) == []
        assert httpx.get(f"{base}/health").status_code == 200
        assert len(httpx.get(f"{base}/maps", headers=AUTH).json()) == 1  # the seeded map only

        # -- a mission whose writes meet a full disk: held, not lost ------------------------------------------
        disk.free()
        options = {"speed": 10, "seed": 1}
        body = {"plan_id": plan_id, "fleet_options": options, "start": True}
        mid = httpx.post(f"{base}/missions", json=body, headers=AUTH).json()["id"]
        poll(f"{base}/missions/{mid}", lambda b: b["last_completed_segment"] >= 0)
        disk.fill()
        time.sleep(15)  # the whole mission's flight time at 10x: it cannot end while its records wait
        held = httpx.get(f"{base}/missions/{mid}", headers=AUTH)
        assert held.status_code == 200 and held.json()["state"] == "running", held.text
        assert httpx.get(f"{base}/health").status_code == 200
        disk.free()
        final = poll(f"{base}/missions/{mid}", lambda b: b["state"] not in ("running", "paused"), 120)
        assert final["state"] == "completed", final

        # -- an export needs no disk: served whole while it is full -------------------------------------------
        disk.fill()
        export = httpx.get(f"{base}/missions/{mid}/export", params={"format": "mcap"}, headers=AUTH, timeout=60)
        assert export.status_code == 200 and export.content[:8] == b"\x89MCAP0\r\n"
        disk.free()
        with cloud.open("rb") as fh:
            accepted = httpx.post(
                f"{base}/maps", files={"file": (cloud.name, fh)}, data={"resolution": "0.25"}, headers=AUTH, timeout=60
            )
        assert accepted.status_code == 201, accepted.text
    finally:
        server.terminate()
        server.wait(timeout=30)
    log = server_log(data, port).read_text()
    assert "Traceback" not in log, log[-3000:]
    intact(data / "harp.db")
    assert leftovers(data) == []
    with ctx.sessions() as session:
        events = session.scalars(select(EventRecord).where(EventRecord.mission_id == mid)).all()
        samples = session.execute(
            select(TelemetrySample.module, TelemetrySample.t_s).where(TelemetrySample.mission_id == mid)
        ).all()
    ctx.engine.dispose()
    seqs = sorted(e.data["seq"] for e in events if e.data.get("seq") is not None)
    assert seqs == list(range(1, len(seqs) + 1))  # every fleet event, once
    assert [e.kind for e in events].count("database_away") == 1
    assert len(samples) == len(set(samples))
    for module in {m for m, _ in samples}:
        times = sorted(t for m, t in samples if m == module)
        assert max(b - a for a, b in itertools.pairwise(times)) <= 1.5 / TELEMETRY_HZ  # no hole


def harp(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "HARP_DEMO_MAP": "false"}
    return subprocess.run(
        [sys.executable, "-m", "backend.cli", *args], env=env, cwd=cwd, capture_output=True, text=True, timeout=300
    )


def test_the_command_line_and_a_migration_meet_a_full_disk_with_one_line_and_nothing_half_done(tmp_path, disk):
    data = disk.mount / "data"
    ctx, plan_id = seeded(data)
    ctx.engine.dispose()
    cloud = tmp_path / "case2.ply"
    write_point_cloud(planner_case(2).points, cloud)

    # -- harp map and harp export writing onto a full disk: exit 2, one line, no half file ---------------------
    disk.fill(leave_bytes=16 * 1024)
    mapped = harp("map", str(cloud), "-o", str(disk.mount / "site.npz"), "--resolution", "0.25", cwd=tmp_path)
    assert mapped.returncode == 2 and "No space left" in mapped.stderr and "Traceback" not in mapped.stderr
    exported = harp(
        "export", "--plan-id", str(plan_id), "--format", "geojson", "-o", str(disk.mount / "route.geojson"),
        "--data-dir", str(data), cwd=tmp_path,
    )  # fmt: skip
    assert "Traceback" not in exported.stderr, exported.stderr
    assert not (disk.mount / "site.npz").exists() and not list(disk.mount.glob(".site.npz.*"))
    if exported.returncode != 0:  # a small file may still fit in the blocks left
        assert exported.returncode == 2 and exported.stderr.count("\n") == 1, exported.stderr
        assert "No space left" in exported.stderr or "database cannot be used" in exported.stderr
        assert not (disk.mount / "route.geojson").exists()

    # -- a migration on a full disk: refused whole, the database as it was; done once space is freed ----------
    disk.free()
    engine = make_engine(f"sqlite:///{data / 'harp.db'}")
    downgrade(engine, "0009")
    engine.dispose()
    disk.fill()
    port = free_port()
    served = subprocess.run(
        [sys.executable, "-m", "backend.cli", "serve", "--port", str(port), "--data-dir", str(data)],
        env={**os.environ, "PYTHONPATH": str(ROOT), "HARP_DEMO_MAP": "false", "HARP_BOOTSTRAP_TOKEN": AUTH_TOKEN},
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert served.returncode == 2, served.stderr[-2000:]
    assert "cannot be used" in served.stderr and "Traceback" not in served.stderr
    disk.free()  # (even reading the WAL database needs a block or two)
    intact(data / "harp.db")
    with sqlite3.connect(data / "harp.db") as connection:
        assert connection.execute("SELECT version_num FROM alembic_version").fetchall() == [("0009",)]
    server = start_server(data, port)
    try:
        assert httpx.get(f"http://127.0.0.1:{port}/api/v1/plans/{plan_id}", headers=AUTH).status_code == 200
    finally:
        server.terminate()
        server.wait(timeout=30)
    with sqlite3.connect(data / "harp.db") as connection:
        assert connection.execute("SELECT version_num FROM alembic_version").fetchall() == [("0010",)]
    intact(data / "harp.db")


AUTH_TOKEN = AUTH["Authorization"].removeprefix("Bearer ")
