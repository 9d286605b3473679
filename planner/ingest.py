"""Read a scout point cloud from disk, clean it, and turn it into a :class:`~planner.terrain.TerrainMap`.

Formats: ``.pcd .ply .xyz .pts`` through open3d, ``.las .laz`` through laspy (LAZ via lazrs). open3d is
imported lazily: it costs over a second, and most of the product never needs it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.cloud_headers import check_cloud_file, check_las_claim, check_laz_chunk_table, check_point_limit
from planner.errors import CloudReadError, CloudTooLargeError, InputError
from planner.geo import GeoOrigin, projected_to_local, vertical_reference, vertical_unit
from planner.rasterize import build_terrain_map
from planner.terrain import FloatArray, Progress, TerrainMap, TerrainParams

OPEN3D_FORMATS = {".pcd": "pcd", ".ply": "ply", ".xyz": "xyz", ".pts": "pts"}
LAS_FORMATS = {".las", ".laz"}
SUPPORTED = sorted([*OPEN3D_FORMATS, *LAS_FORMATS])
MAX_VOXELS_PER_AXIS = 2**20
"""Voxels along the cloud's longest side: open3d's voxel keys overflow far beyond it (a 1 km cloud at 1 mm)."""


@dataclass(frozen=True)
class PointCloud:
    """Points ``(N, 3)`` in metres as read, the file's coordinate reference system (WKT) if any, and each
    point's ASPRS classification code ``(N,)`` where the file has one (LAS/LAZ)."""

    xyz: FloatArray
    crs_wkt: str | None = None
    classes: NDArray[np.uint8] | None = None


@dataclass(frozen=True)
class PreparedCloud:
    """A cloud ready to rasterize: map-frame points ``(N, 3)`` (m), their classes (or None), the map's metadata."""

    xyz: FloatArray
    classes: NDArray[np.uint8] | None
    metadata: dict[str, Any]


@dataclass(frozen=True)
class CloudFilters:
    """Optional clean-up before rasterizing, applied in this order: crop, outlier removal, voxel grid."""

    crop_box: tuple[float, ...] | None = None
    """``(x_min, y_min, z_min, x_max, y_max, z_max)`` in metres, map frame."""
    remove_outliers: bool = False
    outlier_neighbors: int = 20
    """Neighbours whose mean distance a point is compared with (open3d statistical outlier removal)."""
    outlier_std_ratio: float = 2.0
    """Points farther than mean + ratio * std of those distances are dropped."""
    voxel_size_m: float | None = None

    def __post_init__(self) -> None:
        if self.crop_box is not None:
            box = self.crop_box
            if len(box) != 6 or not all(np.isfinite(box)):
                raise InputError(f"crop box must be six finite numbers, got {box}")
            if not all(box[k] < box[k + 3] for k in range(3)):
                raise InputError(f"crop box minimum must be below its maximum on every axis, got {box}")
        if self.voxel_size_m is not None and not (np.isfinite(self.voxel_size_m) and self.voxel_size_m > 0):
            raise InputError(f"voxel size must be a positive number of metres, got {self.voxel_size_m}")
        if self.outlier_neighbors < 1 or not (self.outlier_std_ratio > 0):
            raise InputError("outlier removal needs neighbours >= 1 and a positive std ratio")

    def to_dict(self) -> dict[str, Any]:
        return {
            "crop_box": list(self.crop_box) if self.crop_box else None,
            "remove_outliers": self.remove_outliers,
            "outlier_neighbors": self.outlier_neighbors,
            "outlier_std_ratio": self.outlier_std_ratio,
            "voxel_size_m": self.voxel_size_m,
        }


def _open3d() -> Any:
    import open3d

    open3d.utility.set_verbosity_level(open3d.utility.VerbosityLevel.Error)
    return open3d


