"""MAVLink vocabulary shared by the adapter and the simulated vehicles: mission items, setpoints, constants.

Message ids, commands and enums are pymavlink's (``common`` dialect, MAVLink 2). Setpoint type masks follow
``POSITION_TARGET_TYPEMASK``: a set bit means *ignore this field*.
"""

from __future__ import annotations

import math
import struct
from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Literal

from pymavlink.dialects.v20 import common as mavlink

from fleet.geometry import MODULES, ROVERS
from fleet.mavlink.frames import DEG_E7

MAV = mavlink
"""The pymavlink ``common`` dialect (constants ``MAV.MAV_CMD_NAV_WAYPOINT``... and message classes)."""

GLOBAL_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)
RELATIVE_ALT_FRAMES = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)

IGNORE_POSITION = 0b000_0000_0111
IGNORE_VELOCITY = 0b000_0011_1000
IGNORE_ACCEL = 0b001_1100_0000
FORCE_SETPOINT = 0b010_0000_0000
IGNORE_YAW = 0b100_0000_0000
IGNORE_YAW_RATE = 0b1000_0000_0000

POSITION_VELOCITY_YAW = IGNORE_ACCEL | IGNORE_YAW_RATE
"""Type mask of a flight setpoint: position, velocity feed-forward and yaw."""
VELOCITY_YAW_RATE = IGNORE_POSITION | IGNORE_ACCEL | IGNORE_YAW
"""Type mask of a ground-drive setpoint: body velocity and yaw rate."""

FORCE_DISARM = 21196.0
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that disarms in flight (PX4's magic number)."""
DEFAULT_BASE_PORT = 14540
"""PX4 SITL's first offboard port: vehicle ``k`` sends to ``14540 + k``."""


def system_id(module: str) -> int:
    """MAVLink system id of a module: its index in :data:`fleet.geometry.MODULES` plus one (scout 1 ... payload 6)."""
    return MODULES.index(module) + 1


def default_connections(host: str = "127.0.0.1", base_port: int = DEFAULT_BASE_PORT) -> dict[str, str]:
    """Where each simulated vehicle sends: ``udpout:HOST:(base_port + k)``."""
    return {name: f"udpout:{host}:{base_port + k}" for k, name in enumerate(MODULES)}


def adapter_connections(host: str = "127.0.0.1", base_port: int = DEFAULT_BASE_PORT) -> dict[str, str]:
    """The matching connection strings for the fleet adapter: ``udpin:HOST:(base_port + k)``."""
    return {name: f"udpin:{host}:{base_port + k}" for k, name in enumerate(MODULES)}


class ProtocolVersionMessage(mavlink.MAVLink_message):  # type: ignore[misc]  # pymavlink is untyped
    """PROTOCOL_VERSION (id 300), which pymavlink's ``common`` dialect leaves out: the MAVLink versions a
    system speaks (100 v1 ... 200 v2) and the hashes of its definitions (zero: not pinned)."""

    id = 300
    msgname = "PROTOCOL_VERSION"
    fieldnames: ClassVar[list[str]] = [
        "version",
        "min_version",
        "max_version",
        "spec_version_hash",
        "library_version_hash",
    ]
    ordered_fieldnames = fieldnames
    crc_extra = 217
    unpacker = struct.Struct("<HHH8s8s")

    def __init__(self, version: int = 200, min_version: int = 100, max_version: int = 200) -> None:
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = self.library_version_hash = bytes(8)

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(
            self.version, self.min_version, self.max_version, self.spec_version_hash, self.library_version_hash
        )
        return bytes(self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))


@dataclass(frozen=True)
class MissionItem:
    """One item of a MAVLink mission (MISSION_ITEM_INT), as stored on the vehicle.

    ``x``/``y`` are latitude/longitude in degrees for global frames (sent as degE7 integers) and local
    coordinates otherwise; ``z`` is the altitude (m) in the item's ``frame``.
    """

    command: int
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = math.nan
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    @property
    def is_global(self) -> bool:
        return self.frame in GLOBAL_FRAMES

    def to_message(self, target_system: int, target_component: int, seq: int, *, current: bool = False) -> Any:
        """This item as a MISSION_ITEM_INT message with sequence number ``seq``."""
        scale = DEG_E7 if self.is_global else 1e4  # local frames carry metres * 1e4 in MISSION_ITEM_INT
        return mavlink.MAVLink_mission_item_int_message(
            target_system,
            target_component,
            seq,
            self.frame,
            self.command,
            int(current),
            int(self.autocontinue),
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            round(self.x * scale),
            round(self.y * scale),
            self.z,
            self.mission_type,
        )

    @classmethod
    def from_message(cls, msg: Any) -> MissionItem:
        """The item a MISSION_ITEM_INT message carries."""
        frame = int(msg.frame)
        scale = DEG_E7 if frame in GLOBAL_FRAMES else 1e4
        return cls(
            command=int(msg.command),
            frame=frame,
            param1=float(msg.param1),
            param2=float(msg.param2),
            param3=float(msg.param3),
            param4=float(msg.param4),
            x=msg.x / scale,
            y=msg.y / scale,
            z=float(msg.z),
            autocontinue=bool(msg.autocontinue),
            mission_type=int(getattr(msg, "mission_type", 0)),
        )

    def same_as(self, other: MissionItem, *, tolerance_deg: float = 1.5e-7) -> bool:
        """Equal up to the degE7 rounding of positions (and NaN equal to NaN)."""

        def same(a: float, b: float, tol: float) -> bool:
            return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol

        return (
            self.command == other.command
            and self.frame == other.frame
            and self.autocontinue == other.autocontinue
            and self.mission_type == other.mission_type
            and all(same(getattr(self, f), getattr(other, f), 1e-5) for f in ("param1", "param2", "param3", "param4"))
            and same(self.x, other.x, tolerance_deg)
            and same(self.y, other.y, tolerance_deg)
            and same(self.z, other.z, 1e-3)
        )

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in data.items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MissionItem:
        known = set(cls.__dataclass_fields__)
        values: dict[str, Any] = {k: (math.nan if v is None else v) for k, v in data.items() if k in known}
        return cls(**values)


