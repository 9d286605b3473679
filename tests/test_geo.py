"""Geo reference: ENU <-> WGS84 both ways, and projected CRS (LAS/LAZ) into the local frame."""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import Transformer

from planner.errors import InputError
from planner.geo import GeoOrigin, geodetic_to_local, local_to_geodetic, projected_to_local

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
