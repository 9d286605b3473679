"""The field's standard files: QGroundControl plans, QGC WPL waypoints, GeoJSON routes, GeoTIFF layers.

- :func:`qgc_plan`: a QGroundControl ``.plan`` (JSON, ``fileType`` "Plan", version 1) with a ``mission`` of
  ``SimpleItem``s (MAVLink MISSION_ITEM fields: ``command``, ``frame``, ``params`` [p1..p4, lat, lon, alt],
  ``autoContinue``, ``doJumpId``), ``plannedHomePosition``, a ``geoFence`` (inclusion polygons, circles) and
  ``rallyPoints``. :func:`plan_problems` checks a plan against those documented fields.
- :func:`qgc_wpl`: the plain-text ``QGC WPL 110`` format (tab-separated; line 0 is home, as ArduPilot wants;
  an unset parameter, NaN in MAVLink, is written as 0 as Mission Planner writes it).
- :func:`routes_geojson`: RFC 7946 GeoJSON (WGS84 longitude, latitude, height) of routes: one LineString per
  segment (``mode``, ``length_m``, energies) and one Point per transition (``kind``, ``heading_deg``).
  :func:`geojson_problems` checks the structure RFC 7946 asks for.
- :func:`write_geotiff`: float64 GeoTIFF bands (terrain layers, cost-to-go layers) in the map's own CRS, the
  orthographic (tangent-plane) projection at the geo origin, which is the map frame's ENU x/y to within a
  centimetre over 500 m; QGIS reprojects it on the fly. Row 0 of a GeoTIFF is the northern edge, so grid row
  ``i`` (along +y, :mod:`planner.grid`) is written flipped.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleet.mavlink.protocol import MAV, RELATIVE_ALT_FRAMES, MissionItem
from planner.geo import GeoOrigin, local_to_geodetic
from planner.grid import Grid
from planner.route import Route
from planner.terrain import LAYER_NAMES, TerrainMap

FloatArray = NDArray[np.float64]
PLAN_FILE_VERSION = 1
PLAN_MISSION_VERSION = 2
GEOFENCE_VERSION = 2
RALLY_VERSION = 2
COST_TO_GO_KEYS = ("cost_to_go_ground", "cost_to_go_air")


# ==========================================================================================================
# QGroundControl .plan
# ==========================================================================================================
def _json_number(value: float) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


QGC_ALT_RELATIVE, QGC_ALT_ABSOLUTE = 1, 2
"""QGroundControl's ``AltMode`` for an item: relative to home (MAV_FRAME_GLOBAL_RELATIVE_ALT) or AMSL
(MAV_FRAME_GLOBAL). Its 0 is "mixed", meaningful only for a whole plan's global mode, never for an item."""


def _qgc_altitude_mode(frame: int) -> int:
    return QGC_ALT_RELATIVE if frame in RELATIVE_ALT_FRAMES else QGC_ALT_ABSOLUTE


def simple_item(item: MissionItem, seq: int) -> dict[str, Any]:
    """One mission item as a QGC ``SimpleItem`` (``doJumpId`` is ``seq + 1``)."""
    return {
        "AMSLAltAboveTerrain": None,
        "Altitude": _json_number(item.z),
        "AltitudeMode": _qgc_altitude_mode(item.frame),
        "autoContinue": bool(item.autocontinue),
        "command": int(item.command),
        "doJumpId": seq + 1,
        "frame": _float_frame(item.frame),
        "params": [
            _json_number(v) for v in (item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z)
        ],
        "type": "SimpleItem",
    }


