"""One command lifecycle for every fleet backend (the simulated team, the MAVLink adapter).

A backend flies its commands its own way; what a caller sees of them is written here, once: which commands
may start, how long each may take, the run record, hold, resume and abort, the typed failures of the
watchdogs, and the events every command ends with, which the executor, the metrics and the exports read:

- ``segment_started`` when a segment command starts (its ``describe()``);
- ``hold`` / ``resumed`` when the running command is held or resumed (command and phase);
- ``aborted`` when an abort starts its safe stop (``stopped``: the command it ended, if any);
- ``segment_completed`` (``duration_s``, ``energy_wh``) or ``segment_failed`` (``duration_s``, ``failure``)
  when a command ends; a failure other than an abort is followed by ``intervention_requested``.

Times are the backend's seconds (simulated or vehicle time), energies Wh per module.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, Protocol, TypeVar

from fleet.adapter import CommandProgress, CommandResult
from fleet.commands import Abort, Command, Dock, DriveAssembled, FlyFormation, FlySurvey, Undock
from fleet.errors import (
    CommandAborted,
    CommandFailure,
    CommandRejected,
    CommandTimeout,
    LinkLost,
    LowBattery,
    ModuleUnresponsive,
)
from fleet.geometry import TEAM
from fleet.telemetry import EventKind
from planner.energy import EnergyParams

R = TypeVar("R", bound="CommandRun")
Emit = Callable[[EventKind, int | None, str | None, dict[str, Any]], None]
"""``emit(kind, command_id, module, data)``: the backend's way to publish one event."""


@dataclass
class CommandRun:
    """A command being executed. Backends subclass it for what they drive it with (a behaviour, a task)."""

    id: int
    command: Command
    started_s: float
    bound_s: float
    """How long (s) it may be active (not held) before it fails with :class:`CommandTimeout`."""
    energy_at_start: dict[str, float]
    modules: tuple[str, ...] = TEAM
    """The modules whose loss fails this command."""
    active_s: float = 0.0
    phase: str = "starting"
    fraction: float = 0.0
    held: bool = False
    data: dict[str, Any] = field(default_factory=dict)
    last_progress: tuple[str, float, bool] = ("", -1.0, False)

    def set_phase(self, phase: str, fraction: float) -> None:
        self.phase = phase
        self.fraction = max(self.fraction, min(1.0, fraction))  # progress never goes back

    def overdue(self, dt_s: float, t_s: float) -> CommandTimeout | None:
        """Count ``dt_s`` more active seconds; the timeout failure once the bound is passed."""
        self.active_s += dt_s
        if self.active_s <= self.bound_s:
            return None
        return CommandTimeout(
            f"{self.command.kind} did not finish within {self.bound_s:.0f} s (phase {self.phase})",
            t_s=t_s,
            detail={"bound_s": self.bound_s, "phase": self.phase},
        )


class TimeBounds(Protocol):
    """How long a command may take: ``time_factor`` x its nominal duration + ``time_margin_s`` (s); an
    abort's safe stop ``abort_bound_s``. The sim's ``FailsafeParams`` and MAVLink's ``TeamControlParams``
    both are these."""

    @property
    def time_factor(self) -> float: ...
    @property
    def time_margin_s(self) -> float: ...
    @property
    def abort_bound_s(self) -> float: ...


def time_bound_s(
    command: Command,
    energy: EnergyParams,
    bounds: TimeBounds,
    *,
    max_attempts: int,
    nominal_s: float | None = None,
) -> float:
    """The command's ``timeout_s``, else its bound from its nominal duration: ``nominal_s`` when the backend
    gives it (a command of its own), else length over speed plus phase times; a dock allows ``max_attempts``
    attempts unless it names its own number."""
    if command.timeout_s is not None:
        return float(command.timeout_s)
    if isinstance(command, Abort):
        return bounds.abort_bound_s
    e = energy
    if nominal_s is not None:
        nominal = nominal_s
    elif isinstance(command, DriveAssembled):
        nominal = command.length_m / (command.speed_mps or e.ground_speed_m_s)
    elif isinstance(command, FlyFormation):
        nominal = command.length_m / (command.speed_mps or e.air_speed_m_s) + 10.0
    elif isinstance(command, FlySurvey):
        nominal = command.flight_length_m / command.speed_mps + 3.0 * command.altitude_m / e.descent_rate_m_s + 30.0
    elif isinstance(command, Undock):
        nominal = e.undock_release_s + 3.0 * e.flight_clearance_m / e.climb_rate_m_s + 10.0
    else:
        attempts = (command.max_attempts if isinstance(command, Dock) else None) or max_attempts
        nominal = 20.0 + attempts * (2.0 * e.flight_clearance_m / e.descent_rate_m_s + e.dock_lock_s + 10.0)
    return bounds.time_factor * nominal + bounds.time_margin_s


def check_mode(command: Command, *, all_assembled: bool, any_assembled: bool) -> None:
    """Refuse a team command the team's configuration cannot start (:class:`CommandRejected`)."""
    if isinstance(command, DriveAssembled | Undock) and not all_assembled:
        raise CommandRejected(f"{command.kind} rejected: the team is not assembled")
    if isinstance(command, FlyFormation | Dock) and any_assembled:
        raise CommandRejected(f"{command.kind} rejected: the team is assembled; undock first")


# -- the watchdogs' failures ------------------------------------------------------------------------------


