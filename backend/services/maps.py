"""Maps: build from an uploaded cloud, list, read, read layers, delete."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from backend.errors import Conflict, InvalidInput, NotFound, TooLarge
from backend.missions.state import ACTIVE, MissionState

__all__ = ["NotFound"]
from backend.services.files import ContentStore
from planner.errors import CloudTooLargeError, InputError
from planner.fence import Fence, fence_from_geojson, rasterize
from planner.geo import GeoOrigin
from planner.grid import Grid
from planner.ingest import SUPPORTED, CloudFilters, prepare_points
from planner.rasterize import build_terrain_map
from planner.terrain import TerrainMap, TerrainParams, map_heights
from storage.models import MapRecord, MissionRecord, PlanRecord

DISPLAY_CLOUD_POINTS = 300_000
"""Points kept (a fixed-seed random subset) for the 3-D view."""


def spool_upload(source: BinaryIO, filename: str, folder: Path, max_bytes: int) -> Path:
    """Copy an upload to a private temporary file, keeping only its (checked) extension from ``filename``."""
    suffix = Path(filename or "").suffix.lower()
    if suffix not in SUPPORTED:
        raise InvalidInput(f"unknown point-cloud extension {suffix or '(none)'!r}; supported: {' '.join(SUPPORTED)}")
    folder.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=folder, prefix=".upload-", suffix=suffix)
    written = 0
    try:
        with os.fdopen(fd, "wb") as out:
            for block in iter(lambda: source.read(1 << 20), b""):
                written += len(block)
                if written > max_bytes:
                    raise TooLarge(f"upload exceeds the limit of {max_bytes / 2**20:.0f} MiB")
                out.write(block)
    except BaseException:
        Path(name).unlink(missing_ok=True)
        raise
    return Path(name)


def build_map(
    cloud_path: Path,
    *,
    source_filename: str,
    params: TerrainParams,
    filters: CloudFilters,
    geo_origin: GeoOrigin | None,
    max_points: int,
) -> tuple[TerrainMap, np.ndarray]:
    """Read, clean and rasterize; also return the display cloud. Blocking (run it in a worker thread)."""
    shown = Path(source_filename).name or "upload"  # a user's file name is shown, never used as a path
    try:
        cloud = prepare_points(cloud_path, filters, geo_origin=geo_origin, max_points=max_points)
    except CloudTooLargeError as exc:
        raise TooLarge(str(exc).replace(cloud_path.name, shown)) from None
    except InputError as exc:
        raise InvalidInput(str(exc).replace(cloud_path.name, shown)) from None
    xyz = cloud.xyz
    terrain = build_terrain_map(
        xyz, params, classes=cloud.classes, metadata={**cloud.metadata, "source": source_filename}
    )
    if xyz.shape[0] > DISPLAY_CLOUD_POINTS:
        xyz = xyz[np.random.default_rng(0).choice(xyz.shape[0], DISPLAY_CLOUD_POINTS, replace=False)]
    return terrain, xyz.astype(np.float32)


def record_map(
    session: Session,
    store: ContentStore,
    terrain: TerrainMap,
    display: np.ndarray | None,
    *,
    name: str,
    source_filename: str,
) -> MapRecord:
    summary = terrain.summary()
    record = MapRecord(
        name=name,
        source_filename=source_filename,
        content_hash=store.put_map(terrain),
        cloud_hash=store.put_array("clouds", display) if display is not None else None,
        rows=terrain.shape[0],
        cols=terrain.shape[1],
        resolution_m=float(terrain.resolution),
        origin_x=float(terrain.origin[0]),
        origin_y=float(terrain.origin[1]),
        geo_origin=terrain.metadata.get("geo_origin"),
        summary=summary,
        meta={k: v for k, v in terrain.metadata.items() if k != "params"} | {"params": terrain.metadata.get("params")},
    )
    session.add(record)
    session.flush()
    return record


def map_read(record: MapRecord) -> dict[str, Any]:
    s = record.summary
    return {
        "id": record.id,
        "name": record.name,
        "created_at": record.created_at,
        "source_filename": record.source_filename,
        "shape": [record.rows, record.cols],
        "resolution": record.resolution_m,
        "origin": [record.origin_x, record.origin_y],
        "points_in": s.get("points_in"),
        "points_used": s.get("points_used"),
        "observed_fraction": s["observed_fraction"],
        "inferred_fraction": s.get("inferred_fraction", 0.0),
        "obstacle_fraction": s["obstacle_fraction"],
        "unsafe_landing_fraction": s["unsafe_landing_fraction"],
        "elevation": s["elevation"],
        "geo_origin": record.geo_origin,
        "heights": map_heights(record.meta),
        "params": record.meta.get("params") or {},
        "quality": s.get("quality"),
        "survey_mission_id": record.meta.get("survey_mission_id"),
    }


def get_map_record(session: Session, map_id: int) -> MapRecord:
    record = session.get(MapRecord, map_id)
    if record is None:
        raise NotFound(f"map {map_id} not found")
    return record


def list_map_records(session: Session) -> list[MapRecord]:
    return list(session.scalars(select(MapRecord).order_by(MapRecord.id)))


def delete_map(session: Session, map_id: int) -> None:
    """Delete a map with its plans and missions; :class:`Conflict` while one of its missions flies (or, held or
    interrupted, may fly again): its executor would lose the rows it writes."""
    record = get_map_record(session, map_id)
    in_use = session.scalars(
        select(MissionRecord.id)
        .where(MissionRecord.map_id == map_id, MissionRecord.state.in_([*ACTIVE, MissionState.INTERRUPTED]))
        .order_by(MissionRecord.id)
    ).all()
    if in_use:
        listed = ", ".join(f"#{m}" for m in in_use[:5])
        raise Conflict(f"map {map_id} is in use by mission(s) {listed}: abort them before deleting the map")
    session.delete(record)


def remove_unreferenced_files(session: Session, store: ContentStore) -> int:
    """Delete stored arrays that no map or plan references any more; returns how many were removed."""
    referenced = {("maps", h) for h in session.scalars(select(MapRecord.content_hash))}
    referenced |= {("clouds", h) for h in session.scalars(select(MapRecord.cloud_hash)) if h}
    referenced |= {("cost_to_go", h) for h in session.scalars(select(PlanRecord.cost_to_go_hash)) if h}
    return store.remove_except(referenced)


def load_terrain(store: ContentStore, record: MapRecord) -> TerrainMap:
    try:
        return store.get_map(record.content_hash)
    except InputError as exc:
        raise NotFound(f"the arrays of map {record.id} are missing from the data folder ({exc})") from None


def layer_values(store: ContentStore, record: MapRecord, name: str, plan: PlanRecord | None = None) -> np.ndarray:
    """One layer as a float array (booleans as 0/1; NaN where undefined)."""
    if name.startswith("cost_to_go_"):
        if plan is None:
            raise InvalidInput(f"layer {name} needs a plan_id")
        if plan.map_id != record.id:
            raise InvalidInput(f"plan {plan.id} was made on map {plan.map_id}, not map {record.id}")
        if plan.cost_to_go_hash is None:
            raise NotFound(f"plan {plan.id} kept no cost-to-go")
        layers = store.get_arrays("cost_to_go", plan.cost_to_go_hash)
        return np.where(np.isfinite(layers[name]), layers[name], np.nan)
    terrain = load_terrain(store, record)
    return np.asarray(getattr(terrain, name), dtype=np.float64)


def load_demo_map(sessions: sessionmaker[Session], store: ContentStore, *, force: bool = False) -> MapRecord | None:
    """On a first start (no map at all), add the synthetic field course so the product shows itself at once;
    with ``force``, add it whatever is there."""
    from planner.synthetic import field_course, scene_map

    with sessions() as session, session.begin():
        if not force and session.scalar(select(MapRecord.id).limit(1)) is not None:
            return None
        scene = field_course()
        return record_map(
            session,
            store,
            scene_map(scene),
            scene.points.astype(np.float32),
            name="demo: field course (synthetic)",
            source_filename="synthetic:field-course",
        )


# --- the site's geofence ------------------------------------------------------------------------------


def map_fence(record: MapRecord) -> Fence | None:
    """The map's stored fence (kept in the map frame), or None."""
    return fence_from_geojson(record.fence) if record.fence else None


