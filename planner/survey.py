"""The scout's survey: a lawn-mower pattern over an area of interest, sized by the LiDAR's swath, and the scan it
yields.

Map frame (ENU, metres); polygons are ``(K, 2)`` arrays of ``(x, y)`` vertices. Altitudes are above the
ground (AGL, m) of a level survey.

Swath model (:class:`LidarFootprint`): the Livox Mid-360 (360 x 59 deg field of view, 40 m range at 10 %
reflectivity) is taken as mounted rolled 90 deg, so its 360 deg scan plane stands across the track and sees
straight down and to both sides. The usable part of a sweep on the ground ends where returns graze the
ground (``max_off_nadir_deg``, default 60 deg: beyond it the returns thin out and obstacles shadow the
ground behind them) or where the range runs out. At altitude ``h`` the swath is::

    W(h) = 2 * min(h * tan(max_off_nadir), sqrt(max_range^2 - h^2))

Adjacent lines ``s`` apart share ``overlap = 1 - s / W`` of their swaths: ``s = (1 - overlap) * W(h)``. Give
the altitude (the spacing follows) or the spacing (the lowest altitude with that swath follows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.energy import EnergyParams, battery_budget_wh, flight_power_w
from planner.flight import max_filter_square
from planner.terrain import TerrainMap

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LidarFootprint:
    """Cross-track coverage of a scanning LiDAR in level flight over flat ground (see the module docstring)."""

    name: str = "Livox Mid-360"
    max_off_nadir_deg: float = 60.0
    max_range_m: float = 40.0

    def __post_init__(self) -> None:
        if not 0 < self.max_off_nadir_deg < 90:
            raise ValueError(f"max_off_nadir_deg must be in (0, 90), got {self.max_off_nadir_deg}")
        if not (math.isfinite(self.max_range_m) and self.max_range_m > 0):
            raise ValueError(f"max_range_m must be positive, got {self.max_range_m}")

    def swath_width_m(self, altitude_m: float) -> float:
        """Ground swath (m) at ``altitude_m`` above ground; 0 at or beyond the range."""
        h = float(altitude_m)
        if h <= 0 or h >= self.max_range_m:
            return 0.0
        return 2.0 * min(h * math.tan(math.radians(self.max_off_nadir_deg)), math.sqrt(self.max_range_m**2 - h**2))

    @property
    def widest_swath_m(self) -> float:
        """The largest swath, flown at :attr:`best_altitude_m`."""
        return self.swath_width_m(self.best_altitude_m)

    @property
    def best_altitude_m(self) -> float:
        """Where the angle limit and the range limit meet: ``R cos(max_off_nadir)``."""
        return self.max_range_m * math.cos(math.radians(self.max_off_nadir_deg))

    def altitude_for_swath(self, width_m: float) -> float:
        """The lowest altitude (m) whose swath is ``width_m``; ``ValueError`` beyond the widest swath."""
        if not (math.isfinite(width_m) and 0 < width_m <= self.widest_swath_m + 1e-9):
            raise ValueError(
                f"a swath of {width_m:.1f} m is more than the {self.name} covers "
                f"(at most {self.widest_swath_m:.1f} m at {self.best_altitude_m:.1f} m): reduce the line spacing"
            )
        return 0.5 * width_m / math.tan(math.radians(self.max_off_nadir_deg))


@dataclass(frozen=True)
class SurveyPattern:
    """A lawn-mower pattern: ``waypoints`` ``(M, 2)`` (m, map frame) in flight order, two per line."""

    waypoints: FloatArray
    altitude_m: float
    line_spacing_m: float
    swath_m: float
    overlap: float
    angle_deg: float
    """Direction of the lines, counter-clockwise from ``+x``."""

    @property
    def lines(self) -> int:
        return int(self.waypoints.shape[0] // 2)

    @property
    def length_m(self) -> float:
        return float(np.hypot(*np.diff(self.waypoints, axis=0).T).sum()) if len(self.waypoints) > 1 else 0.0

    def to_dict(self) -> dict[str, object]:
        return {
            "altitude_m": round(self.altitude_m, 3),
            "line_spacing_m": round(self.line_spacing_m, 3),
            "swath_m": round(self.swath_m, 3),
            "overlap": self.overlap,
            "angle_deg": round(self.angle_deg, 3),
            "lines": self.lines,
            "length_m": round(self.length_m, 3),
            "waypoints": self.waypoints.round(3).tolist(),
        }


def _polygon(polygon: ArrayLike) -> FloatArray:
    p = np.asarray(polygon, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3 or not np.all(np.isfinite(p)):
        raise ValueError(f"polygon must be a finite (K, 2) array of (x, y) vertices, K >= 3, got shape {p.shape}")
    if np.allclose(p[0], p[-1]):
        p = p[:-1]
    if abs(polygon_area(p)) < 1e-6:
        raise ValueError("polygon has no area")
    return p


def polygon_area(polygon: FloatArray) -> float:
    """Signed area (m^2) by the shoelace formula (positive counter-clockwise)."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _longest_edge_angle(polygon: FloatArray) -> float:
    edges = np.roll(polygon, -1, axis=0) - polygon
    k = int(np.argmax(np.hypot(*edges.T)))
    return math.degrees(math.atan2(edges[k, 1], edges[k, 0]))


