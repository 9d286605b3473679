"""QGC .plan, QGC WPL, GeoJSON and GeoTIFF exports: their documented fields, and georeference that reads back."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from backend.services.field_files import geojson_file, mission_files
from fleet.field_files import (
    geojson_problems,
    map_crs_wkt,
    parse_wpl,
    plan_items,
    plan_problems,
    read_geotiff,
    terrain_layers,
    write_geotiff,
)
from fleet.geometry import ROVERS, TEAM, AssemblyGeometry, rotation
from fleet.mavlink.frames import MapFrame
from fleet.mavlink.protocol import MAV
from planner.geo import geodetic_to_local, local_to_geodetic
from planner.synthetic import DEMO_GEO_ORIGIN, field_course, scene_map
from tests.mission_fixtures import FIELD_ROUTE

FRAME = MapFrame(DEMO_GEO_ORIGIN)


@pytest.fixture(scope="module")
def field_map():
    return scene_map(field_course())


def _to_map(lat: float, lon: float) -> np.ndarray:
    x, y, _ = geodetic_to_local(lat, lon, DEMO_GEO_ORIGIN.alt_m, DEMO_GEO_ORIGIN)
    return np.array([float(x), float(y)])


def test_each_module_gets_a_qgc_plan_of_its_aerial_leg(field_map):
    files = mission_files([FIELD_ROUTE], "qgc", DEMO_GEO_ORIGIN, terrain=field_map)
    assert [f.filename for f in files] == [f"{m}_leg1.plan" for m in TEAM]
    plans = {f.filename.split("_")[0]: json.loads(f.content) for f in files}
    air = FIELD_ROUTE.segments[1].points
    psi = math.radians(FIELD_ROUTE.transitions[1].heading_deg)
    offsets = 2.0 * (AssemblyGeometry().attachment_m @ rotation(psi).T)
    for module, plan in plans.items():
        assert plan_problems(plan) == []
        assert plan["fileType"] == "Plan" and plan["version"] == 1 and plan["mission"]["version"] == 2
        assert plan["mission"]["firmwareType"] == MAV.MAV_AUTOPILOT_PX4
        assert len(plan["geoFence"]["polygons"][0]["polygon"]) == 4 and len(plan["rallyPoints"]["points"]) == 2
        items = plan_items(plan)
        commands = [i.command for i in items]
        assert commands[0] == MAV.MAV_CMD_NAV_TAKEOFF and commands[-1] == MAV.MAV_CMD_NAV_LAND
        assert commands[1:-1] == [MAV.MAV_CMD_NAV_WAYPOINT] * len(air)
        shift = np.zeros(2) if module == "payload" else offsets[ROVERS.index(module)]
        waypoints = np.array([_to_map(i.x, i.y) for i in items[1:-1]])
        np.testing.assert_allclose(waypoints, air[:, :2] + shift, atol=0.01)
        home = plan["mission"]["plannedHomePosition"]
        np.testing.assert_allclose(_to_map(home[0], home[1]), _to_map(items[0].x, items[0].y), atol=1e-6)
        assert [i["doJumpId"] for i in plan["mission"]["items"]] == list(range(1, len(items) + 1))
    # the payload lands on the dock site; rover 1 on its place in the docking geometry
    np.testing.assert_allclose(
        _to_map(plan_items(plans["payload"])[-1].x, plan_items(plans["payload"])[-1].y), [13.0, 5.0], atol=0.01
    )


def test_plan_problems_names_what_breaks_the_format(field_map):
    plan = json.loads(mission_files([FIELD_ROUTE], "qgc", DEMO_GEO_ORIGIN, modules=["payload"])[0].content)
    broken = json.loads(json.dumps(plan))
    broken["fileType"] = "Mission"
    broken["mission"]["items"][1]["params"] = [0, 0, 0]
    broken["mission"]["items"][2]["command"] = 99999
    broken["mission"]["items"][3]["AltitudeMode"] = 0  # QGC's "mixed": a whole plan's mode, not an item's
    del broken["mission"]["plannedHomePosition"]
    problems = plan_problems(broken)
    assert 'plan.fileType must be "Plan"' in problems
    assert "mission.items[1].params must be 7 numbers or nulls" in problems
    assert "mission.items[2].command is not a MAV_CMD" in problems
    assert "mission.plannedHomePosition is missing" in problems
    frame = broken["mission"]["items"][3]["frame"]
    assert f"mission.items[3].AltitudeMode must be {1 if frame == 3 else 2} for frame {frame}" in problems


def test_wpl_110_round_trips():
    files = mission_files([FIELD_ROUTE], "wpl", DEMO_GEO_ORIGIN, modules=["rover2"])
    text = files[0].content.decode()
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110" and all(len(line.split("\t")) == 12 for line in lines[1:])
    home, items = parse_wpl(text)
    qgc = plan_items(json.loads(mission_files([FIELD_ROUTE], "qgc", DEMO_GEO_ORIGIN, modules=["rover2"])[0].content))
    unset_as_zero = [dataclasses.replace(i, param4=0.0 if math.isnan(i.param4) else i.param4) for i in qgc]
    assert len(items) == len(qgc)
    assert all(a.same_as(b, tolerance_deg=1e-12) for a, b in zip(items, unset_as_zero, strict=True))
    assert lines[1].split("\t")[1] == "1" and home[2] == pytest.approx(FRAME.to_global((3.0, 1.5, 0.02))[2])


def test_geojson_of_the_route_follows_rfc7946():
    collection = json.loads(geojson_file([FIELD_ROUTE], DEMO_GEO_ORIGIN).content)
    assert geojson_problems(collection) == []
    segments = [f for f in collection["features"] if f["properties"]["feature"] == "segment"]
    transitions = [f for f in collection["features"] if f["properties"]["feature"] == "transition"]
    assert [s["properties"]["mode"] for s in segments] == ["ground", "air", "ground"]
    assert [t["properties"]["kind"] for t in transitions] == ["undock", "dock"]
    assert segments[1]["properties"]["team_energy_wh"] == pytest.approx(FIELD_ROUTE.segments[1].team_energy_wh)
    lon, lat, h = np.array(segments[1]["geometry"]["coordinates"]).T
    x, y, z = geodetic_to_local(lat, lon, h, DEMO_GEO_ORIGIN)
    np.testing.assert_allclose(np.column_stack([x, y, z]), FIELD_ROUTE.segments[1].points, atol=0.005)
    assert geojson_problems(
        {
            "type": "FeatureCollection",
            "features": [{"type": "Feature", "geometry": {"type": "Point", "coordinates": [200, 0]}}],
        }
    ) == [
        "features[0].properties must be an object or null",
        "features[0].geometry.coordinates must be a position [lon, lat(, h)]",
    ]


def test_geotiff_reads_back_with_the_same_arrays_and_georeference(tmp_path, field_map):
    import rasterio
    from pyproj import CRS, Transformer

    layers = terrain_layers(field_map)
    rng = np.random.default_rng(2)
    ground = rng.uniform(0, 9, field_map.shape)
    ground[field_map.obstacle] = np.inf
    layers["cost_to_go_ground"] = ground
    path = write_geotiff(tmp_path / "field.tif", layers, field_map.grid, field_map.geo_origin)
    back, grid, crs = read_geotiff(path)
    assert list(back) == list(layers) and grid == field_map.grid and crs is not None
    for name, array in layers.items():
        np.testing.assert_array_equal(back[name], array)  # NaN where unobserved and inf where unreachable included
    with rasterio.open(path) as src:
        assert CRS.from_wkt(src.crs.to_wkt()).equals(CRS.from_wkt(map_crs_wkt(DEMO_GEO_ORIGIN)))
        to_wgs84 = Transformer.from_crs(src.crs.to_wkt(), "EPSG:4326", always_xy=True)
        for i, j in [(0, 0), (40, 90), (field_map.shape[0] - 1, field_map.shape[1] - 1)]:
            x, y = field_map.grid.cell_centers(i, j)
            row = field_map.shape[0] - 1 - i  # GeoTIFF row 0 is the north edge
            t = src.transform
            px, py = t.c + (j + 0.5) * t.a, t.f + (row + 0.5) * t.e  # pixel centre by the file's own geotransform
            assert (px, py) == pytest.approx((float(x), float(y)), abs=1e-9)
            lon, lat = to_wgs84.transform(px, py)
            want_lat, want_lon, _ = local_to_geodetic(x, y, 0.0, DEMO_GEO_ORIGIN)
            assert (lat - want_lat) * 111_000 == pytest.approx(0.0, abs=0.01)
            assert (lon - want_lon) * 111_000 * math.cos(math.radians(lat)) == pytest.approx(0.0, abs=0.01)
    no_geo = write_geotiff(tmp_path / "local.tif", {"elevation": layers["elevation"]}, field_map.grid, None)
    assert read_geotiff(no_geo)[2] is None
