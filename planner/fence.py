"""Geofences: where the team may be, on the ground and in the air.

A site's fence is at most one keep-in polygon and any number of keep-out polygons (map frame, metres), each
with an optional ceiling in metres above the ground under it:

- **keep-in**: the team never leaves it; its ceiling is the highest the team may fly there (under the
  lattice's own legal ceiling, whichever is lower). Holes in a keep-in polygon are keep-outs.
- **keep-out**: the team never enters it on the ground. In the air it is a volume from the ground up to its
  ceiling: with a ceiling the team may fly over it, clearing its top as it clears a roof; without one it
  may not fly over it at all.

The planner reads a fence through :func:`rasterize`: per cell, what is closed on the ground, what is closed
in the air, the top to clear and the ceiling. Cells count by their centre, then the fence is pulled in by
one cell (a keep-in shrinks, a keep-out grows), so that a cell the polygon's edge crosses is closed; the
formation's reach is added on top of that by :func:`planner.flight.flight_heights` and the footprint by the
lattice. :meth:`Fence.breach` is the exact test of one body against the polygons, as the fleet watches it.

GeoJSON (:func:`fence_from_geojson`, :meth:`Fence.to_geojson`): a FeatureCollection of Polygon or
MultiPolygon features with ``properties.zone`` ``"keep_in"`` or ``"keep_out"``, optional ``ceiling_m`` and
``name``. Coordinates are WGS84 ``[lon, lat]`` (RFC 7946) for a map with a geo origin, or map-frame
``[x, y]`` metres when the collection says ``"frame": "map"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from planner.errors import InputError
from planner.geo import GeoOrigin, geodetic_to_local, local_to_geodetic
from planner.grid import Grid

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
ZoneKind = Literal["keep_in", "keep_out"]

MAX_VERTICES = 2000
"""Most vertices of one polygon (the self-crossing check is quadratic; a site boundary has tens)."""
MAX_ZONES = 200


@dataclass(frozen=True)
class Zone:
    """One fence polygon: ``vertices`` ``(N, 2)`` (m, map frame; the ring is not closed)."""

    kind: ZoneKind
    vertices: FloatArray
    ceiling_m: float | None = None
    """m above the ground: a keep-in's highest flight; a keep-out's top. None: unbounded."""
    name: str = ""

    @property
    def label(self) -> str:
        return f"{self.kind.replace('_', '-')} {self.name!r}" if self.name else self.kind.replace("_", "-")

    def contains(self, x: float, y: float) -> bool:
        """``(x, y)`` (m) lies inside the polygon (even-odd rule; a point on an edge may fall either way)."""
        return bool(_inside(self.vertices, np.array([x]), np.array([y]))[0])


@dataclass(frozen=True)
class Fence:
    """A site's fence (see the module docstring); checked as it is made: :class:`InputError` naming the zone."""

    keep_in: Zone | None = None
    keep_out: tuple[Zone, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        zones = self.zones
        if len(zones) > MAX_ZONES:
            raise InputError(f"a fence has at most {MAX_ZONES} zones, got {len(zones)}")
        for zone in zones:
            problem = polygon_problem(zone.vertices)
            if problem is not None:
                raise InputError(f"fence {zone.label}: {problem}")
            c = zone.ceiling_m
            if c is not None and not (math.isfinite(c) and c > 0):
                raise InputError(f"fence {zone.label}: ceiling_m must be a positive number of metres, got {c}")
        if self.keep_in is not None and self.keep_in.kind != "keep_in":
            raise InputError("the fence's keep-in zone must be of kind keep_in")
        if any(z.kind != "keep_out" for z in self.keep_out):
            raise InputError("the fence's keep-out zones must be of kind keep_out")

    @property
    def zones(self) -> list[Zone]:
        return ([self.keep_in] if self.keep_in is not None else []) + list(self.keep_out)

    def __bool__(self) -> bool:
        return bool(self.zones)

    def breach(self, x: float, y: float, height_agl_m: float) -> str | None:
        """Why a body at ``(x, y)`` (m), ``height_agl_m`` above the ground, is outside the fence; None if inside."""
        keep_in = self.keep_in
        if keep_in is not None:
            if not keep_in.contains(x, y):
                return f"left the {keep_in.label} at {x:.2f}, {y:.2f} m"
            if keep_in.ceiling_m is not None and height_agl_m > keep_in.ceiling_m:
                return (
                    f"{height_agl_m:.1f} m above ground, over the {keep_in.label}'s ceiling of {keep_in.ceiling_m:g} m"
                )
        for zone in self.keep_out:
            below_top = zone.ceiling_m is None or height_agl_m <= zone.ceiling_m
            if below_top and zone.contains(x, y):
                return f"entered the {zone.label} at {x:.2f}, {y:.2f} m"
        return None

    def check_position(self, xy: tuple[float, float], what: str) -> None:
        """:class:`InputError` if ``what`` (a start, the goal) at ``xy`` (m) is not a place the team may stand."""
        x, y = xy
        if self.keep_in is not None and not self.keep_in.contains(x, y):
            raise InputError(f"{what} ({x:g}, {y:g}) is outside the fence's {self.keep_in.label}")
        for zone in self.keep_out:
            if zone.contains(x, y):
                raise InputError(f"{what} ({x:g}, {y:g}) is inside the fence's {zone.label}")

    @property
    def keep_in_ceiling_m(self) -> float:
        """The keep-in's ceiling (m above ground; inf if none)."""
        c = None if self.keep_in is None else self.keep_in.ceiling_m
        return math.inf if c is None else c

    def to_geojson(self, geo_origin: GeoOrigin | None = None) -> dict[str, Any]:
        """The fence as a GeoJSON FeatureCollection: WGS84 with a geo origin, else the map frame."""
        features = []
        for zone in self.zones:
            ring = np.vstack([zone.vertices, zone.vertices[:1]])
            if geo_origin is not None:
                lat, lon, _ = local_to_geodetic(ring[:, 0], ring[:, 1], np.zeros(len(ring)), geo_origin)
                coords = [[round(float(a), 9), round(float(b), 9)] for a, b in zip(lon, lat, strict=True)]
            else:
                coords = [[round(float(a), 4), round(float(b), 4)] for a, b in ring]
            props: dict[str, Any] = {"zone": zone.kind, "ceiling_m": zone.ceiling_m}
            if zone.name:
                props["name"] = zone.name
            features.append(
                {"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": [coords]}}
            )
        out: dict[str, Any] = {"type": "FeatureCollection", "features": features}
        if geo_origin is None:
            out["frame"] = "map"
        return out


