"""The paper's end-to-end field mission on the simulated team, without a browser (``harp demo``).

Map (the synthetic field course), plan, mission: ground, undock, formation flight, dock, ground; then the
metrics and the log files (JSON Lines, MCAP, a ZIP of CSVs) under ``<data_dir>/exports``. With ``full``, the
paper's whole field loop: the scout first surveys the course, and the team's plan and mission are made on
the map its scan became.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi.concurrency import run_in_threadpool
from sqlalchemy import func, select

from backend.app import open_context
from backend.services import missions as mission_service
from backend.services import plans as plan_service
from backend.services.maps import load_demo_map
from backend.settings import Settings
from planner.synthetic import field_course
from storage import log_exports
from storage.metrics import compute_mission_metrics
from storage.models import DockingAttemptRecord, MapRecord

FIELD_SURVEY = {"polygon": [[0.0, 0.0], [18.0, 0.0], [18.0, 8.0], [0.0, 8.0]], "altitude_m": 3.0, "overlap": 0.3}
"""The scout's survey of the whole field course (18 x 8 m): one line at 3 m covers it."""


async def run_demo(settings: Settings, *, speed: float, seed: int, full: bool = False) -> dict[str, Any]:
    """Run the field mission and return its summary (the ``harp demo --json`` object); ``full``: survey first,
    and plan on the survey's map (the summary's ``survey`` says how the survey went)."""
    scene = field_course()
    async with open_context(settings) as ctx:
        with ctx.sessions() as session:
            map_id = session.scalar(
                select(func.min(MapRecord.id)).where(MapRecord.source_filename == "synthetic:field-course")
            )
        if map_id is None:
            map_id = (await run_in_threadpool(load_demo_map, ctx.sessions, ctx.store, force=True)).id  # type: ignore[union-attr]
        survey = None
        if full:
            survey = await _survey(ctx, map_id, list(scene.starts[0]), speed=speed, seed=seed)
            if survey["state"] != "completed" or survey["map_id"] is None:
                return {"survey": survey, "state": "not_started", "message": "the survey made no map to plan on"}
            map_id = survey["map_id"]
        with ctx.sessions() as session:
            _, terrain, fence = plan_service.load_map_terrain(session, ctx.store, map_id)
        result = await run_in_threadpool(
            plan_service.compute_plan, terrain, list(scene.goal), [list(scene.starts[0])], "harp", {}, fence
        )
        with ctx.sessions() as session, session.begin():
            plan_id = plan_service.record_plan(session, ctx.store, map_id, result).id
            mission_id = mission_service.create_mission(
                session, plan_id=plan_id, route_index=0, fleet="sim", fleet_options={"speed": speed, "seed": seed}
            ).id
        run = await ctx.missions.start(mission_id)
        assert run.task is not None
        await run.task
        summary = _summary(ctx, mission_id, result.routes[0].to_dict(), Path(settings.data_dir))
        return {"survey": survey, **summary} if full else summary


async def _survey(ctx: Any, map_id: int, home: list[float], *, speed: float, seed: int) -> dict[str, Any]:
    """Fly the scout's survey of the field course and return how it went and the map it made."""
    options = {"speed": speed, "seed": seed}
    with ctx.sessions() as session, session.begin():
        mission = await run_in_threadpool(
            mission_service.create_survey_mission, session, ctx.store, {"map_id": map_id, "home": home, **FIELD_SURVEY},
            fleet="sim", fleet_options=options,
        )  # fmt: skip
        mission_id = mission.id
    run = await ctx.missions.start(mission_id)
    assert run.task is not None
    await run.task
    with ctx.sessions() as session:
        mission = mission_service.get_mission(session, mission_id)
        made = session.get(MapRecord, mission.result_map_id) if mission.result_map_id else None
        energy = compute_mission_metrics(session, mission_id)["energy"]
        return {
            "mission_id": mission_id,
            "state": mission.state,
            "failure": mission.failure,
            "mission_time_s": round(mission.mission_time_s, 2),
            "lines": (mission.survey or {}).get("lines"),
            "planned_scout_energy_wh": (mission.survey or {}).get("energy_wh"),
            "scout_energy_wh": energy.get("executed_by_module_wh", {}).get("scout"),
            "map_id": mission.result_map_id,
            "map_quality": made.summary.get("quality") if made is not None else None,
        }


def _summary(ctx: Any, mission_id: int, route: dict[str, Any], data_dir: Path) -> dict[str, Any]:
    with ctx.sessions() as session:
        mission = mission_service.get_mission(session, mission_id)
        metrics = compute_mission_metrics(session, mission_id)
        attempts = session.scalars(
            select(DockingAttemptRecord).where(DockingAttemptRecord.mission_id == mission_id)
        ).all()
        segments = mission_service.segment_rows(session, mission_id)
    logs = {}
    for fmt, suffix in (("jsonl", "jsonl"), ("mcap", "mcap"), ("csv", "csv.zip")):
        path = data_dir / "exports" / f"mission-{mission_id}.{suffix}"
        log_exports.write_chunks(log_exports.export_mission(ctx.sessions, mission_id, fmt), path)  # type: ignore[arg-type]
        logs[fmt] = str(path)
    executed = metrics["energy"]
    by_segment = {row["index"]: row for row in metrics["energy_by_phase"]["by_segment"]}
    return {
        "mission_id": mission_id,
        "state": mission.state,
        "mission_time_s": round(mission.mission_time_s, 2),
        "segments": [
            {
                "index": s.index,
                "kind": s.kind,
                "mode": s.mode,
                "state": s.state,
                "duration_s": round((s.ended_t_s or s.started_t_s) - s.started_t_s, 2),
                **{k: v for k, v in by_segment.get(s.index, {}).items() if k.endswith("_wh") or k in _ROW_KEYS},
            }
            for s in segments
        ],
        "transitions": route["transitions"],
        "docking_attempts": [
            {"attempt": a.attempt, "touchdown_error_m": a.touchdown_error_m, "success": a.success} for a in attempts
        ],
        "autonomy_ratio": metrics["autonomy_ratio"],
        "team_energy_wh": executed.get("executed_team_wh"),
        "payload_energy_wh": executed.get("executed_payload_wh"),
        "planned_team_energy_wh": route["team_energy_wh"],
        "planned_payload_energy_wh": route["payload_energy_wh"],
        **_planned_at_attempts(route, metrics["energy_by_phase"]["by_segment"]),
        "energy_by_phase": metrics["energy_by_phase"]["by_phase"],
        "ground_length_m": route["ground_length_m"],
        "air_length_m": route["air_length_m"],
        "logs": logs,
        "database": ctx.settings.resolved_database_url,
    }


_ROW_KEYS = ("phase", "attempts")


def _planned_at_attempts(route: dict[str, Any], rows: list[dict[str, Any]]) -> dict[str, float]:
    """The route's price with each dock priced at the attempts it took instead of the expected number."""
    out = {}
    for who in ("team", "payload"):
        extra = sum(r[f"planned_at_attempts_{who}_wh"] - r[f"planned_{who}_wh"] for r in rows if "attempts" in r)
        out[f"planned_at_attempts_{who}_energy_wh"] = route[f"{who}_energy_wh"] + extra
    return out
