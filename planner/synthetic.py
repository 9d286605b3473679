"""Synthetic scout scans for tests and the demo: the paper's field course and three planner cases.

Each scene is an analytic surface ``z = surface(x, y)`` (m) that a simulated scout scans from a few
viewpoints a few metres above ground. The clouds look like real ones: density falls off with range,
returns carry RTK-grade noise, and whatever a ray from the scout cannot see (behind obstacles, under
overhangs of the terrain) is missing, so the maps have occlusion holes.

Scenes (map frame: x east, y north, metres):

- ``field_course``: the paper's outdoor course, 8 x 18 m, with a band of artificial obstacles (boxes too
  close together for the 1.37 m-wide assembled vehicle) that blocks ground travel across its whole width.
- ``planner_case(2)``: rolling terrain with scattered rocks: continuous ground access from every start.
- ``planner_case(1)``: the goal lies on a plateau behind a 1.5 m cliff: an elevation discontinuity cuts
  the ground layer.
- ``planner_case(3)``: a 1 m deep ravine and a boulder field cut the ground layer between starts and goal.
- ``wall_field``: a 24 x 10 m field cut wall to wall by a 4 m high wall: the team must fly over it.
- ``conifer_band``: a 30 x 12 m field crossed by a band of 9-12 m conifers with a 0.8 m wall hidden in it.

Each scene also keeps its ``surface``: the world itself, which the simulated team flies and drives against
(:func:`world_points`); the scan, with its occlusion holes and noise, is only what the scout saw of it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from planner.geo import GeoOrigin
from planner.rasterize import build_terrain_map
from planner.terrain import FloatArray, TerrainMap, TerrainParams

Surface = Callable[[FloatArray, FloatArray], FloatArray]
XY = tuple[float, float]

# Where the demo's local frame sits on Earth: an open field in North Carolina (illustrative).
DEMO_GEO_ORIGIN = GeoOrigin(36.0014, -78.9382, 120.0)


@dataclass(frozen=True)
class SyntheticScene:
    """A synthetic scan and the mission set on it. ``points`` is ``(N, 3)`` in metres, map frame."""

    name: str
    points: FloatArray
    starts: list[XY]
    goal: XY
    resolution_m: float
    description: str
    extent: tuple[float, float, float, float]
    """``(x_min, x_max, y_min, y_max)`` of the scanned area (m)."""
    geo_origin: GeoOrigin | None = field(default=DEMO_GEO_ORIGIN)
    surface: Surface | None = field(default=None, compare=False)
    """The world: ``z = surface(x, y)`` (m) of everything that stands on the ground, solid down to it."""


@dataclass(frozen=True)
class _ScanSpec:
    extent: tuple[float, float, float, float]
    density_per_m2: float
    """Returns per square metre close to the scout (within ``full_density_range_m``): about 20 per cell at
    the scene's resolution, so open ground is observed and holes come from occlusion and range."""
    viewpoints: tuple[XY, ...]
    altitude_m: float = 3.0
    full_density_range_m: float = 6.0
    noise_z_m: float = 0.015
    noise_xy_m: float = 0.01


def _boxes(x: FloatArray, y: FloatArray, boxes: list[tuple[float, float, float, float, float]]) -> FloatArray:
    """Height added by axis-aligned boxes ``(x0, y0, x1, y1, height)``."""
    out = np.zeros_like(x)
    for x0, y0, x1, y1, height in boxes:
        inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        out = np.where(inside, np.maximum(out, height), out)
    return out


