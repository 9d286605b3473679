"""HARP fleet: the adapter contract, the paper's control laws, the simulated team and MAVLink vehicles.

- :mod:`fleet.adapter`: :class:`FleetAdapter` (asyncio contract), handles, progress, results, subscriptions.
- :mod:`fleet.commands`: segment and control commands, :func:`commands_from_route`.
- :mod:`fleet.telemetry`: telemetry frames and events; :mod:`fleet.errors`: typed failures.
- :mod:`fleet.formation`, :mod:`fleet.docking`, :mod:`fleet.ground`: the paper's control laws (pure).
- :mod:`fleet.sim`: the simulated team (:class:`~fleet.sim.team.SimTeam`, :class:`~fleet.sim.adapter.SimFleetAdapter`).
"""

from fleet.adapter import (
    ADAPTERS,
    CommandHandle,
    CommandProgress,
    CommandResult,
    FleetAdapter,
    Subscription,
    create_adapter,
)
from fleet.commands import (
    Abort,
    Command,
    Dock,
    DriveAssembled,
    FlyFormation,
    Hold,
    Resume,
    Undock,
    commands_from_route,
)
from fleet.telemetry import FleetEvent, ModuleTelemetry, TeamTelemetry

__all__ = [
    "ADAPTERS",
    "Abort",
    "Command",
    "CommandHandle",
    "CommandProgress",
    "CommandResult",
    "Dock",
    "DriveAssembled",
    "FleetAdapter",
    "FleetEvent",
    "FlyFormation",
    "Hold",
    "ModuleTelemetry",
    "Resume",
    "Subscription",
    "TeamTelemetry",
    "Undock",
    "commands_from_route",
    "create_adapter",
]