def link_lost(module: str, quiet_s: float | None, t_s: float, timeout_s: float) -> LinkLost:
    """No heartbeat from ``module`` for ``quiet_s`` (None: never one)."""
    message = (
        f"no heartbeat from {module} for {quiet_s:.1f} s" if quiet_s is not None else f"no heartbeat from {module} yet"
    )
    detail = {"silent_s": None if quiet_s is None else round(quiet_s, 3), "timeout_s": timeout_s}
    return LinkLost(message, module=module, t_s=t_s, detail=detail)


def unresponsive(module: str, quiet_s: float, t_s: float) -> ModuleUnresponsive:
    return ModuleUnresponsive(
        f"{module} sends heartbeats but acknowledged no setpoint for {quiet_s:.1f} s",
        module=module,
        t_s=t_s,
        detail={"unacknowledged_s": round(quiet_s, 3)},
    )


def low_battery(module: str, soc: float, reserve_soc: float, t_s: float) -> LowBattery:
    return LowBattery(
        f"{module} battery at {100 * soc:.0f}% (reserve {100 * reserve_soc:.0f}%)",
        module=module,
        t_s=t_s,
        detail={"soc": round(soc, 4), "reserve_soc": reserve_soc},
    )


# -- the lifecycle ----------------------------------------------------------------------------------------


class CommandLifecycle(Generic[R]):
    """The running command of one team and the events of its life; see the module docstring.

    ``emit`` publishes an event, ``now`` reads the backend's clock (s), ``energy`` the energy each module has
    drawn so far (Wh).
    """

    def __init__(self, emit: Emit, now: Callable[[], float], energy: Callable[[], dict[str, float]]) -> None:
        self._emit = emit
        self._now = now
        self._energy = energy
        self.run: R | None = None

    @property
    def run_id(self) -> int | None:
        return None if self.run is None else self.run.id

    def check_idle(self, command: Command) -> None:
        run = self.run
        if run is not None:
            raise CommandRejected(
                f"{command.kind} rejected: {run.command.kind} (command {run.id}) is still running; "
                "wait for it, resume it or abort it"
            )

    def open(self, run: R) -> R:
        """``run`` is now the running command (an abort's safe stop announces itself with ``aborted``)."""
        self.run = run
        if not isinstance(run.command, Abort):
            self._emit("segment_started", run.id, None, run.command.describe())
        return run

    def hold(self) -> R | None:
        """Hold the running command (not an abort's safe stop); the run held, None when nothing was."""
        run = self.run
        if run is None or run.held or isinstance(run.command, Abort):
            return None
        run.held = True
        self._emit("hold", run.id, None, {"command": run.command.kind, "phase": run.phase})
        return run

    def resume(self) -> R:
        run = self.run
        if run is None or not run.held:
            raise CommandRejected("resume rejected: no command is held")
        run.held = False
        self._emit("resumed", run.id, None, {"command": run.command.kind, "phase": run.phase})
        return run

    def abort(self, safe_stop: R, stop: Callable[[R, CommandAborted], None]) -> R:
        """Start ``safe_stop`` (an :class:`Abort`'s run); the running command, if any, is ended first with
        ``stop(run, failure)`` (the backend's way: at once, or by cancelling its task)."""
        run = self.run
        if run is not None and isinstance(run.command, Abort):
            raise CommandRejected(f"abort rejected: abort {run.id} is already bringing the team to a safe stop")
        if run is not None:
            stop(run, CommandAborted(f"{run.command.kind} aborted", t_s=self._now()))
        self.open(safe_stop)
        self._emit("aborted", safe_stop.id, None, {"stopped": None if run is None else run.id})
        return safe_stop

    def finish(self, run: R, failure: CommandFailure | None, data: dict[str, Any] | None = None) -> CommandResult:
        """End ``run``: its result, and the events it ends with (the next command may start)."""
        if self.run is run:
            self.run = None
        t = self._now()
        run.data.update(data or {})
        energy = {name: wh - run.energy_at_start.get(name, 0.0) for name, wh in self._energy().items()}
        result = CommandResult(run.id, run.command.kind, run.started_s, t, failure, energy, dict(run.data))
        info = {**run.command.describe(), "duration_s": round(t - run.started_s, 3)}
        if failure is None:
            self._emit(
                "segment_completed", run.id, None, {**info, "energy_wh": {k: round(v, 5) for k, v in energy.items()}}
            )
        else:
            self._emit("segment_failed", run.id, failure.module, {**info, "failure": failure.to_dict()})
            if not isinstance(failure, CommandAborted):
                reason = {"reason": failure.code, "message": failure.message, "failure": failure.to_dict()}
                self._emit("intervention_requested", run.id, failure.module, reason)
        return result

    def instant(self, cid: int, command: Command, data: dict[str, Any]) -> CommandResult:
        """The result of a command that ends as it starts (hold, resume)."""
        t = self._now()
        return CommandResult(cid, command.kind, t, t, None, {}, data)

    def progress(self) -> CommandProgress | None:
        run = self.run
        if run is None:
            return None
        return CommandProgress(run.id, self._now(), run.fraction, run.phase, "held" if run.held else "running")

    def progress_if_changed(self, force: bool = False) -> CommandProgress | None:
        """The running command's progress when its phase, fraction or hold changed since last asked."""
        run = self.run
        if run is None:
            return None
        key = (run.phase, round(run.fraction, 3), run.held)
        if not force and key == run.last_progress:
            return None
        run.last_progress = key
        return self.progress()