def _scan(surface: Surface, spec: _ScanSpec, rng: np.random.Generator) -> FloatArray:
    """Simulate a scout's scan of ``surface``: range fall-off, occlusion by the surface, noise."""
    x0, x1, y0, y1 = spec.extent
    area = (x1 - x0) * (y1 - y0)
    n = int(spec.density_per_m2 * area)
    x = rng.uniform(x0, x1, n)
    y = rng.uniform(y0, y1, n)
    z = surface(x, y)
    views = np.asarray(spec.viewpoints, dtype=np.float64)
    which = rng.integers(0, len(views), n)
    sx, sy = views[which, 0], views[which, 1]
    sz = surface(sx, sy) + spec.altitude_m
    r = np.hypot(x - sx, y - sy)
    keep = rng.random(n) < np.minimum(1.0, (spec.full_density_range_m / np.maximum(r, 1e-6)) ** 2)
    # A return is occluded when the terrain rises above the ray from the scout anywhere along it; the
    # terrain along rays is looked up in a 5 cm raster of the surface.
    step = 0.05
    cols, rows = int(np.ceil((x1 - x0) / step)) + 1, int(np.ceil((y1 - y0) / step)) + 1
    gx, gy = np.meshgrid(x0 + step * np.arange(cols), y0 + step * np.arange(rows))
    raster = surface(gx, gy)
    x, y, z, sx, sy, sz = (a[keep] for a in (x, y, z, sx, sy, sz))
    visible = np.ones(x.size, dtype=bool)
    for t in np.linspace(0.05, 0.95, 40):
        jj = np.clip(np.rint((sx + t * (x - sx) - x0) / step).astype(np.int64), 0, cols - 1)
        ii = np.clip(np.rint((sy + t * (y - sy) - y0) / step).astype(np.int64), 0, rows - 1)
        visible &= raster[ii, jj] <= sz + t * (z - sz) + 0.02
    keep = visible
    x, y, z = x[keep], y[keep], z[keep]
    m = x.size
    return np.column_stack(
        [
            np.clip(x + rng.normal(0.0, spec.noise_xy_m, m), x0, x1 - 1e-9),
            np.clip(y + rng.normal(0.0, spec.noise_xy_m, m), y0, y1 - 1e-9),
            z + rng.normal(0.0, spec.noise_z_m, m),
        ]
    )


def _field_course_surface(x: FloatArray, y: FloatArray) -> FloatArray:
    ground = 0.03 * np.sin(0.7 * x) * np.cos(0.9 * y) + 0.01 * x
    boxes = []
    # Obstacle band x in [4.5, 11]: 0.5 m boxes, 0.4 m tall, on a 1.2 m lattice (0.7 m gaps < 1.37 m).
    for bx in np.arange(4.5, 11.0, 1.2):
        for k, by in enumerate(np.arange(-0.2, 8.2, 1.2)):
            shift = 0.6 * (k % 2)
            boxes.append((bx + shift, by, bx + shift + 0.5, by + 0.5, 0.4))
    return ground + _boxes(x, y, boxes)


def _rolling_surface(x: FloatArray, y: FloatArray) -> FloatArray:
    hills = 0.6 * np.sin(2 * np.pi * x / 14.0) * np.cos(2 * np.pi * y / 17.0) + 0.02 * x
    rocks = _boxes(
        x,
        y,
        [(6, 6, 7, 7, 0.5), (12, 18, 13.5, 19, 0.6), (20, 8, 21, 9.5, 0.5), (15, 12, 16, 13, 0.4)],
    )
    return hills + rocks


def _cliff_surface(x: FloatArray, y: FloatArray) -> FloatArray:
    base = 0.3 * np.sin(2 * np.pi * x / 16.0) * np.cos(2 * np.pi * y / 19.0)
    plateau = np.where(x + 0.5 * np.sin(y / 3.0) > 19.0, 1.5, 0.0)  # a 1.5 m cliff, wall to wall
    rocks = _boxes(x, y, [(8, 10, 9, 11, 0.5), (12, 22, 13, 23.5, 0.5)])
    return base + plateau + rocks


def _ravine_surface(x: FloatArray, y: FloatArray) -> FloatArray:
    base = 0.25 * np.cos(2 * np.pi * x / 18.0) * np.sin(2 * np.pi * y / 13.0) + 0.01 * y
    ravine = np.where(np.abs(y - 14.0 - 1.5 * np.sin(x / 4.0)) < 1.2, -1.0, 0.0)
    boulders = []
    rng = np.random.default_rng(3)
    for bx, by in rng.uniform([2.0, 17.0], [28.0, 21.0], size=(45, 2)):
        boulders.append((bx, by, bx + 0.8, by + 0.8, 0.5))
    return base + ravine + _boxes(x, y, boulders)