def read_point_cloud(path: str | os.PathLike[str], max_points: int | None = None) -> PointCloud:
    """Read the points of a cloud file; raise :class:`CloudReadError` with a clear message if it cannot.

    The header's point count is checked against the file's size and ``max_points`` before anything is
    allocated (:class:`CloudTooLargeError` above the limit).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in OPEN3D_FORMATS and suffix not in LAS_FORMATS:
        raise CloudReadError(
            f"{path.name}: unknown point-cloud extension {suffix or '(none)'!r}; supported: {' '.join(SUPPORTED)}"
        )
    if not path.is_file():
        raise CloudReadError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise CloudReadError(f"{path.name}: the file is empty")
    check_cloud_file(path, suffix, max_points)
    cloud = _read_las(path, max_points) if suffix in LAS_FORMATS else _read_open3d(path, OPEN3D_FORMATS[suffix])
    if cloud.xyz.shape[0] == 0:
        raise CloudReadError(f"{path.name}: the file holds no points")
    return cloud


def _read_open3d(path: Path, fmt: str) -> PointCloud:
    o3d = _open3d()
    pcd = o3d.io.read_point_cloud(str(path), format=fmt, remove_nan_points=False, remove_infinite_points=False)
    xyz = np.asarray(pcd.points, dtype=np.float64)
    if xyz.shape[0] == 0:
        # open3d reports a bad header or a truncated body only as an empty cloud.
        raise CloudReadError(f"{path.name}: no points could be read (corrupt or truncated {fmt.upper()} file?)")
    return PointCloud(xyz.reshape(-1, 3))


def _laszip_vlr(path: Path, header: Any) -> bytes:
    """The LASzip VLR's record data (how the points are compressed), which laspy has parsed."""
    from laspy.vlrs.known import LasZipVlr

    for vlr in header.vlrs:
        if isinstance(vlr, LasZipVlr):
            return bytes(vlr.record_data_bytes())
    raise CloudReadError(f"{path.name}: a compressed LAS without its LASzip record")


def _read_las(path: Path, max_points: int | None) -> PointCloud:
    import laspy
    from laspy.errors import LaspyException
    from lazrs import LazrsError

    try:
        with laspy.open(path) as reader:
            header = reader.header
            total = int(header.point_count)
            check_point_limit(path.name, total, max_points)
            offset = int(header.offset_to_point_data)
            point_bytes = path.stat().st_size - offset
            if header.are_points_compressed:
                point_bytes = check_laz_chunk_table(path, offset, total, _laszip_vlr(path, header))
            check_las_claim(
                path.name, total, point_bytes, int(header.point_format.size), compressed=header.are_points_compressed
            )
            xyz = np.empty((total, 3), dtype=np.float64)
            classes = np.empty(total, dtype=np.uint8)
            filled = 0
            for chunk in reader.chunk_iterator(2_000_000):
                n = len(chunk)
                xyz[filled : filled + n, 0] = chunk.x
                xyz[filled : filled + n, 1] = chunk.y
                xyz[filled : filled + n, 2] = chunk.z
                classes[filled : filled + n] = chunk.classification
                filled += n
            crs = header.parse_crs()
    except InputError:
        raise
    except (LaspyException, LazrsError, OSError, ValueError, EOFError) as exc:
        raise CloudReadError(f"{path.name}: not a readable LAS/LAZ file ({exc})") from None
    if filled < total:
        raise CloudReadError(f"{path.name}: truncated: header promises {total:,} points, found {filled:,}")
    # A file that classifies nothing (all 0 "created, never classified" or 1 "unclassified") carries no classes.
    classified = bool(filled) and bool((classes[:filled] > 1).any())
    return PointCloud(xyz, crs.to_wkt() if crs is not None else None, classes if classified else None)


def write_point_cloud(xyz: FloatArray, path: str | os.PathLike[str]) -> Path:
    """Write ``xyz`` ``(N, 3)`` (m) as a binary PLY/PCD or a text XYZ file (open3d), atomically."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".ply", ".pcd", ".xyz"):
        raise InputError(f"{path.name}: can write .ply, .pcd or .xyz clouds only")
    o3d = _open3d()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{suffix}")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(xyz, dtype=np.float64)))
    if not o3d.io.write_point_cloud(str(tmp), pcd, write_ascii=suffix == ".xyz"):
        tmp.unlink(missing_ok=True)
        raise OSError(f"open3d could not write {path}")
    os.replace(tmp, path)
    return path


def clean_points(
    xyz: FloatArray, filters: CloudFilters, classes: NDArray[np.uint8] | None = None
) -> tuple[FloatArray, NDArray[np.uint8] | None]:
    """Drop non-finite points, then crop, remove statistical outliers and voxel-down-sample as asked; the
    points' classes (if given) follow their points (a voxel keeps the classes apart: ground stays ground)."""
    xyz, classes = _finite(xyz, classes)
    if xyz.shape[0] == 0:
        raise InputError("every point of the cloud is NaN or infinite")
    if filters.crop_box is not None:
        lo, hi = np.asarray(filters.crop_box[:3]), np.asarray(filters.crop_box[3:])
        inside = ((xyz >= lo) & (xyz <= hi)).all(axis=1)
        xyz, classes = xyz[inside], (classes[inside] if classes is not None else None)
        if xyz.shape[0] == 0:
            raise InputError(f"no point lies inside the crop box {list(filters.crop_box)}")
    if filters.remove_outliers:
        o3d = _open3d()
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
        _, kept = pcd.remove_statistical_outlier(filters.outlier_neighbors, filters.outlier_std_ratio)
        kept = np.asarray(kept, dtype=np.int64)
        xyz, classes = xyz[kept], (classes[kept] if classes is not None else None)
    if filters.voxel_size_m:
        if classes is None:
            return _voxel_down(xyz, filters.voxel_size_m), None
        parts = [(_voxel_down(xyz[classes == c], filters.voxel_size_m), c) for c in np.unique(classes)]
        xyz = np.concatenate([p for p, _ in parts])
        classes = np.concatenate([np.full(len(p), c, dtype=np.uint8) for p, c in parts])
    return xyz, classes


