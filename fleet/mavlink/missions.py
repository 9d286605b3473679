"""Missions in the MAVLink mission protocol's terms: each module's aerial legs of a route, and flying a mission.

- :func:`aerial_leg_missions`: for every air segment of a :class:`~planner.route.Route`, the mission each
  module would fly on its own (take off where the team undocks, the payload's path, or a rover's path held
  at its formation offset, land at its docking place), in global coordinates from the map's geo origin.
  These are what a field team loads into QGroundControl to check, or to fly a leg by hand.
- :class:`FlyMission`: the command that uploads a mission to one module (the scout's survey, say), flies it
  in AUTO.MISSION and reports progress from MISSION_CURRENT and MISSION_ITEM_REACHED.

Altitudes of mission items are relative to the module's home (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT), the
takeoff point, as QGroundControl plans them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from fleet.commands import Command
from fleet.docking import docking_positions
from fleet.geometry import MODULES, ROVERS, TEAM, AssemblyGeometry, rotation
from fleet.mavlink.frames import MapFrame
from fleet.mavlink.protocol import MAV, MissionItem
from planner.fence import Fence
from planner.manoeuvres import FlightParams
from planner.route import Route

FloatArray = NDArray[np.float64]
RELATIVE = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


@dataclass(frozen=True)
class AerialLeg:
    """One module's part of one air segment: its path (``(K, 3)`` map m) between takeoff and landing."""

    module: str
    segment_index: int
    path_m: FloatArray
    takeoff_m: FloatArray
    landing_m: FloatArray
    heading_deg: float


def aerial_legs(
    route: Route, *, geometry: AssemblyGeometry | None = None, spread: float | None = None
) -> list[AerialLeg]:
    """Every team module's legs for the route's air segments, in segment order then :data:`TEAM` order.

    The payload flies the segment's points; rover ``i`` flies them shifted by its flight-formation offset
    ``spread * R(psi) rho_i`` (``psi`` the leg's docking heading) and lands on its docking place.
    """
    geom = geometry or AssemblyGeometry()
    spread = FlightParams().formation_spread if spread is None else spread
    legs: list[AerialLeg] = []
    undocks = [t for t in route.transitions if t.kind == "undock"]
    docks = [t for t in route.transitions if t.kind == "dock"]
    air_index = 0
    for k, seg in enumerate(route.segments):
        if seg.mode != "air":
            continue
        up = undocks[air_index] if air_index < len(undocks) else None
        down = docks[air_index] if air_index < len(docks) else None
        air_index += 1
        psi = math.radians(down.heading_deg if down is not None else (up.heading_deg if up else 0.0))
        points = np.asarray(seg.points, dtype=np.float64)
        start = np.array([up.x, up.y]) if up is not None else points[0, :2]
        end = np.array([down.x, down.y]) if down is not None else points[-1, :2]
        ground_start, ground_end = _ground_below(route, k)
        offsets = spread * (geom.attachment_m @ rotation(psi).T)
        docked = docking_positions(end, psi, geom)
        assembled = docking_positions(start, psi, geom)
        for name in TEAM:
            if name == "payload":
                shift, land_xy, lift_xy = np.zeros(2), end, start
            else:
                i = ROVERS.index(name)
                shift, land_xy, lift_xy = offsets[i], docked[i], assembled[i]
            path = points.copy()
            path[:, :2] += shift
            legs.append(
                AerialLeg(
                    module=name,
                    segment_index=k,
                    path_m=path,
                    takeoff_m=np.array([lift_xy[0], lift_xy[1], ground_start]),
                    landing_m=np.array([land_xy[0], land_xy[1], ground_end]),
                    heading_deg=math.degrees(psi),
                )
            )
    return legs


def _ground_below(route: Route, k: int) -> tuple[float, float]:
    """Ground heights (m) at the start and end of air segment ``k``: the neighbouring ground segments' ends."""
    before = route.segments[k - 1] if k > 0 else None
    after = route.segments[k + 1] if k + 1 < len(route.segments) else None
    first = route.segments[k].points
    start = float(before.points[-1][2]) if before is not None else float(first[0][2])
    end = float(after.points[0][2]) if after is not None else float(first[-1][2])
    return start, end