def _wall_surface(x: FloatArray, y: FloatArray) -> FloatArray:
    ground = 0.02 * np.sin(0.5 * x) * np.cos(0.6 * y)
    return ground + _boxes(x, y, [(11.85, -1.0, 12.15, 11.0, 4.0)])  # 0.3 m thick, 4 m tall, wall to wall


def conifers(seed: int = 7) -> FloatArray:
    """The conifer band's trees: ``(n, 5)`` rows of ``x, y, crown radius, crown base, top`` (m)."""
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.arange(12.0, 19.0, 2.4), np.arange(0.6, 12.0, 2.4))
    centres = np.column_stack([xs.ravel(), ys.ravel()]) + rng.uniform(-0.5, 0.5, (xs.size, 2))
    n = len(centres)
    return np.column_stack([centres, rng.uniform(1.3, 1.8, n), rng.uniform(0.8, 1.5, n), rng.uniform(9.0, 12.0, n)])


_CONIFERS = conifers()


def _conifer_surface(x: FloatArray, y: FloatArray) -> FloatArray:
    """Cone crowns from their base up to their top; a 0.25 m trunk under each; a 0.8 m wall at x = 15."""
    ground = 0.03 * np.sin(0.4 * x) * np.cos(0.5 * y) + 0.01 * x
    stands = _boxes(x, y, [(14.9, -1.0, 15.1, 13.0, 0.8)])
    for tx, ty, radius, base, top in _CONIFERS:
        r = np.hypot(x - tx, y - ty)
        crown = np.where(r < radius, top - (top - base) * r / radius, 0.0)
        trunk = np.where(r < 0.125, top, 0.0)
        stands = np.maximum(stands, np.maximum(crown, trunk))
    return ground + stands


_FIELD = _ScanSpec(
    extent=(0.0, 18.0, 0.0, 8.0),
    density_per_m2=2500.0,
    viewpoints=((2.0, 2.0), (2.0, 6.0), (9.0, 4.0), (16.0, 2.0), (16.0, 6.0)),
    altitude_m=3.5,
)
_CASE_SPEC = _ScanSpec(
    extent=(0.0, 30.0, 0.0, 30.0),
    density_per_m2=400.0,
    viewpoints=((5.0, 5.0), (5.0, 25.0), (15.0, 15.0), (25.0, 5.0), (25.0, 25.0), (5, 15), (25, 15)),
    altitude_m=4.0,
    full_density_range_m=10.0,
)
_WALL_SPEC = _ScanSpec(
    extent=(0.0, 24.0, 0.0, 10.0),
    density_per_m2=1500.0,
    viewpoints=((3.0, 3.0), (3.0, 7.0), (12.0, 5.0), (21.0, 3.0), (21.0, 7.0)),
    altitude_m=8.0,
    full_density_range_m=8.0,
)
_CONIFER_SPEC = _ScanSpec(
    extent=(0.0, 30.0, 0.0, 12.0),
    density_per_m2=1200.0,
    viewpoints=((3.0, 6.0), (10.0, 3.0), (15.0, 6.0), (20.0, 9.0), (27.0, 6.0)),
    altitude_m=16.0,
    full_density_range_m=10.0,
)
_CASES: dict[int, tuple[Surface, str, list[XY], XY]] = {
    1: (
        _cliff_surface,
        "goal on a plateau behind a 1.5 m cliff",
        [(4.0, 4.0), (4.0, 15.0), (4.0, 26.0)],
        (25.0, 15.0),
    ),
    2: (
        _rolling_surface,
        "rolling terrain, continuous ground access",
        [(3.0, 4.0), (3.0, 15.0), (4.0, 26.0)],
        (26.0, 15.0),
    ),
    3: (
        _ravine_surface,
        "a ravine and a boulder field cut the ground",
        [(4.0, 4.0), (15.0, 4.0), (26.0, 4.0)],
        (15.0, 26.0),
    ),
}