def command_name(command: int) -> str:
    """``MAV_CMD_NAV_WAYPOINT`` for 16, and so on (``MAV_CMD_<n>`` when unknown)."""
    entry = mavlink.enums["MAV_CMD"].get(int(command))
    return entry.name if entry is not None else f"MAV_CMD_{command}"


def result_name(result: int) -> str:
    """``MAV_RESULT_ACCEPTED`` for 0, and so on."""
    entry = mavlink.enums["MAV_RESULT"].get(int(result))
    return entry.name if entry is not None else f"MAV_RESULT_{result}"


LockCommand = Literal["gripper", "servo", "relay"]
LockHost = Literal["rover", "payload"]


@dataclass(frozen=True)
class LockWiring:
    """How the four electromagnetic locks are commanded (one lock per rover, on that rover's payload arm).

    - ``command``: ``gripper`` (MAV_CMD_DO_GRIPPER: param1 instance, param2 0 release / 1 grab), ``servo``
      (MAV_CMD_DO_SET_SERVO: param1 output, param2 PWM) or ``relay`` (MAV_CMD_DO_SET_RELAY: param1 relay,
      param2 0 off / 1 on). The locks are power-to-lock: engaging powers them.
    - ``host``: which flight controller drives each lock, every ``rover`` its own (default) or the
      ``payload`` all four.
    - ``channels``: the gripper instance, servo output or relay number of rover 1..4's lock on its host.

    A gripper that reports its state acknowledges a grab with MAV_RESULT_ACCEPTED only when the lock has
    closed (MAV_RESULT_FAILED otherwise); a bare servo or relay cannot tell, and then only the touchdown
    error judges a docking attempt.
    """

    command: LockCommand = "gripper"
    host: LockHost = "rover"
    channels: tuple[int, int, int, int] = (1, 1, 1, 1)
    engage_pwm: int = 1900
    release_pwm: int = 1100

    def __post_init__(self) -> None:
        if self.command not in ("gripper", "servo", "relay"):
            raise ValueError(f"lock command must be gripper, servo or relay, got {self.command!r}")
        if self.host not in ("rover", "payload"):
            raise ValueError(f"lock host must be rover or payload, got {self.host!r}")
        if len(self.channels) != 4 or any(int(c) < 0 for c in self.channels):
            raise ValueError(f"lock channels must be four non-negative numbers, got {self.channels!r}")
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))

    def px4_parameters(self) -> dict[str, float]:
        """The PX4 parameters the lock hosts need for this wiring: the gripper function is off on a stock PX4
        (``PD_GRIPPER_EN`` 0); PX4's servo and relay commands have none (stock builds answer UNSUPPORTED)."""
        return {"PD_GRIPPER_EN": 1.0} if self.command == "gripper" else {}

    @classmethod
    def from_value(cls, value: LockWiring | dict[str, Any] | None) -> LockWiring:
        """A wiring from configuration (a dict such as ``{"command": "relay", "channels": [0, 0, 0, 0]}``)."""
        if value is None:
            return cls()
        if isinstance(value, LockWiring):
            return value
        unknown = sorted(set(value) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"unknown lock option(s): {', '.join(unknown)}")
        data = dict(value)
        if "channels" in data:
            data["channels"] = tuple(data["channels"])
        return cls(**data)

    def host_of(self, rover: str) -> str:
        """The module whose flight controller drives ``rover``'s lock."""
        return rover if self.host == "rover" else "payload"

    def command_for(self, rover_index: int, engage: bool) -> tuple[int, tuple[float, ...]]:
        """``(MAV_CMD, params 1..7)`` that engages or releases the lock of rover ``rover_index`` (0-based)."""
        channel = float(self.channels[rover_index])
        if self.command == "gripper":
            return mavlink.MAV_CMD_DO_GRIPPER, (channel, 1.0 if engage else 0.0, 0, 0, 0, 0, 0)
        if self.command == "servo":
            pwm = float(self.engage_pwm if engage else self.release_pwm)
            return mavlink.MAV_CMD_DO_SET_SERVO, (channel, pwm, 0, 0, 0, 0, 0)
        return mavlink.MAV_CMD_DO_SET_RELAY, (channel, 1.0 if engage else 0.0, 0, 0, 0, 0, 0)

    def decode(self, host: str, command: int, params: tuple[float, ...]) -> tuple[int, bool] | None:
        """``(rover_index, engage)`` a lock command on ``host`` means, or ``None`` if it is no lock command."""
        wanted = {"gripper": mavlink.MAV_CMD_DO_GRIPPER, "servo": mavlink.MAV_CMD_DO_SET_SERVO}.get(
            self.command, mavlink.MAV_CMD_DO_SET_RELAY
        )
        if command != wanted:
            return None
        candidates = [k for k, rover in enumerate(ROVERS) if self.host_of(rover) == host]
        channel = round(params[0])
        matches = [k for k in candidates if self.channels[k] == channel]
        if not matches:
            return None
        threshold = 0.5 * (self.engage_pwm + self.release_pwm) if self.command == "servo" else 0.5
        return matches[0], bool(params[1] >= threshold)
