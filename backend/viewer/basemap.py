"""Basemap imagery under the 3-D view: XYZ ("slippy map", Web Mercator) tiles reprojected onto a map's frame.

Off unless ``HARP_BASEMAP_URL`` names a tile server (``https://tile.example.org/{z}/{x}/{y}.png``), and only
for geo-referenced maps. Tiles are fetched with a timeout from the viewer's worker thread, never on the event
loop, and cached on disk under ``data_dir/tiles`` (public tile servers such as OpenStreetMap's require both a
cache and an identifying User-Agent). The image is resampled pixel by pixel through the map's ENU origin
(:func:`planner.geo.local_to_geodetic`), so it lies on the map where the map is, whatever its latitude.
"""

from __future__ import annotations

import io
import math
import os
import tempfile
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError

from planner.geo import GeoOrigin, local_to_geodetic
from planner.grid import Grid

TILE_PX = 256
"""Side of one tile (px), as every XYZ server serves them."""
MAX_TILES = 36
"""Most tiles fetched for one map: the zoom is the finest whose tiles over the map stay within this."""
MAX_ZOOM = 19
"""Finest zoom asked for (OpenStreetMap's limit; finer servers are rare)."""
IMAGE_PX = 1024
"""Long side of the image laid under the map (px)."""
MAX_TILE_BYTES = 4 * 1024 * 1024
USER_AGENT = "HARP-Mission-Control/1 (basemap under the 3-D view)"


class BasemapError(Exception):
    """Tiles that could not be had; its message says why, for the view's status line."""


def tile_xy(lat_deg: NDArray[np.float64], lon_deg: NDArray[np.float64], zoom: int) -> tuple[NDArray, NDArray]:
    """Fractional Web Mercator tile coordinates ``(x, y)`` at ``zoom`` (x east from -180 deg, y south from
    85.05 deg north): the integer part names the tile, the fraction the place within it."""
    n = float(2**zoom)
    lat = np.radians(np.clip(lat_deg, -85.0511, 85.0511))
    x = (np.asarray(lon_deg, dtype=np.float64) + 180.0) / 360.0 * n
    y = (1.0 - np.arcsinh(np.tan(lat)) / math.pi) / 2.0 * n
    return x, y


def pick_zoom(lat_deg: NDArray[np.float64], lon_deg: NDArray[np.float64], max_tiles: int = MAX_TILES) -> int:
    """The finest zoom (at most :data:`MAX_ZOOM`) at which the tiles under these points number ``max_tiles`` or
    fewer; zoom 0 (one tile, the world) if none is that few."""
    for zoom in range(MAX_ZOOM, -1, -1):
        x, y = tile_xy(lat_deg, lon_deg, zoom)
        count = (int(x.max()) - int(x.min()) + 1) * (int(y.max()) - int(y.min()) + 1)
        if count <= max_tiles:
            return zoom
    return 0


@dataclass(frozen=True)
class TileSource:
    """An XYZ tile server and the folder its tiles are cached in."""

    url_template: str
    cache_dir: Path
    timeout_s: float = 5.0

    def tile(self, zoom: int, x: int, y: int) -> NDArray[np.uint8]:
        """One tile as ``(256, 256, 3)`` RGB, from the cache or the server (then cached)."""
        path = self.cache_dir / str(zoom) / str(x) / f"{y}.img"
        if path.is_file():
            return _decode(path.read_bytes(), f"cached tile {zoom}/{x}/{y}")
        data = self._download(zoom, x, y)
        rgb = _decode(data, f"tile {zoom}/{x}/{y}")
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent)  # written whole, then renamed: never a half tile in cache
        with os.fdopen(fd, "wb") as out:
            out.write(data)
        os.replace(tmp, path)
        return rgb

    def _download(self, zoom: int, x: int, y: int) -> bytes:
        url = self.url_template.format(z=zoom, x=x, y=y)
        request = urllib.request.Request(url, headers={"User-Agent": USER_AGENT})
        try:
            with urllib.request.urlopen(request, timeout=self.timeout_s) as response:
                data: bytes = response.read(MAX_TILE_BYTES + 1)
        except urllib.error.HTTPError as exc:
            raise BasemapError(f"tile server answered {exc.code} for tile {zoom}/{x}/{y}") from None
        except (urllib.error.URLError, TimeoutError, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            raise BasemapError(f"tile server not reachable ({reason})") from None
        if len(data) > MAX_TILE_BYTES:
            raise BasemapError(f"tile {zoom}/{x}/{y} is larger than {MAX_TILE_BYTES // 2**20} MiB")
        return data


def _decode(data: bytes, what: str) -> NDArray[np.uint8]:
    try:
        with Image.open(io.BytesIO(data)) as image:
            if image.size != (TILE_PX, TILE_PX):
                raise BasemapError(f"{what} is {image.size[0]}x{image.size[1]} px, not {TILE_PX}x{TILE_PX}")
            return np.asarray(image.convert("RGB"), dtype=np.uint8)
    except (UnidentifiedImageError, OSError):
        raise BasemapError(f"{what} is not an image") from None


def basemap_image(
    grid: Grid, origin: GeoOrigin, source: TileSource, *, image_px: int = IMAGE_PX
) -> tuple[NDArray[np.uint8], int]:
    """The tiles' imagery over ``grid``'s extent and the zoom it came at: ``(h, w, 3)`` RGB with row 0 along
    the map's south edge (``y`` growing with the row, as the 3-D view's image plane wants it) and column 0
    along its west edge."""
    x0, x1, y0, y1 = grid.extent
    cols = max(1, round(image_px * min(1.0, (x1 - x0) / max(y1 - y0, 1e-9))))
    rows = max(1, round(image_px * min(1.0, (y1 - y0) / max(x1 - x0, 1e-9))))
    xs = x0 + (np.arange(cols) + 0.5) * (x1 - x0) / cols
    ys = y0 + (np.arange(rows) + 0.5) * (y1 - y0) / rows
    east, north = np.meshgrid(xs, ys)
    lat, lon, _ = local_to_geodetic(east, north, np.zeros_like(east), origin)
    zoom = pick_zoom(lat.ravel(), lon.ravel())
    tx, ty = tile_xy(lat, lon, zoom)
    tx0, ty0 = int(tx.min()), int(ty.min())
    tiles_x, tiles_y = int(tx.max()) - tx0 + 1, int(ty.max()) - ty0 + 1
    mosaic = np.zeros((tiles_y * TILE_PX, tiles_x * TILE_PX, 3), dtype=np.uint8)
    for j in range(tiles_y):
        for i in range(tiles_x):
            tile = source.tile(zoom, (tx0 + i) % 2**zoom, ty0 + j)
            mosaic[j * TILE_PX : (j + 1) * TILE_PX, i * TILE_PX : (i + 1) * TILE_PX] = tile
    px = np.clip(((tx - tx0) * TILE_PX).astype(np.int64), 0, mosaic.shape[1] - 1)
    py = np.clip(((ty - ty0) * TILE_PX).astype(np.int64), 0, mosaic.shape[0] - 1)
    return mosaic[py, px], zoom
