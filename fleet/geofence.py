"""The fleet's geofence watch: every body against the site's fence, one breach per excursion of the team.

Both fleets watch the fence the same way: the simulated team against its true positions, the MAVLink team
against the positions its vehicles report (PX4 also holds its own copy, uploaded at connect). The first module
to leave raises a breach; the next is raised only once every module has been back inside, so one excursion is
one event and one request for an operator, not one per module that follows the first out.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from fleet.errors import FenceBreach
from planner.fence import Fence


@dataclass(frozen=True)
class Breach:
    module: str
    reason: str
    position_m: tuple[float, float, float]

    def to_dict(self) -> dict[str, Any]:
        return {"reason": self.reason, "position_m": [round(v, 3) for v in self.position_m]}

    def failure(self, t_s: float) -> FenceBreach:
        return FenceBreach(f"{self.module} {self.reason}", module=self.module, t_s=t_s, detail=self.to_dict())


REARM_S = 5.0
"""How long (s) every module must have been back inside before a new excursion is raised: a team holding on
the fence's edge wanders across it with its position noise, and that is the one breach already raised."""


class FenceWatch:
    """Judge bodies against ``fence``, remembering who is outside and since when all are back inside."""

    def __init__(self, fence: Fence, rearm_s: float = REARM_S) -> None:
        self.fence = fence
        self.rearm_s = rearm_s
        self.outside: set[str] = set()
        self._inside_since: float | None = -math.inf
        """Mission time every module has been inside since (None while one is outside)."""

    def check(self, t_s: float, bodies: Iterable[tuple[str, float, float, float, float]]) -> Breach | None:
        """``bodies`` at mission time ``t_s``: ``(module, x, y, z, ground_z)`` (m, map frame). The new breach,
        if an excursion begins now."""
        first, outside = None, set()
        for name, x, y, z, ground in bodies:
            why = self.fence.breach(x, y, z - ground)
            if why is not None:
                if name not in self.outside and first is None:
                    first = Breach(name, why, (x, y, z))
                outside.add(name)
        self.outside = outside  # of the bodies judged now: a module no longer reported is not left outside
        if not self.outside:
            if self._inside_since is None:
                self._inside_since = t_s
            return None
        rearmed = self._inside_since is not None and t_s - self._inside_since >= self.rearm_s
        self._inside_since = None
        return first if rearmed else None
