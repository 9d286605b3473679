"""2.5-D terrain map ``M = {h, r, O, L}`` from a point cloud (paper, "Mapping and Air-Ground Path Planner").

Per grid cell (see :mod:`planner.grid` for the convention):

- ``count``: number of ground returns in the cell; cells with fewer than ``min_returns`` (default one) have no
  measured ground. A cell's confidence comes from its count: one return gives an elevation, three or more
  also a roughness.
- ``inferred``: cells without ground returns whose ground is estimated. Inside a small hole of locally planar
  observed ground, from the plane through the hole's rim. Elsewhere within ``max_ground_gap_m`` of a cell
  holding ground returns (sparse ground under canopy), from a TIN of the ground around it. Both are drivable;
  a landing or docking site only in a small gap of well-covered ground (see ``unsafe_landing``). Farther
  cells stay unobserved.
- ``ground_distance`` (m): from the cell's centre to the centre of the nearest cell holding ground returns;
  0 in such a cell, infinite on a map without ground. How far an inferred cell's ground is from a return.
- ``observed``: cells whose ground is known, measured or inferred.
- ``elevation`` ``h`` (m): the 10th-percentile ground-return height, smoothed as a mean over the observed cells
  within ``smoothing_radius_m``; NaN where unobserved.
- ``roughness`` ``r`` (m): the interquartile range ``Q75 - Q25`` of the returns' heights where a cell has three
  or more; where it has fewer, the largest roughness among its 8 neighbours (terrain is locally alike); NaN
  (unknown) where neither.
- ``slope`` (deg): magnitude of the gradient of the smoothed elevation; NaN where unobserved.
- ``obstacle`` ``O``: observed cells the assembled vehicle cannot drive on: a rise to an observed neighbour
  above ``max_step_m`` plus the drivable grade over the cells' distance, a slope above ``max_slope_deg``, or
  objects standing in the vehicle's body band (returns between ``obstacle_height_m`` plus the slope's own rise
  across the cell and ``overhead_clearance_m`` above the cell's ground).
- ``unsafe_landing`` ``L``: ``O``, plus unobserved cells, roughness above ``max_landing_roughness_m``, slope
  above ``max_landing_slope_deg``, inferred cells of gaps larger than ``max_landing_hole_m2``, and cells that
  cannot judge themselves (inferred, or roughness unknown) where the footprint-sized window of returns around
  them does not vouch for them (:mod:`planner.landing`: coverage, one gentle plane, no obstacle near), and
  cells with objects under a foot (returns between ``max_step_m`` above the ground and the body band: a
  stone a classified file did not call ground).
- ``surface`` (m): the top of what stands in the cell (ground, a wall, a crown), from every return of every
  class but noise and water; a lone return more than ``surface_spike_m`` above every other return of its cell
  and its 8 neighbours is noise too (a bird, multipath). NaN where a cell holds no return. Flight clears it
  (:mod:`planner.flight`), not the ground.

Ground returns are the cloud's ground class (ASPRS 2) where it has one, else those a ground filter
(:mod:`planner.ground`, SMRF) picks; every return still counts in the body band.

Percentiles use linear interpolation between order statistics (numpy's default ``"linear"`` method).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.errors import InputError, MapFormatError
from planner.geo import AmslTie, GeoOrigin, amsl_tie
from planner.grid import Grid

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Progress = Callable[[str], None]

MAP_FORMAT_VERSION = 3
"""2 adds the ``inferred`` layer and stores the layers uncompressed; 3 adds the ``surface`` layer. Older maps
still load: without a surface their flight clears the ground model only (``metadata["surface"]`` says so)."""
MAX_RESOLUTION_M = 100.0
"""Coarsest cell accepted: beyond it a cell is larger than any site the team works on."""
ARRAY_NAMES = (
    "elevation", "roughness", "count", "observed", "inferred", "obstacle", "unsafe_landing", "slope", "surface",
)  # fmt: skip
LAYER_NAMES = (*ARRAY_NAMES, "ground_distance")
"""Every layer a map serves: the stored arrays, and ``ground_distance``, computed from ``count`` on demand."""
OPTIONAL_ARRAYS = ("inferred", "surface")
"""Layers older maps lack: version 1 has no ``inferred``, versions 1 and 2 no ``surface``."""
ROUGHNESS_MIN_RETURNS = 3
"""Returns a cell needs for its own interquartile range."""
MAX_WINDOW_CELLS = 200
"""Most SMRF openings (window over cell): 18 with PDAL's defaults; beyond a few hundred it is only cost."""