def qgc_plan(
    items: Sequence[MissionItem],
    *,
    home: tuple[float, float, float],
    vehicle_type: int = MAV.MAV_TYPE_QUADROTOR,
    firmware_type: int = MAV.MAV_AUTOPILOT_PX4,
    cruise_speed_mps: float = 1.0,
    hover_speed_mps: float = 1.0,
    fence_polygon: Sequence[tuple[float, float]] | None = None,
    rally_points: Sequence[tuple[float, float, float]] = (),
) -> dict[str, Any]:
    """A QGroundControl plan for ``items``; ``home`` is ``(lat_deg, lon_deg, alt_amsl_m)``.

    ``fence_polygon`` (``(lat, lon)`` vertices) becomes an inclusion geofence; ``rally_points`` are
    ``(lat, lon, alt_rel_m)``.
    """
    if not items:
        raise ValueError("a QGroundControl plan needs at least one mission item")
    polygons = []
    if fence_polygon:
        polygons.append({"inclusion": True, "polygon": [[float(a), float(b)] for a, b in fence_polygon], "version": 1})
    relative = all(i.frame in RELATIVE_ALT_FRAMES for i in items if i.is_global)
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": polygons, "version": GEOFENCE_VERSION},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": float(cruise_speed_mps),
            "firmwareType": int(firmware_type),
            "globalPlanAltitudeMode": 1 if relative else 2,
            "hoverSpeed": float(hover_speed_mps),
            "items": [simple_item(item, k) for k, item in enumerate(items)],
            "plannedHomePosition": [float(home[0]), float(home[1]), float(home[2])],
            "vehicleType": int(vehicle_type),
            "version": PLAN_MISSION_VERSION,
        },
        "rallyPoints": {"points": [[float(v) for v in p] for p in rally_points], "version": RALLY_VERSION},
        "version": PLAN_FILE_VERSION,
    }


def plan_items(plan: Mapping[str, Any]) -> list[MissionItem]:
    """The mission items of a QGC plan's ``SimpleItem``s (complex items are not read)."""
    items = []
    for entry in plan["mission"]["items"]:
        if entry.get("type") != "SimpleItem":
            raise ValueError(f"only SimpleItem entries are read, got {entry.get('type')!r}")
        p = [math.nan if v is None else float(v) for v in entry["params"]]
        items.append(
            MissionItem(
                command=int(entry["command"]),
                frame=int(entry["frame"]),
                param1=p[0],
                param2=p[1],
                param3=p[2],
                param4=p[3],
                x=p[4],
                y=p[5],
                z=p[6],
                autocontinue=bool(entry["autoContinue"]),
            )
        )
    return items


def plan_problems(plan: Any) -> list[str]:
    """What in ``plan`` disagrees with QGroundControl's documented plan format (empty: none)."""
    problems: list[str] = []

    def need(obj: Any, key: str, kind: type | tuple[type, ...], where: str) -> Any:
        if not isinstance(obj, dict) or key not in obj:
            problems.append(f"{where}.{key} is missing")
            return None
        if not isinstance(obj[key], kind) or (kind is not bool and isinstance(obj[key], bool)):
            problems.append(f"{where}.{key} must be {getattr(kind, '__name__', kind)}")
            return None
        return obj[key]

    if need(plan, "fileType", str, "plan") not in (None, "Plan"):
        problems.append('plan.fileType must be "Plan"')
    if need(plan, "version", int, "plan") not in (None, PLAN_FILE_VERSION):
        problems.append(f"plan.version must be {PLAN_FILE_VERSION}")
    need(plan, "groundStation", str, "plan")
    mission = need(plan, "mission", dict, "plan")
    if mission is not None:
        problems += _mission_problems(mission, need)
    fence = plan.get("geoFence") if isinstance(plan, dict) else None
    if fence is not None:
        need(fence, "version", int, "geoFence")
        for k, poly in enumerate(need(fence, "polygons", list, "geoFence") or []):
            verts = need(poly, "polygon", list, f"geoFence.polygons[{k}]") or []
            need(poly, "inclusion", bool, f"geoFence.polygons[{k}]")
            if len(verts) < 3 or not all(_is_lat_lon(v) for v in verts):
                problems.append(f"geoFence.polygons[{k}].polygon needs 3 or more [lat, lon] vertices")
        need(fence, "circles", list, "geoFence")
    rally = plan.get("rallyPoints") if isinstance(plan, dict) else None
    if rally is not None:
        need(rally, "version", int, "rallyPoints")
        for k, point in enumerate(need(rally, "points", list, "rallyPoints") or []):
            if not (isinstance(point, list) and len(point) == 3 and _is_lat_lon(point[:2])):
                problems.append(f"rallyPoints.points[{k}] must be [lat, lon, alt]")
    return problems


