"""Telemetry of the simulated team: what each module reports, sampled at the telemetry rate.

A module without a link reports nothing new: its last sample stands (with its own time) until the link
returns, as a ground station sees it.
"""

from __future__ import annotations

import math

import numpy as np

from fleet.geometry import MODULES
from fleet.sim.health import TeamHealth
from fleet.sim.physics import PAYLOAD, TEAM_INDEX, TEAM_TO_MODULE, TeamPhysics
from fleet.telemetry import ModuleMode, ModuleTelemetry, TeamTelemetry
from planner.geo import GeoOrigin, local_to_geodetic

_SCOUT = MODULES.index("scout")


class TelemetrySampler:
    """Samples the estimates every module would report; :meth:`frame` builds the telemetry of the sample."""

    def __init__(self, physics: TeamPhysics, health: TeamHealth, geo_origin: GeoOrigin | None) -> None:
        self.physics = physics
        self.health = health
        self.geo_origin = geo_origin
        n = len(MODULES)
        self.t_s = physics.t
        self._t = np.full(n, physics.t)
        self._pos = np.zeros((n, 3))
        self._vel = np.zeros((n, 3))
        self._yaw = np.zeros(n)
        self._mode: list[ModuleMode] = ["landed"] * n
        self._locks: list[tuple[bool, ...]] = [()] * n
        self._soc = np.ones(n)
        self._energy = np.zeros(n)

    def sample(self) -> None:
        """Take what every linked module reports now."""
        ph, up = self.physics, self.health.link_up
        n = len(MODULES)
        pos = np.empty((n, 3))
        pos[TEAM_TO_MODULE] = ph.est_pos
        pos[_SCOUT] = ph.scout_pos
        vel = np.zeros((n, 3))
        vel[TEAM_TO_MODULE] = ph.est_vel
        vel[_SCOUT] = ph.scout_vel
        yaw = np.empty(n)
        yaw[TEAM_TO_MODULE] = ph.est_yaw
        yaw[_SCOUT] = ph.scout_yaw
        self._t[up] = ph.t
        self._pos[up] = pos[up]
        self._vel[up] = vel[up]
        self._yaw[up] = yaw[up]
        self._soc[up] = np.maximum(0.0, ph.remaining_wh[up] / ph.capacity_wh[up])
        self._energy[up] = ph.energy_used_wh[up]
        for mi, name in enumerate(MODULES):
            if not up[mi]:
                continue
            if mi == _SCOUT:
                self._mode[mi], self._locks[mi] = ("flying" if ph.scout_flying else "landed"), ()
            else:
                k = TEAM_INDEX[name]
                self._mode[mi] = ph.mode[k]
                self._locks[mi] = tuple(bool(v) for v in ph.locks) if k == PAYLOAD else (bool(ph.locks[k - 1]),)
        self.t_s = ph.t

    def frame(self) -> TeamTelemetry:
        """The telemetry frame of the latest sample (WGS84 positions added when there is a geo origin)."""
        geo = None
        if self.geo_origin is not None:
            lat, lon, alt = local_to_geodetic(self._pos[:, 0], self._pos[:, 1], self._pos[:, 2], self.geo_origin)
            geo = np.column_stack([lat, lon, alt])
        frames = []
        for mi, name in enumerate(MODULES):
            pos, vel = self._pos[mi], self._vel[mi]
            frames.append(
                ModuleTelemetry(
                    module=name,
                    t_s=float(self._t[mi]),
                    position_m=(float(pos[0]), float(pos[1]), float(pos[2])),
                    yaw_deg=math.degrees(float(self._yaw[mi])),
                    velocity_mps=(float(vel[0]), float(vel[1]), float(vel[2])),
                    mode=self._mode[mi],
                    locks=self._locks[mi],
                    battery_soc=float(self._soc[mi]),
                    energy_used_wh=float(self._energy[mi]),
                    link="ok" if self.health.link_up[mi] else "lost",
                    geo=None if geo is None else (float(geo[mi, 0]), float(geo[mi, 1]), float(geo[mi, 2])),
                )
            )
        return TeamTelemetry(self.t_s, tuple(frames))
