"""Exports for field tools (QGroundControl, Mission Planner, QGIS): the shared core of ``harp export`` and the
``/exports`` API. The file formats themselves live in :mod:`fleet.field_files`.

Formats:

- ``qgc``: one QGroundControl ``.plan`` per module and aerial leg (``{module}_leg{n}.plan``), its geofence the
  map's extent and its rally points the route's transition sites;
- ``wpl``: the same missions as ``QGC WPL 110`` text (``.waypoints``);
- ``geojson``: every route's segments and transitions;
- ``geotiff``: the terrain layers and, when the plan kept them, the two cost-to-go layers.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from sqlalchemy.orm import Session

from backend.errors import InvalidInput, NotFound
from backend.services.files import ContentStore
from backend.services.maps import get_map_record, load_terrain
from fleet import field_files as files
from fleet.geometry import MODULES, TEAM
from fleet.mavlink.frames import MapFrame
from fleet.mavlink.missions import aerial_legs, leg_mission, survey_mission
from planner.geo import GeoOrigin
from planner.route import Route
from planner.survey import LidarFootprint, survey_pattern
from planner.terrain import TerrainMap
from storage.models import PlanRecord

FORMATS: tuple[str, ...] = ("qgc", "wpl", "geojson", "geotiff")


@dataclass(frozen=True)
class ExportFile:
    """One exported file: name, media type and bytes."""

    filename: str
    media_type: str
    content: bytes


def routes_from_json(data: Any) -> list[Route]:
    """The routes of a plan JSON: ``{"routes": [...]}`` (``harp plan --json``, a stored plan) or one route."""
    if isinstance(data, dict) and "routes" in data:
        raw = data["routes"]
    elif isinstance(data, dict) and "segments" in data:
        raw = [data]
    else:
        raise InvalidInput('a plan JSON must hold "routes" (a list of routes) or be one route with "segments"')
    try:
        return [Route.from_dict(r) for r in raw]
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInput(f"a route in the plan JSON is malformed: {exc}") from None


def geo_origin_from_json(data: Any) -> GeoOrigin | None:
    """A geo origin carried by a plan JSON (``geo_origin`` at the top or under ``map``), if any."""
    if not isinstance(data, dict):
        return None
    raw = data.get("geo_origin") or (data.get("map") or {}).get("geo_origin")
    return GeoOrigin.from_dict(raw) if raw else None


def mission_files(
    routes: Sequence[Route],
    fmt: Literal["qgc", "wpl"],
    origin: GeoOrigin,
    *,
    route_index: int = 0,
    modules: Sequence[str] | None = None,
    terrain: TerrainMap | None = None,
    speed_mps: float | None = None,
) -> list[ExportFile]:
    """Each chosen module's aerial-leg missions of route ``route_index`` as ``.plan`` or ``.waypoints`` files."""
    route = _route(routes, route_index)
    chosen = list(modules) if modules else list(TEAM)
    bad = [m for m in chosen if m not in TEAM]
    if bad:
        raise InvalidInput(f"aerial legs are flown by {', '.join(TEAM)}; not by {', '.join(bad)}")
    frame = MapFrame(origin)
    legs = [leg for leg in aerial_legs(route) if leg.module in chosen]
    if not legs:
        raise InvalidInput(f"route {route_index} has no air segment: there is no mission to export")
    fence = _fence(terrain, frame)
    rally = [_rally(t.x, t.y, frame) for t in route.transitions]
    out = []
    numbers: dict[str, int] = {}
    for leg in legs:
        numbers[leg.module] = n = numbers.get(leg.module, 0) + 1
        items = leg_mission(leg, frame, speed_mps=speed_mps)
        home = frame.to_global(tuple(float(v) for v in leg.takeoff_m))  # type: ignore[arg-type]
        if fmt == "qgc":
            plan = files.qgc_plan(items, home=home, fence_polygon=fence, rally_points=rally)
            out.append(ExportFile(f"{leg.module}_leg{n}.plan", "application/json", _json_bytes(plan)))
        else:
            text = files.qgc_wpl(items, home=home)
            out.append(ExportFile(f"{leg.module}_leg{n}.waypoints", "text/plain", text.encode()))
    return out


def _route(routes: Sequence[Route], index: int) -> Route:
    if not 0 <= index < len(routes):
        raise InvalidInput(f"route_index {index} is out of range: the plan has {len(routes)} route(s)")
    route = routes[index]
    if not route.feasible:
        raise InvalidInput(f"route {index} is infeasible ({route.reason}); there is nothing to fly")
    return route


def _fence(terrain: TerrainMap | None, frame: MapFrame) -> list[tuple[float, float]] | None:
    if terrain is None:
        return None
    x0, x1, y0, y1 = terrain.grid.extent
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return [frame.to_global((x, y, 0.0))[:2] for x, y in corners]


def _rally(x: float, y: float, frame: MapFrame) -> tuple[float, float, float]:
    """A rally point over a transition site, 2 m above the home altitude."""
    lat, lon, _ = frame.to_global((x, y, 0.0))
    return (lat, lon, 2.0)


def geojson_file(routes: Sequence[Route], origin: GeoOrigin, *, name: str = "plan") -> ExportFile:
    collection = files.routes_geojson(routes, origin, properties={"name": name})
    return ExportFile(f"{name}.geojson", "application/geo+json", _json_bytes(collection))


