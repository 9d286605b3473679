"""Survey missions: check an operator's area against the map and the scout's battery, and turn the scout's
scan into a new map by the same path an upload takes.

A survey is stored on its mission row (``MissionRecord.survey``): the area, the lawn-mower pattern, its price
and the :class:`~fleet.commands.FlySurvey` command. On the simulated fleet the scout's LiDAR poses come back
with the command's result; the scan is then simulated over the map the area was drawn on
(:func:`planner.survey.simulated_world`) and rasterized like an uploaded cloud. A real scout keeps its
cloud on board: it is uploaded afterwards (``POST /maps`` with ``survey_mission_id``).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from backend.errors import Conflict, InvalidInput, NotFound
from backend.services.files import ContentStore
from backend.services.maps import build_map, load_terrain, record_map
from fleet.commands import FlySurvey
from fleet.sim.scout import ScanPose
from planner.energy import EnergyParams
from planner.errors import InputError
from planner.geo import geodetic_to_local
from planner.ingest import CloudFilters, write_point_cloud
from planner.survey import (
    LidarFootprint,
    SurveyPattern,
    polygon_area,
    scan_from_poses,
    self_intersection,
    simulated_world,
    survey_clearance,
    survey_cost,
    survey_coverage,
    survey_pattern,
)
from planner.terrain import TerrainMap, TerrainParams
from storage.models import MapRecord, MissionRecord

EDGE_M = 1e-3
"""A vertex this close outside the map's edge is on it (a WGS84 round trip leaves such differences)."""


def survey_request(terrain: TerrainMap, request: dict[str, Any], energy: EnergyParams) -> dict[str, Any]:
    """What a survey mission stores, from its request; :class:`InvalidInput` naming why the area cannot be
    flown: no area, crossing edges, a vertex off the map, a home off the map, more than the scout's battery."""
    polygon = _polygon_m(terrain, request)
    if np.linalg.matrix_rank(polygon - polygon.mean(axis=0), tol=1e-6) < 2:
        raise InvalidInput("the survey area is empty: its vertices lie on one line or one point")
    crossing = self_intersection(polygon)
    if crossing is not None:
        a, b = crossing
        raise InvalidInput(f"the survey area crosses itself: edges {a} and {b} meet (give the vertices in order)")
    if abs(polygon_area(polygon)) < 1e-6:
        raise InvalidInput("the survey area is empty: its vertices enclose no area")
    x0, x1, y0, y1 = terrain.grid.extent
    _inside(polygon, (x0, x1, y0, y1), "the survey area's vertex")
    try:
        pattern = survey_pattern(
            polygon,
            overlap=request.get("overlap", 0.3),
            altitude_m=request.get("altitude_m"),
            line_spacing_m=request.get("line_spacing_m"),
            angle_deg=request.get("angle_deg"),
        )
    except ValueError as exc:
        raise InvalidInput(str(exc)) from None
    if pattern.lines == 0:
        raise InvalidInput("the survey area gives no line to fly: widen it or lower the line spacing")
    home = np.asarray(request.get("home") or pattern.waypoints[0], dtype=np.float64)
    _inside(home[None, :], (x0, x1, y0, y1), "the survey's home")
    pattern, raised_from = _above_the_surface(terrain, pattern, home, energy, bool(request.get("raise_altitude")))
    speed = float(request.get("speed_mps", 2.0))
    command = FlySurvey(
        waypoints=pattern.waypoints, altitude_m=pattern.altitude_m, speed_mps=speed,
        home_xy_m=(float(home[0]), float(home[1])),
    )  # fmt: skip
    turns = len(command.waypoints) + 1  # each waypoint, and the way out and back home
    cost = survey_cost(command.flight_length_m, pattern.altitude_m, speed, energy, turns=turns)
    if not cost.fits:
        raise InvalidInput(
            f"the survey is too large for the scout's battery: {cost.energy_wh:.1f} Wh for {cost.duration_s / 60:.1f} "
            f"min of flight ({command.flight_length_m:.0f} m), and the scout may spend {cost.budget_wh:.1f} Wh above "
            "its reserve: split the area, fly higher or widen the line spacing"
        )
    resolution = float(request.get("resolution") or terrain.resolution)
    span = polygon.max(axis=0) - polygon.min(axis=0) + pattern.swath_m  # half a swath beyond either side
    cells = float(np.prod(np.ceil(span / resolution)))
    limit = TerrainParams().max_cells
    if cells > limit:  # refused before the flight, not when its scan is mapped
        raise InvalidInput(
            f"the survey's map at {resolution:g} m cells would have {cells:,.0f} cells, more than {limit:,}: "
            "give a coarser resolution or a smaller area"
        )
    figures = pattern.to_dict()
    return {
        **({"altitude_raised_from_m": raised_from} if raised_from is not None else {}),
        **{k: figures[k] for k in ("altitude_m", "line_spacing_m", "swath_m", "overlap", "angle_deg", "lines")},
        "length_m": figures["length_m"],
        "flight_length_m": round(command.flight_length_m, 3),
        "speed_mps": speed,
        "polygon": polygon.round(4).tolist(),
        "home": [round(float(home[0]), 4), round(float(home[1]), 4)],
        "coverage": round(survey_coverage(pattern, polygon, resolution_m=max(0.25, terrain.resolution)), 4),
        **cost.to_dict(),
        "resolution_m": resolution,
        "waypoints": figures["waypoints"],
        "command": command.to_dict(),
    }