def _finite(xyz: FloatArray, classes: NDArray[np.uint8] | None) -> tuple[FloatArray, NDArray[np.uint8] | None]:
    """The finite points and their classes; no copy when all are (one pass, the usual case)."""
    if np.isfinite(xyz).all():
        return xyz, classes
    finite = np.isfinite(xyz).all(axis=1)
    return xyz[finite], (classes[finite] if classes is not None else None)


def _voxel_down(xyz: FloatArray, voxel_size_m: float) -> FloatArray:
    span = float((xyz.max(axis=0) - xyz.min(axis=0)).max()) if xyz.shape[0] else 0.0
    if span / voxel_size_m > MAX_VOXELS_PER_AXIS:
        raise InputError(
            f"voxel size {voxel_size_m:g} m is too small for the cloud's {span:.1f} m extent: at least "
            f"{span / MAX_VOXELS_PER_AXIS:.3g} m"
        )
    o3d = _open3d()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    return np.asarray(pcd.voxel_down_sample(voxel_size_m).points, dtype=np.float64).reshape(-1, 3)


def prepare_points(
    path: str | os.PathLike[str],
    filters: CloudFilters | None = None,
    *,
    geo_origin: GeoOrigin | None = None,
    max_points: int | None = None,
) -> PreparedCloud:
    """Read and clean a cloud file into map-frame points ``(N, 3)`` (m), their classes and the map's metadata.

    A LAS/LAZ file with a CRS is re-expressed in a local ENU frame whose geo origin is derived from the CRS;
    otherwise ``geo_origin`` (if given) ties the file's own frame to WGS84. More than ``max_points`` points
    raise :class:`CloudTooLargeError`.
    """
    filters = filters or CloudFilters()
    cloud = read_point_cloud(path, max_points)
    points_in = int(cloud.xyz.shape[0])
    if max_points is not None and points_in > max_points:
        raise CloudTooLargeError(f"the cloud has {points_in:,} points; the limit is {max_points:,}")
    xyz, classes = _finite(cloud.xyz, cloud.classes)
    crs_name = height_unit = datum = None
    if cloud.crs_wkt is not None and xyz.shape[0]:
        xyz, geo_origin = projected_to_local(xyz, cloud.crs_wkt)
        crs_name = _crs_name(cloud.crs_wkt)
        height_unit = vertical_unit(cloud.crs_wkt)[0]
        datum = vertical_reference(cloud.crs_wkt)
    if not xyz.shape[0]:
        xyz, classes = cloud.xyz, None  # clean_points names the problem
    xyz, classes = clean_points(xyz, filters, classes)
    metadata = {
        "source": Path(path).name,
        "points_in": points_in,
        "filters": filters.to_dict(),
        "geo_origin": geo_origin.to_dict() if geo_origin else None,
        "source_crs": crs_name,
        "source_height_unit": height_unit,  # converted to metres
        "source_vertical_datum": datum,  # what the heights are measured from; they are kept as they are
    }
    return PreparedCloud(xyz, classes, metadata)


def map_from_file(
    path: str | os.PathLike[str],
    params: TerrainParams | None = None,
    *,
    filters: CloudFilters | None = None,
    geo_origin: GeoOrigin | None = None,
    progress: Progress | None = None,
) -> TerrainMap:
    """Read, clean and rasterize a cloud file into a terrain map (see :func:`prepare_points`)."""
    cloud = prepare_points(path, filters, geo_origin=geo_origin)
    if progress:
        progress("read")
    params = params or TerrainParams()
    return build_terrain_map(cloud.xyz, params, classes=cloud.classes, metadata=cloud.metadata, progress=progress)


def _crs_name(wkt: str) -> str:
    from pyproj import CRS

    crs = CRS.from_wkt(wkt)
    epsg = crs.to_epsg()
    return f"EPSG:{epsg}" if epsg else crs.name
