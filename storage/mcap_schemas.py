"""JSON schemas of the MCAP export's messages: Foxglove's well-known ones and HARP's own.

The Foxglove schemas follow https://github.com/foxglove/foxglove-sdk ``schemas/jsonschema`` (their required
fields; optional newer ones such as ``message_id`` are left out), so Foxglove's 3-D and Map panels
recognize the messages by schema name. Times inside Foxglove messages are ``{"sec", "nsec"}`` objects.
"""

from __future__ import annotations

from typing import Any

NUMBER: dict[str, Any] = {"type": "number"}
NULLABLE_NUMBER: dict[str, Any] = {"type": ["number", "null"]}
STRING: dict[str, Any] = {"type": "string"}
NULLABLE_STRING: dict[str, Any] = {"type": ["string", "null"]}
INTEGER: dict[str, Any] = {"type": "integer"}
BOOLEAN: dict[str, Any] = {"type": "boolean"}
OBJECT: dict[str, Any] = {"type": "object"}

TIME: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}


def _object(title: str, description: str, properties: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
    }


def _vector(n: int, description: str) -> dict[str, Any]:
    return {"type": "array", "items": NUMBER, "minItems": n, "maxItems": n, "description": description}


VECTOR3 = _object("foxglove.Vector3", "Point denoting position in 3D space", dict.fromkeys("xyz", NUMBER), list("xyz"))
QUATERNION = _object(
    "foxglove.Quaternion", "Quaternion denoting orientation in 3D space", dict.fromkeys("xyzw", NUMBER), list("xyzw")
)
POSE = _object(
    "foxglove.Pose",
    "Pose in 3D space",
    {"position": VECTOR3, "orientation": QUATERNION},
    ["position", "orientation"],
)

POSE_IN_FRAME = _object(
    "foxglove.PoseInFrame",
    "A timestamped pose for an object or reference frame in 3D space",
    {"timestamp": TIME, "frame_id": STRING, "pose": POSE},
    ["timestamp", "frame_id", "pose"],
)

POSES_IN_FRAME = _object(
    "foxglove.PosesInFrame",
    "An array of timestamped poses for an object or reference frame in 3D space",
    {"timestamp": TIME, "frame_id": STRING, "poses": {"type": "array", "items": POSE}},
    ["timestamp", "frame_id", "poses"],
)

LOCATION_FIX = _object(
    "foxglove.LocationFix",
    "A navigation satellite fix for any Global Navigation Satellite System",
    {
        "timestamp": TIME,
        "frame_id": STRING,
        "latitude": {"type": "number", "description": "Latitude in degrees"},
        "longitude": {"type": "number", "description": "Longitude in degrees"},
        "altitude": {"type": "number", "description": "Altitude in meters"},
        "position_covariance": _vector(9, "Position covariance (m^2), East-North-Up, row-major"),
        "position_covariance_type": {
            "title": "foxglove.PositionCovarianceType",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "APPROXIMATED", "const": 1},
                {"title": "DIAGONAL_KNOWN", "const": 2},
                {"title": "KNOWN", "const": 3},
            ],
        },
    },
    ["timestamp", "frame_id", "latitude", "longitude", "altitude", "position_covariance", "position_covariance_type"],
)

TELEMETRY = _object(
    "harp.ModuleTelemetry",
    "One module's state (the fleet's telemetry frame); t_s in mission seconds, positions in map metres",
    {
        "module": STRING,
        "t_s": NUMBER,
        "position_m": _vector(3, "x, y, z in the map frame (m)"),
        "geo": {"type": ["array", "null"], "items": NUMBER, "description": "lat_deg, lon_deg, alt_m"},
        "yaw_deg": {"type": "number", "description": "Degrees counter-clockwise from +x"},
        "velocity_mps": _vector(3, "vx, vy, vz (m/s)"),
        "mode": STRING,
        "locks": {"type": ["array", "null"], "items": BOOLEAN},
        "battery_soc": {"type": "number", "description": "State of charge in [0, 1]"},
        "energy_used_wh": {"type": "number", "description": "Energy drawn since the fleet started (Wh)"},
        "link": {"enum": ["ok", "lost"]},
    },
    ["module", "t_s", "position_m", "yaw_deg", "mode", "battery_soc", "energy_used_wh", "link"],
)

EVENT = _object(
    "harp.Event",
    "Something that happened during the mission (segment, docking, fault, operator action)",
    {"t_s": NUMBER, "wall_at": STRING, "kind": STRING, "module": NULLABLE_STRING, "data": OBJECT},
    ["t_s", "kind", "data"],
)

INTERVENTION = _object(
    "harp.Intervention",
    "A span of human control of the team (module null) or of one module; ended_t_s null while open",
    {
        "started_t_s": NUMBER,
        "ended_t_s": NULLABLE_NUMBER,
        "module": NULLABLE_STRING,
        "reason": STRING,
        "operator": STRING,
        "requested_by_system": BOOLEAN,
    },
    ["started_t_s", "reason", "operator"],
)

ALERT = _object(
    "harp.Alert",
    "One root cause of the mission's trouble, at its raising, with what followed (consequences) and who "
    "acknowledged it",
    {
        "raised_t_s": NUMBER,
        "key": STRING,
        "level": STRING,
        "module": NULLABLE_STRING,
        "text": STRING,
        "consequences": {"type": "array"},
        "cleared_t_s": NULLABLE_NUMBER,
        "acked_by": NULLABLE_STRING,
        "acked_at": NULLABLE_STRING,
    },
    ["raised_t_s", "key", "level", "text"],
)

DOCKING_ATTEMPT = _object(
    "harp.DockingAttempt",
    "One vertical docking attempt: touchdown error to the rover formation's centre and the locks",
    {
        "t_s": NUMBER,
        "segment_index": INTEGER,
        "attempt": INTEGER,
        "touchdown_error_m": NUMBER,
        "locks_engaged": {"type": "array"},
        "success": BOOLEAN,
    },
    ["t_s", "touchdown_error_m", "success"],
)

SEGMENT = _object(
    "harp.SegmentExecution",
    "One fleet command of the mission and how it ended (energies in Wh per module)",
    {
        "index": INTEGER,
        "attempt": INTEGER,
        "kind": STRING,
        "mode": NULLABLE_STRING,
        "state": STRING,
        "started_t_s": NUMBER,
        "ended_t_s": NULLABLE_NUMBER,
        "length_m": NUMBER,
        "planned_energy_wh": NUMBER,
        "energy_wh": OBJECT,
        "failure": {"type": ["object", "null"]},
    },
    ["index", "kind", "state", "started_t_s"],
)

SCHEMAS: dict[str, dict[str, Any]] = {
    schema["title"]: schema
    for schema in (
        POSE_IN_FRAME,
        POSES_IN_FRAME,
        LOCATION_FIX,
        TELEMETRY,
        EVENT,
        INTERVENTION,
        ALERT,
        DOCKING_ATTEMPT,
        SEGMENT,
    )
}
"""Every schema by its name (its ``title``), as registered in the MCAP file."""