MAX_SURVEY_ALTITUDE_M = 120.0
"""The highest a survey is raised to (m above home): the common legal limit, as the lattice's ceiling."""


def _above_the_surface(
    terrain: TerrainMap, pattern: SurveyPattern, home: np.ndarray, energy: EnergyParams, raise_altitude: bool
) -> tuple[SurveyPattern, float | None]:
    """The pattern if it clears what stands under its track by the flight clearance; else, asked to, the same
    lines flown higher (their overlap grows with the swath), with the altitude it was raised from; else
    :class:`InvalidInput` naming the highest obstacle and the altitude that clears it."""
    clearance = energy.flight_clearance_m
    home_xy = (float(home[0]), float(home[1]))
    clear = survey_clearance(terrain, pattern.waypoints, home_xy, pattern.altitude_m, clearance_m=clearance)
    if clear.margin_m >= clearance:
        return pattern, None
    needed = math.ceil(clear.needed_altitude_m * 10.0 - 1e-9) / 10.0
    x, y = clear.worst_xy
    where = (
        f"what stands at ({x:.1f}, {y:.1f}) m, {clear.top_above_home_m:.1f} m above the home's ground, and the "
        f"scout keeps {clearance:g} m above it"
    )
    if needed > MAX_SURVEY_ALTITUDE_M:
        raise InvalidInput(f"no survey altitude up to {MAX_SURVEY_ALTITUDE_M:g} m clears {where}")
    if not raise_altitude:
        raise InvalidInput(
            f"the survey at {_metres(pattern.altitude_m)} m above its home is too low for {where}: fly at "
            f"{needed:g} m or more, or ask for raise_altitude (harp survey --raise-altitude)"
        )
    swath = LidarFootprint().swath_width_m(needed)
    raised = dataclasses.replace(
        pattern, altitude_m=needed, swath_m=swath, overlap=1.0 - pattern.line_spacing_m / swath
    )
    return raised, pattern.altitude_m


def _metres(value: float) -> str:
    return f"{value:.2f}".rstrip("0").rstrip(".")


def _polygon_m(terrain: TerrainMap, request: dict[str, Any]) -> np.ndarray:
    if request.get("polygon") is not None:
        return np.asarray(request["polygon"], dtype=np.float64)
    origin = terrain.geo_origin
    if origin is None:
        raise InvalidInput("the map has no geo origin: give the survey area as polygon (map m), not polygon_wgs84")
    latlon = np.asarray(request["polygon_wgs84"], dtype=np.float64)
    x, y, _ = geodetic_to_local(latlon[:, 0], latlon[:, 1], np.full(len(latlon), origin.alt_m), origin)
    return np.column_stack([x, y])


def _inside(points: np.ndarray, extent: tuple[float, float, float, float], what: str) -> None:
    x0, x1, y0, y1 = extent
    for k, (x, y) in enumerate(points):
        if not (x0 - EDGE_M <= x <= x1 + EDGE_M and y0 - EDGE_M <= y <= y1 + EDGE_M):
            which = f" {k}" if len(points) > 1 else ""
            raise InvalidInput(
                f"{what}{which} ({x:.2f}, {y:.2f}) m lies outside the map, which spans x {x0:.2f}..{x1:.2f} and "
                f"y {y0:.2f}..{y1:.2f} m"
            )


def simulated_scan(terrain: TerrainMap, display_cloud: np.ndarray | None, scan: list[list[float]], seed: int) -> Any:
    """The cloud the simulated scout's LiDAR recorded from its poses ``scan`` over the map's world."""
    poses = [ScanPose.from_list(row) for row in scan]
    true = np.array([p.true_m for p in poses])
    estimated = np.array([p.estimate_m for p in poses])
    return scan_from_poses(simulated_world(terrain, display_cloud), true, estimated, seed=seed)


