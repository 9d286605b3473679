"""``harp export`` / ``harp survey`` and the /exports endpoints, on a plan file and on a stored plan."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from typer.testing import CliRunner

from backend.cli import app as cli
from backend.errors import install_error_handlers
from backend.routers import exports
from fleet.field_files import geojson_problems, plan_problems, read_geotiff
from planner.synthetic import DEMO_GEO_ORIGIN, field_course, scene_map
from storage.models import PlanRecord
from tests.api_fixtures import ADMIN_TOKEN
from tests.mission_fixtures import FIELD_ROUTE, seed_plan

runner = CliRunner()


@pytest.fixture
def plan_file(tmp_path):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps({"routes": [FIELD_ROUTE.to_dict()], "geo_origin": DEMO_GEO_ORIGIN.to_dict()}))
    return path


@pytest.fixture(scope="module")
def map_file(tmp_path_factory):
    return scene_map(field_course()).save(tmp_path_factory.mktemp("map") / "field.npz")


def test_export_a_plan_file_in_every_format(tmp_path, plan_file, map_file):
    out = runner.invoke(cli, ["export", str(plan_file), "--format", "qgc", "-o", str(tmp_path / "qgc"), "--json"])
    assert out.exit_code == 0, out.output
    written = json.loads(out.stdout)["files"]
    assert len(written) == 5 and all(plan_problems(json.loads(Path(f).read_text())) == [] for f in written)
    out = runner.invoke(cli, ["export", str(plan_file), "-f", "wpl", "-o", str(tmp_path / "wpl"), "--module", "rover4"])
    assert out.exit_code == 0 and (tmp_path / "wpl" / "rover4_leg1.waypoints").read_text().startswith("QGC WPL 110\n")
    out = runner.invoke(cli, ["export", str(plan_file), "-f", "geojson", "-o", str(tmp_path / "route.geojson")])
    assert out.exit_code == 0 and geojson_problems(json.loads((tmp_path / "route.geojson").read_text())) == []
    ctg = tmp_path / "ctg.npz"
    shape = scene_map(field_course()).shape
    np.savez(ctg, cost_to_go_ground=np.full(shape, 2.0), cost_to_go_air=np.full(shape, np.inf))
    tif = tmp_path / "layers.tif"
    args = ["export", str(plan_file), "-f", "geotiff", "--map", str(map_file), "--cost-to-go", str(ctg), "-o", str(tif)]
    out = runner.invoke(cli, [*args, "--layers", "elevation,cost_to_go_air"])
    assert out.exit_code == 0, out.output
    layers, _, crs = read_geotiff(tif)
    assert list(layers) == ["elevation", "cost_to_go_air"] and np.isinf(layers["cost_to_go_air"]).all() and crs


def test_export_errors_are_one_line_and_exit_2(tmp_path, plan_file):
    no_origin = tmp_path / "bare.json"
    no_origin.write_text(json.dumps(FIELD_ROUTE.to_dict()))
    out = runner.invoke(cli, ["export", str(no_origin), "-f", "qgc", "-o", str(tmp_path / "x")])
    assert out.exit_code == 2 and "geo origin is unknown" in out.output
    out = runner.invoke(cli, ["export", str(plan_file), "-f", "kml"])
    assert out.exit_code == 2 and "unknown --format 'kml'" in out.output
    out = runner.invoke(cli, ["export", str(plan_file), "-f", "qgc", "--module", "scout", "-o", str(tmp_path / "y")])
    assert out.exit_code == 2 and "not by scout" in out.output


def test_survey_command(tmp_path, map_file):
    out = runner.invoke(
        cli, ["survey", "0,0;18,0;18,8;0,8", "--map", str(map_file), "--overlap", "0.5", "--spacing", "3", "--json",
              "-o", str(tmp_path / "survey.plan")],
    )  # fmt: skip
    # 3 m lines at 50 % overlap fly at 1.73 m: too low over the course's 0.55 m boxes, with 1.5 m to keep
    assert (
        out.exit_code == 2 and "too low for what stands at" in out.output and "at 1.73 m above its home" in out.output
    )
    raised = runner.invoke(
        cli, ["survey", "0,0;18,0;18,8;0,8", "--map", str(map_file), "--overlap", "0.5", "--spacing", "3", "--json",
              "--raise-altitude", "-o", str(tmp_path / "survey.plan")],
    )  # fmt: skip
    assert raised.exit_code == 0, raised.output
    figures = json.loads(raised.stdout)
    assert figures["line_spacing_m"] == 3.0 and figures["lines"] == 2  # the same lines, higher
    assert figures["altitude_raised_from_m"] == pytest.approx(1.732, abs=1e-3) and figures["altitude_m"] == 2.2
    plan = json.loads((tmp_path / "survey.plan").read_text())
    assert plan_problems(plan) == []
    waypoints = [i for i in plan["mission"]["items"] if i["command"] == 16]  # MAV_CMD_NAV_WAYPOINT
    assert waypoints and {i["params"][6] for i in waypoints} == {2.2}


def test_survey_command_flies_the_simulated_scout_and_its_scan_maps_and_plans_on_the_ground(tmp_path, map_file):
    scan = tmp_path / "scan.ply"
    out = runner.invoke(
        cli, ["survey", "0,0;18,0;18,8;0,8", "--map", str(map_file), "--altitude", "3", "--home", "1,1",
              "--fly-sim", str(scan), "--json", "-o", str(tmp_path / "survey.plan")],
    )  # fmt: skip
    assert out.exit_code == 0, out.output
    figures = json.loads(out.stdout)
    assert figures["points"] > 40_000 and figures["cloud"] == str(scan) and figures["scout_energy_wh"] > 0
    made = runner.invoke(cli, ["map", str(scan), "-o", str(tmp_path / "scan.npz"), "--json"])
    assert made.exit_code == 0, made.output
    assert json.loads(made.stdout)["quality"]["coverage"] > 0.95
    planned = runner.invoke(cli, ["plan", str(tmp_path / "scan.npz"), "--start", "1,1.5", "--goal", "16.5,6", "--json"])
    assert planned.exit_code == 0, planned.output
    assert json.loads(planned.stdout)["routes"][0]["feasible"]


def test_survey_command_refuses_what_a_survey_mission_refuses(tmp_path, map_file):
    outside = runner.invoke(cli, ["survey", "0,0;30,0;18,8;0,8", "--map", str(map_file), "-o", str(tmp_path / "a")])
    assert outside.exit_code == 2 and "vertex 1 (30.00, 0.00) m lies outside the map" in outside.output
    bow_tie = runner.invoke(cli, ["survey", "1,1;9,7;9,1;1,7", "--map", str(map_file), "-o", str(tmp_path / "b")])
    assert bow_tie.exit_code == 2 and "crosses itself" in bow_tie.output
    no_map = runner.invoke(cli, ["survey", "0,0;9,0;9,7", "--geo-origin", "36,-78", "--fly-sim", str(tmp_path / "c")])
    assert no_map.exit_code == 2 and "--fly-sim needs --map" in no_map.output


def _api(ctx) -> TestClient:
    app = FastAPI()
    install_error_handlers(app)
    app.state.ctx = ctx
    app.include_router(exports.router, prefix="/api/v1")
    return TestClient(app, headers={"Authorization": f"Bearer {ADMIN_TOKEN}"})


def test_stored_plan_exports_over_rest_and_cli(api, tmp_path, monkeypatch):
    _, ctx = api
    plan_id = seed_plan(ctx)
    with ctx.sessions() as session, session.begin():
        plan = session.get(PlanRecord, plan_id)
        shape = (plan.map.rows, plan.map.cols)
        plan.cost_to_go_hash = ctx.store.put_arrays(
            "cost_to_go", {"cost_to_go_ground": np.ones(shape), "cost_to_go_air": np.full(shape, 3.0)}
        )
    client = _api(ctx)
    r = client.get(f"/api/v1/exports/plans/{plan_id}/qgc", params={"module": "rover3"})
    assert r.status_code == 200 and 'filename="rover3_leg1.plan"' in r.headers["content-disposition"]
    assert plan_problems(r.json()) == []
    r = client.get(f"/api/v1/exports/plans/{plan_id}/wpl", params={"module": "payload"})
    assert r.status_code == 200 and r.text.startswith("QGC WPL 110")
    r = client.get(f"/api/v1/exports/plans/{plan_id}/geojson")
    assert r.headers["content-type"] == "application/geo+json" and geojson_problems(r.json()) == []
    r = client.get(f"/api/v1/exports/plans/{plan_id}/geotiff", params={"layers": "cost_to_go_air,unsafe_landing"})
    assert r.status_code == 200
    (tmp_path / "p.tif").write_bytes(r.content)
    layers, _, _ = read_geotiff(tmp_path / "p.tif")
    assert list(layers) == ["cost_to_go_air", "unsafe_landing"] and (layers["cost_to_go_air"] == 3.0).all()
    with ctx.sessions() as session:
        map_id = session.get(PlanRecord, plan_id).map_id
    assert client.get(f"/api/v1/exports/maps/{map_id}/geotiff").status_code == 200
    r = client.post(
        "/api/v1/exports/survey", json={"map_id": map_id, "polygon_m": [[0, 0], [18, 0], [18, 8]], "altitude_m": 3}
    )
    assert (
        r.status_code == 200 and plan_problems(r.json()) == [] and json.loads(r.headers["x-harp-survey"])["lines"] >= 1
    )
    low = {"map_id": map_id, "polygon_m": [[0, 0], [18, 0], [18, 8]], "altitude_m": 1.5}  # the boxes need 2.1 m
    r = client.post("/api/v1/exports/survey", json=low)
    assert r.status_code == 422 and "too low for what stands at" in r.json()["error"], r.text
    r = client.post("/api/v1/exports/survey", json={**low, "raise_altitude": True})
    figures = json.loads(r.headers["x-harp-survey"])
    assert r.status_code == 200 and figures["altitude_raised_from_m"] == 1.5 and figures["altitude_m"] >= 2.0
    assert client.get("/api/v1/exports/plans/999/qgc").status_code == 404
    assert client.get(f"/api/v1/exports/plans/{plan_id}/qgc", params={"leg": 2}).status_code == 422
    assert client.post("/api/v1/exports/survey", json={"polygon_m": [[0, 0], [1, 0], [1, 1]]}).status_code == 422
    for hostile, message in (
        ({"polygon_lonlat": []}, "at least 3"),
        ({"polygon_lonlat": [[0, 0], [0, 95], [1, 1]]}, "lat in [-90, 90]"),
        ({"polygon_m": [[0, 0], [18, 0], [18, 8]], "map_id": map_id, "line_spacing_m": 1e-6}, "at most 2,000"),
    ):
        r = client.post("/api/v1/exports/survey", json=hostile)
        assert r.status_code == 422 and message in r.text, r.text
    # the same stored plan through the CLI
    monkeypatch.setenv("HARP_DATABASE_URL", ctx.settings.resolved_database_url)
    out = runner.invoke(
        cli, ["export", "--plan-id", str(plan_id), "--data-dir", str(ctx.settings.data_dir), "-f", "geojson",
              "-o", str(tmp_path / "stored.geojson")],
    )  # fmt: skip
    assert out.exit_code == 0, out.output
    assert geojson_problems(json.loads((tmp_path / "stored.geojson").read_text())) == []