@lru_cache(maxsize=8)
def field_course(seed: int = 0) -> SyntheticScene:
    """The paper's 8 x 18 m outdoor course: drive, fly over the obstacle band, land, drive to the goal."""
    rng = np.random.default_rng(seed)
    return SyntheticScene(
        name="field-course",
        points=_scan(_field_course_surface, _FIELD, rng),
        starts=[(1.0, 1.5)],
        goal=(16.5, 6.0),
        resolution_m=0.1,
        description="8 x 18 m course; boxes 0.4 m tall with 0.7 m gaps block ground travel for x in 4.5..11.6 m",
        extent=_FIELD.extent,
        surface=_field_course_surface,
    )


_TALL: dict[str, tuple[Surface, _ScanSpec, int, XY, XY, str]] = {
    "wall": (
        _wall_surface, _WALL_SPEC, 4000, (2.0, 5.0), (22.0, 5.0),
        "24 x 10 m field; a 4 m wall, 0.3 m thick, cuts it wall to wall at x = 12 m",
    ),
    "forest": (
        _conifer_surface, _CONIFER_SPEC, 5000, (2.0, 6.0), (28.0, 6.0),
        "30 x 12 m field; conifers 9-12 m tall for x in 11..20 m, a 0.8 m wall inside at x = 15 m",
    ),
}  # fmt: skip
"""Scenes with tall things: surface, scan, seed base, start, goal, description."""


@lru_cache(maxsize=8)
def _tall_scene(name: str, seed: int) -> SyntheticScene:
    surface, spec, seed_base, start, goal, description = _TALL[name]
    return SyntheticScene(
        name=name,
        points=_scan(surface, spec, np.random.default_rng(seed_base + seed)),
        starts=[start],
        goal=goal,
        resolution_m=0.1,
        description=description,
        extent=spec.extent,
        surface=surface,
    )


def wall_field(seed: int = 0) -> SyntheticScene:
    """A 24 x 10 m field cut wall to wall by a 4 m wall at x = 12: no way round on the ground."""
    return _tall_scene("wall", seed)


def conifer_band(seed: int = 0) -> SyntheticScene:
    """A 30 x 12 m field crossed by a band of 9-12 m conifers (x 11-20) with a 0.8 m wall hidden at x = 15."""
    return _tall_scene("forest", seed)


@lru_cache(maxsize=8)
def planner_case(case: int, seed: int = 0) -> SyntheticScene:
    """One of three 30 x 30 m planner cases like the paper's Fig. 4 (``case`` in 1, 2, 3)."""
    if case not in _CASES:
        raise ValueError(f"case must be 1, 2 or 3, got {case}")
    surface, description, starts, goal = _CASES[case]
    rng = np.random.default_rng(1000 * case + seed)
    spec = _CASE_SPEC
    return SyntheticScene(
        name=f"case{case}",
        points=_scan(surface, spec, rng),
        starts=starts,
        goal=goal,
        resolution_m=0.25,
        description=description,
        extent=spec.extent,
        surface=surface,
    )


def flat_field(density_per_m2: float, side_m: float = 20.0, *, noise_z_m: float = 0.015, seed: int = 0) -> FloatArray:
    """An open, flat field as a sparse scan gives it: ``density_per_m2`` returns per square metre, uniform
    at random (Poisson per cell), RTK-grade noise; ``(N, 3)`` (m) over ``[0, side_m]^2``, ground at 0."""
    rng = np.random.default_rng(seed)
    n = rng.poisson(density_per_m2 * side_m**2)
    return np.column_stack([rng.uniform(0.0, side_m, (n, 2)), rng.normal(0.0, noise_z_m, n)])


