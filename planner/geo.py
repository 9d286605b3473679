"""Geo reference: the local map frame (ENU, metres) tied to WGS84.

The map frame is East-North-Up around a geo origin ``(lat_deg, lon_deg, alt_m)``: the point
``(0, 0, 0)`` of the map is that geodetic position. All conversions live here (pymap3d for ENU,
pyproj for projected coordinate reference systems such as UTM carried by LAS/LAZ files).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

from planner.errors import InputError

FloatArray = NDArray[np.float64]

SYSTEM_PROJ_GRIDS = Path("/usr/share/proj")
"""Debian's ``proj-data`` (installed by ``scripts/setup.sh``): PROJ's transformation grids, among them the
EGM96 geoid (``egm96_15.gtx``). pyproj's wheel ships PROJ without grids, and nothing is downloaded."""
GEOID_MODEL = "EGM96"
"""The geoid of GPS receivers' and PX4's altitudes above mean sea level (AMSL)."""


@dataclass(frozen=True)
class GeoOrigin:
    """WGS84 position of the map frame's origin: latitude and longitude (deg), ellipsoidal altitude (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        values = (self.lat_deg, self.lon_deg, self.alt_m)
        if not all(np.isfinite(v) for v in values):
            raise InputError(f"geo origin must be finite numbers, got {values}")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise InputError(f"geo origin latitude must be within [-90, 90] degrees, got {self.lat_deg}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise InputError(f"geo origin longitude must be within [-180, 180] degrees, got {self.lon_deg}")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GeoOrigin:
        return cls(float(data["lat_deg"]), float(data["lon_deg"]), float(data.get("alt_m", 0.0)))

    @classmethod
    def parse(cls, text: str) -> GeoOrigin:
        """Parse ``"LAT,LON[,ALT]"`` (degrees, degrees, metres)."""
        parts = [p.strip() for p in text.split(",")]
        if len(parts) not in (2, 3):
            raise InputError(f"geo origin must be LAT,LON or LAT,LON,ALT, got {text!r}")
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise InputError(f"geo origin must be numbers LAT,LON[,ALT], got {text!r}") from None
        return cls(*values)


def local_to_geodetic(
    x_m: ArrayLike, y_m: ArrayLike, z_m: ArrayLike, origin: GeoOrigin
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Map-frame ENU ``(x, y, z)`` in metres to WGS84 ``(lat_deg, lon_deg, alt_m)``."""
    lat, lon, alt = pymap3d.enu2geodetic(
        np.asarray(x_m, dtype=np.float64),
        np.asarray(y_m, dtype=np.float64),
        np.asarray(z_m, dtype=np.float64),
        origin.lat_deg,
        origin.lon_deg,
        origin.alt_m,
    )
    return np.asarray(lat), np.asarray(lon), np.asarray(alt)


def geodetic_to_local(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, origin: GeoOrigin
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """WGS84 ``(lat_deg, lon_deg, alt_m)`` to map-frame ENU ``(x, y, z)`` in metres."""
    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat_deg, dtype=np.float64),
        np.asarray(lon_deg, dtype=np.float64),
        np.asarray(alt_m, dtype=np.float64),
        origin.lat_deg,
        origin.lon_deg,
        origin.alt_m,
    )
    return np.asarray(e), np.asarray(n), np.asarray(u)


def projected_to_local(xyz: FloatArray, crs_wkt: str) -> tuple[FloatArray, GeoOrigin]:
    """Re-express points given in a coordinate reference system in a local ENU frame.

    ``xyz`` is ``(N, 3)`` in the CRS's horizontal units, heights in its vertical unit
    (:func:`vertical_unit`: feet are feet, not metres). The geo origin is placed at the centre of the points'
    horizontal bounding box with altitude 0, so local ``z`` keeps the file's heights, in metres (a height
    datum offset, if any, is not modelled). Returns the ``(N, 3)`` local points (m) and the origin.
    """
    from pyproj import Transformer

    crs = _parse_crs(crs_wkt)
    to_wgs84 = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    cx = 0.5 * (xyz[:, 0].min() + xyz[:, 0].max())
    cy = 0.5 * (xyz[:, 1].min() + xyz[:, 1].max())
    lon0, lat0 = to_wgs84.transform(cx, cy)
    origin = GeoOrigin(float(lat0), float(lon0), 0.0)
    lon, lat = to_wgs84.transform(xyz[:, 0], xyz[:, 1])
    _, metres_per_unit = vertical_unit(crs_wkt)
    e, n, u = geodetic_to_local(lat, lon, xyz[:, 2] * metres_per_unit, origin)
    return np.column_stack([e, n, u]), origin


