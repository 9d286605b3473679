"""Fault injection for the simulated team, by configuration.

A :class:`Fault` says what goes wrong, to which module, and when: ``after_s`` seconds of simulated time
from the start (``during`` None) or from the start of the first command of kind ``during``. Each kind
surfaces as its typed failure through the same detection a real team would need:

==================  ==========================================================  ======================
kind                what the simulation does                                    detected as
==================  ==========================================================  ======================
``lock_failure``    rover ``module``'s lock does not engage on docking            ``LockFailure``
                    (``attempts`` attempts, all when None)
``docking_miss``    the payload slides ``miss_m`` sideways at touchdown            ``DockingMiss``
                    (``attempts`` attempts, all when None; ``module`` unused)
``link_loss``       ``module`` stops sending heartbeats and obeying setpoints      ``LinkLost`` after the
                    (for ``duration_s``, forever when None); it holds position     link timeout
``low_battery``     ``module``'s pack drops to ``soc`` (a failing cell)             ``LowBattery`` below
                                                                                   the reserve
``unresponsive``    ``module`` keeps its heartbeat but ignores setpoints and       ``ModuleUnresponsive``
                    stops acknowledging them; it holds position                    after the ack timeout
``new_object``      a box appears in the world after the map was made (a parked    ``Collision`` if the
                    vehicle, a fallen tree): ``box`` [x0, y0, x1, y1] (m, map      team meets it; an
                    frame), ``height_m`` over the ground there; ``module`` unused  operator may report it
==================  ==========================================================  ======================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, get_args

from fleet.geometry import MODULES, ROVERS

FaultKind = Literal["lock_failure", "docking_miss", "link_loss", "low_battery", "unresponsive", "new_object"]
FAULT_KINDS: tuple[str, ...] = get_args(FaultKind)
COMMAND_KINDS = ("drive_assembled", "undock", "fly_formation", "dock")


@dataclass(frozen=True)
class Fault:
    """One injected fault; see the module docstring for what each ``kind`` does."""

    kind: FaultKind
    module: str = "rover2"
    during: str | None = None
    """Command kind whose start the fault's clock counts from; ``None``: the simulation's start."""
    after_s: float = 0.0
    duration_s: float | None = None
    """How long a ``link_loss`` or ``unresponsive`` fault lasts (s); ``None``: until the end."""
    attempts: int | None = None
    """Docking attempts a ``lock_failure`` or ``docking_miss`` spoils; ``None``: every one."""
    soc: float = 0.1
    """State of charge a ``low_battery`` fault drops the pack to."""
    miss_m: float = 0.3
    """Sideways slide (m) of a ``docking_miss``."""
    box: tuple[float, float, float, float] | None = None
    """Where a ``new_object`` stands: ``(x0, y0, x1, y1)`` (m, map frame)."""
    height_m: float = 0.5
    """How high a ``new_object`` stands over the ground (m)."""

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r}; choose one of {', '.join(FAULT_KINDS)}")
        if self.module not in MODULES:
            raise ValueError(f"fault module must be one of {', '.join(MODULES)}, got {self.module!r}")
        if self.kind == "lock_failure" and self.module not in ROVERS:
            raise ValueError(f"a lock_failure needs a rover (a lock sits on each rover), got {self.module!r}")
        if self.during is not None and self.during not in COMMAND_KINDS:
            raise ValueError(f"fault 'during' must be one of {', '.join(COMMAND_KINDS)} or None, got {self.during!r}")
        if not (math.isfinite(self.after_s) and self.after_s >= 0):
            raise ValueError(f"fault after_s must be a non-negative number, got {self.after_s}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"fault duration_s must be positive or None, got {self.duration_s}")
        if self.attempts is not None and self.attempts < 1:
            raise ValueError(f"fault attempts must be at least 1 or None, got {self.attempts}")
        if not 0 <= self.soc < 1:
            raise ValueError(f"fault soc must be in [0, 1), got {self.soc}")
        if not (math.isfinite(self.miss_m) and self.miss_m > 0):
            raise ValueError(f"fault miss_m must be positive, got {self.miss_m}")
        if self.kind == "new_object":
            box = self.box
            if box is None or len(box) != 4 or not all(isinstance(v, int | float) and math.isfinite(v) for v in box):
                raise ValueError("a new_object needs box [x0, y0, x1, y1]: four finite numbers (m, map frame)")
            if not (box[2] > box[0] and box[3] > box[1]):
                raise ValueError(f"a new_object's box must have x1 > x0 and y1 > y0, got {list(box)}")
            if (box[2] - box[0]) * (box[3] - box[1]) > 10_000:
                raise ValueError("a new_object's box is at most 10,000 m² (a vehicle or a tree, not a site)")
            if not (math.isfinite(self.height_m) and 0 < self.height_m <= 100):
                raise ValueError(f"a new_object's height_m must be in (0, 100] m, got {self.height_m}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Fault:
        """A fault from configuration (e.g. JSON ``{"kind": "link_loss", "module": "rover3", "after_s": 4}``)."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown fault field(s): {', '.join(unknown)}")
        box = data.get("box")
        if isinstance(box, list):
            data = {**data, "box": tuple(box)}
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        if out["box"] is not None:
            out["box"] = list(out["box"])
        return out