def forest_ground(x: FloatArray, y: FloatArray) -> FloatArray:
    """The ground of :func:`forest_plot` (m): hills up to about 25 deg, with 12 m of relief over 100 m."""
    return 6.0 * np.sin(2 * np.pi * x / 90.0) * np.cos(2 * np.pi * y / 70.0) + 0.15 * x + 0.4 * np.sin(x / 6.0)


def forest_plot(
    side_m: float = 100.0, *, returns_per_m2: float = 40.0, trees_per_ha: float = 500.0, seed: int = 0
) -> FloatArray:
    """An unclassified scan of a forest on hills, as a drone's LiDAR (Livox Mid-360) gives it: ``(N, 3)`` (m).

    Trees have crowns of 2-4 m radius between 4 and 22 m above :func:`forest_ground`; under a crown four in
    five returns stop in the canopy, the rest reach the ground, trunks or 0.3-1.5 m of understorey shrubs.
    A tenth of the open ground carries shrubs too. Noise 3 cm.
    """
    rng = np.random.default_rng(seed)
    n = rng.poisson(returns_per_m2 * side_m**2)
    x, y = rng.uniform(0.0, side_m, n), rng.uniform(0.0, side_m, n)
    ground = forest_ground(x, y)
    trees = rng.uniform(0.0, side_m, (rng.poisson(trees_per_ha * side_m**2 / 1e4), 2))
    radius = rng.uniform(2.0, 4.0, len(trees))
    base, top = rng.uniform(4.0, 10.0, len(trees)), rng.uniform(12.0, 22.0, len(trees))
    z = ground.copy()
    if len(trees):
        from scipy.spatial import cKDTree

        dist, which = cKDTree(trees).query(np.column_stack([x, y]))
        under = dist < radius[which]
        canopy = under & (rng.random(n) < 0.95)
        w = which[canopy]
        depth = np.sqrt(np.clip(1 - (dist[canopy] / radius[w]) ** 2, 0, 1))  # dome-shaped crowns
        z[canopy] += base[w] + (top[w] - base[w]) * depth * rng.uniform(0.3, 1.0, canopy.sum())
        shrub = under & ~canopy & (rng.random(n) < 0.3)
        z[shrub] += rng.uniform(0.3, 1.5, shrub.sum())
    open_shrub = (z == ground) & (rng.random(n) < 0.1)
    z[open_shrub] += rng.uniform(0.2, 1.0, open_shrub.sum())
    return np.column_stack([x, y, z + rng.normal(0.0, 0.03, n)])


SCENES: dict[str, Callable[[int], SyntheticScene]] = {
    "field-course": field_course,
    "case1": lambda seed: planner_case(1, seed),
    "case2": lambda seed: planner_case(2, seed),
    "case3": lambda seed: planner_case(3, seed),
    "wall": wall_field,
    "forest": conifer_band,
}


def world_points(scene: SyntheticScene, spacing_m: float = 0.05) -> FloatArray:
    """The scene's world as points ``(N, 3)`` (m): its surface sampled every ``spacing_m`` over its extent
    and a metre beyond, each a column solid down to the ground. What the simulated team can hit."""
    if scene.surface is None:
        raise ValueError(f"scene {scene.name} keeps no surface")
    x0, x1, y0, y1 = scene.extent
    xs = np.arange(x0 - 1.0, x1 + 1.0 + 1e-9, spacing_m)
    ys = np.arange(y0 - 1.0, y1 + 1.0 + 1e-9, spacing_m)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel(), scene.surface(gx, gy).ravel()])


def scene_map(scene: SyntheticScene, params: TerrainParams | None = None) -> TerrainMap:
    """Rasterize a scene's cloud at its own resolution (or ``params``) into a terrain map."""
    params = params or TerrainParams(resolution_m=scene.resolution_m)
    metadata = {
        "source": f"synthetic:{scene.name}",
        "points_in": int(scene.points.shape[0]),
        "geo_origin": scene.geo_origin.to_dict() if scene.geo_origin else None,
    }
    return build_terrain_map(scene.points, params, metadata=metadata)
