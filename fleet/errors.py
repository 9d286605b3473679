"""Fleet errors: bad input to the control laws, rejected commands, and the typed failures of commands.

Three families:

- :class:`FormationGraphError` (a ``ValueError``): a formation graph the paper's controller cannot use.
- :class:`CommandRejected`: a command that cannot start now (busy, wrong mode); nothing moved.
- :class:`CommandFailure` and its subclasses: a command that started and ended without success. Each has a
  stable ``code`` (stored with mission events), the module at fault when there is one, the time it was
  detected (s, adapter clock) and a ``detail`` dict of figures. After any failure the team holds position
  (hovers in flight, stands still on the ground) until the next command.
"""

from __future__ import annotations

from typing import Any, ClassVar


class FleetError(Exception):
    """Base of every error raised by the fleet room."""


class FormationGraphError(FleetError, ValueError):
    """A follower graph without a directed spanning tree rooted at the leader, or malformed weights."""


class CommandRejected(FleetError):
    """A command that cannot start in the team's present state (busy, wrong mode, adapter closed)."""


class CommandFailure(FleetError):
    """A command ended without success. ``code`` is stable; ``module`` names the module at fault, if any."""

    code: ClassVar[str] = "failed"

    def __init__(
        self,
        message: str,
        *,
        module: str | None = None,
        t_s: float = 0.0,
        detail: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.module = module
        self.t_s = float(t_s)
        self.detail = dict(detail or {})

    def to_dict(self) -> dict[str, Any]:
        return {
            "code": self.code,
            "type": type(self).__name__,
            "message": self.message,
            "module": self.module,
            "t_s": self.t_s,
            "detail": self.detail,
        }


class DockingFailed(CommandFailure):
    """Every docking attempt failed; a person should adjust the formation (the paper's one intervention)."""

    code = "docking_failed"


class DockingMiss(DockingFailed):
    """The last attempt touched down too far (at or over the tolerance) from the rover formation's centre."""

    code = "docking_miss"


class LockFailure(DockingFailed):
    """The last attempt touched down close enough, but not all four electromagnetic locks engaged."""

    code = "lock_failure"


class LinkLost(CommandFailure):
    """No heartbeat from a module for longer than the link timeout."""

    code = "link_lost"


class LowBattery(CommandFailure):
    """A module's battery fell below its reserve state of charge."""

    code = "low_battery"


class ModuleUnresponsive(CommandFailure):
    """A module still sends heartbeats but stopped acknowledging and executing setpoints."""

    code = "module_unresponsive"


class LeftOffboard(CommandFailure):
    """A module left offboard control on its own (its autopilot's failsafe took over): the team's command ends."""

    code = "left_offboard"


class FenceNotSet(CommandFailure):
    """A vehicle did not take the site's geofence, or read back another one: the team does not start."""

    code = "fence_not_set"


class LocksNotReady(CommandFailure):
    """A lock host's parameters do not enable the docking locks as they are wired (PX4's gripper is off by
    default): docking would fail, so the team does not start."""

    code = "locks_not_ready"


class ParametersNotSet(CommandFailure):
    """A vehicle did not take a parameter the team depends on (it refused the value or did not answer)."""

    code = "parameters_not_set"


class NotArmable(CommandFailure):
    """A vehicle reports failing pre-arm checks (SYS_STATUS): the team cannot start until it passes them."""

    code = "not_armable"


class Collision(CommandFailure):
    """A module's body met something standing in the world: that module is lost, the mission ends."""

    code = "collision"


class FenceBreach(CommandFailure):
    """A module left the site's fence (out of the keep-in, into a keep-out, over a ceiling): the team holds and
    an operator decides."""

    code = "fence_breach"


class CommandTimeout(CommandFailure):
    """The command did not finish within its time bound (given, or derived from its length and speeds)."""

    code = "timeout"


class CommandAborted(CommandFailure):
    """The command was stopped by an abort."""

    code = "aborted"


FAILURE_TYPES: dict[str, type[CommandFailure]] = {
    cls.code: cls
    for cls in (
        CommandFailure,
        DockingFailed,
        DockingMiss,
        LockFailure,
        LinkLost,
        LowBattery,
        ModuleUnresponsive,
        CommandTimeout,
        CommandAborted,
        Collision,
    )
}
"""Failure class by ``code``: lets a stored failure be turned back into its type."""
