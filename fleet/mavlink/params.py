"""The MAVLink parameter protocol as PX4 speaks it: a documented parameter set, its encoding, a store.

PX4 sends every parameter value in the ``float`` field of PARAM_VALUE / PARAM_SET and, for integer
parameters, puts the int32's four bytes there unchanged (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``,
which its AUTOPILOT_VERSION announces): an INT32 of 1 travels as the float whose bits are ``0x00000001``,
not as ``1.0``. :func:`encode` and :func:`decode` do that; QGroundControl, MAVSDK and MAVProxy decode it so
once the capability bit is set.

:data:`PX4_PARAMETERS` are the parameters the simulated vehicles hold, with PX4's names, types, units and
meaning; the simulated autopilot reads the ones marked *read by the simulation* (a ``param set`` changes what
the vehicle does, as on PX4). Their defaults are the simulated HARP modules' values, not PX4's airframe
defaults, where the two differ (a cruise speed of 2 m/s, not 5).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass

from fleet.mavlink.protocol import MAV

FLOAT = MAV.MAV_PARAM_TYPE_REAL32
INT32 = MAV.MAV_PARAM_TYPE_INT32
NAME_BYTES = 16
"""A parameter id is at most 16 ASCII characters (null-terminated only when shorter)."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: PX4's name, type (REAL32 or INT32), default, allowed range, unit and meaning."""

    name: str
    type: int
    default: float
    minimum: float
    maximum: float
    unit: str
    description: str
    read_by_sim: bool = False

    def valid(self, value: float) -> bool:
        if not math.isfinite(value) or not self.minimum <= value <= self.maximum:
            return False
        return self.type != INT32 or float(value).is_integer()


PX4_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("MIS_TAKEOFF_ALT", FLOAT, 2.5, 0.0, 80.0, "m", "Takeoff altitude above the vehicle: the height of "
              "a takeoff without an altitude, and the least a takeoff climbs", read_by_sim=True),
    ParamSpec("MPC_XY_CRUISE", FLOAT, 2.0, 0.5, 20.0, "m/s", "Horizontal speed of missions, go-to and return",
              read_by_sim=True),
    ParamSpec("MPC_TKO_SPEED", FLOAT, 0.5, 0.1, 5.0, "m/s", "Climb speed of a takeoff (the modules' rated climb "
              "rate; the planner prices climbs at it)"),
    ParamSpec("MPC_LAND_SPEED", FLOAT, 0.5, 0.1, 5.0, "m/s", "Descent speed of the last metres of a landing"),
    ParamSpec("RTL_RETURN_ALT", FLOAT, 5.0, 0.0, 150.0, "m", "Height above home a return climbs to (at least) "
              "before it flies home", read_by_sim=True),
    ParamSpec("RTL_DESCEND_ALT", FLOAT, 2.0, 0.0, 150.0, "m", "Height above home a return descends to over home "
              "before it lands"),
    ParamSpec("NAV_RCL_ACT", INT32, 2, 0, 6, "", "Action on RC loss: 0 disabled, 1 hold, 2 return, 3 land, "
              "5 terminate, 6 lockdown (the modules fly without RC; kept for ground stations that check it)"),
    ParamSpec("NAV_DLL_ACT", INT32, 0, 0, 6, "", "Action on data-link loss: 0 disabled, 1 hold, 2 return, 3 land "
              "(0: the module holds where the link went, the team's own failsafe)"),
    ParamSpec("COM_OF_LOSS_T", FLOAT, 1.0, 0.0, 60.0, "s", "Offboard loss timeout: with no setpoint for this long "
              "the module leaves offboard control; entering offboard needs a setpoint younger than this",
              read_by_sim=True),
    ParamSpec("COM_OBL_RC_ACT", INT32, 5, 0, 7, "", "Action on offboard loss: 5 hold (the simulation holds "
              "position; other values are accepted and held to)"),
    ParamSpec("COM_DISARM_LAND", FLOAT, 1.0, -1.0, 20.0, "s", "Disarm this long after landing (-1: never)",
              read_by_sim=True),
    ParamSpec("COM_ARM_WO_GPS", INT32, 0, 0, 2, "", "Arming without GPS: 0 refused (the modules fly on RTK)"),
    ParamSpec("PD_GRIPPER_EN", INT32, 1, 0, 1, "", "The gripper function, which drives the docking lock "
              "(MAV_CMD_DO_GRIPPER); off on a stock PX4, on here"),
    ParamSpec("BAT1_N_CELLS", INT32, 6, 1, 14, "", "Cells in series of the module's pack (its voltage reports)"),
    ParamSpec("MAV_SYS_ID", INT32, 1, 1, 250, "", "This vehicle's MAVLink system id (set per module)"),
    ParamSpec("HARP_MODULE", INT32, 0, 0, 5, "", "The HARP module this vehicle is: its index in scout, rover1-4, "
              "payload (set per module)"),
)  # fmt: skip
"""Every parameter a simulated vehicle holds, in the order of PARAM_REQUEST_LIST."""


def encode(value: float, param_type: int) -> float:
    """The PARAM_VALUE / PARAM_SET float of ``value``: INT32 values bytewise (PX4), REAL32 as they are."""
    if param_type == INT32:
        (carried,) = struct.unpack("<f", struct.pack("<i", int(value)))
        return float(carried)
    return float(value)


def decode(carried: float, param_type: int) -> float:
    """The value a PARAM_VALUE / PARAM_SET float carries (inverse of :func:`encode`)."""
    if param_type == INT32:
        (value,) = struct.unpack("<i", struct.pack("<f", carried))
        return float(value)
    return float(carried)


def param_name(raw: str | bytes) -> str:
    """A parameter id from a message field (pymavlink gives ``str`` or ``bytes``, maybe null-padded)."""
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\x00", 1)[0]


class ParamStore:
    """One vehicle's parameters: :data:`PX4_PARAMETERS` at their defaults, with ``overrides`` (by name)."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self.specs = {spec.name: spec for spec in PX4_PARAMETERS}
        self.names = [spec.name for spec in PX4_PARAMETERS]
        self._values = {spec.name: float(spec.default) for spec in PX4_PARAMETERS}
        for name, value in (overrides or {}).items():
            if not self.set(name, value):
                raise ValueError(f"parameter {name}={value} is unknown or out of its range")

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[tuple[int, ParamSpec, float]]:
        for index, name in enumerate(self.names):
            yield index, self.specs[name], self._values[name]

    def get(self, name: str) -> float:
        return self._values[name]

    def set(self, name: str, value: float) -> bool:
        """Set ``name`` to ``value``; False (and nothing changes) when unknown, of the wrong kind or out of range."""
        spec = self.specs.get(name)
        if spec is None or not spec.valid(value):
            return False
        self._values[name] = float(value)
        return True

    def index(self, name: str) -> int | None:
        return self.names.index(name) if name in self.specs else None
