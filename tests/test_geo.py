"""Geo reference: ENU <-> WGS84 both ways, and projected CRS (LAS/LAZ) into the local frame."""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import Transformer

from planner.errors import InputError
from planner.geo import GeoOrigin, geodetic_to_local, local_to_geodetic, projected_to_local
from planner.terrain import TerrainParams

ORIGIN = GeoOrigin(36.0014, -78.9382, 120.0)


def test_origin_maps_to_local_zero_and_back():
    lat, lon, alt = local_to_geodetic(0.0, 0.0, 0.0, ORIGIN)
    assert (float(lat), float(lon), float(alt)) == pytest.approx((36.0014, -78.9382, 120.0), abs=1e-9)


def test_round_trip_over_a_field_sized_area():
    rng = np.random.default_rng(0)
    x, y, z = rng.uniform(-500, 500, 200), rng.uniform(-500, 500, 200), rng.uniform(-20, 80, 200)
    lat, lon, alt = local_to_geodetic(x, y, z, ORIGIN)
    x2, y2, z2 = geodetic_to_local(lat, lon, alt, ORIGIN)
    np.testing.assert_allclose(np.column_stack([x2, y2, z2]), np.column_stack([x, y, z]), atol=1e-6)


def test_north_and_east_have_the_right_scale():
    lat, _, _ = local_to_geodetic(0.0, 1000.0, 0.0, ORIGIN)
    assert float(lat) - ORIGIN.lat_deg == pytest.approx(1000.0 / 110_950.0, rel=2e-3)  # ~111 km per degree
    _, lon, _ = local_to_geodetic(1000.0, 0.0, 0.0, ORIGIN)
    assert float(lon) - ORIGIN.lon_deg == pytest.approx(1000.0 / (111_320.0 * np.cos(np.radians(36.0014))), rel=3e-3)


def test_projected_crs_to_local_keeps_geometry():
    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:32617", always_xy=True)
    e0, n0 = to_utm.transform(-78.9382, 36.0014)
    pts = np.array([[e0 - 100, n0 - 50, 100.0], [e0 + 100, n0 + 50, 110.0], [e0, n0, 105.0]])
    from pyproj import CRS

    local, origin = projected_to_local(pts, CRS.from_epsg(32617).to_wkt())
    assert origin.lat_deg == pytest.approx(36.0014, abs=1e-6)
    assert origin.lon_deg == pytest.approx(-78.9382, abs=1e-6)
    np.testing.assert_allclose(local[2], [0.0, 0.0, 105.0], atol=1e-3)
    # Distances survive to within the UTM scale factor (< 0.1 % here).
    assert np.linalg.norm(local[1, :2] - local[0, :2]) == pytest.approx(np.hypot(200, 100), rel=1e-3)


def test_parse_and_validate():
    assert GeoOrigin.parse("36.5, -78.25") == GeoOrigin(36.5, -78.25, 0.0)
    assert GeoOrigin.parse("1,2,3").alt_m == 3.0
    for bad in ("91,0", "0,181", "a,b", "1", "nan,0"):
        with pytest.raises(InputError):
            GeoOrigin.parse(bad)


@pytest.mark.parametrize(
    ("crs", "unit", "metres"),
    [
        ("EPSG:2264", "US survey foot", 1200 / 3937),  # NC state plane (ftUS), 2-D: heights follow the feet
        ("EPSG:2264+6360", "US survey foot", 1200 / 3937),  # + NAVD88 height (ftUS)
        ("EPSG:2264+5703", "metre", 1.0),  # feet across, NAVD88 height in metres
        ("EPSG:2222", "foot", 0.3048),  # Arizona East (international foot)
        ("EPSG:32617", "metre", 1.0),
        ("EPSG:4326", "metre", 1.0),
    ],
)
def test_heights_are_read_in_the_crs_s_vertical_unit(crs, unit, metres):
    from pyproj import CRS

    from planner.geo import vertical_unit

    assert vertical_unit(CRS.from_user_input(crs).to_wkt()) == (unit, pytest.approx(metres, rel=1e-12))


def test_a_las_file_in_us_survey_feet_is_mapped_in_metres(tmp_path):
    """Ground at 400 ftUS (121.92 m) in a North Carolina state plane LAS: the map is at 121.9 m, not 400."""
    import laspy
    from pyproj import CRS

    from planner.ingest import prepare_points

    to_plane = Transformer.from_crs("EPSG:4326", "EPSG:2264", always_xy=True)
    x0, y0 = to_plane.transform(-78.9382, 36.0014)
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 100, (4000, 2)) + np.array([x0, y0])  # 100 ft square
    header = laspy.LasHeader(point_format=3, version="1.4")
    header.scales, header.offsets = np.full(3, 0.01), np.array([x0, y0, 0.0])
    header.add_crs(CRS.from_epsg(2264))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xy[:, 0], xy[:, 1], np.full(len(xy), 400.0)
    las.write(tmp_path / "feet.las")
    cloud = prepare_points(tmp_path / "feet.las")
    assert cloud.metadata["source_height_unit"] == "US survey foot"
    assert np.median(cloud.xyz[:, 2]) == pytest.approx(400 * 1200 / 3937, abs=0.02)
    span = cloud.xyz[:, :2].max(axis=0) - cloud.xyz[:, :2].min(axis=0)
    assert span == pytest.approx([100 * 1200 / 3937] * 2, rel=0.01)  # 100 ft across is 30.5 m