def _geo_origin(record: MapRecord) -> GeoOrigin | None:
    return GeoOrigin.from_dict(record.geo_origin) if record.geo_origin else None


def set_fence(session: Session, record: MapRecord, geojson: dict[str, Any]) -> Fence:
    """Check ``geojson`` against the map (simple polygons, somewhere left open) and store it in the map frame;
    :class:`InvalidInput` naming the cause, and nothing stored, if it is bad. Plans made before keep theirs."""
    grid = Grid(record.rows, record.cols, record.resolution_m, record.origin_x, record.origin_y)
    try:
        fence = fence_from_geojson(geojson, _geo_origin(record))
        if not fence:
            raise InputError("the fence has no zone: give a keep_in or keep_out polygon (DELETE removes a fence)")
        rasterize(fence, grid)
    except InputError as exc:
        raise InvalidInput(str(exc)) from None
    record.fence = fence.to_geojson()
    session.flush()
    return fence


def fence_geojson(record: MapRecord, fence: Fence, frame: str | None) -> dict[str, Any]:
    """``fence`` as GeoJSON in ``frame`` (default: WGS84 where the map has a geo origin, else the map frame)."""
    origin = _geo_origin(record)
    if frame == "wgs84" and origin is None:
        raise InvalidInput(f"map {record.id} has no geo origin: its fence is in the map frame only (frame=map)")
    return {"map_id": record.id, **fence.to_geojson(origin if frame != "map" else None)}