def parse_resolution(text: str) -> float | None:
    """A resolution as an operator types it: metres, or ``auto`` (None: chosen from the scan's density)."""
    if text.strip().lower() == "auto":
        return None
    try:
        return float(text)
    except ValueError:
        raise InputError(f"resolution must be a number of metres or 'auto', got {text!r}") from None


@dataclass(frozen=True)
class GroundFilterParams:
    """SMRF's parameters; the defaults are PDAL's, which Pingel et al. found robust across their test sites."""

    cell_m: float = 1.0
    """Side of the minimum-surface cells (m): about the spacing of ground returns under canopy."""
    slope: float = 0.15
    """Rise over run an opening may remove and still call ground: 0.15 keeps rolling hills and 8.5 deg grades."""
    window_m: float = 18.0
    """Widest object to remove (m): wider than tree crowns and most buildings; larger costs more and eats hills."""
    threshold_m: float = 0.5
    """Height above the provisional ground (m) within which a return on flat ground is ground."""
    scalar: float = 1.25
    """Widening of that band per unit of the ground's grade (m per m/m): steep ground keeps its returns."""
    low_noise_m: float = 2.0
    """A cell's lowest return this far below the median of its neighbours' is noise (multipath, a bird
    under the sensor), not a pit: SMRF keeps pits, so one such return would drag the ground down around it."""

    def __post_init__(self) -> None:
        for name in ("cell_m", "slope", "window_m", "threshold_m", "low_noise_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"ground filter {name} must be a positive number, got {value}")
        if not (np.isfinite(self.scalar) and self.scalar >= 0):
            raise InputError(f"ground filter scalar must be >= 0, got {self.scalar}")
        if self.window_m < self.cell_m:
            raise InputError(f"ground filter window_m ({self.window_m}) must be at least cell_m ({self.cell_m})")
        if self.window_m > MAX_WINDOW_CELLS * self.cell_m:
            raise InputError(
                f"ground filter window_m ({self.window_m}) must be at most {MAX_WINDOW_CELLS} cells of cell_m "
                f"({self.cell_m}): one opening a cell"
            )


@dataclass(frozen=True)
class TerrainParams:
    """Rasterization and classification thresholds; defaults suit the assembled HARP vehicle.

    The assembled vehicle is 1.41 x 1.37 x 0.49 m with 11.4 cm ground clearance (paper, "Docking and
    ground assembly").
    """

    resolution_m: float | None = 0.1
    """Cell side (m): fine enough for the landing guides' 10 cm tolerance. None picks the finest cell that
    holds ``target_returns_per_cell`` ground returns (see :func:`planner.map_quality.auto_resolution`)."""
    min_returns: int = 1
    """Ground returns that make a cell observed: one gives an elevation; its roughness then comes from its
    neighbours. Sparse scans (a few returns per cell) are the rule, not the exception."""
    smoothing_radius_m: float = 0.1
    """Radius (m) of the observed-neighbour mean that smooths the 10th-percentile elevation: the nearest
    neighbours at 0.1 m cells, none at 0.25 m and coarser (a cell is then wide enough to average itself)."""
    max_step_m: float = 0.07
    """Abrupt step the tracks climb; with the slope allowance a 0.1 m grid allows 10.6 cm < 11.4 cm clearance."""
    max_slope_deg: float = 20.0
    """Steepest grade the assembled tracked vehicle drives on (grip and 85 rpm motor torque)."""
    obstacle_height_m: float = 0.114
    """Returns higher than the ground clearance above a cell's ground are objects the belly would hit."""
    overhead_clearance_m: float = 0.60
    """Returns higher than this above ground are overhead (canopy, wires): the 0.49 m vehicle passes under."""
    overhead_margin_m: float = 0.2
    """Room (m) kept between a landing site and what hangs over its edge: the rovers come down beside it, and
    their bodies, alignment error and a crown's edge the scan saw only in part need it."""
    min_obstacle_returns: int = 2
    """Returns in the body band needed to call a cell an obstacle: one stray return is noise."""
    max_landing_roughness_m: float = 0.05
    """Roughness (IQR) above which landing and docking are unsafe: half the guides' 10 cm tolerance."""
    max_hole_cells: int = 8
    """Largest hole (cells without ground returns, 8-connected, away from the map's edge) filled and marked
    inferred: a few cells, the gaps a sparse scan leaves on open ground, not the shadow of an object. The rim
    must be planar within the rise the tracks take between neighbours (``max_step_m`` plus the drivable grade
    over one cell), so no step or ditch the vehicle could not cross hides in a filled hole."""
    max_landing_hole_m2: float = 0.16
    """Largest gap (m², 8-connected cells without ground returns) a module may land or dock over, where the
    window around it vouches for it (``landing_window_m``): a skid, a foot or a track spans a gap of a few
    cells, and a flat field scanned at 400 returns/m² and mapped at 0.1 m leaves about one cell in fifty
    without a return (Poisson; one in seven at 200 returns/m²). A wider gap in well-covered ground is a
    puddle the pulses did not come back from, or a shadow: no landing site. 0 lands on measured cells only."""
    landing_window_m: float = 1.0
    """Side (m, rounded to an odd number of cells) of the square window whose returns judge a cell that cannot
    judge itself (no ground return, or too few for a roughness): a rover's footprint with its landing
    tolerance. See :mod:`planner.landing`."""
    min_landing_coverage: float = 0.75
    """Share of a window's cells that must hold ground returns for it to vouch for the cells without: a
    scan's random gaps leave far more (98 % at 400 returns/m² and 0.1 m, 87 % at 200), a pond, a shadow or
    the ground under canopy far less."""
    max_landing_slope_deg: float = 14.0
    """Steepest ground a module lands or docks on: the tilt of the plane through the returns of the window
    around a cell (``landing_window_m``; the cell's own slope where no plane fits), not one cell's slope, which
    wanders by degrees with the noise. 14 degrees takes the rolling ground of the paper's case 2 (10 to 14
    degrees around its goal) and refuses a 15 degree slope the tracks still drive: a chosen margin, to be
    measured on the real modules (the rovers' pitch hinges take the slope, the payload comes down vertically)."""
    max_landing_step_m: float = 0.05
    """Farthest a cell's returns may lie off the plane of the window around it, up or down, for a module to
    land or dock over it: a 10 cm stone or a 12 cm ditch's floor under a foot tilts the payload past its guides
    (half their 10 cm tolerance), though a 1 m window's spread hardly shows it and the tracks drive over it."""
    max_ground_gap_m: float = 3.0
    """Under canopy a sparse scan leaves ground returns metres apart. A cell still without ground after the
    holes are filled gets it from a TIN (linear interpolation over a Delaunay triangulation, as lidR's
    ``tin()`` and PDAL's DTM pipelines do) of the ground around it, where a cell holding ground returns lies
    within this distance (m, centre to centre). Such a cell is inferred: it may be driven on, never landed or
    docked on. On an airborne forest scan at 1.5 returns/m² (0.14 ground returns/m²) mapped at 2 m, 3 m
    takes the ground known from 46 % to 93 % of the cells, 1 % of those interpolated more than 0.5 m off a
    TIN of the file's full ground class. On a grid coarser than this, a cell's 8 neighbours are within
    reach (:meth:`ground_gap_cells`): a coarse map must not know less ground than a fine one. 0 interpolates
    nothing."""
    canopy_depth_m: float = 1.0
    """Returns above the body band that all lie within this of their cell's top are one thin layer: the top
    of a wall or a roof, opaque, not a crown the scan saw through. Ground is never interpolated under it, so
    a wall's top is no bridge for the tracks."""
    max_cells: int = 50_000_000
    """Largest grid accepted (rows x cols); a bigger one asks for a coarser resolution."""
    use_classes: bool = True
    """Where the cloud classifies its points (ASPRS codes, LAS/LAZ) and has ground returns: ground (2) alone
    gives ``h`` and roughness, so canopy and buildings do not lift the ground; water (9) cells are obstacles
    and unsafe for landing; noise (7, 18) is dropped. Other classes count as objects in the body band."""
    ground_filter: bool = True
    """Where no ground class is used (none in the file, or ``use_classes`` off), pick the ground returns with
    SMRF (:mod:`planner.ground`) first. Off, every return is ground and canopy lifts ``h``."""
    ground_cell_m: float = 1.0
    """SMRF minimum-surface cell (m); see :class:`planner.ground.GroundFilterParams` for these five."""
    ground_slope: float = 0.15
    """SMRF slope (rise over run)."""
    ground_window_m: float = 18.0
    """SMRF widest object (m)."""
    ground_threshold_m: float = 0.5
    """SMRF height band (m) above the provisional ground on flat terrain."""
    ground_scalar: float = 1.25
    """SMRF widening of the band per unit grade."""
    target_returns_per_cell: float = 4.0
    """Ground returns per cell that an automatic resolution aims for (median over the scanned area)."""
    surface_spike_m: float = 1.0
    """A cell's highest return standing more than this above every other return of the cell and its 8
    neighbours is noise, not the top of an object: a wire or a pole leaves several returns down its height."""

    def __post_init__(self) -> None:
        if self.resolution_m is not None:
            if self.resolution_m > MAX_RESOLUTION_M:
                raise InputError(f"resolution_m must be at most {MAX_RESOLUTION_M} m, got {self.resolution_m}")
            if not (np.isfinite(self.resolution_m) and self.resolution_m > 0):
                raise InputError(f"resolution_m must be a positive number, got {self.resolution_m}")
        for name in ("max_step_m", "max_slope_deg", "obstacle_height_m", "target_returns_per_cell", "surface_spike_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"{name} must be a positive number, got {value}")
        if not (np.isfinite(self.overhead_clearance_m) and self.overhead_clearance_m > self.obstacle_height_m):
            raise InputError(
                f"overhead_clearance_m must exceed obstacle_height_m ({self.obstacle_height_m}), "
                f"got {self.overhead_clearance_m}"
            )
        for name in (
            "max_landing_roughness_m", "smoothing_radius_m", "overhead_margin_m", "max_landing_hole_m2",
            "max_landing_step_m",
            "max_ground_gap_m", "canopy_depth_m",
        ):  # fmt: skip
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise InputError(f"{name} must be >= 0, got {value}")
        if not (np.isfinite(self.landing_window_m) and self.landing_window_m > 0):
            raise InputError(f"landing_window_m must be a positive number, got {self.landing_window_m}")
        if not (0.0 <= self.min_landing_coverage <= 1.0):
            raise InputError(f"min_landing_coverage must be between 0 and 1, got {self.min_landing_coverage}")
        if not (0.0 < self.max_landing_slope_deg < 90.0):
            raise InputError(f"max_landing_slope_deg must be in (0, 90) degrees, got {self.max_landing_slope_deg}")
        for name in ("min_returns", "min_obstacle_returns", "max_cells"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"{name} must be at least 1, got {getattr(self, name)}")
        if int(self.max_hole_cells) < 0:
            raise InputError(f"max_hole_cells must be >= 0, got {self.max_hole_cells}")
        self.ground_filter_params()  # validates the SMRF parameters

    def ground_gap_cells(self, resolution_m: float) -> float:
        """``max_ground_gap_m`` in cells of ``resolution_m``, at least the diagonal neighbour (0 when off)."""
        if self.max_ground_gap_m <= 0:
            return 0.0
        return max(self.max_ground_gap_m / resolution_m, math.sqrt(2.0))

    def ground_filter_params(self) -> GroundFilterParams:
        return GroundFilterParams(
            cell_m=self.ground_cell_m,
            slope=self.ground_slope,
            window_m=self.ground_window_m,
            threshold_m=self.ground_threshold_m,
            scalar=self.ground_scalar,
        )

    def smoothing_radius_cells(self, resolution_m: float) -> int:
        """Half-width k of the ``(2k+1)^2`` smoothing window at ``resolution_m`` (rounded half up)."""
        return int(np.floor(self.smoothing_radius_m / resolution_m + 0.5 + 1e-9))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TerrainParams:
        data = dict(data)
        if "smoothing_radius_cells" in data:  # maps and plans recorded before the radius was in metres
            cells = data.pop("smoothing_radius_cells")
            data.setdefault("smoothing_radius_m", float(cells) * float(data.get("resolution_m") or 0.1))
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"unknown terrain parameter(s): {', '.join(unknown)}")
        return cls(**data)


def map_heights(metadata: dict[str, Any]) -> dict[str, Any]:
    """What a map's heights are, from its metadata: the source CRS, the unit the file gave them in (the map
    holds metres), and the vertical datum they are measured from (:func:`planner.geo.vertical_reference`).
    All None for a cloud without a CRS. ``amsl``: with a geo origin, how the heights stand to mean sea level
    (:func:`planner.geo.amsl_tie`), else None."""
    origin = metadata.get("geo_origin")
    datum = metadata.get("source_vertical_datum")
    return {
        "source_crs": metadata.get("source_crs"),
        "source_unit": metadata.get("source_height_unit"),
        "vertical_datum": datum,
        "amsl": amsl_tie(GeoOrigin.from_dict(origin), datum).to_dict() if origin else None,
    }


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
    inferred: BoolArray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    """Observed cells whose ground is filled from a small hole's rim, not measured (none if not given)."""
    surface: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    """Top of what stands in each cell (m, NaN without returns); the ground where not given (an old map)."""

    def __post_init__(self) -> None:
        if self.inferred.shape != self.observed.shape:  # not given (or a version-1 map): no cell is inferred
            self.inferred = np.zeros(self.observed.shape, dtype=bool)
        if self.surface.shape != self.observed.shape:  # not given (a version-1 or 2 map): the ground alone
            self.surface = np.where(self.observed, self.elevation, np.nan)
            self.metadata.setdefault("surface", "ground only: the map was made without a surface model")

    def tallest_objects(self, count: int = 3, min_height_m: float = 1.0) -> list[dict[str, float]]:
        """The ``count`` tallest things standing on the ground, tallest first: ``x, y`` (m, map frame) of each
        one's top, ``top_m`` its height and ``height_m`` how far it stands above the ground there.

        An object is a cell whose surface stands ``min_height_m`` or more above the ground; one object per
        8-connected patch of such cells (a wall, a crown), named by its highest cell.
        """
        from scipy import ndimage  # only the quality report needs it; harp plan never loads scipy

        ground = _ground_under(self.elevation, self.observed, self.resolution)
        with np.errstate(invalid="ignore"):
            above = self.surface - ground
            tall = above >= min_height_m
        labels, n = ndimage.label(tall, structure=np.ones((3, 3)))
        if n == 0:
            return []
        index = np.arange(1, n + 1)
        peaks = ndimage.maximum_position(np.where(tall, above, -np.inf), labels, index)
        best = sorted(peaks, key=lambda ij: -float(above[ij]))[:count]
        out = []
        for i, j in best:
            (x,), (y,) = self.grid.cell_centers(np.array([i]), np.array([j]))
            out.append({
                "x": round(float(x), 2), "y": round(float(y), 2),
                "top_m": round(float(self.surface[i, j]), 2), "height_m": round(float(above[i, j]), 2),
            })  # fmt: skip
        return out

    @property
    def ground_distance(self) -> FloatArray:
        """Distance (m) from each cell's centre to the centre of the nearest cell holding ground returns (as
        many as the map's ``min_returns``): 0 there, how far an inferred cell's ground is from a measurement,
        infinite everywhere on a map without ground."""
        from scipy import ndimage

        min_returns = int((self.metadata.get("params") or {}).get("min_returns", 1))
        measured = self.count >= min_returns
        if not measured.any():
            return np.full(self.shape, np.inf)
        return np.asarray(ndimage.distance_transform_edt(~measured), dtype=np.float64) * float(self.resolution)

    @property
    def grid(self) -> Grid:
        rows, cols = self.elevation.shape
        return Grid(rows, cols, float(self.resolution), float(self.origin[0]), float(self.origin[1]))

    @property
    def shape(self) -> tuple[int, int]:
        rows, cols = self.elevation.shape
        return rows, cols

    @property
    def geo_origin(self) -> GeoOrigin | None:
        data = self.metadata.get("geo_origin")
        return GeoOrigin.from_dict(data) if data else None

    @property
    def amsl(self) -> AmslTie | None:
        """How the map's heights stand to mean sea level (None without a geo origin)."""
        origin = self.geo_origin
        return amsl_tie(origin, self.metadata.get("source_vertical_datum")) if origin is not None else None

    # -- point queries: the one way fleet, executor and viewer read the map at a position (m, map frame) ----

    def ground_height_m(self, x: float, y: float, default: float) -> float:
        """Ground height (m) at ``(x, y)`` where the map knows it (measured or inferred), else ``default``."""
        return self.grid.value_at(self.elevation, x, y, default)

    def roughness_m(self, x: float, y: float, default: float = 0.0) -> float:
        """Roughness (m) at ``(x, y)`` where known, else ``default``."""
        return self.grid.value_at(self.roughness, x, y, default)

    def safe_to_land(self, x: float, y: float) -> bool:
        """Whether a module may land at ``(x, y)``: on the map and not ``unsafe_landing``."""
        ij = self.grid.cell(x, y)
        return ij is not None and not bool(self.unsafe_landing[ij])

    def summary(self) -> dict[str, Any]:
        """Figures a person checks first: size, coverage, obstacle share, elevation range, map quality."""
        cells = self.observed.size
        observed_h = self.elevation[self.observed]
        return {
            "shape": list(self.shape),
            "resolution": float(self.resolution),
            "origin": [float(self.origin[0]), float(self.origin[1])],
            "points_in": self.metadata.get("points_in"),
            "points_used": self.metadata.get("points_used"),
            "observed_fraction": float(self.observed.sum() / cells),
            "inferred_fraction": float(self.inferred.sum() / cells),
            "obstacle_fraction": float(self.obstacle.sum() / cells),
            "unsafe_landing_fraction": float(self.unsafe_landing.sum() / cells),
            "elevation": {
                "min": float(observed_h.min()) if observed_h.size else None,
                "max": float(observed_h.max()) if observed_h.size else None,
            },
            "geo_origin": self.metadata.get("geo_origin"),
            "heights": map_heights(self.metadata),
            "quality": self.metadata.get("quality"),
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write one ``.npz`` atomically (a temporary file renamed into place): never a half-written map.

        Uncompressed: zlib took a third of ``harp map`` on large maps for a file read back at once.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(self.metadata, format_version=MAP_FORMAT_VERSION)
        arrays = {name: getattr(self, name) for name in ARRAY_NAMES}
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(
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
                required = [n for n in ARRAY_NAMES if n not in OPTIONAL_ARRAYS]
                missing = [n for n in (*required, "resolution", "origin", "metadata") if n not in npz.files]
                if missing:
                    raise MapFormatError(f"{path} is not a HARP terrain map: missing {', '.join(missing)}")
                arrays = {name: npz[name] for name in ARRAY_NAMES if name in npz.files}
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
            inferred=arrays["inferred"].astype(bool) if "inferred" in arrays else np.zeros((0, 0), dtype=bool),
            surface=arrays["surface"].astype(np.float64) if "surface" in arrays else np.zeros((0, 0)),
        )


def _ground_under(elevation: FloatArray, observed: BoolArray, resolution_m: float) -> FloatArray:
    """The ground (m) under every cell: the elevation where observed, else the lowest observed ground within
    5 m (a crown's cells often hold no ground return), else NaN."""
    from scipy import ndimage

    k = min(50, math.ceil(5.0 / resolution_m))
    known = np.where(observed, elevation, np.inf)
    near = ndimage.minimum_filter(known, size=2 * k + 1, mode="constant", cval=np.inf)
    ground = np.where(observed, elevation, near)
    return np.where(np.isfinite(ground), ground, np.nan)