def _las_in(path, crs, z_m: float = 100.0):
    """A small flat LAS file (30 x 30 units) in ``crs``, near Durham NC, ground at ``z_m`` in its own units."""
    import laspy
    from pyproj import CRS

    crs = CRS.from_user_input(crs)
    x0, y0 = Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(-78.9382, 36.0014)[:2]
    rng = np.random.default_rng(2)
    xy = rng.uniform(0, 30, (3000, 2)) + np.array([x0, y0])
    header = laspy.LasHeader(point_format=6, version="1.4")  # point format 6: the CRS as WKT, compound or 3-D
    header.scales, header.offsets = np.full(3, 0.01), np.array([x0, y0, 0.0])
    header.add_crs(crs)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xy[:, 0], xy[:, 1], np.full(len(xy), z_m)
    las.write(path)
    return path


@pytest.mark.parametrize(
    ("crs", "kind", "name", "says"),
    [
        ("EPSG:2264+6360", "gravity-related", "NAVD88 height (ftUS)", None),  # a levelling datum, near AMSL
        (None, "ellipsoidal", "WGS 84", "above the WGS 84 ellipsoid"),  # UTM 17N with an ellipsoidal up axis
        ("EPSG:32617", "unknown", None, "names no vertical datum"),  # 2-D: nothing said of the heights
    ],
)
def test_the_map_says_what_its_heights_are_measured_from(tmp_path, crs, kind, name, says):
    from pyproj import CRS

    from planner.ingest import map_from_file

    crs = crs or CRS.from_epsg(32617).to_3d()
    terrain = map_from_file(_las_in(tmp_path / "survey.las", crs), TerrainParams(resolution_m=1.0))
    datum = terrain.metadata["source_vertical_datum"]
    assert (datum["kind"], datum["name"]) == (kind, name)
    warnings = terrain.metadata["quality"]["warnings"]
    if kind == "gravity-related" and datum["to_ellipsoid"]:  # no geoid grid installed here: named, not silent
        says = datum["to_ellipsoid"]
        assert "geoid" in says
    if says:
        assert any(says in w for w in warnings), warnings
    else:
        assert not any("vertical datum" in w or "ellipsoid" in w for w in warnings), warnings
    assert np.median(terrain.elevation[terrain.observed]) == pytest.approx(
        100.0 * (1200 / 3937 if "ftUS" in (name or "") else 1.0), abs=0.05
    )  # the heights are kept as the file gives them, in metres


@pytest.mark.parametrize(
    ("lat", "lon", "low_m", "high_m"),
    [
        (0.0, 0.0, 17.1, 17.2),  # EGM96's often-quoted 17.16 m at 0 N 0 E
        (36.0014, -78.9382, -35.0, -30.0),  # the US east coast lies 30 to 35 m below the ellipsoid
        (47.3977, 8.5456, 45.0, 50.0),  # PX4's default home (Zurich): central Europe is 40 to 50 m above
    ],
)
def test_the_geoid_height_comes_from_the_packaged_egm96_grid(lat, lon, low_m, high_m):
    from planner.geo import geoid_height_m

    assert low_m <= geoid_height_m(lat, lon) <= high_m


def test_each_map_says_how_its_heights_stand_to_mean_sea_level():
    from planner.geo import amsl_tie, geoid_height_m

    durham = GeoOrigin(36.0014, -78.9382, 0.0)
    n = geoid_height_m(durham.lat_deg, durham.lon_deg)
    ellipsoidal = amsl_tie(durham, {"kind": "ellipsoidal", "name": "WGS 84"})
    assert ellipsoidal.offset_m == n and ellipsoidal.origin_alt_amsl_m == pytest.approx(-n)  # 0 m on the ellipsoid
    navd88 = amsl_tie(GeoOrigin(36.0014, -78.9382, 120.0), {"kind": "gravity-related", "name": "NAVD88 height"})
    assert navd88.offset_m == 0.0 and navd88.origin_alt_amsl_m == 120.0
    assert navd88.origin_alt_ellipsoid_m == pytest.approx(120.0 + n)
    given = amsl_tie(GeoOrigin(47.3977, 8.5456, 488.0), None)  # a survey's origin: the scout's home, AMSL
    assert given.offset_m == 0.0 and given.origin_alt_amsl_m == 488.0 and "AMSL" in given.basis


def test_an_ellipsoidal_map_flies_px4_at_amsl_and_an_unknown_tie_is_refused(tmp_path, monkeypatch):
    from pyproj import CRS

    import planner.geo
    from fleet.mavlink.adapter import MavlinkFleetAdapter
    from planner.geo import geoid_height_m
    from planner.ingest import map_from_file

    terrain = map_from_file(
        _las_in(tmp_path / "gps.las", CRS.from_epsg(32617).to_3d()), TerrainParams(resolution_m=1.0)
    )
    tie = terrain.summary()["heights"]["amsl"]
    n = geoid_height_m(terrain.geo_origin.lat_deg, terrain.geo_origin.lon_deg)
    assert tie["offset_m"] == n and -35.0 < n < -30.0
    adapter = MavlinkFleetAdapter(terrain=terrain)
    ground = float(np.median(terrain.elevation[terrain.observed]))  # 100 m above the ellipsoid
    assert adapter.frame.to_global((0.0, 0.0, ground))[2] == pytest.approx(100.0 - n, abs=0.01)  # AMSL
    assert MavlinkFleetAdapter(terrain=terrain, geoid_height_m=0.0).frame.geoid_height_m == 0.0  # as told

    monkeypatch.setattr(planner.geo, "_to_egm96", lambda: None)  # a machine without the grid
    with pytest.raises(ValueError, match=r"egm96_15.*give geoid_height_m"):
        MavlinkFleetAdapter(terrain=terrain)
