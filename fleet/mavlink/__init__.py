"""The MAVLink face of the fleet: real PX4 vehicles behind the adapter contract, and the simulated team as
MAVLink vehicles.

- :class:`~fleet.mavlink.adapter.MavlinkFleetAdapter` (``create_adapter("mavlink", ...)``): one MAVLink system
  per module over UDP, TCP or serial; link health, telemetry, commands, setpoints, missions.
- :class:`~fleet.mavlink.sim_vehicles.SimVehicles` over :class:`~fleet.mavlink.autopilot.AutopilotTeam`: the
  simulated team answering as PX4 vehicles on loopback sockets (``harp sim-vehicles``).
- :mod:`fleet.mavlink.frames` (map ENU <-> WGS84 / NED, PX4 modes), :mod:`fleet.mavlink.protocol` (mission
  items, setpoint masks, lock wiring), :mod:`fleet.mavlink.missions` (each module's aerial legs, FlyMission).
"""

from fleet.mavlink.adapter import MavlinkFleetAdapter
from fleet.mavlink.autopilot import AutopilotTeam
from fleet.mavlink.client import MissionTransferFailed
from fleet.mavlink.control import TeamControlParams
from fleet.mavlink.frames import MapFrame
from fleet.mavlink.missions import FlyMission, aerial_leg_missions, aerial_legs
from fleet.mavlink.protocol import LockWiring, MissionItem, adapter_connections, default_connections, system_id
from fleet.mavlink.sim_vehicles import SimVehicles
from fleet.mavlink.transport import Endpoint, LinkStats, MavlinkLink

__all__ = [
    "AutopilotTeam",
    "Endpoint",
    "FlyMission",
    "LinkStats",
    "LockWiring",
    "MapFrame",
    "MavlinkFleetAdapter",
    "MavlinkLink",
    "MissionItem",
    "MissionTransferFailed",
    "SimVehicles",
    "TeamControlParams",
    "adapter_connections",
    "aerial_leg_missions",
    "aerial_legs",
    "default_connections",
    "system_id",
]
