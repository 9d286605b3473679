"""Basemap tiles under the 3-D view: tile arithmetic on exact cases, and imagery from a real HTTP tile server
on loopback (none is fetched from the internet), laid where the map is, cached, and refused with reasons."""

from __future__ import annotations

import numpy as np
import pytest
import viser
from pydantic import ValidationError

from backend.settings import Settings
from backend.viewer.basemap import MAX_TILES, BasemapError, TileSource, basemap_image, pick_zoom, tile_xy
from backend.viewer.scene import MissionScene
from planner.geo import GeoOrigin
from planner.grid import Grid
from tests.tile_server import TileServer


def test_tile_coordinates_of_exact_places():
    x, y = tile_xy(np.array([0.0]), np.array([0.0]), 1)  # null island: the corner of zoom 1's four tiles
    assert (x[0], y[0]) == (1.0, 1.0)
    x, y = tile_xy(np.array([0.0, 85.0511]), np.array([-180.0, 180.0]), 0)
    assert x.tolist() == [0.0, 1.0]
    assert y[0] == 0.5 and y[1] == pytest.approx(0.0, abs=1e-5)
    x, y = tile_xy(np.array([-30.0]), np.array([90.0]), 2)  # south of the equator: y grows southwards
    assert x[0] == 3.0 and 2.0 < y[0] < 3.0


def test_zoom_is_the_finest_within_the_tile_budget():
    lat, lon = np.array([10.0, 10.0001]), np.array([20.0, 20.0001])  # about 11 m: one tile even at zoom 19
    assert pick_zoom(lat, lon) == 19
    lat, lon = np.array([-60.0, 60.0]), np.array([-120.0, 120.0])  # most of the world
    zoom = pick_zoom(lat, lon)
    x, y = tile_xy(lat, lon, zoom)
    assert (int(x.max()) - int(x.min()) + 1) * (int(y.max()) - int(y.min()) + 1) <= MAX_TILES
    x, y = tile_xy(lat, lon, zoom + 1)
    assert (int(x.max()) - int(x.min()) + 1) * (int(y.max()) - int(y.min()) + 1) > MAX_TILES


@pytest.fixture
def tiles():
    server = TileServer()
    yield server
    server.close()


GRID = Grid(rows=40, cols=60, resolution=1.0, origin_x=-30.0, origin_y=-20.0)  # 60 m x 40 m, centred on the map origin
NULL_ISLAND = GeoOrigin(0.0, 0.0)


def test_imagery_lies_where_the_map_is_north_up(tiles, tmp_path):
    image, zoom = basemap_image(GRID, NULL_ISLAND, TileSource(tiles.url, tmp_path), image_px=120)
    assert image.shape == (80, 120, 3) and zoom == 19
    west, east = image[:, :59], image[:, 61:]  # the map's origin, null island, is the tiles' corner
    assert (west[..., 0] == 0).all() and (east[..., 0] == 255).all()
    south, north = image[:39], image[41:]  # row 0 along the south edge
    assert (south[..., 1] == 255).all() and (north[..., 1] == 0).all()
    assert len(tiles.requests) == 4 and all(agent.startswith("HARP-Mission-Control") for _, agent in tiles.requests)


def test_tiles_are_cached_and_reused_without_the_server(tiles, tmp_path):
    source = TileSource(tiles.url, tmp_path)
    first, _ = basemap_image(GRID, NULL_ISLAND, source, image_px=60)
    tiles.close()
    again, _ = basemap_image(GRID, NULL_ISLAND, source, image_px=60)
    assert np.array_equal(first, again)
    assert len(list(tmp_path.rglob("*.img"))) == 4  # whole tiles only: no temporary file left


@pytest.mark.parametrize(
    ("mode", "message"), [("missing", "answered 404"), ("junk", "is not an image"), ("down", "not reachable")]
)
def test_a_failing_tile_server_is_named_and_nothing_is_cached(tiles, tmp_path, mode, message):
    tiles.mode = mode
    url = tiles.url
    if mode == "down":
        tiles.close()
    with pytest.raises(BasemapError, match=message):
        basemap_image(GRID, NULL_ISLAND, TileSource(url, tmp_path, timeout_s=2.0), image_px=60)
    assert not list(tmp_path.rglob("*.img"))


@pytest.mark.parametrize(
    "url", ["file:///etc/passwd/{z}/{x}/{y}", "https://t.example/{z}/{x}.png", "https://{s}.t/{z}/{x}/{y}"]
)
def test_a_tile_url_that_cannot_work_is_refused_at_start(url):
    with pytest.raises(ValidationError, match="HARP_BASEMAP_URL"):
        Settings(basemap_url=url)


def test_the_view_lays_the_imagery_under_the_map_and_names_its_source(tiles, tmp_path):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = MissionScene(server)
        elevation = np.full(GRID.shape, 5.0)
        scene.show_map(name="null island", grid=GRID, elevation=elevation, geo_referenced=True)
        serial = scene.map_serial
        assert not scene.toggles["basemap"].visible  # no imagery yet: no toggle for it
        image, _ = basemap_image(GRID, NULL_ISLAND, TileSource(tiles.url, tmp_path), image_px=60)
        scene.show_basemap(serial, image, "Basemap: test tiles (zoom 19)")
        node = scene.nodes["/map/basemap"]
        assert node.render_width == 60 and node.render_height == 40
        assert float(node.position[2]) < 5.0 - scene.frame.offset[2]  # under the ground, so routes stay on top
        assert "Basemap: test tiles" in scene.status.content and scene.toggles["basemap"].visible
        scene.set_visible("basemap", False)
        assert not node.visible
        scene.show_map(name="another", grid=GRID, elevation=elevation)
        scene.show_basemap(serial, image, "Basemap: late")  # tiles of the map shown before: dropped
        assert "/map/basemap" not in scene.nodes and "late" not in scene.status.content
    finally:
        server.stop()