def _crossings(polygon: FloatArray, y: float) -> FloatArray:
    """``x`` where the horizontal line at ``y`` crosses the polygon's edges."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    straddles = (a[:, 1] <= y) != (b[:, 1] <= y)
    a, b = a[straddles], b[straddles]
    t = (y - a[:, 1]) / (b[:, 1] - a[:, 1])
    return a[:, 0] + t * (b[:, 0] - a[:, 0])


MAX_SURVEY_LINES = 2000
"""Most lines of one survey: a day of the scout's flying at the narrowest useful spacing; more is an input error."""


def survey_pattern(
    polygon: ArrayLike,
    *,
    overlap: float = 0.3,
    altitude_m: float | None = None,
    line_spacing_m: float | None = None,
    angle_deg: float | None = None,
    lidar: LidarFootprint | None = None,
    run_in_m: float = 0.0,
) -> SurveyPattern:
    """A lawn-mower pattern covering ``polygon`` with adjacent swaths sharing ``overlap`` (in ``[0, 1)``).

    Give ``altitude_m`` (AGL) or ``line_spacing_m`` (not both; neither: 10 m). Lines run along ``angle_deg``
    (default: the polygon's longest edge), centred across the polygon, alternating direction, each clipped to
    the polygon's extent along it and lengthened by ``run_in_m`` at both ends.
    """
    lidar = lidar or LidarFootprint()
    poly = _polygon(polygon)
    if not 0 <= overlap < 1:
        raise ValueError(f"overlap must be in [0, 1), got {overlap}")
    if altitude_m is not None and line_spacing_m is not None:
        raise ValueError("give altitude_m or line_spacing_m, not both: the overlap sets the other")
    if line_spacing_m is not None:
        if not (math.isfinite(line_spacing_m) and line_spacing_m > 0):
            raise ValueError(f"line_spacing_m must be positive, got {line_spacing_m}")
        swath = line_spacing_m / (1.0 - overlap)
        altitude = lidar.altitude_for_swath(swath)
        spacing = float(line_spacing_m)
    else:
        altitude = 10.0 if altitude_m is None else float(altitude_m)
        swath = lidar.swath_width_m(altitude)
        if swath <= 0:
            raise ValueError(f"altitude_m must be in (0, {lidar.max_range_m}) m for the {lidar.name}, got {altitude}")
        spacing = (1.0 - overlap) * swath
    angle = _longest_edge_angle(poly) if angle_deg is None else float(angle_deg)
    waypoints = _lines(poly, math.radians(angle), spacing, swath, run_in_m)
    return SurveyPattern(waypoints, altitude, spacing, swath, float(overlap), angle)