def _mission_problems(mission: dict[str, Any], need: Any) -> list[str]:
    problems: list[str] = []
    if need(mission, "version", int, "mission") not in (None, PLAN_MISSION_VERSION):
        problems.append(f"mission.version must be {PLAN_MISSION_VERSION}")
    for key in ("firmwareType", "vehicleType"):
        need(mission, key, int, "mission")
    for key in ("cruiseSpeed", "hoverSpeed"):
        need(mission, key, (int, float), "mission")
    home = need(mission, "plannedHomePosition", list, "mission")
    if home is not None and not (len(home) == 3 and _is_lat_lon(home[:2])):
        problems.append("mission.plannedHomePosition must be [lat, lon, alt]")
    items = need(mission, "items", list, "mission") or []
    if not items:
        problems.append("mission.items must hold at least one item")
    known = set(MAV.enums["MAV_CMD"])
    for k, item in enumerate(items):
        where = f"mission.items[{k}]"
        if need(item, "type", str, where) != "SimpleItem":
            problems.append(f'{where}.type must be "SimpleItem"')
            continue
        if need(item, "command", int, where) not in known:
            problems.append(f"{where}.command is not a MAV_CMD")
        frame = need(item, "frame", int, where)
        if frame not in MAV.enums["MAV_FRAME"]:
            problems.append(f"{where}.frame is not a MAV_FRAME")
        elif "AltitudeMode" in item and item["AltitudeMode"] != _qgc_altitude_mode(frame):
            problems.append(f"{where}.AltitudeMode must be {_qgc_altitude_mode(frame)} for frame {frame}")
        need(item, "autoContinue", bool, where)
        need(item, "doJumpId", int, where)
        params = need(item, "params", list, where)
        if params is not None and (
            len(params) != 7 or not all(p is None or isinstance(p, (int, float)) for p in params)
        ):
            problems.append(f"{where}.params must be 7 numbers or nulls")
    return problems


def _is_lat_lon(value: Any) -> bool:
    return (
        isinstance(value, (list, tuple))
        and len(value) >= 2
        and all(isinstance(v, (int, float)) for v in value[:2])
        and -90 <= value[0] <= 90
        and -180 <= value[1] <= 180
    )


# ==========================================================================================================
# QGC WPL 110
# ==========================================================================================================
def qgc_wpl(items: Sequence[MissionItem], *, home: tuple[float, float, float]) -> str:
    """``QGC WPL 110`` text: line 0 the home position (AMSL), then the items, tab-separated fields
    ``INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE``.

    Line 0 is home as QGroundControl and Mission Planner read it and ArduPilot stores it; PX4 has no home
    item, so a tool that uploads every line to a PX4 (MAVProxy ``wp load``) flies line 0 as a waypoint: for
    PX4 the ``.plan`` file is the one to load."""
    rows = [
        ["0", "1", str(MAV.MAV_FRAME_GLOBAL), str(MAV.MAV_CMD_NAV_WAYPOINT), "0", "0", "0", "0"]
        + [_wpl_number(v) for v in home]
        + ["1"]
    ]
    for k, item in enumerate(items, start=1):
        frame = _float_frame(item.frame)
        params = [item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z]
        rows.append(
            [str(k), "0", str(frame), str(item.command)]
            + [_wpl_number(v) for v in params]
            + [str(int(item.autocontinue))]
        )
    return "QGC WPL 110\n" + "".join("\t".join(row) + "\n" for row in rows)


def _wpl_number(value: float) -> str:
    return "0" if not math.isfinite(value) else repr(float(value))


def _float_frame(frame: int) -> int:
    """WPL files carry the float frames (MISSION_ITEM): GLOBAL_RELATIVE_ALT_INT (6) is written as 3, and so on."""
    floats = {
        MAV.MAV_FRAME_GLOBAL_INT: MAV.MAV_FRAME_GLOBAL,
        MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    }
    return floats.get(frame, frame)


