"""The simulated HARP team: :class:`SimTeam` (synchronous core) and :class:`SimFleetAdapter` (asyncio)."""

from fleet.sim.adapter import SimFleetAdapter
from fleet.sim.faults import FAULT_KINDS, Fault
from fleet.sim.params import (
    FailsafeParams,
    GroundParams,
    NoiseParams,
    SimParams,
    TouchdownParams,
    WindParams,
)
from fleet.sim.physics import StartPose
from fleet.sim.team import SimTeam, start_pose_for_route
from planner.manoeuvres import FlightParams

__all__ = [
    "FAULT_KINDS",
    "FailsafeParams",
    "Fault",
    "FlightParams",
    "GroundParams",
    "NoiseParams",
    "SimFleetAdapter",
    "SimParams",
    "SimTeam",
    "StartPose",
    "TouchdownParams",
    "WindParams",
    "start_pose_for_route",
]
