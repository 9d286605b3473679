"""The fleet's geofence watch: every body against the site's fence, one breach per excursion of the team.

Both fleets watch the fence the same way: the simulated team against its true positions, the MAVLink team
against the positions its vehicles report (PX4 also holds its own copy, uploaded at connect). The first module
to leave raises a breach; the next is raised only once every module has been back inside, so one excursion is
one event and one request for an operator, not one per module that follows the first out.
"""

from __future__ import annotations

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


class FenceWatch:
    """Judge bodies against ``fence``, remembering who is outside."""

    def __init__(self, fence: Fence) -> None:
        self.fence = fence
        self.outside: set[str] = set()

    def check(self, bodies: Iterable[tuple[str, float, float, float, float]]) -> Breach | None:
        """``bodies``: ``(module, x, y, z, ground_z)`` (m, map frame). The new breach, if one begins now."""
        breach = None
        for name, x, y, z, ground in bodies:
            why = self.fence.breach(x, y, z - ground)
            if why is None:
                self.outside.discard(name)
            elif name not in self.outside:
                if not self.outside and breach is None:
                    breach = Breach(name, why, (x, y, z))
                self.outside.add(name)
        return breach
