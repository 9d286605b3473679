"""Telemetry frames and events that every fleet adapter publishes.

Times ``t_s`` are seconds on the adapter's clock (simulated time for the simulated team, vehicle time for
real hardware). Positions are metres in the map frame; ``geo`` is ``(lat_deg, lon_deg, alt_m)`` when the
map has a geo origin. Yaw is degrees counter-clockwise from ``+x``. Telemetry reports what the modules
*estimate* (with their RTK noise), as real modules would; a module whose link is lost keeps its last
received values with ``link = "lost"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, get_args

ModuleMode = Literal["assembled", "flying", "landed"]
LinkStatus = Literal["ok", "lost"]
EventKind = Literal[
    "segment_started",
    "segment_completed",
    "segment_failed",
    "docking_attempt",
    "fault_raised",
    "intervention_requested",
    "hold",
    "resumed",
    "aborted",
    "collision",
    "fence_breach",
]
EVENT_KINDS: tuple[str, ...] = get_args(EventKind)


@dataclass(frozen=True)
class ModuleTelemetry:
    """One module's state at ``t_s``."""

    module: str
    t_s: float
    position_m: tuple[float, float, float]
    yaw_deg: float
    velocity_mps: tuple[float, float, float]
    mode: ModuleMode
    locks: tuple[bool, ...]
    """Electromagnetic locks: one per rover (its interface), four on the payload (rover 1..4), none on the
    scout. ``True`` is engaged."""
    battery_soc: float
    """State of charge in ``[0, 1]``."""
    energy_used_wh: float
    """Energy drawn from the battery since the adapter started (Wh)."""
    link: LinkStatus
    geo: tuple[float, float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "module": self.module,
            "t_s": round(self.t_s, 3),
            "position_m": [round(v, 4) for v in self.position_m],
            "geo": None if self.geo is None else [round(self.geo[0], 9), round(self.geo[1], 9), round(self.geo[2], 3)],
            "yaw_deg": round(self.yaw_deg, 3),
            "velocity_mps": [round(v, 4) for v in self.velocity_mps],
            "mode": self.mode,
            "locks": list(self.locks),
            "battery_soc": round(self.battery_soc, 5),
            "energy_used_wh": round(self.energy_used_wh, 5),
            "link": self.link,
        }


@dataclass(frozen=True)
class TeamTelemetry:
    """Every module's telemetry at one instant, in :data:`fleet.geometry.MODULES` order."""

    t_s: float
    modules: tuple[ModuleTelemetry, ...]

    def module(self, name: str) -> ModuleTelemetry:
        for m in self.modules:
            if m.module == name:
                return m
        raise KeyError(f"no module named {name!r} in this telemetry frame")

    def energy_used_wh(self) -> dict[str, float]:
        return {m.module: m.energy_used_wh for m in self.modules}

    def to_dict(self) -> dict[str, Any]:
        return {"t_s": round(self.t_s, 3), "modules": [m.to_dict() for m in self.modules]}


@dataclass(frozen=True)
class FleetEvent:
    """Something that happened: ``seq`` orders events of one adapter (1, 2, ...), ``t_s`` is when.

    ``data`` holds the figures: the command description for segment events, the
    :class:`~fleet.docking.DockingAttempt` for ``docking_attempt``, the failure's ``to_dict()`` for
    ``segment_failed`` and ``fault_raised``, the reason for ``intervention_requested``.
    """

    seq: int
    t_s: float
    kind: EventKind
    command_id: int | None = None
    module: str | None = None
    data: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "seq": self.seq,
            "t_s": round(self.t_s, 3),
            "kind": self.kind,
            "command_id": self.command_id,
            "module": self.module,
            "data": self.data,
        }