def parse_wpl(text: str) -> tuple[tuple[float, float, float], list[MissionItem]]:
    """Home ``(lat, lon, alt)`` and items of a ``QGC WPL 110`` text (inverse of :func:`qgc_wpl`)."""
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines or lines[0].strip() != "QGC WPL 110":
        raise ValueError("not a QGC WPL 110 file: the first line must be 'QGC WPL 110'")
    rows = [line.split("\t") for line in lines[1:]]
    for k, row in enumerate(rows):
        if len(row) != 12 or int(row[0]) != k:
            raise ValueError(f"WPL line {k + 2} must have 12 tab-separated fields and index {k}")
    home = (float(rows[0][8]), float(rows[0][9]), float(rows[0][10]))
    items = [
        MissionItem(
            command=int(r[3]),
            frame=int(r[2]),
            param1=float(r[4]),
            param2=float(r[5]),
            param3=float(r[6]),
            param4=float(r[7]),
            x=float(r[8]),
            y=float(r[9]),
            z=float(r[10]),
            autocontinue=r[11] == "1",
        )
        for r in rows[1:]
    ]
    return home, items


# ==========================================================================================================
# GeoJSON
# ==========================================================================================================
def _lon_lat_h(points: FloatArray, origin: GeoOrigin) -> list[list[float]]:
    lat, lon, h = local_to_geodetic(points[:, 0], points[:, 1], points[:, 2], origin)
    return [[round(float(a), 9), round(float(b), 9), round(float(c), 3)] for a, b, c in zip(lon, lat, h, strict=True)]


def routes_geojson(
    routes: Sequence[Route], origin: GeoOrigin, *, properties: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """A GeoJSON FeatureCollection of ``routes``: LineString segments and Point transitions (see module doc)."""
    features: list[dict[str, Any]] = []
    for r, route in enumerate(routes):
        if not route.feasible:
            continue
        for k, seg in enumerate(route.segments):
            pts = np.asarray(seg.points, dtype=np.float64).reshape(-1, 3)
            if pts.shape[0] == 1:
                pts = np.vstack([pts, pts])
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "LineString", "coordinates": _lon_lat_h(pts, origin)},
                    "properties": {
                        "feature": "segment",
                        "route_index": r,
                        "segment_index": k,
                        "mode": seg.mode,
                        "length_m": round(float(seg.length_m), 4),
                        "team_energy_wh": round(float(seg.team_energy_wh), 5),
                        "payload_energy_wh": round(float(seg.payload_energy_wh), 5),
                    },
                }
            )
        for k, t in enumerate(route.transitions):
            z = _transition_height(route, t.x, t.y)
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Point", "coordinates": _lon_lat_h(np.array([[t.x, t.y, z]]), origin)[0]},
                    "properties": {
                        "feature": "transition",
                        "route_index": r,
                        "transition_index": k,
                        "kind": t.kind,
                        "heading_deg": round(float(t.heading_deg), 3),
                    },
                }
            )
    collection: dict[str, Any] = {"type": "FeatureCollection", "features": features}
    if properties:
        collection["properties"] = dict(properties)
    return collection


def _transition_height(route: Route, x: float, y: float) -> float:
    """Ground height at a transition: the nearest ground-segment point's (0 without one)."""
    best, z = math.inf, 0.0
    for seg in route.segments:
        if seg.mode != "ground":
            continue
        pts = np.asarray(seg.points, dtype=np.float64).reshape(-1, 3)
        d = np.hypot(pts[:, 0] - x, pts[:, 1] - y)
        k = int(np.argmin(d))
        if d[k] < best:
            best, z = float(d[k]), float(pts[k, 2])
    return z


def geojson_problems(data: Any) -> list[str]:
    """What in ``data`` breaks RFC 7946's rules for a FeatureCollection of Points and LineStrings."""
    problems: list[str] = []
    if not isinstance(data, dict) or data.get("type") != "FeatureCollection":
        return ['the top level must be an object with "type": "FeatureCollection"']
    features = data.get("features")
    if not isinstance(features, list):
        return ['"features" must be an array']
    for k, f in enumerate(features):
        where = f"features[{k}]"
        if not isinstance(f, dict) or f.get("type") != "Feature":
            problems.append(f'{where}.type must be "Feature"')
            continue
        if "properties" not in f or not (f["properties"] is None or isinstance(f["properties"], dict)):
            problems.append(f"{where}.properties must be an object or null")
        g = f.get("geometry")
        if not isinstance(g, dict):
            problems.append(f"{where}.geometry must be an object")
            continue
        coords = g.get("coordinates")
        if g.get("type") == "Point":
            if not _position_ok(coords):
                problems.append(f"{where}.geometry.coordinates must be a position [lon, lat(, h)]")
        elif g.get("type") == "LineString":
            if not (isinstance(coords, list) and len(coords) >= 2 and all(_position_ok(c) for c in coords)):
                problems.append(f"{where}.geometry.coordinates must be two or more positions")
        else:
            problems.append(f"{where}.geometry.type {g.get('type')!r} is not Point or LineString")
    return problems