def vertical_unit(crs_wkt: str) -> tuple[str, float]:
    """The unit of a CRS's heights and its length in metres: its vertical axis's (a compound CRS's vertical
    part, or a 3-D CRS's up axis); else, for a projected CRS, its horizontal unit (a LAS file in a US state
    plane CRS in feet gives its heights in feet too); else metres."""
    crs = _parse_crs(crs_wkt)
    for part in crs.sub_crs_list or [crs]:
        for axis in part.axis_info:
            if axis.direction.lower() == "up":
                return axis.unit_name, float(axis.unit_conversion_factor)
    if crs.is_projected and crs.axis_info:
        axis = crs.axis_info[0]
        return axis.unit_name, float(axis.unit_conversion_factor)
    return "metre", 1.0


def vertical_reference(crs_wkt: str) -> dict[str, str | None]:
    """What a CRS's heights are measured from, as the map's metadata keeps it (``source_vertical_datum``).

    - ``kind``: ``gravity-related`` (a compound CRS's vertical part: NAVD88, EGM2008 height, a national
      levelling datum; within a metre or so of mean sea level, as PX4's AMSL altitudes are), ``ellipsoidal``
      (a 3-D CRS: GPS heights, tens of metres from AMSL) or ``unknown`` (a 2-D CRS says nothing).
    - ``name``: the vertical CRS's or the ellipsoid's name (None when unknown).
    - ``to_ellipsoid``: for gravity-related heights, the PROJ grid that turns them into ellipsoidal heights
      when it is not installed (PROJ would otherwise leave them unchanged without a word); None when it is,
      or nothing is needed.
    Heights are kept as the file gives them in every case (in metres): this says what they mean.
    """
    crs = _parse_crs(crs_wkt)
    vertical = next((c for c in crs.sub_crs_list if c.is_vertical), None) if crs.is_compound else None
    if vertical is not None:
        return {"kind": "gravity-related", "name": vertical.name, "to_ellipsoid": _missing_grid(crs)}
    if any(axis.direction.lower() == "up" for axis in crs.axis_info):
        ellipsoid = crs.ellipsoid.name if crs.ellipsoid is not None else None
        return {"kind": "ellipsoidal", "name": ellipsoid, "to_ellipsoid": None}
    return {"kind": "unknown", "name": None, "to_ellipsoid": None}


def _missing_grid(crs: Any) -> str | None:
    """The grid PROJ needs, and lacks, to take ``crs``'s heights to WGS84 ellipsoidal ones (None: none)."""
    from pyproj.transformer import TransformerGroup

    _use_system_grids()  # the same grids, whichever conversion asks first
    with warnings.catch_warnings():  # pyproj warns of the missing grid; the map's report names it instead
        warnings.simplefilter("ignore", UserWarning)
        group = TransformerGroup(crs, "EPSG:4979", always_xy=True)
    best = group.transformers[0].description.lower() if group.transformers else "ballpark"
    if group.best_available and "ballpark vertical" not in best:
        return None
    for operation in group.unavailable_operations:
        names = [g.short_name for g in operation.grids if not g.available]
        if names:
            return ", ".join(names)
    return "none that PROJ knows (its ballpark transformation leaves the heights unchanged)"


def _parse_crs(crs_wkt: str) -> Any:
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        return CRS.from_wkt(crs_wkt)
    except CRSError as exc:
        raise InputError(f"the file's coordinate reference system is not understood: {exc}") from None


