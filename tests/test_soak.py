"""Missions back to back: the server's memory and the database's growth per mission stay bounded (no leak of
runs, subscriptions or planners, no runaway rows). A fixed number of missions, however fast the machine."""

from __future__ import annotations

import gc

import pytest
from sqlalchemy import func, select

from storage.models import EventRecord, TelemetrySample
from tests.mission_fixtures import create, seed_plan, wait_for

MISSIONS = 6


def rss_bytes() -> int:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS")


@pytest.mark.slow
def test_back_to_back_missions_stay_bounded(api):
    client, ctx = api
    plan_id = seed_plan(ctx)
    rss, rows = [], []
    for k in range(MISSIONS):
        mission = create(client, plan_id, seed=k)
        assert wait_for(client, mission["id"], {"completed", "failed", "paused"})["state"] == "completed"
        gc.collect()
        rss.append(rss_bytes())
        with ctx.sessions() as session:
            rows.append(
                session.scalar(select(func.count()).select_from(TelemetrySample))
                + session.scalar(select(func.count()).select_from(EventRecord))
            )
    assert ctx.missions.runs == {}  # every finished run was let go
    growth = (rss[-1] - rss[1]) / (len(rss) - 2)
    assert growth < 8 * 2**20, f"memory grows {growth / 2**20:.1f} MiB per mission"
    per_mission = [b - a for a, b in zip([0, *rows], rows, strict=False)]
    assert max(per_mission) < 2 * min(per_mission), per_mission  # rows per mission do not creep up
