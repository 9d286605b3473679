"""2.5-D terrain map ``M = {h, r, O, L}`` from a point cloud (paper, "Mapping and Air-Ground Path Planner").

Per grid cell (see :mod:`planner.grid` for the convention):

- ``count``: number of returns in the cell; cells with fewer than ``min_returns`` are *unobserved*.
- ``elevation`` ``h`` (m): the 10th-percentile return height, smoothed as a mean over the observed cells of
  the ``(2k+1) x (2k+1)`` neighbourhood; NaN where unobserved.
- ``roughness`` ``r`` (m): the interquartile range ``Q75 - Q25`` of the returns' heights; NaN where unobserved.
- ``slope`` (deg): magnitude of the gradient of the smoothed elevation; NaN where unobserved.
- ``obstacle`` ``O``: observed cells the assembled vehicle cannot drive on: a rise to an observed neighbour
  above ``max_step_m`` plus the drivable grade over the cells' distance, a slope above ``max_slope_deg``, or
  objects standing in the vehicle's body band (returns between ``obstacle_height_m`` plus the slope's own rise
  across the cell and ``overhead_clearance_m`` above the cell's ground).
- ``unsafe_landing`` ``L``: ``O``, plus roughness above ``max_landing_roughness_m``, plus unobserved cells.

Percentiles use linear interpolation between order statistics (numpy's default ``"linear"`` method).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from planner.errors import GridTooLargeError, InputError, MapFormatError
from planner.geo import GeoOrigin
from planner.grid import Grid

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Progress = Callable[[str], None]

MAP_FORMAT_VERSION = 1
MAX_RESOLUTION_M = 100.0
"""Coarsest cell accepted: beyond it a cell is larger than any site the team works on."""
ARRAY_NAMES = ("elevation", "roughness", "count", "observed", "obstacle", "unsafe_landing", "slope")


@dataclass(frozen=True)
class TerrainParams:
    """Rasterization and classification thresholds; defaults suit the assembled HARP vehicle.

    The assembled vehicle is 1.41 x 1.37 x 0.49 m with 11.4 cm ground clearance (paper, "Docking and
    ground assembly").
    """

    resolution_m: float = 0.1
    """Cell side (m): fine enough for the landing guides' 10 cm tolerance."""
    min_returns: int = 3
    """Cells with fewer returns are unobserved: three is the fewest that give a 10th percentile and an IQR."""
    smoothing_radius_cells: int = 1
    """Half-width k of the (2k+1)^2 observed-neighbour mean that smooths the 10th-percentile elevation."""
    max_step_m: float = 0.07
    """Abrupt step the tracks climb; with the slope allowance a 0.1 m grid allows 10.6 cm < 11.4 cm clearance."""
    max_slope_deg: float = 20.0
    """Steepest grade the assembled tracked vehicle drives on (grip and 85 rpm motor torque)."""
    obstacle_height_m: float = 0.114
    """Returns higher than the ground clearance above a cell's ground are objects the belly would hit."""
    overhead_clearance_m: float = 0.60
    """Returns higher than this above ground are overhead (canopy, wires): the 0.49 m vehicle passes under."""
    min_obstacle_returns: int = 2
    """Returns in the body band needed to call a cell an obstacle: one stray return is noise."""
    max_landing_roughness_m: float = 0.05
    """Roughness (IQR) above which landing and docking are unsafe: half the guides' 10 cm tolerance."""
    max_cells: int = 50_000_000
    """Largest grid accepted (rows x cols); a bigger one asks for a coarser resolution."""
    use_classes: bool = True
    """Where the cloud classifies its points (ASPRS codes, LAS/LAZ) and has ground returns: ground (2) alone
    gives ``h`` and roughness, so canopy and buildings do not lift the ground; water (9) cells are obstacles
    and unsafe for landing; noise (7, 18) is dropped. Other classes count as objects in the body band."""

    def __post_init__(self) -> None:
        if self.resolution_m > MAX_RESOLUTION_M:
            raise InputError(f"resolution_m must be at most {MAX_RESOLUTION_M} m, got {self.resolution_m}")
        for name in ("resolution_m", "max_step_m", "max_slope_deg", "obstacle_height_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"{name} must be a positive number, got {value}")
        if not (np.isfinite(self.overhead_clearance_m) and self.overhead_clearance_m > self.obstacle_height_m):
            raise InputError(
                f"overhead_clearance_m must exceed obstacle_height_m ({self.obstacle_height_m}), "
                f"got {self.overhead_clearance_m}"
            )
        if not (np.isfinite(self.max_landing_roughness_m) and self.max_landing_roughness_m >= 0):
            raise InputError(f"max_landing_roughness_m must be >= 0, got {self.max_landing_roughness_m}")
        for name in ("min_returns", "min_obstacle_returns", "max_cells"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"{name} must be at least 1, got {getattr(self, name)}")
        if int(self.smoothing_radius_cells) < 0:
            raise InputError(f"smoothing_radius_cells must be >= 0, got {self.smoothing_radius_cells}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TerrainParams:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"unknown terrain parameter(s): {', '.join(unknown)}")
        return cls(**data)


@dataclass
class TerrainMap:
    """The planner's map. Arrays are ``(rows, cols)``, indexed ``[i, j]`` with ``i`` along y, ``j`` along x."""

    elevation: FloatArray
    roughness: FloatArray
    count: NDArray[np.int32]
    observed: BoolArray
    obstacle: BoolArray
    unsafe_landing: BoolArray
    slope: FloatArray
    resolution: float
    origin: tuple[float, float]
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def grid(self) -> Grid:
        rows, cols = self.elevation.shape
        return Grid(rows, cols, float(self.resolution), float(self.origin[0]), float(self.origin[1]))

    @property
    def shape(self) -> tuple[int, int]:
        return self.elevation.shape  # type: ignore[return-value]

    @property
    def geo_origin(self) -> GeoOrigin | None:
        data = self.metadata.get("geo_origin")
        return GeoOrigin.from_dict(data) if data else None

    def summary(self) -> dict[str, Any]:
        """Figures a person checks first: size, coverage, obstacle share, elevation range."""
        cells = self.observed.size
        observed_h = self.elevation[self.observed]
        return {
            "shape": list(self.shape),
            "resolution": float(self.resolution),
            "origin": [float(self.origin[0]), float(self.origin[1])],
            "points_in": self.metadata.get("points_in"),
            "points_used": self.metadata.get("points_used"),
            "observed_fraction": float(self.observed.sum() / cells),
            "obstacle_fraction": float(self.obstacle.sum() / cells),
            "unsafe_landing_fraction": float(self.unsafe_landing.sum() / cells),
            "elevation": {
                "min": float(observed_h.min()) if observed_h.size else None,
                "max": float(observed_h.max()) if observed_h.size else None,
            },
            "geo_origin": self.metadata.get("geo_origin"),
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write one ``.npz`` atomically (a temporary file renamed into place): never a half-written map."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(self.metadata, format_version=MAP_FORMAT_VERSION)
        arrays = {name: getattr(self, name) for name in ARRAY_NAMES}
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez_compressed(
                    fh,
                    **arrays,
                    resolution=np.float64(self.resolution),
                    origin=np.asarray(self.origin, dtype=np.float64),
                    metadata=np.asarray(json.dumps(meta)),
                )
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TerrainMap:
        path = Path(path)
        if not path.is_file():
            raise MapFormatError(f"terrain map {path} does not exist")
        try:
            with np.load(path, allow_pickle=False) as npz:
                missing = [n for n in (*ARRAY_NAMES, "resolution", "origin", "metadata") if n not in npz.files]
                if missing:
                    raise MapFormatError(f"{path} is not a HARP terrain map: missing {', '.join(missing)}")
                arrays = {name: npz[name] for name in ARRAY_NAMES}
                resolution = float(npz["resolution"])
                origin = tuple(float(v) for v in npz["origin"])
                metadata = json.loads(str(npz["metadata"]))
        except MapFormatError:
            raise
        except (OSError, ValueError, KeyError, EOFError) as exc:
            raise MapFormatError(f"{path} is not a readable terrain map ({exc})") from None
        shapes = {a.shape for a in arrays.values()}
        if len(shapes) != 1 or len(next(iter(shapes))) != 2 or len(origin) != 2:
            raise MapFormatError(f"{path} is not a HARP terrain map: layer shapes disagree")
        return cls(
            elevation=arrays["elevation"].astype(np.float64),
            roughness=arrays["roughness"].astype(np.float64),
            count=arrays["count"].astype(np.int32),
            observed=arrays["observed"].astype(bool),
            obstacle=arrays["obstacle"].astype(bool),
            unsafe_landing=arrays["unsafe_landing"].astype(bool),
            slope=arrays["slope"].astype(np.float64),
            resolution=resolution,
            origin=(origin[0], origin[1]),
            metadata=metadata,
        )


@dataclass
class CellStats:
    """Per-cell statistics of the returns, before smoothing and classification (``(rows, cols)`` arrays).

    Quantiles are NaN where a cell has fewer than the ``min_returns`` they were computed with.
    """

    grid: Grid
    count: NDArray[np.int32]
    q10: FloatArray
    q25: FloatArray
    q75: FloatArray


def grid_for_points(xy: FloatArray, resolution_m: float, max_cells: int) -> Grid:
    """Smallest grid aligned to multiples of the resolution that holds every point of ``xy`` ``(N, 2)``."""
    if not (np.isfinite(resolution_m) and resolution_m > 0):
        raise InputError(f"resolution must be a positive number of metres, got {resolution_m}")
    lo = np.floor(xy.min(axis=0) / resolution_m) * resolution_m
    span = xy.max(axis=0) - lo
    cols, rows = (np.floor(span / resolution_m).astype(np.int64) + 1).tolist()
    cells = rows * cols
    if cells > max_cells:
        suggested = resolution_m * float(np.sqrt(cells / max_cells)) * 1.01
        raise GridTooLargeError(
            f"a {rows} x {cols} grid ({cells:,} cells) at {resolution_m} m exceeds the limit of "
            f"{max_cells:,} cells; use a coarser resolution (at least {suggested:.3g} m) or a crop box"
        )
    return Grid(rows, cols, float(resolution_m), float(lo[0]), float(lo[1]))


@numba.njit(cache=True, nogil=True)
def _pack_keys(
    x: FloatArray, y: FloatArray, z: FloatArray, grid_geometry: FloatArray, z_min: float, quantum: float, z_bits: int
) -> NDArray[np.int64]:
    """``(cell << z_bits) | quantized height`` of every point, in one pass (the cell as :meth:`Grid.cell_of`)."""
    ox, oy, res, rows, cols = grid_geometry
    z_max_q = (1 << z_bits) - 1
    keys = np.empty(x.size, dtype=np.int64)
    for k in range(x.size):
        j = min(max(int(np.floor((x[k] - ox) / res)), 0), int(cols) - 1)  # far-edge points: last cell
        i = min(max(int(np.floor((y[k] - oy) / res)), 0), int(rows) - 1)
        zq = min(int(np.rint((z[k] - z_min) / quantum)), z_max_q)
        keys[k] = ((i * int(cols) + j) << z_bits) | zq
    return keys


@numba.njit(cache=True, nogil=True)
def _unpack_keys(
    keys: NDArray[np.int64], z_bits: int, z_min: float, quantum: float, n_cells: int
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Heights of sorted keys and the number of returns per cell."""
    mask = (1 << z_bits) - 1
    z = np.empty(keys.size, dtype=np.float64)
    count = np.zeros(n_cells, dtype=np.int64)
    for k in range(keys.size):
        z[k] = (keys[k] & mask) * quantum + z_min
        count[keys[k] >> z_bits] += 1
    return z, count


@numba.njit(cache=True, nogil=True)
def _count_between(
    z: FloatArray, start: NDArray[np.int64], count: NDArray[np.int64], low: FloatArray, high: FloatArray
) -> NDArray[np.int32]:
    out = np.zeros(count.size, dtype=np.int32)
    for c in range(count.size):
        lo, hi = low[c], high[c]
        if not (lo <= hi):  # NaN bounds, or an empty band
            continue
        n = 0
        for k in range(start[c], start[c] + count[c]):
            if lo < z[k] <= hi:
                n += 1
        out[c] = n
    return out


class SortedReturns:
    """The returns grouped by cell: the heights of every cell's returns, sorted, cell after cell.

    Sorting uses a single ``np.sort`` of int64 keys that pack the cell index with the height quantized to
    ``z_range / 2**z_bits`` (sub-micrometre for any real cloud): several times faster than an argsort. The
    packing and unpacking are compiled loops (numba) so no full-size temporary array is made twice.
    """

    def __init__(self, points: FloatArray, grid: Grid) -> None:
        self.grid = grid
        n_cells = grid.rows * grid.cols
        z_bits = 63 - max(1, int(n_cells - 1).bit_length())
        z = np.ascontiguousarray(points[:, 2])
        z_min = float(z.min())
        z_range = float(z.max()) - z_min
        quantum = max(z_range / float(2**z_bits - 1), 1e-300) if z_range > 0 else 1.0
        geometry = np.array([grid.origin_x, grid.origin_y, grid.resolution, grid.rows, grid.cols], dtype=np.float64)
        x, y = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
        key = _pack_keys(x, y, z, geometry, z_min, quantum, z_bits)
        del x, y, z
        key.sort()
        self.z, self.count = _unpack_keys(key, z_bits, z_min, quantum, n_cells)
        del key
        self.start = np.cumsum(self.count) - self.count

    def quantile(self, q: float, min_returns: int = 1) -> FloatArray:
        """Linear-interpolation quantile ``q`` of the heights of each cell, ``(rows, cols)``."""
        has = self.count >= max(1, min_returns)
        s, n = self.start[has], self.count[has]
        pos = q * (n - 1).astype(np.float64)
        lo = np.floor(pos).astype(np.int64)
        frac = pos - lo
        hi = np.minimum(lo + 1, n - 1)
        flat = np.full(self.count.size, np.nan)
        flat[has] = self.z[s + lo] * (1.0 - frac) + self.z[s + hi] * frac
        return flat.reshape(self.grid.shape)

    def count_between(self, low_m: FloatArray, high_m: FloatArray) -> NDArray[np.int32]:
        """Per cell, the returns with height in ``(low, high]`` of that cell (NaN bounds count none)."""
        low = np.ascontiguousarray(low_m, dtype=np.float64).ravel()
        high = np.ascontiguousarray(high_m, dtype=np.float64).ravel()
        return _count_between(self.z, self.start, self.count, low, high).reshape(self.grid.shape)

    def statistics(self, min_returns: int = 1) -> CellStats:
        return CellStats(
            grid=self.grid,
            count=self.count.astype(np.int32).reshape(self.grid.shape),
            q10=self.quantile(0.10, min_returns),
            q25=self.quantile(0.25, min_returns),
            q75=self.quantile(0.75, min_returns),
        )


def cell_statistics(points: FloatArray, *, grid: Grid, min_returns: int = 1) -> CellStats:
    """Per-cell return count and 10th, 25th and 75th height percentiles of ``points`` ``(N, 3)`` (m)."""
    return SortedReturns(points, grid).statistics(min_returns)


def smooth_observed(values: FloatArray, observed: BoolArray, radius_cells: int) -> FloatArray:
    """Mean of ``values`` over the observed cells of each ``(2k+1)^2`` window; NaN where unobserved."""
    if radius_cells == 0:
        return np.where(observed, values, np.nan)
    size = 2 * radius_cells + 1
    filled = np.where(observed, values, 0.0)
    weight = observed.astype(np.float64)
    total = ndimage.uniform_filter(filled, size=size, mode="constant", cval=0.0)
    norm = ndimage.uniform_filter(weight, size=size, mode="constant", cval=0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = total / norm
    return np.where(observed, out, np.nan)


def slope_degrees(elevation: FloatArray, resolution_m: float) -> FloatArray:
    """Gradient magnitude (deg) of ``elevation`` (m, NaN = unobserved).

    Central differences where both neighbours along an axis are observed, one-sided where only one is,
    zero along an axis with neither.
    """
    obs = np.isfinite(elevation)

    def axis_gradient(axis: int) -> FloatArray:
        h = np.moveaxis(elevation, axis, 0)
        o = np.moveaxis(obs, axis, 0)
        fwd = np.full_like(h, np.nan)
        bwd = np.full_like(h, np.nan)
        fwd[:-1] = h[1:] - h[:-1]
        bwd[1:] = h[1:] - h[:-1]
        has_f = np.zeros_like(o)
        has_b = np.zeros_like(o)
        has_f[:-1] = o[1:]
        has_b[1:] = o[:-1]
        g = np.where(has_f & has_b, 0.5 * (fwd + bwd), np.where(has_f, fwd, np.where(has_b, bwd, 0.0)))
        return np.moveaxis(g / resolution_m, 0, axis)

    gy, gx = axis_gradient(0), axis_gradient(1)
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    return np.where(obs, slope, np.nan)


def step_obstacle(ground_m: FloatArray, resolution_m: float, max_step_m: float, max_slope_deg: float) -> BoolArray:
    """Cells with an undrivable rise to an observed 8-neighbour (``ground_m`` NaN = unobserved).

    A rise between neighbouring cell centres ``d`` apart is drivable if it is at most a climbable step plus a
    drivable grade over ``d``: ``|dh| <= max_step_m + d * tan(max_slope_deg)``. Both cells of a step are
    marked: the vehicle can neither climb nor descend it.
    """
    rows, cols = ground_m.shape
    padded = np.pad(ground_m, 1, constant_values=np.nan)
    grade = np.tan(np.radians(max_slope_deg))
    blocked = np.zeros(ground_m.shape, dtype=bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == 0 and dj == 0:
                continue
            neighbour = padded[1 + di : 1 + di + rows, 1 + dj : 1 + dj + cols]
            limit = max_step_m + np.hypot(di, dj) * resolution_m * grade
            with np.errstate(invalid="ignore"):
                blocked |= np.abs(ground_m - neighbour) > limit  # NaN compares False
    return blocked


@dataclass
class GroundSurface:
    """Observed mask, raw (10th-percentile) and smoothed ground (m), and slope (deg) of a grid."""

    observed: BoolArray
    ground: FloatArray
    elevation: FloatArray
    slope: FloatArray


def ground_surface(stats: CellStats, params: TerrainParams) -> GroundSurface:
    observed = stats.count >= params.min_returns
    ground = np.where(observed, stats.q10, np.nan)
    elevation = smooth_observed(ground, observed, int(params.smoothing_radius_cells))
    return GroundSurface(observed, ground, elevation, slope_degrees(elevation, stats.grid.resolution))


def classify(
    stats: CellStats,
    params: TerrainParams,
    surface: GroundSurface | None = None,
    body_returns: NDArray[np.int32] | None = None,
) -> TerrainMap:
    """Classify obstacles and unsafe landing from per-cell statistics and the ground surface.

    ``body_returns`` (optional, ``(rows, cols)``) counts each cell's returns in the vehicle's body band.
    """
    s = surface or ground_surface(stats, params)
    observed = s.observed
    roughness = np.where(observed, stats.q75 - stats.q25, np.nan)
    # Steps use the unsmoothed ground: smoothing would spread a wall over several small steps.
    steps = step_obstacle(s.ground, stats.grid.resolution, params.max_step_m, params.max_slope_deg)
    obstacle = observed & (steps | (s.slope > params.max_slope_deg))
    if body_returns is not None:
        obstacle |= observed & (body_returns >= params.min_obstacle_returns)
    unsafe = obstacle | ~observed | (observed & (roughness > params.max_landing_roughness_m))
    grid = stats.grid
    return TerrainMap(
        elevation=s.elevation,
        roughness=roughness,
        count=stats.count,
        observed=observed,
        obstacle=obstacle,
        unsafe_landing=unsafe,
        slope=s.slope,
        resolution=grid.resolution,
        origin=grid.origin,
    )


def body_band(
    ground_m: FloatArray, slope_deg: FloatArray, resolution_m: float, params: TerrainParams
) -> tuple[FloatArray, FloatArray]:
    """Heights ``(low, high]`` (m) per cell between which a return is an object the vehicle would hit.

    ``low`` is the ground clearance above the cell's ground plus the rise of the slope across the cell's
    diagonal, so that sloping ground inside a coarse cell is not taken for an object.
    """
    rise = resolution_m * np.sqrt(2.0) * np.tan(np.radians(np.nan_to_num(slope_deg)))
    return ground_m + params.obstacle_height_m + rise, ground_m + params.overhead_clearance_m


ASPRS_GROUND = 2
ASPRS_WATER = 9
ASPRS_NOISE = (7, 18)
"""Low and high noise."""


@dataclass
class ClassifiedPoints:
    """The returns a map is built from: ``ground`` gives ``h`` (all points when unclassified), ``solid``
    may be objects in the body band, ``water`` marks water cells (None when unclassified)."""

    ground: FloatArray
    solid: FloatArray
    water: FloatArray | None
    summary: dict[str, Any]


def split_by_class(points: FloatArray, classes: NDArray[np.integer] | None, params: TerrainParams) -> ClassifiedPoints:
    """Which returns play which part (see :attr:`TerrainParams.use_classes`)."""
    if classes is not None and classes.shape != (points.shape[0],):
        raise InputError(f"classes must give one code per point: {classes.shape} for {points.shape[0]} points")
    if classes is None or not params.use_classes or not (classes == ASPRS_GROUND).any():
        return ClassifiedPoints(points, points, None, {"used": False})
    noise = np.isin(classes, ASPRS_NOISE)
    is_water = classes == ASPRS_WATER
    ground = points[classes == ASPRS_GROUND]
    summary = {
        "used": True,
        "ground_points": int(ground.shape[0]),
        "water_points": int(is_water.sum()),
        "noise_points_dropped": int(noise.sum()),
    }
    return ClassifiedPoints(ground, points[~noise & ~is_water], points[is_water], summary)


def water_cells(water: FloatArray | None, ground_count: NDArray[np.int32], grid: Grid, min_returns: int) -> BoolArray:
    """Cells with at least ``min_returns`` water returns and no more ground returns than water returns."""
    if water is None or water.shape[0] == 0:
        return np.zeros(grid.shape, dtype=bool)
    i, j = grid.cell_of(water[:, 0], water[:, 1])
    inside = grid.contains(i, j)
    count = np.bincount(i[inside] * grid.cols + j[inside], minlength=grid.rows * grid.cols).reshape(grid.shape)
    return (count >= min_returns) & (count >= ground_count)


def build_terrain_map(
    points: FloatArray,
    params: TerrainParams | None = None,
    *,
    classes: NDArray[np.integer] | None = None,
    metadata: dict[str, Any] | None = None,
    progress: Progress | None = None,
) -> TerrainMap:
    """Rasterize ``points`` ``(N, 3)`` (m, map frame, finite) into a :class:`TerrainMap`.

    ``classes`` ``(N,)``: the points' ASPRS classification codes, if the cloud has them. The grid is the
    smallest one aligned to multiples of ``params.resolution_m`` that covers the points (noise excepted).
    ``progress`` is called with a stage name as each stage finishes.
    """
    params = params or TerrainParams()
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points must be an (N, 3) array, got shape {points.shape}")
    if points.shape[0] == 0:
        raise InputError("the cloud has no points to rasterize")
    if not np.isfinite(points).all():
        raise InputError("points must be finite; drop NaN and infinite returns first")
    split = split_by_class(points, None if classes is None else np.asarray(classes), params)
    extent = points if split.water is None else np.concatenate([split.solid, split.water])
    grid = grid_for_points(extent[:, :2], params.resolution_m, params.max_cells)
    del extent
    returns = SortedReturns(split.ground, grid)
    stats = returns.statistics(params.min_returns)
    if progress:
        progress("rasterize")
    surface = ground_surface(stats, params)
    if not surface.observed.any():
        raise InputError(
            f"no cell has {params.min_returns} or more returns at {params.resolution_m} m: use a coarser "
            "resolution or a lower min_returns"
        )
    low, high = body_band(surface.ground, surface.slope, grid.resolution, params)
    if split.solid is not split.ground:
        returns = SortedReturns(split.solid, grid)  # vegetation and buildings: objects, not ground
    body = returns.count_between(low, high)
    del returns
    terrain = classify(stats, params, surface, body)
    water = water_cells(split.water, stats.count, grid, params.min_returns)
    terrain.obstacle |= water & terrain.observed  # unobserved cells stay apart from obstacles
    terrain.unsafe_landing |= water
    if progress:
        progress("classify")
    terrain.metadata = {
        **(metadata or {}),
        "params": params.to_dict(),
        "points_used": int(points.shape[0]),
        "classes": {**split.summary, "water_cells": int(water.sum())} if split.summary["used"] else split.summary,
    }
    terrain.metadata.setdefault("points_in", int(points.shape[0]))
    return terrain
