"""What the team behaviours (:mod:`fleet.mavlink.behaviours`) may do with the team (:class:`TeamControl`, the one
interface between the behaviours and the adapter that runs them, :class:`fleet.mavlink.adapter.MavlinkFleetAdapter`)
and the figures they fly by (:class:`TeamControlParams`).

Positions are metres in the map frame (x east, y north, z up), yaw radians, times vehicle seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from fleet.docking import DockingCriteria
from fleet.geometry import AssemblyGeometry
from fleet.mavlink.client import ModuleClient, Target
from fleet.sim.params import FailsafeParams
from fleet.telemetry import EventKind
from planner.energy import EnergyParams
from planner.manoeuvres import FlightParams

FloatArray = NDArray[np.float64]
_FLIGHT = FlightParams()
_FAILSAFE = FailsafeParams()


@dataclass(frozen=True)
class TeamControlParams:
    """Gains-free figures of the team controllers (the modules' autopilots close the loops).

    Defaults are the simulated team's (:class:`planner.manoeuvres.FlightParams` and ``FailsafeParams``), so a
    plan flies the same on both backends.
    """

    formation_spread: float = _FLIGHT.formation_spread
    """Flight offsets are the docking geometry scaled by this (rovers 1.26 m from the payload)."""
    rover_hover_agl_m: float = _FLIGHT.rover_hover_agl_m
    payload_clearance_m: float = _FLIGHT.payload_clearance_m
    converge_position_m: float = _FLIGHT.converge_position_m
    """Horizontal convergence limit (m). The simulated team holds 0.15 m; real PX4 positions wander about
    0.4 m (loosen it, and ``converge_height_m``, for a real team)."""
    converge_height_m: float = 0.1
    """Height convergence limit (m) of the climbs, the rovers' hover and the payload's alignment."""
    start_tolerance_m: float = 1.0
    """A drive starts only with the team within this of its first point (m)."""
    converge_speed_mps: float = _FLIGHT.converge_speed_mps
    converge_yaw_deg: float = _FLIGHT.converge_yaw_deg
    settle_s: float = _FLIGHT.settle_s
    arrive_position_m: float = _FLIGHT.arrive_position_m
    path_accel_mps2: float = _FLIGHT.path_accel_mps2
    final_height_m: float = _FLIGHT.final_height_m
    final_descent_mps: float = _FLIGHT.final_descent_mps
    battery_reserve_soc: float = _FAILSAFE.battery_reserve_soc
    time_factor: float = _FAILSAFE.time_factor
    time_margin_s: float = _FAILSAFE.time_margin_s
    abort_bound_s: float = _FAILSAFE.abort_bound_s

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"TeamControlParams.{f.name} must be a non-negative number, got {value}")

    @classmethod
    def from_value(cls, value: TeamControlParams | dict[str, Any] | None) -> TeamControlParams:
        if value is None or isinstance(value, TeamControlParams):
            return value or cls()
        unknown = sorted(set(value) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"unknown team control parameter(s): {', '.join(unknown)}")
        return cls(**value)


class TeamControl(Protocol):
    """The team as the behaviours drive it."""

    control: TeamControlParams
    energy: EnergyParams
    geometry: AssemblyGeometry
    docking: DockingCriteria
    assembled: bool
    """The rovers are docked under the payload (a behaviour sets it when it docks or undocks)."""
    ground_ref_m: float
    """Ground height (m) where the team last stood: the fallback off the map."""

    @property
    def t_s(self) -> float:
        """The team's clock (s)."""
        ...

    def client(self, name: str) -> ModuleClient: ...
    def link_ok(self, name: str) -> bool: ...
    def estimate(self, name: str) -> tuple[FloatArray, FloatArray, float]:
        """A module's position, velocity (m/s) and yaw, extrapolated to now."""
        ...

    def rover_centre(self) -> FloatArray: ...
    def max_speed(self, modules: Sequence[str]) -> float: ...
    def ground_z(self, x: float, y: float) -> float: ...
    def safe_to_land(self, x: float, y: float) -> bool: ...
    def set_target(self, name: str, target: Target) -> None: ...
    def hold_target(self, name: str, position: FloatArray, yaw_rad: float) -> None: ...
    def clear_target(self, name: str) -> None: ...
    def set_phase(self, phase: str, fraction: float) -> None: ...
    def emit(self, kind: EventKind, module: str | None, data: dict[str, Any]) -> None: ...
    async def tick(self) -> float:
        """Wait for the next control tick; the vehicle time elapsed (s)."""
        ...

    async def wait_s(self, seconds: float) -> None: ...
    async def engage_offboard(self, modules: Sequence[str]) -> None: ...
    async def command_all(self, modules: Sequence[str], command: int, params: Sequence[float]) -> None: ...
    async def set_all_locks(self, engage: bool) -> tuple[bool, ...]: ...