def _position_ok(p: Any) -> bool:
    return (
        isinstance(p, list)
        and len(p) in (2, 3)
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in p)
        and -180 <= p[0] <= 180
        and -90 <= p[1] <= 90
    )


# ==========================================================================================================
# GeoTIFF
# ==========================================================================================================
def map_crs_wkt(origin: GeoOrigin) -> str:
    """WKT of the map's CRS: the orthographic projection (tangent plane) at the geo origin, WGS84, metres."""
    from pyproj import CRS

    proj = (
        f"+proj=ortho +lat_0={origin.lat_deg!r} +lon_0={origin.lon_deg!r} +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs"
    )
    return str(CRS.from_proj4(proj).to_wkt())


def terrain_layers(terrain: TerrainMap, names: Sequence[str] | None = None) -> dict[str, FloatArray]:
    """The terrain map's layers as float64 ``(rows, cols)`` arrays (booleans 0/1, unobserved NaN)."""
    chosen = list(names) if names is not None else list(LAYER_NAMES)
    unknown = sorted(set(chosen) - set(LAYER_NAMES))
    if unknown:
        raise ValueError(f"unknown terrain layer(s) {', '.join(unknown)}; layers are {', '.join(LAYER_NAMES)}")
    return {name: np.asarray(getattr(terrain, name), dtype=np.float64) for name in chosen}


def write_geotiff(
    path: str | os.PathLike[str], layers: Mapping[str, Any], grid: Grid, origin: GeoOrigin | None
) -> Path:
    """One float64 band per layer (band description = layer name), georeferenced on ``grid`` in the map's CRS
    (no CRS when the map has no geo origin). ``inf`` (unreachable cost-to-go) and NaN (unobserved) are kept."""
    import rasterio
    from affine import Affine

    if not layers:
        raise ValueError("nothing to write: no layers")
    arrays = {name: np.asarray(a, dtype=np.float64) for name, a in layers.items()}
    for name, a in arrays.items():
        if a.shape != grid.shape:
            raise ValueError(f"layer {name!r} has shape {a.shape}, the grid {grid.shape}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    top = grid.origin_y + grid.rows * grid.resolution  # the north edge: GeoTIFF rows run southward
    transform = Affine(grid.resolution, 0.0, grid.origin_x, 0.0, -grid.resolution, top)
    profile = {
        "driver": "GTiff",
        "width": grid.cols,
        "height": grid.rows,
        "count": len(arrays),
        "dtype": "float64",
        "transform": transform,
        "crs": None if origin is None else map_crs_wkt(origin),
        "nodata": float("nan"),
        "compress": "deflate",
    }
    with rasterio.open(path, "w", **profile) as dst:
        for band, (name, a) in enumerate(arrays.items(), start=1):
            dst.write(a[::-1, :], band)
            dst.set_band_description(band, name)
        dst.update_tags(HARP_FRAME="map ENU (x east, y north, metres) around the geo origin")
        if origin is not None:
            dst.update_tags(HARP_GEO_ORIGIN=json.dumps(origin.to_dict()))
    return path


def read_geotiff(path: str | os.PathLike[str]) -> tuple[dict[str, FloatArray], Grid, str | None]:
    """Layers (in grid order, row ``i`` along +y), grid and CRS WKT of a file from :func:`write_geotiff`."""
    import rasterio

    with rasterio.open(path) as src:
        t = src.transform
        res = float(t.a)
        rows, cols = src.height, src.width
        grid = Grid(rows, cols, res, float(t.c), float(t.f) - rows * res)
        layers = {(src.descriptions[b - 1] or f"band{b}"): src.read(b).astype(np.float64)[::-1, :] for b in src.indexes}
        crs = None if src.crs is None else src.crs.to_wkt()
    return layers, grid, crs