def geotiff_file(
    terrain: TerrainMap,
    *,
    cost_to_go: dict[str, np.ndarray] | None = None,
    layers: Sequence[str] | None = None,
    name: str = "map",
) -> ExportFile:
    """The chosen layers (default: every terrain layer and the cost-to-go layers there are) as one GeoTIFF."""
    available = dict(files.terrain_layers(terrain))
    for key in files.COST_TO_GO_KEYS:
        if cost_to_go is not None and key in cost_to_go:
            available[key] = np.asarray(cost_to_go[key], dtype=np.float64)
    chosen = list(layers) if layers else list(available)
    unknown = [n for n in chosen if n not in available]
    if unknown:
        raise InvalidInput(f"unknown or unavailable layer(s) {', '.join(unknown)}; available: {', '.join(available)}")
    with tempfile.TemporaryDirectory() as tmp:
        path = files.write_geotiff(
            Path(tmp) / "layers.tif", {n: available[n] for n in chosen}, terrain.grid, terrain.geo_origin
        )
        return ExportFile(f"{name}.tif", "image/tiff", path.read_bytes())


def survey_file(
    polygon_m: np.ndarray,
    origin: GeoOrigin,
    *,
    overlap: float,
    altitude_m: float | None = None,
    line_spacing_m: float | None = None,
    angle_deg: float | None = None,
    home_m: tuple[float, float, float] | None = None,
    speed_mps: float = 2.0,
    lidar: LidarFootprint | None = None,
    fly_at_m: float | None = None,
) -> tuple[ExportFile, dict[str, Any]]:
    """The scout's lawn-mower survey over ``polygon_m`` (map frame) as a ``.plan`` and the pattern's figures;
    ``fly_at_m``: the same lines flown at this altitude instead (a survey raised over what stands there)."""
    try:
        pattern = survey_pattern(
            polygon_m,
            overlap=overlap,
            altitude_m=altitude_m,
            line_spacing_m=line_spacing_m,
            angle_deg=angle_deg,
            lidar=lidar,
        )
    except ValueError as exc:
        raise InvalidInput(str(exc)) from None
    if fly_at_m is not None and fly_at_m != pattern.altitude_m:
        swath = (lidar or LidarFootprint()).swath_width_m(fly_at_m)
        overlap = 1.0 - pattern.line_spacing_m / swath
        pattern = dataclasses.replace(pattern, altitude_m=fly_at_m, swath_m=swath, overlap=overlap)
    frame = MapFrame(origin)
    home = np.asarray(home_m if home_m is not None else (*pattern.waypoints[0], 0.0), dtype=np.float64)
    items = survey_mission(pattern.waypoints, pattern.altitude_m, frame, home_m=home, speed_mps=speed_mps)
    poly = np.asarray(polygon_m, dtype=np.float64)
    fence = [frame.to_global((float(x), float(y), 0.0))[:2] for x, y in poly]
    home_geo = frame.to_global((float(home[0]), float(home[1]), float(home[2])))
    plan = files.qgc_plan(
        items, home=home_geo, cruise_speed_mps=speed_mps, hover_speed_mps=speed_mps, fence_polygon=fence
    )
    return ExportFile("scout_survey.plan", "application/json", _json_bytes(plan)), pattern.to_dict()


def _json_bytes(data: Any) -> bytes:
    return (json.dumps(data, indent=2, allow_nan=False) + "\n").encode()


# ==========================================================================================================
# stored plans and maps
# ==========================================================================================================
def get_plan(session: Session, plan_id: int) -> PlanRecord:
    plan = session.get(PlanRecord, plan_id)
    if plan is None:
        raise NotFound(f"plan {plan_id} does not exist")
    return plan


def stored_plan_export(
    session: Session,
    store: ContentStore,
    plan_id: int,
    fmt: str,
    *,
    route_index: int = 0,
    modules: Sequence[str] | None = None,
    layers: Sequence[str] | None = None,
) -> list[ExportFile]:
    """Export stored plan ``plan_id`` in ``fmt``: mission files, one GeoJSON, or one GeoTIFF."""
    if fmt not in FORMATS:
        raise InvalidInput(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    plan = get_plan(session, plan_id)
    record = get_map_record(session, plan.map_id)
    terrain = load_terrain(store, record)
    routes = [Route.from_dict(r) for r in plan.routes]
    name = f"plan{plan_id}"
    if fmt == "geotiff":
        arrays = store.get_arrays("cost_to_go", plan.cost_to_go_hash) if plan.cost_to_go_hash else None
        return [geotiff_file(terrain, cost_to_go=arrays, layers=layers, name=name)]
    origin = _origin(terrain, f"map {record.id}")
    if fmt == "geojson":
        return [geojson_file(routes, origin, name=name)]
    return mission_files(routes, fmt, origin, route_index=route_index, modules=modules, terrain=terrain)  # type: ignore[arg-type]


def stored_map_geotiff(session: Session, store: ContentStore, map_id: int, layers: Sequence[str] | None) -> ExportFile:
    record = get_map_record(session, map_id)
    return geotiff_file(load_terrain(store, record), layers=layers, name=f"map{map_id}")


def _origin(terrain: TerrainMap, what: str) -> GeoOrigin:
    if terrain.geo_origin is None:
        raise InvalidInput(f"{what} has no geo origin: give one (LAT,LON[,ALT]) to export in WGS84")
    return terrain.geo_origin


def check_modules(modules: Sequence[str] | None) -> list[str] | None:
    if not modules:
        return None
    bad = [m for m in modules if m not in MODULES]
    if bad:
        raise InvalidInput(f"unknown module(s) {', '.join(bad)}; modules are {', '.join(MODULES)}")
    return list(modules)