def simplify_path(path: FloatArray, tolerance_m: float = 0.05) -> FloatArray:
    """``path`` (``(K, 3)`` m) without the points that lie within ``tolerance_m`` of the straight line between
    their neighbours (Ramer-Douglas-Peucker): a planner's cell-by-cell route becomes a few waypoints."""
    p = np.asarray(path, dtype=np.float64)
    if p.shape[0] <= 2:
        return p.copy()
    a, b = p[0], p[-1]
    d = b - a
    span = float(np.linalg.norm(d))
    rel = p[1:-1] - a
    dist = np.linalg.norm(rel if span < 1e-9 else np.cross(rel, d / span), axis=1)
    k = int(np.argmax(dist)) + 1
    if dist[k - 1] <= tolerance_m:
        return np.vstack([a, b])
    return np.vstack([simplify_path(p[: k + 1], tolerance_m)[:-1], simplify_path(p[k:], tolerance_m)])


def leg_mission(
    leg: AerialLeg, frame: MapFrame, *, speed_mps: float | None = None, tolerance_m: float = 0.05
) -> list[MissionItem]:
    """The mission items that fly ``leg``: takeoff, (speed), waypoints, land; altitudes above the takeoff point.
    Waypoints are the leg's path simplified to ``tolerance_m`` (:func:`simplify_path`)."""
    home_z = float(leg.takeoff_m[2])
    items: list[MissionItem] = []
    first = leg.path_m[0]
    lat, lon, _ = frame.to_global((float(leg.takeoff_m[0]), float(leg.takeoff_m[1]), home_z))
    items.append(MissionItem(MAV.MAV_CMD_NAV_TAKEOFF, RELATIVE, x=lat, y=lon, z=float(first[2]) - home_z))
    if speed_mps is not None:
        items.append(_speed_item(speed_mps))
    for p in simplify_path(leg.path_m, tolerance_m):
        lat, lon, _ = frame.to_global((float(p[0]), float(p[1]), float(p[2])))
        items.append(MissionItem(MAV.MAV_CMD_NAV_WAYPOINT, RELATIVE, param2=0.3, x=lat, y=lon, z=float(p[2]) - home_z))
    lat, lon, _ = frame.to_global((float(leg.landing_m[0]), float(leg.landing_m[1]), float(leg.landing_m[2])))
    items.append(MissionItem(MAV.MAV_CMD_NAV_LAND, RELATIVE, x=lat, y=lon, z=float(leg.landing_m[2]) - home_z))
    return items


def aerial_leg_missions(
    route: Route, frame: MapFrame, *, speed_mps: float | None = None
) -> dict[str, list[list[MissionItem]]]:
    """Per team module, the missions of its aerial legs (one list of items per air segment)."""
    out: dict[str, list[list[MissionItem]]] = {name: [] for name in TEAM}
    for leg in aerial_legs(route):
        out[leg.module].append(leg_mission(leg, frame, speed_mps=speed_mps))
    return out


def mission_length_m(items: list[MissionItem], frame: MapFrame) -> float:
    """Horizontal length (m) through the mission's positioned items (for time bounds)."""
    points = [frame.from_global(i.x, i.y, 0.0)[:2] for i in items if i.is_global and (i.x or i.y)]
    if len(points) < 2:
        return 0.0
    xy = np.asarray(points)
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())


@dataclass(frozen=True, eq=False, kw_only=True)
class FlyMission(Command):
    """Upload ``items`` to ``module`` and fly them (AUTO.MISSION); ends when the last item is reached and, for a
    mission ending in a landing, the module is on the ground. ``speed_mps`` sizes the time bound."""

    kind: ClassVar[str] = "fly_mission"
    module: str = "scout"
    items: tuple[MissionItem, ...] = ()
    speed_mps: float = 2.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.module not in MODULES:
            raise ValueError(f"fly_mission module must be one of {', '.join(MODULES)}, got {self.module!r}")
        if not self.items:
            raise ValueError("fly_mission needs at least one mission item")
        object.__setattr__(self, "items", tuple(self.items))
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0):
            raise ValueError(f"speed_mps must be positive, got {self.speed_mps}")

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "module": self.module, "items": len(self.items)}


