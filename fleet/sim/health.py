"""Faults and watchdogs of the simulated team: what breaks (by schedule), and how the team notices.

:class:`TeamHealth` holds each module's link and responsiveness, activates the injected
:class:`~fleet.sim.faults.Fault` s on their schedule, keeps the heartbeat and setpoint-acknowledgement
clocks, freezes a module that lost its link or stopped listening where its fault began (its own failsafe
hover), and turns the watchdogs' findings into typed failures (:mod:`fleet.runs`): link first, then
acknowledgements, then battery. It never ends a command itself; the team decides what a failure ends.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fleet.errors import CommandFailure
from fleet.geometry import MODULES
from fleet.runs import link_lost, low_battery, unresponsive
from fleet.sim.faults import Fault
from fleet.sim.params import FailsafeParams
from fleet.sim.physics import IN_TEAM, N_TEAM, TEAM_INDEX, TEAM_TO_MODULE, TeamPhysics


@dataclass
class _FaultState:
    fault: Fault
    start_s: float | None = None
    """Simulated time the fault became active (None: not yet)."""
    ended: bool = False
    attempts_spoiled: int = 0


@dataclass(frozen=True)
class Finding:
    """A watchdog's finding about one module: its typed failure, and whether it is newly raised."""

    module: str
    failure: CommandFailure
    new: bool


class TeamHealth:
    """Links, responsiveness and injected faults of every module (telemetry order); see the module docstring."""

    def __init__(self, physics: TeamPhysics, faults: Sequence[Fault] = ()) -> None:
        self.physics = physics
        self.link_up = np.ones(len(MODULES), dtype=bool)
        self.responsive = np.ones(len(MODULES), dtype=bool)
        self.last_heartbeat = np.full(len(MODULES), physics.t)
        self.last_ack = np.full(len(MODULES), physics.t)
        self.freeze_p = physics.pos.copy()
        """Where each team module holds while it has no link or ignores setpoints (m)."""
        self._faults = [_FaultState(f) for f in faults]
        self._raised: set[tuple[str, str]] = set()
        self.appeared: list[Fault] = []
        """``new_object`` faults whose time has come, for the team to put into its world."""

    def update_faults(self, command_starts: Mapping[str, float]) -> None:
        """Activate the faults whose time has come and end those that ran their course. ``command_starts``:
        when the first command of each kind started (s), the clock of faults ``during`` a command."""
        t = self.physics.t
        for st in self._faults:
            f = st.fault
            if st.ended:
                continue
            if st.start_s is None:
                origin = self.physics.start_t_s if f.during is None else command_starts.get(f.during)
                if origin is None or t + 1e-9 < origin + f.after_s:
                    continue
                st.start_s = t
                self._activate(f)
            elif f.duration_s is not None and t + 1e-9 >= st.start_s + f.duration_s:
                st.ended = True
                self._deactivate(f)

    def heartbeats(self, commanding: bool) -> None:
        """Heartbeats arrive from every linked module; while a command runs, setpoints are acknowledged by
        the modules that have a link and listen."""
        t = self.physics.t
        self.last_heartbeat[self.link_up] = t
        if commanding:
            self.last_ack[self.link_up & self.responsive] = t

    def acknowledge_all(self) -> None:
        """A command starts: its first setpoints count as acknowledged now."""
        self.last_ack[:] = self.physics.t

    def healthy(self, k: int) -> bool:
        """Whether team module ``k`` has a link and obeys setpoints."""
        mi = int(TEAM_TO_MODULE[k])
        return bool(self.link_up[mi] and self.responsive[mi])

    def cut_link(self, name: str) -> None:
        """The module's radio goes silent now; a team module holds where it is."""
        self.link_up[MODULES.index(name)] = False
        if name in TEAM_INDEX:
            k = TEAM_INDEX[name]
            self.freeze_p[k] = self.physics.est_pos[k].copy()

    def restore_link(self, name: str) -> None:
        self.link_up[MODULES.index(name)] = True

    def hold_failed(self) -> None:
        """Modules without a link, or that ignore setpoints, hold where their fault began."""
        if self.link_up.all() and self.responsive.all():
            return
        ph = self.physics
        for k in range(N_TEAM):
            if self.healthy(k):
                continue
            if ph.mode[k] == "flying":
                ph.u[k] = ph.pd_one(k, self.freeze_p[k])
            elif ph.mode[k] == "assembled":
                ph.twist[:] = 0.0

    def spoils(self, kind: str, module: str | None = None) -> Fault | None:
        """The active fault of ``kind`` (for ``module``) that spoils this docking attempt, if any."""
        for st in self._faults:
            f = st.fault
            if f.kind != kind or st.start_s is None or st.ended or (module is not None and f.module != module):
                continue
            if f.attempts is None or st.attempts_spoiled < f.attempts:
                st.attempts_spoiled += 1
                return f
        return None

    def watchdogs(self, failsafe: FailsafeParams, commanding: bool) -> list[Finding]:
        """Every module the watchdogs find at fault now; ``new`` the first time each failure is found."""
        ph, fs, t = self.physics, failsafe, self.physics.t
        silent = t - self.last_heartbeat > fs.link_timeout_s
        deaf = (t - self.last_ack > fs.ack_timeout_s) & self.link_up & IN_TEAM & commanding
        low = ph.remaining_wh < fs.battery_reserve_soc * ph.capacity_wh
        bad = silent | deaf | low
        if self._raised and not bad.all():
            self._raised = {key for key in self._raised if bad[MODULES.index(key[1])]}
        findings = []
        for mi in np.flatnonzero(bad):
            name = MODULES[mi]
            failure: CommandFailure
            if silent[mi]:
                failure = link_lost(name, t - self.last_heartbeat[mi], t, fs.link_timeout_s)
            elif deaf[mi]:
                failure = unresponsive(name, t - self.last_ack[mi], t)
            else:
                soc = float(ph.remaining_wh[mi] / ph.capacity_wh[mi])
                failure = low_battery(name, soc, fs.battery_reserve_soc, t)
            key = (failure.code, name)
            findings.append(Finding(name, failure, key not in self._raised))
            self._raised.add(key)
        return findings

    def _activate(self, f: Fault) -> None:
        ph = self.physics
        if f.kind == "new_object":
            self.appeared.append(f)  # the team puts it into its world
            return
        mi = MODULES.index(f.module)
        if f.kind == "link_loss":
            self.link_up[mi] = False
        elif f.kind == "unresponsive":
            self.responsive[mi] = False
        elif f.kind == "low_battery":
            ph.remaining_wh[mi] = min(ph.remaining_wh[mi], f.soc * ph.capacity_wh[mi])
        if f.kind in ("link_loss", "unresponsive") and f.module in TEAM_INDEX:
            k = TEAM_INDEX[f.module]
            self.freeze_p[k] = ph.est_pos[k]

    def _deactivate(self, f: Fault) -> None:
        mi = MODULES.index(f.module)
        if f.kind == "link_loss":
            self.link_up[mi] = True
        elif f.kind == "unresponsive":
            self.responsive[mi] = True