def _use_system_grids() -> None:
    """Let PROJ find the system's grids after the wheel's own data (its ``proj.db`` stays first)."""
    import pyproj.datadir

    if SYSTEM_PROJ_GRIDS.is_dir() and str(SYSTEM_PROJ_GRIDS) not in pyproj.datadir.get_data_dir().split(os.pathsep):
        pyproj.datadir.append_data_dir(str(SYSTEM_PROJ_GRIDS))


@lru_cache(maxsize=1)
def _to_egm96() -> Any:
    """WGS84 ellipsoidal heights to EGM96 heights, or None where PROJ lacks the grid (it would otherwise fall
    back to a "ballpark" transformation that leaves heights unchanged without a word)."""
    from pyproj.transformer import TransformerGroup

    _use_system_grids()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        group = TransformerGroup("EPSG:4979", "EPSG:4326+5773", always_xy=True)
    if not group.transformers or "ballpark" in group.transformers[0].description.lower():
        return None
    return group.transformers[0]


def geoid_height_m(lat_deg: float, lon_deg: float) -> float | None:
    """EGM96's geoid height ``N`` (m) at a WGS84 position: ``h_ellipsoid = H_amsl + N`` (17.16 m at 0 N 0 E,
    -34 m in North Carolina, 40 to 50 m in central Europe). None where PROJ lacks the EGM96 grid."""
    transformer = _to_egm96()
    if transformer is None:
        return None
    _, _, height = transformer.transform(lon_deg, lat_deg, 0.0)
    return -float(height) if np.isfinite(height) else None


@dataclass(frozen=True)
class AmslTie:
    """How a map's heights stand to mean sea level, for PX4's AMSL altitudes (:func:`amsl_tie`).

    ``offset_m``: what to subtract from a map height, taken as above the ellipsoid (as the map frame's ENU
    conversion takes it), to get AMSL; None when it cannot be known here (``basis`` says why).
    ``origin_alt_amsl_m``, ``origin_alt_ellipsoid_m``: the geo origin's altitude above each, where known.
    """

    offset_m: float | None
    basis: str
    geoid_height_m: float | None
    origin_alt_amsl_m: float | None
    origin_alt_ellipsoid_m: float | None
    geoid_model: str = GEOID_MODEL

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def amsl_tie(origin: GeoOrigin, datum: dict[str, Any] | None) -> AmslTie:
    """The tie of a map's heights to AMSL, from its geo origin and the vertical datum of the file it came from
    (:func:`vertical_reference`; None for a cloud without a CRS).

    - Ellipsoidal heights (a 3-D CRS: GPS heights): AMSL is the height less EGM96's ``N`` at the origin; without
      the grid, unknown (never silently equal: ``N`` is tens of metres).
    - Gravity-related heights (NAVD88, a national levelling datum, EGM2008): AMSL within a metre or so.
    - A file that names no vertical datum, or a cloud without a CRS whose geo origin was given: the heights
      are taken as AMSL, as the vehicles report theirs (a survey's origin is the scout's home).
    """
    n = geoid_height_m(origin.lat_deg, origin.lon_deg)
    kind = (datum or {}).get("kind")
    alt = origin.alt_m
    plus_n = alt + n if n is not None else None
    if kind == "ellipsoidal":
        if n is None:
            basis = "heights above the WGS 84 ellipsoid; the EGM96 grid (egm96_15) is not installed: AMSL unknown"
            return AmslTie(None, basis, None, None, alt)
        return AmslTie(n, f"heights above the WGS 84 ellipsoid, less {GEOID_MODEL}'s N at the origin", n, alt - n, alt)
    if kind == "gravity-related":
        name = (datum or {}).get("name") or "a levelling datum"
        return AmslTie(0.0, f"gravity-related heights ({name}): AMSL within a metre or so", n, alt, plus_n)
    if kind == "unknown":
        return AmslTie(0.0, "the file names no vertical datum: its heights are taken as AMSL", n, alt, plus_n)
    return AmslTie(0.0, "the geo origin's altitude is taken as AMSL, as the vehicles report theirs", n, alt, plus_n)