def survey_mission(
    waypoints_m: FloatArray,
    altitude_m: float,
    frame: MapFrame,
    *,
    home_m: FloatArray,
    speed_mps: float | None = None,
) -> list[MissionItem]:
    """The scout's survey as mission items: take off at ``home_m`` to ``altitude_m`` above it, fly the pattern's
    ``waypoints_m`` (``(M, 2)`` map m) at that height, land back at home. Altitudes are relative to home, so
    the survey is level: on sloping ground pick the altitude for the highest part."""
    home = np.asarray(home_m, dtype=np.float64)
    lat, lon, _ = frame.to_global((float(home[0]), float(home[1]), float(home[2])))
    items = [MissionItem(MAV.MAV_CMD_NAV_TAKEOFF, RELATIVE, x=lat, y=lon, z=float(altitude_m))]
    if speed_mps is not None:
        items.append(_speed_item(speed_mps))
    for x, y in np.asarray(waypoints_m, dtype=np.float64).reshape(-1, 2):
        wlat, wlon, _ = frame.to_global((float(x), float(y), float(home[2])))
        items.append(MissionItem(MAV.MAV_CMD_NAV_WAYPOINT, RELATIVE, param2=0.5, x=wlat, y=wlon, z=float(altitude_m)))
    items.append(MissionItem(MAV.MAV_CMD_NAV_LAND, RELATIVE, x=lat, y=lon, z=0.0))
    return items


def _speed_item(speed_mps: float) -> MissionItem:
    """DO_CHANGE_SPEED: ground speed (param1 = 1) of ``speed_mps``, throttle unchanged (-1)."""
    return MissionItem(
        MAV.MAV_CMD_DO_CHANGE_SPEED, MAV.MAV_FRAME_MISSION, param1=1.0, param2=float(speed_mps), param3=-1.0, param4=0.0
    )


FENCE_VERTEX_TOLERANCE_DEG = 2e-7
"""How far a fence vertex read back may lie from the one sent (degE7 rounding, both ways)."""


def fence_items(fence: Fence, frame: MapFrame) -> list[MissionItem]:
    """The site's fence as PX4 keeps it (MAV_MISSION_TYPE_FENCE): the keep-in as an inclusion polygon, each
    keep-out without a ceiling as an exclusion polygon, vertex by vertex (param1: the polygon's vertex count).

    A keep-out with a ceiling is not sent: PX4's exclusion polygons have no top, so it would forbid the
    overflight the plan makes; the adapter watches it itself. Neither are ceilings: PX4's one vertical limit
    (GF_MAX_VER_DIST) is measured from home, not from the ground under the vehicle.
    """
    zones = [(MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, fence.keep_in)] if fence.keep_in else []
    zones += [(MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, z) for z in fence.keep_out if z.ceiling_m is None]
    items = []
    for command, zone in zones:
        assert zone is not None
        for x, y in zone.vertices:
            lat, lon, _ = frame.to_global((float(x), float(y), 0.0))
            items.append(
                MissionItem(
                    command, MAV.MAV_FRAME_GLOBAL, param1=float(len(zone.vertices)), x=lat, y=lon,
                    mission_type=MAV.MAV_MISSION_TYPE_FENCE,
                )
            )  # fmt: skip
    return items


def fence_matches(sent: list[MissionItem], stored: list[MissionItem]) -> bool:
    """The vehicle holds the fence that was sent: the same polygons, vertex for vertex."""
    return len(sent) == len(stored) and all(
        a.command == b.command
        and int(a.param1) == int(b.param1)
        and abs(a.x - b.x) <= FENCE_VERTEX_TOLERANCE_DEG
        and abs(a.y - b.y) <= FENCE_VERTEX_TOLERANCE_DEG
        for a, b in zip(sent, stored, strict=True)
    )
