"""The simulated team behind the :class:`~fleet.adapter.FleetAdapter` contract (asyncio).

A clock task on the event loop steps the :class:`~fleet.sim.team.SimTeam` in chunks of ``chunk_s``
simulated seconds (one 20 ms step by default) and yields to the loop between chunks, so the server stays
responsive: a request waits for one step of each running team, not five:

- ``speed_factor`` finite (1.0 for demos in real time, 20.0 for twenty times faster): simulated time
  is paced against the loop's clock; the team keeps flying (hovering, draining batteries) between commands.
- ``speed_factor = math.inf`` (the default, for tests and benchmarks): as fast as the machine goes while a
  command runs; between commands the clock waits, so idle time takes no simulated time. With the same seed,
  faults and command sequence every run is identical.

Telemetry frames are published at ``telemetry_hz`` of simulated time; events and command results as they
happen. If the simulation itself raised (a bug), the running command fails with a ``CommandFailure``
of code ``failed`` and the adapter refuses further commands: a caller never waits forever.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
from collections.abc import Mapping, Sequence
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from fleet.adapter import CommandHandle, CommandProgress, CommandResult, FleetAdapter, MissionSetup
from fleet.commands import Command, Dock, DriveAssembled, FlyFormation, FlySurvey, Undock
from fleet.errors import CommandAborted, CommandFailure, CommandRejected
from fleet.geometry import AssemblyGeometry
from fleet.sim.faults import Fault
from fleet.sim.params import SimParams
from fleet.sim.physics import SCOUT_PARKED_M, StartPose
from fleet.sim.team import SimTeam, start_pose_for_route
from fleet.sim.world import SimWorld
from fleet.telemetry import FleetEvent, TeamTelemetry
from planner.fence import Fence
from planner.geo import GeoOrigin
from planner.route import Route
from planner.terrain import TerrainMap

log = logging.getLogger(__name__)


class SimFleetAdapter(FleetAdapter):
    """Fleet adapter over a simulated team; see the module docstring for the clock."""

    name = "sim"

    def __init__(
        self,
        *,
        params: SimParams | None = None,
        seed: int = 0,
        start: StartPose | None = None,
        faults: Sequence[Fault | dict[str, Any]] = (),
        terrain: TerrainMap | None = None,
        geo_origin: GeoOrigin | None = None,
        speed_factor: float = math.inf,
        chunk_s: float = 0.02,
        battery_soc: Mapping[str, float] | None = None,
        start_t_s: float = 0.0,
        fence: Fence | None = None,
        world: SimWorld | None = None,
    ) -> None:
        super().__init__()
        if not (speed_factor > 0):
            raise ValueError(f"speed_factor must be positive (math.inf: as fast as possible), got {speed_factor}")
        if not (math.isfinite(chunk_s) and chunk_s > 0):
            raise ValueError(f"chunk_s must be a positive number of seconds, got {chunk_s}")
        parsed = [f if isinstance(f, Fault) else Fault.from_dict(f) for f in faults]
        self.team = SimTeam(
            params, seed=seed, start=start, faults=parsed, terrain=terrain, geo_origin=geo_origin,
            battery_soc=battery_soc, start_t_s=start_t_s, fence=fence, world=world,
        )  # fmt: skip
        self.speed_factor = float(speed_factor)
        self.chunk_steps = max(1, round(chunk_s / self.team.params.dt_s))
        self._handles: dict[int, CommandHandle] = {}
        self._task: asyncio.Task[None] | None = None
        self._wake: asyncio.Event | None = None
        self._closed = False
        self._broken: str | None = None
        self._world_points: NDArray[np.float64] | None = None
        """A mission's world as points, until :meth:`start` indexes them into the team's :class:`SimWorld`."""
        self.team.on_event = self._on_event
        self.team.on_telemetry = self._on_telemetry
        self.team.on_progress = self._on_progress
        self.team.on_finish = self._on_finish

    MISSION_OPTIONS = ("speed", "seed", "faults", "telemetry_hz")

    @classmethod
    def check_options(cls, options: dict[str, Any]) -> None:
        unknown = sorted(set(options) - set(cls.MISSION_OPTIONS))
        if unknown:
            raise ValueError(
                f"unknown simulated-fleet option(s): {', '.join(unknown)}; use {', '.join(cls.MISSION_OPTIONS)}"
            )
        for k, fault in enumerate(options.get("faults", [])):
            try:
                Fault.from_dict(fault)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"fleet_options.faults[{k}]: {exc}") from None

    @classmethod
    def for_mission(cls, options: dict[str, Any], setup: MissionSetup) -> Self:
        """A mission's simulated team: it flies by the plan's energy, flight and drive parameters, stands where
        the mission starts (or resumes, with the charge its modules had and its clock going on from the mission
        time), on the plan's map. Options: ``speed``
        (the speed factor), ``telemetry_hz``, and the constructor's ``seed`` and ``faults``."""
        options = dict(options)
        speed = options.pop("speed", 1.0)
        telemetry_hz = options.pop("telemetry_hz", None)
        p, terrain = setup.params, setup.terrain
        sim = SimParams(
            energy=p.energy, flight=p.flight, drive=p.drive, geometry=AssemblyGeometry.from_energy(p.energy)
        )
        if telemetry_hz is not None:
            sim = dataclasses.replace(sim, telemetry_hz=float(telemetry_hz))
        adapter = cls(
            **options,
            params=sim,
            speed_factor=float(speed),
            start=resume_pose(setup.route, setup.commands, setup.next_index, terrain),
            terrain=terrain,
            geo_origin=terrain.geo_origin if terrain is not None else None,
            battery_soc=setup.battery_soc,
            start_t_s=setup.start_t_s,
            fence=setup.fence,
        )
        if setup.world is not None and len(setup.world):
            adapter._world_points = setup.world  # indexed as the adapter starts, off the event loop
        return adapter

    # --- contract -----------------------------------------------------------------------------------------
    async def start(self) -> None:
        if self._closed:
            raise CommandRejected("this simulated fleet was closed; make a new one")
        if self._world_points is not None:
            # a site's cloud takes seconds to index; every live page and command waits on this loop meanwhile
            self.team.world = await asyncio.to_thread(SimWorld, self._world_points)
            self._world_points = None
        if self._task is None:
            self._wake = asyncio.Event()
            self._task = asyncio.get_running_loop().create_task(self._clock(), name="harp-sim-clock")

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.team.cancel("the simulated fleet was closed")
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for handle in list(self._handles.values()):
            if not handle.done():
                handle.finish(self._closed_result(handle))
        self._events.close()
        self._telemetry.close()

    async def submit(self, command: Command) -> CommandHandle:
        if self._closed:
            raise CommandRejected(f"{command.kind} rejected: the simulated fleet is closed")
        if self._broken is not None:
            raise CommandRejected(f"{command.kind} rejected: the simulation stopped ({self._broken})")
        if self._task is None:
            await self.start()
        cid = self._next_id()
        handle = CommandHandle(cid, command, self.team.t)
        self._handles[cid] = handle
        try:
            self.team.start(command, command_id=cid)
        except CommandRejected:
            del self._handles[cid]
            raise
        if self._wake is not None:
            self._wake.set()
        return handle

    def telemetry(self) -> TeamTelemetry:
        return self.team.telemetry()

    @property
    def active(self) -> CommandHandle | None:
        cid = self.team.active
        return None if cid is None else self._handles.get(cid)

    @property
    def sim_time_s(self) -> float:
        return self.team.t

    # --- team callbacks (on the loop's thread, inside the clock task or submit) -------------------------
    def _on_event(self, event: FleetEvent) -> None:
        self._events.publish(event)

    def _on_telemetry(self, frame: TeamTelemetry) -> None:
        self._telemetry.publish(frame)

    def _on_progress(self, command_id: int, progress: CommandProgress) -> None:
        handle = self._handles.get(command_id)
        if handle is not None:
            handle.update(progress)

    def _on_finish(self, result: CommandResult) -> None:
        handle = self._handles.pop(result.command_id, None)
        if handle is not None:
            handle.finish(result)

    def _closed_result(self, handle: CommandHandle) -> CommandResult:
        failure: CommandFailure = CommandAborted("the simulated fleet was closed", t_s=self.team.t)
        if self._broken is not None:
            failure = CommandFailure(f"the simulation stopped: {self._broken}", t_s=self.team.t)
        return CommandResult(handle.id, handle.command.kind, handle.progress.t_s, self.team.t, failure)

    # --- clock --------------------------------------------------------------------------------------------
    async def _clock(self) -> None:
        loop = asyncio.get_running_loop()
        assert self._wake is not None
        wall0, sim0 = loop.time(), self.team.t
        try:
            while True:
                if math.isinf(self.speed_factor):
                    if self.team.active is None:
                        self._wake.clear()
                        await self._wake.wait()
                        continue
                    for _ in range(self.chunk_steps):
                        self.team.step()
                        if self.team.active is None:
                            break
                    await asyncio.sleep(0)
                    continue
                for _ in range(self.chunk_steps):
                    self.team.step()
                delay = wall0 + (self.team.t - sim0) / self.speed_factor - loop.time()
                if delay < -1.0:  # the machine cannot keep up: continue from here rather than race to catch up
                    wall0, sim0 = loop.time(), self.team.t
                await asyncio.sleep(max(0.0, delay))
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # a bug in the simulation must end commands, not leave them waiting
            log.exception("simulated fleet stopped")
            self._broken = f"{type(exc).__name__}: {exc}"
            for handle in list(self._handles.values()):
                if not handle.done():
                    handle.finish(self._closed_result(handle))
            self._handles.clear()


