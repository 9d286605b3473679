"""The terrain defaults are written once (``TerrainParams``): `harp map` and the upload form take theirs."""

from __future__ import annotations

import typer

from backend.cli import app as cli
from planner.terrain import TerrainParams

# option of `harp map` or field of the upload form -> the TerrainParams field it sets
CLI = {
    "min_returns": "min_returns",
    "target_returns": "target_returns_per_cell",
    "smoothing_radius": "smoothing_radius_m",
    "max_hole_cells": "max_hole_cells",
    "max_landing_hole": "max_landing_hole_m2",
    "max_ground_gap": "max_ground_gap_m",
    "max_step": "max_step_m",
    "max_slope": "max_slope_deg",
    "max_roughness": "max_landing_roughness_m",
    "max_landing_slope": "max_landing_slope_deg",
    "max_cells": "max_cells",
    "smrf_cell": "ground_cell_m",
    "smrf_slope": "ground_slope",
    "smrf_window": "ground_window_m",
    "smrf_threshold": "ground_threshold_m",
    "smrf_scalar": "ground_scalar",
    "ground_filter": "ground_filter",
}
FORM = [
    "min_returns",
    "target_returns_per_cell",
    "smoothing_radius_m",
    "max_hole_cells",
    "max_landing_hole_m2",
    "max_ground_gap_m",
    "ground_filter",
    "ground_cell_m",
    "ground_slope",
    "ground_window_m",
    "ground_threshold_m",
    "ground_scalar",
    "max_step_m",
    "max_slope_deg",
    "max_landing_roughness_m",
    "max_landing_slope_deg",
]


def test_harp_map_defaults_are_the_terrain_parameters():
    defaults = TerrainParams()
    params = {p.name: p.default for p in typer.main.get_command(cli).commands["map"].params}  # type: ignore[attr-defined]
    assert {name: params[name] for name in CLI} == {name: getattr(defaults, field) for name, field in CLI.items()}
    assert float(params["resolution"]) == defaults.resolution_m


def test_the_upload_forms_defaults_are_the_terrain_parameters(api):
    client, _ = api
    schema = client.get("/openapi.json").json()
    ref = schema["paths"]["/api/v1/maps"]["post"]["requestBody"]["content"]["multipart/form-data"]["schema"]["$ref"]
    form = schema["components"]["schemas"][ref.rsplit("/", 1)[1]]["properties"]
    defaults = TerrainParams()
    assert {name: form[name]["default"] for name in FORM} == {name: getattr(defaults, name) for name in FORM}
    assert float(form["resolution"]["default"]) == defaults.resolution_m