def _lines(poly: FloatArray, angle: float, spacing: float, swath: float, run_in_m: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    to_line = np.array([[c, s], [-s, c]])  # map -> frame with the lines along +x'
    q = poly @ to_line.T
    lo, hi = float(q[:, 1].min()), float(q[:, 1].max())
    width = hi - lo
    gaps = 0.0 if width <= swath else (width - swath) / spacing  # inf for a subnormal spacing
    if not gaps < MAX_SURVEY_LINES:
        count = f"{math.ceil(gaps) + 1:,}" if math.isfinite(gaps) else "countless"
        raise ValueError(
            f"a line spacing of {spacing:.3g} m gives {count} lines across the polygon's {width:.0f} m; at most "
            f"{MAX_SURVEY_LINES:,}: use a spacing of at least {width / MAX_SURVEY_LINES:.3g} m or a higher altitude"
        )
    n = 1 if width <= swath else math.ceil(gaps - 1e-9) + 1
    first = lo + 0.5 * (width - (n - 1) * spacing)
    points: list[tuple[float, float]] = []
    for k in range(n):
        y = min(max(first + k * spacing, lo + 1e-9), hi - 1e-9)
        xs = _crossings(q, y)
        if xs.size < 2:
            continue
        a, b = float(xs.min()) - run_in_m, float(xs.max()) + run_in_m
        ends = [(a, y), (b, y)] if len(points) % 4 == 0 else [(b, y), (a, y)]
        points.extend(ends)
    return np.asarray(points, dtype=np.float64) @ to_line


def survey_coverage(pattern: SurveyPattern, polygon: ArrayLike, *, resolution_m: float = 0.25) -> float:
    """Share of ``polygon`` (sampled every ``resolution_m``) within half a swath of a survey line."""
    from matplotlib.path import Path

    poly = _polygon(polygon)
    xs = np.arange(poly[:, 0].min(), poly[:, 0].max() + resolution_m, resolution_m)
    ys = np.arange(poly[:, 1].min(), poly[:, 1].max() + resolution_m, resolution_m)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    pts = pts[Path(poly).contains_points(pts)]
    if pts.size == 0:
        return 0.0
    covered = np.zeros(len(pts), dtype=bool)
    w = pattern.waypoints
    for a, b in zip(w[0::2], w[1::2], strict=False):
        covered |= _distance_to_segment(pts, a, b) <= 0.5 * pattern.swath_m + 1e-9
    return float(covered.mean())


def _distance_to_segment(pts: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    d = b - a
    t = np.clip(((pts - a) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
    return np.hypot(*(pts - (a + t[:, None] * d)).T)


def scan_from_poses(
    reference_m: ArrayLike,
    true_poses_m: ArrayLike,
    estimated_poses_m: ArrayLike,
    *,
    lidar: LidarFootprint | None = None,
    noise_m: float = 0.01,
    seed: int = 0,
) -> FloatArray:
    """The cloud a scout records flying through ``true_poses_m`` (``(P, 3)`` m) over the terrain sampled by
    ``reference_m`` (``(N, 3)`` m, e.g. a dense synthetic scan).

    A point is seen from a pose when it lies below it within the footprint (off-nadir angle and range of
    ``lidar``); each seen point is kept once, displaced by that pose's georeferencing error
    (``estimated - true``, the scout's RTK and SLAM error) plus ``noise_m`` of range noise. Returns ``(M, 3)``.
    """
    from scipy.spatial import cKDTree

    lidar = lidar or LidarFootprint()
    ref = np.asarray(reference_m, dtype=np.float64).reshape(-1, 3)
    true = np.asarray(true_poses_m, dtype=np.float64).reshape(-1, 3)
    est = np.asarray(estimated_poses_m, dtype=np.float64).reshape(-1, 3)
    if true.shape != est.shape:
        raise ValueError(f"true and estimated poses must have the same shape, got {true.shape} and {est.shape}")
    rng = np.random.default_rng(seed)
    tree = cKDTree(ref[:, :2])
    seen_by = np.full(len(ref), -1, dtype=np.int64)
    tan_max = math.tan(math.radians(lidar.max_off_nadir_deg))
    for k, pose in enumerate(true):
        radius = min(lidar.max_range_m, max(0.0, float(pose[2] - ref[:, 2].min())) * tan_max)
        idx = np.asarray(tree.query_ball_point(pose[:2], radius), dtype=np.int64)
        if idx.size == 0:
            continue
        idx = idx[seen_by[idx] < 0]
        drop = pose[2] - ref[idx, 2]
        dist = np.hypot(*(ref[idx, :2] - pose[:2]).T)
        visible = (drop > 0) & (dist <= drop * tan_max) & (np.hypot(dist, drop) <= lidar.max_range_m)
        seen_by[idx[visible]] = k
    kept = np.flatnonzero(seen_by >= 0)
    shift = (est - true)[seen_by[kept]]
    return ref[kept] + shift + rng.normal(0.0, noise_m, (kept.size, 3))


# -- checks an operator's area must pass, and what the survey costs ---------------------------------------------


def self_intersection(polygon: ArrayLike) -> tuple[int, int] | None:
    """The first pair of edges ``(a, b)`` (edge ``k`` runs from vertex ``k`` to ``k + 1``) that cross or touch
    where they should not, or None for a simple polygon. Adjacent edges share only their common vertex."""
    p = np.asarray(polygon, dtype=np.float64)
    if np.allclose(p[0], p[-1]):
        p = p[:-1]
    k = p.shape[0]
    a, b = p, np.roll(p, -1, axis=0)
    for i in range(k):
        j = np.arange(i + 1, k)
        j = j[(j != i + 1) & ~((i == 0) & (j == k - 1))]  # neighbours meet at a vertex by construction
        if j.size and np.any(hit := _segments_meet(a[i], b[i], a[j], b[j])):
            return i, int(j[np.argmax(hit)])
    return None


def _segments_meet(p: FloatArray, q: FloatArray, r: FloatArray, s: FloatArray) -> NDArray[np.bool_]:
    """Whether segment ``p q`` meets each segment ``r s`` (``(N, 2)``), collinear overlaps included."""

    def side(o: FloatArray, u: FloatArray, v: FloatArray) -> FloatArray:
        return np.sign(
            (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0])
        )

    def on(o: FloatArray, u: FloatArray, v: FloatArray) -> NDArray[np.bool_]:
        lo, hi = np.minimum(o, u), np.maximum(o, u)
        return np.all((v >= lo - 1e-12) & (v <= hi + 1e-12), axis=-1)

    d1, d2 = side(r, s, p), side(r, s, q)
    d3, d4 = side(p[None], q[None], r), side(p[None], q[None], s)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    touching = ((d1 == 0) & on(r, s, p)) | ((d2 == 0) & on(r, s, q))
    touching |= ((d3 == 0) & on(p[None], q[None], r)) | ((d4 == 0) & on(p[None], q[None], s))
    return crossing | touching


TURN_DECEL_MPS2 = 1.0
"""How hard the scout slows into a survey waypoint and speeds up out of it (m/s^2), as PX4's mission mode."""
TURN_SPEED_MPS = 0.3
"""Its speed through a waypoint (m/s)."""


def turn_time_s(speed_mps: float) -> float:
    """Time a waypoint adds (s): slowing from ``speed_mps`` to :data:`TURN_SPEED_MPS` and back at
    :data:`TURN_DECEL_MPS2` covers ``(v^2 - v_t^2) / a`` metres in ``2 (v - v_t) / a`` seconds."""
    v, vt, a = speed_mps, min(TURN_SPEED_MPS, speed_mps), TURN_DECEL_MPS2
    return 2.0 * (v - vt) / a - (v * v - vt * vt) / (a * v)


@dataclass(frozen=True)
class SurveyCost:
    """What a survey flight takes from the scout: duration (s), energy (Wh) and what its pack may spend (Wh)."""

    duration_s: float
    energy_wh: float
    budget_wh: float

    @property
    def fits(self) -> bool:
        return self.energy_wh <= self.budget_wh

    def to_dict(self) -> dict[str, float]:
        return {"duration_s": round(self.duration_s, 1), "energy_wh": round(self.energy_wh, 3),
                "budget_wh": round(self.budget_wh, 3)}  # fmt: skip


def survey_cost(
    flight_length_m: float, altitude_m: float, speed_mps: float, params: EnergyParams, *, turns: int = 0
) -> SurveyCost:
    """The scout's survey priced as it flies: climb ``altitude_m`` at the climb rate (take-off power), fly
    ``flight_length_m`` (home, the lines, home) at ``speed_mps`` with ``turns`` waypoints it slows through
    (:func:`turn_time_s` each; cruise power), descend at the descent rate (landing power); against the pack's
    usable share (the rest is the reserve)."""
    climb_s = altitude_m / params.climb_rate_m_s
    cruise_s = flight_length_m / speed_mps + turns * turn_time_s(speed_mps)
    descent_s = altitude_m / params.descent_rate_m_s
    joules = (
        float(flight_power_w(params, "scout", "takeoff")) * climb_s
        + float(flight_power_w(params, "scout", "cruise")) * cruise_s
        + float(flight_power_w(params, "scout", "landing")) * descent_s
    )
    return SurveyCost(climb_s + cruise_s + descent_s, joules / 3600.0, battery_budget_wh(params, "scout"))


def surface_points(
    terrain: TerrainMap, where: NDArray[np.bool_] | None = None, *, per_side: int = 2, seed: int = 0
) -> FloatArray:
    """``per_side`` x ``per_side`` points in each observed cell (of ``where``, if given), one at a random place
    in each part of the cell, at the cell's elevation: the map's ground as a cloud, for a simulated scout to
    scan where no measured cloud is kept (four a cell give each cell its own roughness)."""
    cells = terrain.observed & ~terrain.inferred
    if where is not None:
        cells &= where
    i, j = np.nonzero(cells)
    x0, y0 = terrain.grid.cell_centers(i, j)
    r, n = terrain.resolution, per_side
    offsets = (np.arange(n) + 0.5) / n - 0.5  # centres of the parts, in cells
    ox, oy = (a.ravel() for a in np.meshgrid(offsets, offsets))
    jitter = np.random.default_rng(seed).uniform(-0.45 / n, 0.45 / n, (i.size, n * n, 2))
    x = x0[:, None] + (ox[None, :] + jitter[..., 0]) * r
    y = y0[:, None] + (oy[None, :] + jitter[..., 1]) * r
    z = np.repeat(terrain.elevation[i, j][:, None], n * n, axis=1)
    return np.column_stack([x.ravel(), y.ravel(), z.ravel()])


def simulated_world(terrain: TerrainMap, cloud: ArrayLike | None) -> FloatArray:
    """What a simulated scout scans over ``terrain``: the map's kept ``cloud`` (what its own scan saw, walls
    and trees included), and the map's ground surface in the cells that cloud leaves empty (a kept cloud is
    a thinned copy of the scan)."""
    if cloud is None:
        return surface_points(terrain)
    pts = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
    i, j = terrain.grid.cell_of(pts[:, 0], pts[:, 1])
    inside = terrain.grid.contains(i, j)
    empty = np.ones(terrain.shape, dtype=bool)
    empty[i[inside], j[inside]] = False
    return np.vstack([pts, surface_points(terrain, empty)])


SCOUT_REACH_M = 1.0
"""How far from its track the scout's body may be (m): its half-span and its tracking error, rounded up."""


@dataclass(frozen=True)
class SurveyClearance:
    """How a level survey flight clears what stands under its track (see :func:`survey_clearance`)."""

    margin_m: float
    """Least height (m) of the flight above the highest surface within the scout's reach of its track."""
    worst_xy: tuple[float, float]
    """Where that is (m, map frame)."""
    top_m: float
    """The surface there (m, map frame)."""
    top_above_home_m: float
    """That top above the home's ground (m)."""
    needed_altitude_m: float
    """The least altitude above home that clears every top by the clearance (m)."""


def survey_clearance(
    terrain: TerrainMap,
    waypoints_m: ArrayLike,
    home_xy_m: tuple[float, float],
    altitude_m: float,
    *,
    clearance_m: float,
    reach_m: float = SCOUT_REACH_M,
) -> SurveyClearance:
    """The survey's margin over the map's surface: the scout flies level at ``altitude_m`` above the ground at
    home, out to the first waypoint, along the pattern and back home (its mission's altitudes are relative to
    home). Samples every half cell; the surface is the highest within ``reach_m`` (a square window)."""
    res = terrain.resolution
    home = np.asarray(home_xy_m, dtype=np.float64)
    track = np.vstack([home, np.asarray(waypoints_m, dtype=np.float64).reshape(-1, 2), home])
    seg = np.diff(track, axis=0)
    steps = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / (0.5 * res))).astype(int)
    samples = np.vstack([track[k] + seg[k] * (np.arange(n)[:, None] / n) for k, n in enumerate(steps)] + [track[-1:]])
    surface = np.fmax(terrain.surface, np.where(terrain.observed, terrain.elevation, np.nan))
    tops = max_filter_square(surface, math.ceil(reach_m / res - 1e-9))
    i, j = terrain.grid.cell_of(samples[:, 0], samples[:, 1])
    on = (i >= 0) & (i < terrain.grid.rows) & (j >= 0) & (j < terrain.grid.cols)
    top = np.full(len(samples), -np.inf)
    top[on] = tops[i[on], j[on]]
    home_ground = terrain.ground_height_m(float(home[0]), float(home[1]), 0.0)
    worst = int(np.argmax(top))
    highest = float(top[worst]) if np.isfinite(top[worst]) else home_ground
    return SurveyClearance(
        margin_m=home_ground + altitude_m - highest,
        worst_xy=(float(samples[worst, 0]), float(samples[worst, 1])),
        top_m=highest,
        top_above_home_m=highest - home_ground,
        needed_altitude_m=highest + clearance_m - home_ground,
    )