def resume_pose(route: Route | None, commands: Sequence[Command], index: int, terrain: TerrainMap | None) -> StartPose:
    """Where the simulated team stands before ``commands[index]``: the route's start, or, when a mission
    resumes after an interruption, the start of the next command (assembled, or hovering for a flight). For
    a survey (no route), parked so that the scout stands at the survey's home."""
    command = commands[index]

    def ground_z(x: float, y: float) -> float:
        return 0.0 if terrain is None else terrain.ground_height_m(x, y, 0.0)

    if isinstance(command, FlySurvey):
        x, y = command.home_xy_m if command.home_xy_m is not None else (float(v) for v in command.waypoints[0])
        return StartPose(x + SCOUT_PARKED_M, y, ground_z(x, y), 0.0)
    if index == 0:
        assert route is not None
        return start_pose_for_route(route)

    if isinstance(command, DriveAssembled):
        p = command.path
        d = p[min(1, len(p) - 1), :2] - p[0, :2]
        heading = math.degrees(math.atan2(d[1], d[0])) if np.hypot(*d) > 1e-9 else 0.0
        return StartPose(float(p[0, 0]), float(p[0, 1]), float(p[0, 2]), heading)
    if isinstance(command, Undock):
        return StartPose(command.x, command.y, ground_z(command.x, command.y), command.heading_deg)
    if isinstance(command, FlyFormation):
        x, y, z = (float(v) for v in command.path[0])
        return StartPose(x, y, ground_z(x, y), command.heading_deg, flying_altitude_m=z)
    assert isinstance(command, Dock)
    previous = commands[index - 1]
    z = ground_z(command.x, command.y)
    altitude = float(previous.path[-1, 2]) if isinstance(previous, FlyFormation) else z + 3.0
    return StartPose(command.x, command.y, z, command.heading_deg, flying_altitude_m=max(altitude, z + 1.0))
