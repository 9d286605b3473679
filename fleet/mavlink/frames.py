"""Every frame conversion between the map and MAVLink, in one place.

- The **map frame** is East-North-Up (ENU) around the map's geo origin (:mod:`planner.geo`), metres; yaw is
  counter-clockwise from ``+x`` (east). MAVLink's local frames are North-East-Down (NED) and its yaw is
  clockwise from north.
- **Global positions** in MAVLink messages (GLOBAL_POSITION_INT, SET_POSITION_TARGET_GLOBAL_INT, mission
  items) are WGS84 latitude/longitude with altitudes above mean sea level (AMSL). The map's geo origin
  altitude is ellipsoidal; ``geoid_height_m`` (N, the geoid's height above the ellipsoid at the site, e.g.
  -33 m in North Carolina) links them: ``h_ellipsoid = H_amsl + N``. The default 0 treats the two as equal,
  which is exact when the geo origin's altitude was itself taken from the vehicles' AMSL readings.
- Each PX4 vehicle's **local frame** (LOCAL_POSITION_NED, SET_POSITION_TARGET_LOCAL_NED) is NED around its own
  EKF origin (GPS_GLOBAL_ORIGIN). Its axes are taken parallel to the map's: within a few kilometres the
  tangent planes differ by less than 1e-5 rad.
- A vehicle's **body frame** is Forward-Right-Down (FRD); the payload frame of :mod:`fleet.geometry` is
  Forward-Left-Up (FLU).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.geo import GeoOrigin, geodetic_to_local, local_to_geodetic

Vec3 = tuple[float, float, float]

DEG_E7 = 1e7
"""MAVLink ``int32`` latitudes and longitudes are degrees times 1e7."""


def ned_to_enu(v: Vec3) -> Vec3:
    """A NED vector ``(north, east, down)`` as ENU ``(east, north, up)`` (same units)."""
    return (float(v[1]), float(v[0]), -float(v[2]))


def enu_to_ned(v: Vec3) -> Vec3:
    """An ENU vector ``(east, north, up)`` as NED ``(north, east, down)`` (same units)."""
    return (float(v[1]), float(v[0]), -float(v[2]))


def wrap_pi(angle_rad: float) -> float:
    """``angle_rad`` wrapped to ``[-pi, pi)``."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """Heading clockwise from north (NED yaw, rad) to counter-clockwise from east (map yaw, rad)."""
    return wrap_pi(math.pi / 2.0 - yaw_ned_rad)


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """Map yaw (counter-clockwise from east, rad) to NED yaw (clockwise from north, rad)."""
    return wrap_pi(math.pi / 2.0 - yaw_enu_rad)


def yaw_rate_enu_to_ned(rate_enu_rps: float) -> float:
    """A yaw rate about ``+z`` up (rad/s) as one about ``+z`` down: the sign flips."""
    return -float(rate_enu_rps)


@dataclass(frozen=True)
class MapFrame:
    """The map frame tied to WGS84 with MAVLink's AMSL altitudes (see the module docstring)."""

    origin: GeoOrigin
    geoid_height_m: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.geoid_height_m) or abs(self.geoid_height_m) > 150.0:
            raise ValueError(f"geoid_height_m must be a finite height within +-150 m, got {self.geoid_height_m}")

    def to_global(self, xyz: Vec3) -> Vec3:
        """Map ``(x, y, z)`` (m) to ``(lat_deg, lon_deg, alt_amsl_m)``."""
        lat, lon, h = local_to_geodetic(xyz[0], xyz[1], xyz[2], self.origin)
        return (float(lat), float(lon), float(h) - self.geoid_height_m)

    def from_global(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> Vec3:
        """``(lat_deg, lon_deg, alt_amsl_m)`` to map ``(x, y, z)`` (m)."""
        e, n, u = geodetic_to_local(lat_deg, lon_deg, alt_amsl_m + self.geoid_height_m, self.origin)
        return (float(e), float(n), float(u))

    def to_global_int(self, xyz: Vec3) -> tuple[int, int, float]:
        """Map ``(x, y, z)`` to MAVLink's ``(lat_int, lon_int, alt_amsl_m)`` (degE7, degE7, m)."""
        lat, lon, alt = self.to_global(xyz)
        return (round(lat * DEG_E7), round(lon * DEG_E7), alt)

    def from_global_int(self, lat_int: int, lon_int: int, alt_amsl_m: float) -> Vec3:
        return self.from_global(lat_int / DEG_E7, lon_int / DEG_E7, alt_amsl_m)


@dataclass(frozen=True)
class LocalFrame:
    """A vehicle's local NED frame: its EKF origin sits at ``origin_m`` in the map frame."""

    origin_m: Vec3

    def to_map(self, ned: Vec3) -> Vec3:
        """A local NED position (m) as a map position (m)."""
        e, n, u = ned_to_enu(ned)
        return (self.origin_m[0] + e, self.origin_m[1] + n, self.origin_m[2] + u)

    def from_map(self, xyz: Vec3) -> Vec3:
        """A map position (m) as a local NED position (m)."""
        return enu_to_ned((xyz[0] - self.origin_m[0], xyz[1] - self.origin_m[1], xyz[2] - self.origin_m[2]))


# --- PX4 flight modes (custom_mode of HEARTBEAT; MAV_CMD_DO_SET_MODE param2/param3) -------------------------
PX4_MAIN_MODES = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_AUTO_SUB_MODES = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}
PX4_POSCTL_SUB_MODES = {"ORBIT": 1}
"""PX4 reports an orbit (DO_ORBIT) as a sub-mode of POSCTL."""
_SUB_MODES = {"AUTO": PX4_AUTO_SUB_MODES, "POSCTL": PX4_POSCTL_SUB_MODES}
PX4_MODES: tuple[str, ...] = (
    "POSCTL",
    "POSCTL.ORBIT",
    "OFFBOARD",
    "AUTO.TAKEOFF",
    "AUTO.LOITER",
    "AUTO.MISSION",
    "AUTO.RTL",
    "AUTO.LAND",
    "MANUAL",
    "ALTCTL",
    "STABILIZED",
)


def px4_mode_numbers(name: str) -> tuple[int, int]:
    """``(main_mode, sub_mode)`` of a PX4 mode name such as ``OFFBOARD`` or ``AUTO.MISSION``."""
    main, _, sub = name.partition(".")
    if main not in PX4_MAIN_MODES or (sub and sub not in _SUB_MODES.get(main, {})):
        raise ValueError(f"unknown PX4 mode {name!r}; choose one of {', '.join(PX4_MODES)}")
    return PX4_MAIN_MODES[main], _SUB_MODES[main][sub] if sub else 0


def px4_custom_mode(name: str) -> int:
    """HEARTBEAT ``custom_mode`` of a PX4 mode: ``main << 16 | sub << 24``."""
    main, sub = px4_mode_numbers(name)
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    """The PX4 mode name of a HEARTBEAT ``custom_mode`` (``UNKNOWN(n)`` when not a PX4 mode)."""
    main = (int(custom_mode) >> 16) & 0xFF
    sub = (int(custom_mode) >> 24) & 0xFF
    mains = {v: k for k, v in PX4_MAIN_MODES.items()}
    if main not in mains:
        return f"UNKNOWN({custom_mode})"
    subs = {v: k for k, v in _SUB_MODES.get(mains[main], {}).items()}
    if mains[main] == "AUTO" or sub in subs:
        return f"{mains[main]}.{subs.get(sub, str(sub))}"
    return mains[main]