def polygon_problem(vertices: FloatArray) -> str | None:
    """What is wrong with a polygon ring ``(N, 2)`` for a fence (None when it is a simple polygon)."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2:
        return "a polygon needs [x, y] vertices"
    if len(v) > MAX_VERTICES:
        return f"a polygon has at most {MAX_VERTICES} vertices, got {len(v)}"
    if not np.isfinite(v).all():
        return "a vertex is not a finite number"
    if len(v) < 3:
        return f"a polygon needs at least 3 distinct vertices, got {len(v)}"
    crossing = _first_crossing(v)
    if crossing is not None:  # before the area: a figure of eight's two lobes can cancel it out
        a, b = crossing
        return f"the polygon crosses itself (edges {a + 1} and {b + 1})"
    x, y = v[:, 0], v[:, 1]
    if not 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))) > 0:
        return "the polygon has no area"
    return None


def _first_crossing(v: FloatArray) -> tuple[int, int] | None:
    """The first pair of non-adjacent edges of ring ``v`` that touch or cross (edge k joins k and k+1)."""
    a, b = v, np.roll(v, -1, axis=0)
    n = len(v)
    for k in range(n - 2):
        others = np.arange(k + 2, n if k > 0 else n - 1)  # the last edge is adjacent to edge 0
        touching = others[_segments_touch(a[k], b[k], a[others], b[others])] if others.size else others
        if touching.size:
            return k, int(touching[0])
    return None


def _segments_touch(p: FloatArray, q: FloatArray, r: FloatArray, s: FloatArray) -> BoolArray:
    """Segment ``p-q`` touches or crosses each segment ``r[m]-s[m]``."""

    def orient(a: Any, b: Any, c: Any) -> Any:
        return np.sign(
            (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
        )

    def on_segment(a: Any, b: Any, c: Any) -> Any:  # c collinear with a-b: within its bounding box
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        return ((c >= lo) & (c <= hi)).all(axis=-1)

    o1, o2 = orient(p, q, r), orient(p, q, s)
    o3, o4 = orient(r, s, p), orient(r, s, q)
    proper = (o1 * o2 < 0) & (o3 * o4 < 0)
    touch = (
        ((o1 == 0) & on_segment(p, q, r))
        | ((o2 == 0) & on_segment(p, q, s))
        | ((o3 == 0) & on_segment(r, s, p))
        | ((o4 == 0) & on_segment(r, s, q))
    )
    return np.asarray(proper | touch)


def _inside(vertices: FloatArray, x: FloatArray, y: FloatArray) -> BoolArray:
    """Points ``(x, y)`` inside the ring (even-odd rule)."""
    a, b = vertices, np.roll(vertices, -1, axis=0)
    px, py = x[:, None], y[:, None]
    spans = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross_x = a[None, :, 0] + (py - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (
            b[None, :, 1] - a[None, :, 1]
        )
    return np.asarray((spans & (px < cross_x)).sum(axis=1) % 2 == 1)


def polygon_cells(vertices: FloatArray, grid: Grid) -> BoolArray:
    """``(rows, cols)``: cells whose centre lies inside the ring (even-odd), by scanlines along the rows."""
    rows, cols, res = grid.rows, grid.cols, grid.resolution
    a, b = vertices, np.roll(vertices, -1, axis=0)
    yc = grid.origin_y + (np.arange(rows) + 0.5) * res
    spans = (a[None, :, 1] > yc[:, None]) != (b[None, :, 1] > yc[:, None])  # (rows, edges)
    ri, ei = np.nonzero(spans)
    t = (yc[ri] - a[ei, 1]) / (b[ei, 1] - a[ei, 1])
    cross_x = a[ei, 0] + t * (b[ei, 0] - a[ei, 0])
    # the first column whose centre lies right of the crossing toggles inside/outside
    first = np.clip(np.ceil((cross_x - grid.origin_x) / res - 0.5), 0, cols).astype(np.int64)
    toggles = np.zeros((rows, cols + 1), dtype=np.int64)
    np.add.at(toggles, (ri, first), 1)
    return np.asarray(np.cumsum(toggles, axis=1)[:, :cols] % 2 == 1)


def _grow(mask: BoolArray) -> BoolArray:
    """``mask`` grown by one cell to its 8 neighbours."""
    out = mask.copy()
    padded = np.pad(mask, 1)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            out |= padded[1 + di : 1 + di + mask.shape[0], 1 + dj : 1 + dj + mask.shape[1]]
    return out


@dataclass(frozen=True)
class FenceRaster:
    """A fence on a grid, as the planner reads it; ``(rows, cols)`` arrays."""

    ground_closed: BoolArray
    """The team may not stand or drive here (outside the keep-in, or in a keep-out)."""
    air_closed: BoolArray
    """The formation may not fly over here (outside the keep-in, or in a keep-out without a ceiling)."""
    top_agl_m: FloatArray
    """Height above ground the formation must clear (a keep-out's ceiling); NaN where none."""
    ceiling_agl_m: FloatArray
    """Highest flight above ground (the keep-in's ceiling); inf where none."""


def rasterize(fence: Fence, grid: Grid) -> FenceRaster:
    """The fence on ``grid``, pulled in by one cell (see the module docstring); :class:`InputError` if it
    leaves no cell of the map open."""
    shape = grid.shape
    ground_closed = np.zeros(shape, dtype=bool)
    air_closed = np.zeros(shape, dtype=bool)
    top = np.full(shape, np.nan)
    ceiling = np.full(shape, np.inf)
    if fence.keep_in is not None:
        outside = _grow(~polygon_cells(fence.keep_in.vertices, grid))
        if outside.all():
            x0, x1, y0, y1 = grid.extent
            raise InputError(
                f"the fence's {fence.keep_in.label} holds no cell of the map (x {x0:g} .. {x1:g} m, y {y0:g} .. "
                f"{y1:g} m); WGS84 positions are [lon, lat]"
            )
        ground_closed |= outside
        air_closed |= outside
        if fence.keep_in.ceiling_m is not None:
            ceiling[:] = fence.keep_in.ceiling_m
    for zone in fence.keep_out:
        inside = _grow(polygon_cells(zone.vertices, grid) | _vertex_cells(zone.vertices, grid))
        ground_closed |= inside
        if zone.ceiling_m is None:
            air_closed |= inside
        else:
            top = np.where(inside, np.fmax(top, zone.ceiling_m), top)
    if ground_closed.all():
        raise InputError("the fence's keep-out zones cover the whole map (inside its keep-in): nowhere is left open")
    return FenceRaster(ground_closed, air_closed, top, ceiling)


def _vertex_cells(vertices: FloatArray, grid: Grid) -> BoolArray:
    """Cells holding a vertex (a keep-out thinner than a cell still closes where its corners are)."""
    mask = np.zeros(grid.shape, dtype=bool)
    i, j = grid.cell_of(vertices[:, 0], vertices[:, 1])
    ok = (i >= 0) & (i < grid.rows) & (j >= 0) & (j < grid.cols)
    mask[i[ok], j[ok]] = True
    return mask


# --- GeoJSON ---------------------------------------------------------------------------------------------


def fence_from_geojson(data: Any, geo_origin: GeoOrigin | None = None) -> Fence:
    """A :class:`Fence` from a GeoJSON FeatureCollection (or one Feature); :class:`InputError` naming what is
    wrong. WGS84 coordinates need the map's ``geo_origin``; ``"frame": "map"`` gives map-frame metres."""
    if not isinstance(data, dict):
        raise InputError("a fence is a GeoJSON object (a FeatureCollection of Polygon features)")
    kind = data.get("type")
    features = data.get("features") if kind == "FeatureCollection" else [data] if kind == "Feature" else None
    if not isinstance(features, list):
        raise InputError(f"a fence is a GeoJSON FeatureCollection or Feature, got type {kind!r}")
    frame = data.get("frame", "wgs84")
    if frame not in ("map", "wgs84"):
        raise InputError(f"fence frame must be 'map' or 'wgs84', got {frame!r}")
    if frame == "wgs84" and geo_origin is None:
        raise InputError(
            'this map has no geo origin, so a WGS84 fence cannot be placed on it: give "frame": "map" and '
            "map-frame metres, or set the map's geo origin"
        )
    keep_in: list[Zone] = []
    keep_out: list[Zone] = []
    for n, feature in enumerate(features, start=1):
        for zone in _feature_zones(feature, n, None if frame == "map" else geo_origin):
            (keep_in if zone.kind == "keep_in" else keep_out).append(zone)
    if len(keep_in) > 1:
        raise InputError(f"a fence has at most one keep-in polygon, got {len(keep_in)}")
    return Fence(keep_in[0] if keep_in else None, tuple(keep_out))


def _feature_zones(feature: Any, n: int, geo_origin: GeoOrigin | None) -> list[Zone]:
    where = f"fence feature {n}"
    if not isinstance(feature, dict) or feature.get("type") != "Feature":
        raise InputError(f"{where} is not a GeoJSON Feature")
    props = feature.get("properties") or {}
    geometry = feature.get("geometry") or {}
    if not isinstance(props, dict) or not isinstance(geometry, dict):
        raise InputError(f"{where}: properties and geometry must be objects")
    kind = props.get("zone")
    if kind not in ("keep_in", "keep_out"):
        raise InputError(f"{where}: properties.zone must be 'keep_in' or 'keep_out', got {kind!r}")
    name = str(props.get("name") or "")[:100]
    ceiling = props.get("ceiling_m")
    if ceiling is not None and (isinstance(ceiling, bool) or not isinstance(ceiling, int | float)):
        raise InputError(f"{where}: ceiling_m must be a number of metres or null, got {ceiling!r}")
    gtype, coords = geometry.get("type"), geometry.get("coordinates")
    polygons = [coords] if gtype == "Polygon" else coords if gtype == "MultiPolygon" else None
    if not isinstance(polygons, list) or not polygons:
        raise InputError(f"{where}: geometry must be a Polygon or MultiPolygon, got {gtype!r}")
    zones = []
    for polygon in polygons:
        if not isinstance(polygon, list) or not polygon:
            raise InputError(f"{where}: a polygon is a list of rings")
        outer, *holes = (_ring(r, where, geo_origin) for r in polygon)
        zones.append(Zone(kind, outer, None if ceiling is None else float(ceiling), name))
        if holes and kind == "keep_out":
            raise InputError(f"{where}: a keep-out polygon cannot have holes (give the open part as its own zone)")
        zones += [Zone("keep_out", hole, None, f"{name} hole {k}".strip()) for k, hole in enumerate(holes, 1)]
    return zones


def _ring(ring: Any, where: str, geo_origin: GeoOrigin | None) -> FloatArray:
    try:
        v = np.asarray([[float(p[0]), float(p[1])] for p in ring], dtype=np.float64)
    except (TypeError, ValueError, IndexError):
        raise InputError(f"{where}: a ring is a list of [x, y] positions") from None
    if len(v) > MAX_VERTICES + 1:
        raise InputError(f"{where}: a polygon has at most {MAX_VERTICES} vertices, got {len(v)}")
    if len(v) > 1:  # a repeated vertex is no edge; GeoJSON closes its rings
        v = v[np.concatenate([[True], np.any(v[1:] != v[:-1], axis=1)])]
        v = v[:-1] if len(v) > 1 and np.array_equal(v[0], v[-1]) else v
    if geo_origin is not None and len(v):
        lon, lat = v[:, 0], v[:, 1]
        if not (np.isfinite(v).all() and (np.abs(lat) <= 90).all() and (np.abs(lon) <= 180).all()):
            raise InputError(f"{where}: WGS84 positions are [lon, lat] in degrees")
        x, y, _ = geodetic_to_local(lat, lon, np.full(len(v), geo_origin.alt_m), geo_origin)
        v = np.column_stack([x, y])
    return v
