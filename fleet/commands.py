"""Fleet commands, and the command sequence that executes a plan's :class:`~planner.route.Route`.

A route's segments and transitions become, in order (the paper's end-to-end field demonstration)::

    DriveAssembled -> Undock -> FlyFormation -> Dock -> DriveAssembled ...

Segment commands (:data:`SEGMENT_COMMANDS`) run one at a time and each ends in success or a typed
failure. :class:`Hold`, :class:`Resume` and :class:`Abort` act on the team and on the running segment
command: hold pauses it (flying modules hover, the assembled vehicle stops), resume continues it, abort ends
it with :class:`~fleet.errors.CommandAborted` and brings the team to a safe stop (flying modules land where
the map says landing is safe, else hover in place; the assembled vehicle stops).

Coordinates are metres in the map frame; headings are degrees counter-clockwise from ``+x``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.route import Route

FloatArray = NDArray[np.float64]


def _path(points: ArrayLike, name: str) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1 or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite (K, 3) array of (x, y, z) metres, got shape {p.shape}")
    return p


def _positive_or_none(value: float | None, name: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number or None, got {value}")


@dataclass(frozen=True, eq=False, kw_only=True)
class Command:
    """Base of every command. ``timeout_s`` bounds its duration (adapter clock, s); ``None`` lets the
    adapter derive a bound from the command's length and the team's speeds. ``segment_index`` and
    ``transition_index`` point back into the route the command came from."""

    kind: ClassVar[str] = "command"
    timeout_s: float | None = None
    segment_index: int | None = None
    transition_index: int | None = None

    def __post_init__(self) -> None:
        _positive_or_none(self.timeout_s, "timeout_s")

    def describe(self) -> dict[str, Any]:
        """A JSON-able summary for events and logs."""
        out: dict[str, Any] = {"command": self.kind}
        if self.segment_index is not None:
            out["segment_index"] = self.segment_index
        if self.transition_index is not None:
            out["transition_index"] = self.transition_index
        return out


@dataclass(frozen=True, eq=False, kw_only=True)
class DriveAssembled(Command):
    """Drive the assembled vehicle along ``path`` (``(K, 3)`` m) at ``speed_mps`` (adapter default if None)."""

    kind: ClassVar[str] = "drive_assembled"
    path: FloatArray
    speed_mps: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "path", _path(self.path, "path"))
        _positive_or_none(self.speed_mps, "speed_mps")

    @property
    def length_m(self) -> float:
        return float(np.hypot(*np.diff(self.path[:, :2], axis=0).T).sum())

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "length_m": round(self.length_m, 3), "points": int(self.path.shape[0])}


@dataclass(frozen=True, eq=False, kw_only=True)
class Undock(Command):
    """Disassemble at ``(x, y)``: locks release, the payload takes off, the rovers take off into formation.

    ``altitude_m`` is the map-frame height of the flight that follows (the next air segment's first point);
    ``heading_deg`` orients the flight formation.
    """

    kind: ClassVar[str] = "undock"
    x: float
    y: float
    heading_deg: float
    altitude_m: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if not all(math.isfinite(v) for v in (self.x, self.y, self.heading_deg)):
            raise ValueError("undock x, y and heading_deg must be finite")

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "x": self.x, "y": self.y, "heading_deg": self.heading_deg}


@dataclass(frozen=True, eq=False, kw_only=True)
class FlyFormation(Command):
    """Fly the payload along ``path`` (``(K, 3)`` m) with the rovers holding their offsets, the formation
    turned to ``heading_deg`` (the next docking heading, so the rovers arrive near the docking geometry)."""

    kind: ClassVar[str] = "fly_formation"
    path: FloatArray
    heading_deg: float
    speed_mps: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "path", _path(self.path, "path"))
        _positive_or_none(self.speed_mps, "speed_mps")
        if not math.isfinite(self.heading_deg):
            raise ValueError("fly_formation heading_deg must be finite")

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum())

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "length_m": round(self.length_m, 3), "heading_deg": self.heading_deg}


@dataclass(frozen=True, eq=False, kw_only=True)
class Dock(Command):
    """Land and reassemble at ``(x, y)`` with the assembled heading ``heading_deg``.

    ``ground_z_m`` is the ground height at the site (the next ground segment's first point), ``None`` to let
    the adapter find it; ``max_attempts`` overrides the adapter's retry count.
    """

    kind: ClassVar[str] = "dock"
    x: float
    y: float
    heading_deg: float
    ground_z_m: float | None = None
    max_attempts: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if not all(math.isfinite(v) for v in (self.x, self.y, self.heading_deg)):
            raise ValueError("dock x, y and heading_deg must be finite")
        if self.max_attempts is not None and self.max_attempts < 1:
            raise ValueError(f"max_attempts must be at least 1, got {self.max_attempts}")

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "x": self.x, "y": self.y, "heading_deg": self.heading_deg}


@dataclass(frozen=True, eq=False, kw_only=True)
class FlySurvey(Command):
    """The scout's survey: take off where it stands to ``altitude_m`` above that ground, fly the lawn-mower
    ``waypoints`` (``(M, 2)`` m, in order) at ``speed_mps`` with its LiDAR sweeping, come back and land where it
    took off. The altitude is relative to the take-off point (a level survey, as a mission's relative items);
    the result's data holds the LiDAR's poses (``scan``), where the fleet can report them."""

    kind: ClassVar[str] = "fly_survey"
    module: ClassVar[str] = "scout"
    waypoints: FloatArray
    altitude_m: float
    speed_mps: float = 2.0
    home_xy_m: tuple[float, float] | None = None
    """Where the scout takes off and lands, if known when the command is made (it sizes the time bound)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.home_xy_m is not None:
            if len(self.home_xy_m) != 2 or not all(math.isfinite(v) for v in self.home_xy_m):
                raise ValueError(f"fly_survey home_xy_m must be a finite (x, y), got {self.home_xy_m}")
            object.__setattr__(self, "home_xy_m", (float(self.home_xy_m[0]), float(self.home_xy_m[1])))
        w = np.asarray(self.waypoints, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] < 2 or not np.all(np.isfinite(w)):
            raise ValueError(f"fly_survey waypoints must be a finite (M, 2) array, M >= 2, got shape {w.shape}")
        object.__setattr__(self, "waypoints", w)
        for name in ("altitude_m", "speed_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"fly_survey {name} must be positive, got {value}")

    @property
    def length_m(self) -> float:
        """Along the waypoints (m), without the climb, the way out and back, and the descent."""
        return float(np.hypot(*np.diff(self.waypoints, axis=0).T).sum())

    @property
    def flight_length_m(self) -> float:
        """The whole horizontal flight (m): out from home to the first waypoint, the lines, back home."""
        if self.home_xy_m is None:
            return self.length_m
        home = np.asarray(self.home_xy_m)
        out, back = np.hypot(*(self.waypoints[0] - home)), np.hypot(*(self.waypoints[-1] - home))
        return self.length_m + float(out + back)

    def describe(self) -> dict[str, Any]:
        return {
            **super().describe(),
            "module": self.module,
            "waypoints": int(self.waypoints.shape[0]),
            "altitude_m": self.altitude_m,
            "length_m": round(self.length_m, 3),
        }

    def to_dict(self) -> dict[str, Any]:
        """What a stored survey mission keeps, to fly it again after a restart."""
        return {
            "waypoints": self.waypoints.round(4).tolist(),
            "altitude_m": self.altitude_m,
            "speed_mps": self.speed_mps,
            "home_xy_m": list(self.home_xy_m) if self.home_xy_m is not None else None,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FlySurvey:
        home = data.get("home_xy_m")
        return cls(
            waypoints=np.asarray(data["waypoints"]),
            altitude_m=data["altitude_m"],
            speed_mps=data["speed_mps"],
            home_xy_m=(home[0], home[1]) if home is not None else None,
        )


@dataclass(frozen=True, eq=False, kw_only=True)
class Hold(Command):
    """Pause: flying modules hover, the assembled vehicle stops; a running segment command waits."""

    kind: ClassVar[str] = "hold"


@dataclass(frozen=True, eq=False, kw_only=True)
class Resume(Command):
    """Continue the held segment command."""

    kind: ClassVar[str] = "resume"


@dataclass(frozen=True, eq=False, kw_only=True)
class Abort(Command):
    """Stop the running command (it fails with ``CommandAborted``) and bring the team to a safe stop."""

    kind: ClassVar[str] = "abort"


SEGMENT_COMMANDS: tuple[type[Command], ...] = (DriveAssembled, Undock, FlyFormation, Dock)
CONTROL_COMMANDS: tuple[type[Command], ...] = (Hold, Resume, Abort)


def commands_from_route(route: Route, start_mode: str = "ground") -> list[Command]:
    """The segment commands that execute ``route``, in order. The team starts assembled at the start, or in
    formation flight there (``start_mode`` "air": a route re-planned in flight).

    Every change of mode between consecutive segments consumes the next transition, whose kind must match
    (``undock`` ground -> air, ``dock`` air -> ground); a route that starts in the air begins with its
    first transition (an undock at the start) and one that ends in the air ends with a dock. Raises
    ``ValueError`` for an infeasible route or transitions that do not match the segments.
    """
    if not route.feasible:
        raise ValueError(f"route from {route.start} is infeasible ({route.reason}); there is nothing to execute")
    transitions = list(route.transitions)
    commands: list[Command] = []
    if start_mode not in ("ground", "air"):
        raise ValueError(f"start_mode must be 'ground' or 'air', not {start_mode!r}")
    mode = start_mode
    used = 0

    def take(kind: str, next_z: float | None) -> None:
        nonlocal used, mode
        if used >= len(transitions):
            raise ValueError(f"route changes mode to {'air' if kind == 'undock' else 'ground'} without a transition")
        t = transitions[used]
        if t.kind != kind:
            raise ValueError(f"route transition {used} is {t.kind!r} where the segments need {kind!r}")
        if kind == "undock":
            commands.append(Undock(x=t.x, y=t.y, heading_deg=t.heading_deg, altitude_m=next_z, transition_index=used))
            mode = "air"
        else:
            commands.append(Dock(x=t.x, y=t.y, heading_deg=t.heading_deg, ground_z_m=next_z, transition_index=used))
            mode = "ground"
        used += 1

    for k, seg in enumerate(route.segments):
        if seg.mode not in ("ground", "air"):
            raise ValueError(f"segment {k} has unknown mode {seg.mode!r}")
        if seg.mode != mode:
            take("undock" if seg.mode == "air" else "dock", float(seg.points[0, 2]))
        if seg.mode == "ground":
            commands.append(DriveAssembled(path=seg.points, segment_index=k))
        else:
            heading = _formation_heading(route, used, seg.points)
            commands.append(FlyFormation(path=seg.points, heading_deg=heading, segment_index=k))
    if mode == "air":
        take("dock", None)
    if used != len(transitions):
        raise ValueError(f"route has {len(transitions)} transitions but its segments use {used}")
    return commands


REPLANNED = "replanned"
"""Kind of the event that stores a re-plan in flight; its data holds ``from_command`` (the first command it
replaces), ``from_state.mode`` (``ground`` or ``air``) and ``route`` (:meth:`Route.to_dict`)."""


def commands_with_replans(
    route: Route, replans: list[dict[str, Any]], docking_attempts: int | None = None
) -> tuple[list[Command], list[tuple[int, Route]]]:
    """The commands of ``route`` with each re-plan's commands replacing those from its ``from_command`` on, in
    order; and the pieces ``(first command index, route)`` each command comes from (the last piece starting at
    or before its index). Docks get ``docking_attempts`` when given. ``ValueError`` for a re-plan that does not
    hold a route that executes, or starts beyond the commands."""

    def built(r: Route, mode: str) -> list[Command]:
        commands = commands_from_route(r, start_mode=mode)
        if docking_attempts is None:
            return commands
        return [replace(c, max_attempts=docking_attempts) if isinstance(c, Dock) else c for c in commands]

    commands, pieces = built(route, "ground"), [(0, route)]
    for data in replans:
        try:
            start, mode, new = (
                int(data["from_command"]),
                str(data["from_state"]["mode"]),
                Route.from_dict(data["route"]),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"a re-plan lacks {exc}") from None
        if not 0 <= start <= len(commands):
            raise ValueError(f"a re-plan starts at command {start} of {len(commands)}")
        commands[start:] = built(new, mode)
        pieces = [p for p in pieces if p[0] < start] + [(start, new)]
    return commands, pieces


def _formation_heading(route: Route, next_transition: int, points: FloatArray) -> float:
    """The heading of the dock that ends this flight, else the flight's last direction (deg)."""
    for t in route.transitions[next_transition:]:
        if t.kind == "dock":
            return float(t.heading_deg)
    if points.shape[0] >= 2:
        d = points[-1, :2] - points[-2, :2]
        return math.degrees(math.atan2(d[1], d[0]))
    return 0.0