def build_survey_map(
    store: ContentStore,
    reference: MapRecord,
    mission: MissionRecord,
    scan: list[list[float]],
    *,
    max_points: int,
    max_cells: int,
) -> tuple[TerrainMap, np.ndarray]:
    """The simulated survey's cloud written as a file and read back as an upload is (clean, rasterize, the
    display cloud), with the reference map's terrain parameters at the survey's resolution. Blocking."""
    if not scan:
        raise InvalidInput("the scout's LiDAR recorded nothing: no survey line was flown")
    assert mission.survey is not None
    terrain = load_terrain(store, reference)
    display = store.get_array("clouds", reference.cloud_hash) if reference.cloud_hash else None
    cloud = simulated_scan(terrain, display, scan, seed=int((mission.fleet_options or {}).get("seed", 0)))
    params = _terrain_params(reference, mission.survey["resolution_m"], max_cells)
    name = f"survey-{mission.id}.ply"
    spool = store.root / "uploads"  # where uploads are spooled: the same disk
    spool.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=spool, prefix=".survey-") as tmp:
        path = write_point_cloud(cloud, Path(tmp) / name)
        return build_map(
            path, source_filename=name, params=params, filters=CloudFilters(), geo_origin=terrain.geo_origin,
            max_points=max_points,
        )  # fmt: skip


def _terrain_params(reference: MapRecord, resolution_m: float, max_cells: int) -> TerrainParams:
    """The reference map's parameters (what its operator chose) at the survey's resolution."""
    recorded = dict((reference.meta or {}).get("params") or {})
    fields = set(TerrainParams.__dataclass_fields__)
    kept = {k: v for k, v in recorded.items() if k in fields and not (isinstance(v, float) and not math.isfinite(v))}
    try:
        return TerrainParams(**{**kept, "resolution_m": resolution_m, "max_cells": max_cells})
    except (TypeError, InputError, ValueError):
        return TerrainParams(resolution_m=resolution_m, max_cells=max_cells)


def record_survey_map(
    session: Any, store: ContentStore, mission: MissionRecord, terrain: TerrainMap, display: np.ndarray
) -> MapRecord:
    """Store the survey's map, named after its mission, and link it to the mission."""
    record = record_map(
        session, store, terrain, display, name=f"survey {mission.id}", source_filename=f"survey:mission-{mission.id}"
    )
    record.meta = {**record.meta, "survey_mission_id": mission.id}
    mission.result_map_id = record.id
    return record


def make_survey_map(
    sessions: Any, store: ContentStore, mission_id: int, scan: list[list[float]], *, max_points: int, max_cells: int
) -> dict[str, Any]:
    """Build, store and link the map of survey ``mission_id`` from its scout's poses; returns the new map's
    id, name and quality report. Blocking (the mission runs it in a worker thread)."""
    with sessions() as session:  # read what the build needs, then let the connection go for the heavy part
        mission = session.get(MissionRecord, mission_id)
        assert mission is not None and mission.map_id is not None
        reference = session.get(MapRecord, mission.map_id)
        if reference is None:
            raise InvalidInput(f"map {mission.map_id}, the survey's world, was deleted during the survey")
    terrain, display = build_survey_map(store, reference, mission, scan, max_points=max_points, max_cells=max_cells)
    with sessions() as session, session.begin():
        mission = session.get(MissionRecord, mission_id)
        assert mission is not None
        record = record_survey_map(session, store, mission, terrain, display)
        return {"map_id": record.id, "name": record.name, "points": int(display.shape[0]),
                "quality": record.summary.get("quality")}  # fmt: skip


def check_awaits_cloud(session: Any, mission_id: int) -> MissionRecord:
    """The survey mission an uploaded cloud is for: it exists, is a survey, has flown, and has no map yet."""
    mission = session.get(MissionRecord, mission_id)
    if mission is None:
        raise NotFound(f"mission {mission_id} not found")
    if mission.kind != "survey":
        raise InvalidInput(f"mission {mission_id} is a team mission, not a survey: its cloud makes no map")
    if mission.state != "completed":
        raise Conflict(f"survey {mission_id} is {mission.state}: a cloud is linked to a survey once it has flown")
    if mission.result_map_id is not None:
        raise Conflict(f"survey {mission_id} already made map {mission.result_map_id}")
    return mission


def link_uploaded_map(session: Any, mission_id: int, record: MapRecord) -> None:
    """Link an uploaded map to its survey (checked again: another upload may have won meanwhile)."""
    mission = check_awaits_cloud(session, mission_id)
    mission.result_map_id = record.id
    record.meta = {**record.meta, "survey_mission_id": mission.id}


def fly_simulated_survey(terrain: TerrainMap, survey: dict[str, Any], *, seed: int = 0) -> tuple[Any, np.ndarray]:
    """Fly a checked survey (:func:`survey_request`) on the simulated scout over ``terrain`` as its world
    (the map's ground surface), at once; the command's result and the LiDAR's cloud. Blocking."""
    from fleet.sim.physics import SCOUT_PARKED_M, StartPose
    from fleet.sim.team import SimTeam

    command = FlySurvey.from_dict(survey["command"])
    x, y = survey["home"]
    team = SimTeam(seed=seed, start=StartPose(x + SCOUT_PARKED_M, y, terrain.ground_height_m(x, y, 0.0)),
                   terrain=terrain)  # fmt: skip
    result = team.execute(command)
    scan = result.data.get("scan") or []
    cloud = simulated_scan(terrain, None, scan, seed=seed) if scan else np.zeros((0, 3))
    return result, cloud
