"""The fleet adapter contract over MAVLink: one PX4 vehicle per module (paper, "End-to-End Outdoor Field
Demonstration": companion computers talk to PX4 through MAVLink).

.. code-block:: python

    fleet = create_adapter(
        "mavlink",
        connections={"payload": "udpin:0.0.0.0:14546", "rover1": "serial:/dev/ttyUSB0:921600", ...},
        geo_origin="36.0014,-78.9382,120",      # the map's geo origin (or terrain=TerrainMap with one)
    )

How it works (see :mod:`fleet.mavlink.behaviours` for the team controllers):

- One :class:`~fleet.mavlink.transport.MavlinkLink` per module, each with its own I/O thread; received
  messages reach the loop through ``call_soon_threadsafe``. Nothing blocks the event loop.
- A control task runs at ``setpoint_hz`` (wall clock, 20 Hz by default; PX4's offboard mode needs more than
  2 Hz): it sends this adapter's HEARTBEAT (1 Hz), runs the watchdogs, streams every module's current target
  (SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT), publishes telemetry at ``telemetry_hz`` and wakes the running
  behaviour.
- **Link health**: a module whose HEARTBEAT has not arrived for ``link_timeout_s`` (wall) is ``link: lost``;
  a ``fault_raised`` event and a :class:`~fleet.errors.LinkLost` failure of the running command follow within
  ``link_timeout_s + 1 / setpoint_hz``. The other modules then hold: flying ones hover where they are, the
  assembled vehicle stops. Below ``battery_reserve_soc`` the failure is :class:`~fleet.errors.LowBattery`.
- **Time**: the adapter's clock (``t_s``, events, command time bounds, ramps) is vehicle time, ``time_scale``
  vehicle seconds per wall second: 1 for real vehicles, the simulation's speed factor for simulated ones.
  Link and protocol timeouts are wall seconds.
- Each module's EKF origin (GPS_GLOBAL_ORIGIN, asked for with MAV_CMD_REQUEST_MESSAGE) turns its
  LOCAL_POSITION_NED into the map frame and the flight setpoints into SET_POSITION_TARGET_LOCAL_NED; a vehicle
  that never tells it is flown by SET_POSITION_TARGET_GLOBAL_INT from GLOBAL_POSITION_INT (``start()`` waits
  ``connect_timeout_s`` for it).
- The team's state: assembled (locks engaged) is known from the lock acknowledgements; at start it is read
  from the geometry (every module on the ground and the rovers in the docking geometry around the payload)
  unless ``assembled`` says it.
- **At connect**, before any command: each PX4's events metadata is read (so refusals quote PX4's reasons,
  :mod:`fleet.mavlink.events`); the ``parameters`` the team depends on (:data:`TEAM_PX4_PARAMETERS`) are set
  and read back; a lock host whose parameters disable the locks as wired is given them and named (PX4
  applies them at boot); a module failing its pre-arm checks is named. Any of these stops the start.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import math
import time
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from fleet.adapter import CommandHandle, FleetAdapter, MissionSetup
from fleet.commands import Abort, Command, Dock, DriveAssembled, FlyFormation, FlySurvey, Hold, Resume, Undock
from fleet.docking import DockingCriteria, docking_positions, formation_centre
from fleet.errors import (
    CommandAborted,
    CommandFailure,
    CommandRejected,
    FenceNotSet,
    LeftOffboard,
    LocksNotReady,
    NotArmable,
    ParametersNotSet,
)
from fleet.geofence import FenceWatch
from fleet.geometry import MODULES, ROVERS, TEAM, AssemblyGeometry
from fleet.mavlink import behaviours
from fleet.mavlink.client import DriveTarget, FlightTarget, ModuleClient, Target
from fleet.mavlink.control import TeamControlParams
from fleet.mavlink.frames import MapFrame
from fleet.mavlink.missions import FlyMission, fence_items, fence_matches, mission_length_m, survey_mission
from fleet.mavlink.protocol import MAV, LockWiring, MissionItem, adapter_connections, result_name, system_id
from fleet.mavlink.transport import Endpoint, MavlinkLink
from fleet.runs import CommandLifecycle, CommandRun, check_mode, link_lost, low_battery, time_bound_s
from fleet.telemetry import EventKind, FleetEvent, ModuleMode, ModuleTelemetry, TeamTelemetry
from planner.energy import EnergyParams
from planner.fence import Fence
from planner.geo import GeoOrigin, local_to_geodetic
from planner.terrain import TerrainMap

log = logging.getLogger(__name__)
METADATA_ATTEMPTS = 3
"""How many times the events metadata is asked for before the adapter goes on without it."""
ARM_WAIT_S = 15.0
"""How long (wall s) arming retries while the vehicle answers TEMPORARILY_REJECTED (PX4 before it is ready)."""
TEAM_PX4_PARAMETERS: dict[str, float] = {"COM_OBL_RC_ACT": 5.0}
"""PX4 parameters the adapter sets on every module at connect (the ``parameters`` option replaces them):
``COM_OBL_RC_ACT`` 5, hold on offboard loss. PX4's default (0, position mode, which without RC falls back
further) suits a pilot with sticks; a module of a team whose adapter went silent must stop where it is, not
fly a fallback of its own through its teammates."""
FloatArray = NDArray[np.float64]
Behaviour = Callable[[Any, Any], Awaitable[dict[str, Any]]]
ASK_AGAIN_S = 3.0
"""While connecting, how often (wall s) a module's EKF origin and home are asked for again until it says them."""
DEFAULT_SOURCE_SYSTEM = 245
"""This adapter's MAVLink system id (a ground-control system; QGroundControl uses 255)."""
_BEHAVIOURS: dict[type[Command], Behaviour] = {
    DriveAssembled: behaviours.drive_assembled,
    Undock: behaviours.undock,
    FlyFormation: behaviours.fly_formation,
    Dock: behaviours.dock,
}


@dataclass
class _Run(CommandRun):
    """A command the adapter executes: its behaviour runs as a task on the event loop."""

    handle: CommandHandle | None = None
    task: asyncio.Task[None] | None = None
    failure: CommandFailure | None = None
    """Why the task was cancelled (a watchdog, an abort, closing)."""


def _geo_origin(value: GeoOrigin | dict[str, Any] | str | None, terrain: TerrainMap | None) -> GeoOrigin:
    if isinstance(value, GeoOrigin):
        return value
    if isinstance(value, dict):
        return GeoOrigin.from_dict(value)
    if isinstance(value, str):
        return GeoOrigin.parse(value)
    if terrain is not None and terrain.geo_origin is not None:
        return terrain.geo_origin
    raise ValueError("the MAVLink adapter needs the map's geo origin: pass geo_origin=, or terrain= with one")


def _geoid_height(value: float | None, geo_origin: object, terrain: TerrainMap | None) -> float:
    """The map heights' offset from PX4's AMSL altitudes: ``value`` if given, else the map's own tie
    (:attr:`TerrainMap.amsl`: EGM96's N for ellipsoidal heights, 0 for gravity-related ones), else 0 (a geo
    origin given by its altitude above mean sea level, as the vehicles report it)."""
    if value is not None:
        return float(value)
    tie = terrain.amsl if terrain is not None and geo_origin is None else None
    if tie is None:
        return 0.0
    if tie.offset_m is None:
        raise ValueError(f"the map's heights cannot be tied to PX4's AMSL altitudes ({tie.basis}): give geoid_height_m")
    return tie.offset_m


class MavlinkFleetAdapter(FleetAdapter):
    """Fleet adapter over MAVLink vehicles; see the module docstring.

    ``connections`` maps module names to connection strings (default: ``udpin:127.0.0.1:(14540 + k)`` for
    module ``k``, the simulated vehicles' ports). Every module of :data:`fleet.geometry.TEAM` is needed; the
    scout is optional. ``systems`` overrides the MAVLink system ids (default: ``k + 1``).
    """

    name = "mavlink"

    FROM_SETUP = ("terrain", "energy", "start_t_s", "fence")

    @classmethod
    def for_mission(cls, options: dict[str, Any], setup: MissionSetup) -> Self:
        """A mission's MAVLink team: its geo origin from the plan's map (unless the options name one), the
        plan's energy parameters (its batteries and reserves), and the options as the constructor takes them."""
        from_setup = {"terrain": setup.terrain, "energy": setup.params.energy, "start_t_s": setup.start_t_s}
        return cls(**{**from_setup, "fence": setup.fence, **options})

    def __init__(
        self,
        *,
        connections: Mapping[str, str] | None = None,
        systems: Mapping[str, int] | None = None,
        geo_origin: GeoOrigin | dict[str, Any] | str | None = None,
        terrain: TerrainMap | None = None,
        geoid_height_m: float | None = None,
        time_scale: float = 1.0,
        setpoint_hz: float = 20.0,
        telemetry_hz: float = 10.0,
        link_timeout_s: float = 3.0,
        ack_timeout_s: float = 1.0,
        command_retries: int = 3,
        mission_timeout_s: float = 1.5,
        mission_retries: int = 5,
        connect_timeout_s: float = 10.0,
        locks: LockWiring | dict[str, Any] | None = None,
        control: TeamControlParams | dict[str, Any] | None = None,
        assembled: bool | None = None,
        team: bool = True,
        source_system: int = DEFAULT_SOURCE_SYSTEM,
        source_component: int = MAV.MAV_COMP_ID_MISSIONPLANNER,
        energy: EnergyParams | None = None,
        parameters: Mapping[str, float] | None = None,
        start_t_s: float = 0.0,
        fence: Fence | None = None,
    ) -> None:
        super().__init__()
        self.fence = fence or None
        """The site's geofence: uploaded to every module at connect and read back, and watched on telemetry."""
        self._fence_watch = FenceWatch(fence) if fence else None
        if not (isinstance(start_t_s, (int, float)) and math.isfinite(start_t_s) and start_t_s >= 0):
            raise ValueError(f"start_t_s must be a finite number of seconds >= 0, got {start_t_s!r}")
        self.start_t_s = float(start_t_s)
        """Where the adapter's clock starts (s): a resumed mission's time goes on from its first part's."""
        for label, value in (("time_scale", time_scale), ("setpoint_hz", setpoint_hz), ("telemetry_hz", telemetry_hz)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive number, got {value!r}")
        if setpoint_hz <= 2.0:
            raise ValueError(f"setpoint_hz must exceed the 2 Hz PX4's offboard mode needs, got {setpoint_hz}")
        for label, value in (("link_timeout_s", link_timeout_s), ("ack_timeout_s", ack_timeout_s)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a positive number of seconds, got {value!r}")
        chosen = dict(connections) if connections is not None else adapter_connections()
        unknown = sorted(set(chosen) - set(MODULES))
        if unknown:
            raise ValueError(
                f"unknown module(s) in connections: {', '.join(unknown)}; modules are {', '.join(MODULES)}"
            )
        missing = [m for m in TEAM if m not in chosen]
        self.team = bool(team)
        """False: only the modules of ``connections`` (a scout, one test vehicle); team commands are refused."""
        if missing and self.team:
            raise ValueError(f"connections must include every team module; missing {', '.join(missing)}")
        for url in chosen.values():
            Endpoint.parse(url)  # a bad connection string is a configuration error, found before anything opens
        self.frame = MapFrame(_geo_origin(geo_origin, terrain), _geoid_height(geoid_height_m, geo_origin, terrain))
        self.terrain = terrain
        self.time_scale = float(time_scale)
        self.setpoint_hz = float(setpoint_hz)
        self.telemetry_hz = float(telemetry_hz)
        self.link_timeout_s = float(link_timeout_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.locks = LockWiring.from_value(locks)
        self.parameters = _parameters(TEAM_PX4_PARAMETERS if parameters is None else parameters)
        """PX4 parameters set on every PX4 module at connect (a module without the parameter is left alone)."""
        self.control = TeamControlParams.from_value(control)
        self.energy = energy or EnergyParams()
        self.geometry = AssemblyGeometry.from_energy(self.energy)
        self.docking = DockingCriteria()
        self._assembled_option = assembled
        self._source = (int(source_system), int(source_component))
        self._systems = {m: int((systems or {}).get(m, system_id(m))) for m in chosen}
        self._client_options: dict[str, Any] = {
            "ack_timeout_s": float(ack_timeout_s),
            "retries": int(command_retries),
            "mission_timeout_s": float(mission_timeout_s),
            "mission_retries": int(mission_retries),
        }
        self._urls = chosen
        self.clients: dict[str, ModuleClient] = {}
        self.targets: dict[str, Target] = {}
        self.offboard: dict[str, int] = {}
        """Modules this adapter put in OFFBOARD, with their heartbeat count then: one that reports another mode
        after that left offboard control on its own (a PX4 failsafe), and fails the command it serves."""
        self.assembled = False
        self.lock_state = [False] * 4
        self.ground_ref_m = 0.0
        self._life: CommandLifecycle[_Run] = CommandLifecycle(
            self._emit_event, lambda: self.t_s, self._energy_by_module
        )
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task[None] | None = None
        self._tick_future: asyncio.Future[None] | None = None
        self._tick_dt = 0.0
        self._t0 = time.monotonic()
        self._closed = False
        self._seq = 0
        self._raised: set[tuple[str, str]] = set()
        self._next_heartbeat = 0.0
        self._next_frame = 0.0

    # ======================================================================================================
    # the contract
    # ======================================================================================================
    async def start(self) -> None:
        if self._closed:
            raise CommandRejected("this MAVLink fleet was closed; make a new one")
        if self._task is not None:
            return
        self._loop = asyncio.get_running_loop()
        for name, url in self._urls.items():
            link = MavlinkLink(
                url,
                source_system=self._source[0],
                source_component=self._source[1],
                on_messages=functools.partial(self._from_link, name),
                expected_system=self._systems[name],
                name=name,
            )
            capacity = self.energy.module("rover" if name in ROVERS else name).battery_wh
            self.clients[name] = ModuleClient(
                name, self._systems[name], link, self.frame, capacity_wh=capacity, **self._client_options
            )
        try:
            await asyncio.to_thread(self._open_links)
        except OSError as exc:
            await asyncio.to_thread(self._close_links)
            self._closed = True
            raise ValueError(f"cannot open the MAVLink connections: {exc}") from exc
        self._t0 = time.monotonic()
        self._tick_future = self._loop.create_future()
        self._task = self._loop.create_task(self._control_loop(), name="harp-mavlink-control")
        await self._await_modules()
        await self._read_events_metadata()
        try:
            self._check_armable()
            await self._set_parameters()
            await self._check_lock_parameters()
            await self._upload_fence()
        except (NotArmable, LocksNotReady, ParametersNotSet, FenceNotSet):
            await self.close()
            raise
        self._read_assembly()

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        run = self._run
        if run is not None and run.task is not None:
            run.failure = CommandAborted("the MAVLink fleet was closed", t_s=self.t_s)
            run.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await run.task
        await self._hand_over_offboard()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        await asyncio.to_thread(self._close_links)
        self._events.close()
        self._telemetry.close()

    async def submit(self, command: Command) -> CommandHandle:
        if self._closed:
            raise CommandRejected(f"{command.kind} rejected: the MAVLink fleet is closed")
        if self._task is None:
            await self.start()
        if isinstance(command, FlySurvey):
            command = self._survey_mission(command)
        handle = CommandHandle(self._next_id(), command, self.t_s)
        if isinstance(command, Hold):
            return self._hold(handle)
        if isinstance(command, Resume):
            return self._resume(handle)
        if isinstance(command, Abort):
            return self._abort(handle)
        self._check_can_start(command)
        if isinstance(command, FlyMission):
            modules: tuple[str, ...] = (command.module,)
            behaviour: Behaviour = self._fly_mission
        else:
            modules, behaviour = TEAM, _BEHAVIOURS[type(command)]
        run = self._life.open(self._new_run(handle, modules))
        self._start_task(run, behaviour)
        return handle

    def telemetry(self) -> TeamTelemetry:
        return self._frame()

    @property
    def active(self) -> CommandHandle | None:
        return None if self._run is None else self._run.handle

    @property
    def _run(self) -> _Run | None:
        return self._life.run

    @property
    def t_s(self) -> float:
        """The adapter's clock: vehicle seconds since start (``time_scale`` per wall second), from ``start_t_s``."""
        return self.start_t_s + (time.monotonic() - self._t0) * self.time_scale

    def link_stats(self) -> dict[str, dict[str, Any]]:
        """Per module: what its link received, sent and dropped (see :class:`LinkStats`)."""
        return {name: c.stats.to_dict() for name, c in self.clients.items()}

    # --- missions (the mission protocol, for a module of one's choice) -----------------------------------------
    async def upload_mission(self, module: str, items: Sequence[MissionItem]) -> None:
        """Upload ``items`` to ``module`` (MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK)."""
        await self._connected(module).upload_mission(list(items))

    async def download_mission(self, module: str) -> list[MissionItem]:
        """The mission stored on ``module``."""
        return await self._connected(module).download_mission()

    # --- single modules, by hand (arming, modes, takeoff, landing, locks) -------------------------------------
    async def arm(self, module: str, arm: bool = True) -> None:
        """Arm (or disarm) ``module``: MAV_CMD_COMPONENT_ARM_DISARM, which must be accepted (a refusal quotes
        the vehicle's reason). From any prior mode: a module sitting in OFFBOARD without this adapter's
        setpoints (PX4 returns there after an offboard flight ends in a landing) is switched to hold first,
        since PX4 refuses to arm there."""
        client = self._connected(module)
        if not arm:
            self.offboard.pop(module, None)
        elif client.mode == "OFFBOARD" and module not in self.targets:
            await self.set_mode(module, "AUTO.LOITER")
        if arm:
            await _arm_when_ready(client)
        else:
            await client.command_ok(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,))

    async def set_mode(self, module: str, mode: str) -> None:
        """Switch ``module`` to a PX4 mode (``OFFBOARD``, ``AUTO.LOITER``, ``AUTO.MISSION``...)."""
        if mode != "OFFBOARD":
            self.offboard.pop(module, None)
        client = self._connected(module)
        result = await client.set_mode(mode)
        if result != MAV.MAV_RESULT_ACCEPTED:
            raise CommandFailure(f"{module} refused mode {mode}: {result_name(result)}", module=module)
        if mode == "OFFBOARD":
            self.offboard[module] = client.heartbeats

    async def takeoff(self, module: str, altitude_m: float, *, climb_within_s: float = 10.0) -> None:
        """MAV_CMD_NAV_TAKEOFF to map height ``altitude_m`` (sent as AMSL through the geo origin), confirmed by
        the climb: PX4 accepts a takeoff it will not fly (disarmed, say), so accepted is not enough; no
        0.3 m of climb within ``climb_within_s`` (vehicle seconds) is a :class:`CommandFailure`."""
        client = self._connected(module)
        p = self.estimate(module)[0]
        amsl = self.frame.to_global((float(p[0]), float(p[1]), float(altitude_m)))[2]
        params = (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, amsl)
        await client.command_ok(MAV.MAV_CMD_NAV_TAKEOFF, params)
        ground = float(p[2])
        deadline = time.monotonic() + climb_within_s / self.time_scale
        while float(self.estimate(module)[0][2]) < ground + 0.3:
            if time.monotonic() > deadline:
                said = client.said_since(deadline - climb_within_s / self.time_scale)
                raise CommandFailure(
                    f"{module} accepted the takeoff but did not climb (armed: {client.armed}, mode: {client.mode})"
                    + (f": {'; '.join(said)}" if said else ""),
                    module=module,
                    detail={"armed": client.armed, "mode": client.mode, "vehicle_said": said},
                )
            await asyncio.sleep(0.05)

    async def land(self, module: str) -> None:
        """MAV_CMD_NAV_LAND where ``module`` is."""
        params = (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan)
        self.offboard.pop(module, None)
        await self._connected(module).command_ok(MAV.MAV_CMD_NAV_LAND, params)

    def _connected(self, module: str) -> ModuleClient:
        if self._task is None:
            raise CommandRejected("start the adapter first")
        if module not in self.clients:
            raise CommandRejected(f"{module} is not connected (connections: {', '.join(self.clients)})")
        return self.clients[module]

    # ======================================================================================================
    # what behaviours use (see fleet.mavlink.behaviours)
    # ======================================================================================================
    def client(self, name: str) -> ModuleClient:
        return self.clients[name]

    def estimate(self, name: str) -> tuple[FloatArray, FloatArray, float]:
        """A module's position (m, extrapolated to now), velocity (m/s) and yaw (rad) in the map frame."""
        return self.clients[name].estimate(scale=self.time_scale)

    def set_target(self, name: str, target: Target) -> None:
        self.targets[name] = target

    def clear_target(self, name: str) -> None:
        self.targets.pop(name, None)

    def hold_target(self, name: str, position: FloatArray, yaw_rad: float) -> None:
        self.targets[name] = FlightTarget(np.asarray(position, dtype=np.float64).copy(), None, yaw_rad)

    def set_phase(self, phase: str, fraction: float) -> None:
        run = self._run
        if run is not None:
            run.set_phase(phase, fraction)

    async def tick(self) -> float:
        """Wait for the next control tick (while held, for the resume); returns the vehicle time elapsed (s)."""
        run = self._run
        while True:
            assert self._tick_future is not None
            await asyncio.shield(self._tick_future)  # a cancelled behaviour must not cancel the shared tick
            if run is None or not run.held:
                break
        dt = self._tick_dt
        overdue = None if run is None else run.overdue(dt, self.t_s)
        if overdue is not None:
            raise overdue
        return dt

    async def wait_s(self, seconds: float) -> None:
        """Let ``seconds`` of vehicle time pass (streaming the current targets)."""
        waited = 0.0
        while waited < seconds:
            waited += await self.tick()

    async def engage_offboard(self, modules: Sequence[str]) -> None:
        """Switch ``modules`` to OFFBOARD and arm them, once their setpoints have been streaming a moment."""
        for _ in range(3):
            await self.tick()
        await asyncio.gather(*(self._offboard_and_arm(m) for m in modules))

    async def _offboard_and_arm(self, module: str) -> None:
        client = self.clients[module]
        for _ in range(5):
            result = await client.set_mode("OFFBOARD")
            if result == MAV.MAV_RESULT_ACCEPTED:
                self.offboard[module] = client.heartbeats
                break
            if result != MAV.MAV_RESULT_TEMPORARILY_REJECTED:
                raise CommandFailure(f"{module} refused OFFBOARD: {result_name(result)}", module=module)
            await self.tick()
        else:
            raise CommandFailure(f"{module} kept refusing OFFBOARD (setpoints not arriving?)", module=module)
        await _arm_when_ready(client)

    async def command_all(self, modules: Sequence[str], command: int, params: Sequence[float]) -> None:
        for m in modules:  # every command the behaviours send to a group takes it out of offboard control
            self.offboard.pop(m, None)
        await asyncio.gather(*(self.clients[m].command_ok(command, params) for m in modules))

    async def set_all_locks(self, engage: bool) -> tuple[bool, ...]:
        """Engage or release the four locks (one command at a time); which ones ended engaged."""
        for k, rover in enumerate(ROVERS):
            host = self.locks.host_of(rover)
            command, params = self.locks.command_for(k, engage)
            result = await self.clients[host].command(command, params)
            if not engage and result != MAV.MAV_RESULT_ACCEPTED:
                raise CommandFailure(f"{rover}'s lock did not release: {result_name(result)}", module=rover)
            self.lock_state[k] = engage and result == MAV.MAV_RESULT_ACCEPTED
        if not engage:
            self.assembled = False
        return tuple(self.lock_state)

    def emit(self, kind: EventKind, module: str | None, data: dict[str, Any]) -> None:
        """An event of the running command (or of none)."""
        self._emit_event(kind, self._life.run_id, module, data)

    def _emit_event(self, kind: EventKind, command_id: int | None, module: str | None, data: dict[str, Any]) -> None:
        self._seq += 1
        self._events.publish(FleetEvent(self._seq, self.t_s, kind, command_id, module, data))

    def _energy_by_module(self) -> dict[str, float]:
        return {name: c.energy_wh for name, c in self.clients.items()}

    def rover_centre(self) -> FloatArray:
        return formation_centre(np.array([self.estimate(r)[0][:2] for r in ROVERS]))

    def max_speed(self, modules: Sequence[str]) -> float:
        return max((float(np.linalg.norm(self.estimate(m)[1])) for m in modules), default=0.0)

    def link_ok(self, name: str) -> bool:
        client = self.clients.get(name)
        hb = None if client is None else client.heartbeat_wall
        return hb is not None and time.monotonic() - hb <= self.link_timeout_s

    def ground_z(self, x: float, y: float) -> float:
        """Ground height (m) at ``(x, y)``: the map's where known, else where the team last stood."""
        return self.ground_ref_m if self.terrain is None else self.terrain.ground_height_m(x, y, self.ground_ref_m)

    def safe_to_land(self, x: float, y: float) -> bool:
        return self.terrain is not None and self.terrain.safe_to_land(x, y)

    # ======================================================================================================
    # commands
    # ======================================================================================================
    def _survey_mission(self, cmd: FlySurvey) -> FlyMission:
        """The survey as PX4 flies it: a mission from where the scout stands (its home), altitudes relative."""
        if "scout" not in self.clients:
            raise CommandRejected("fly_survey rejected: no scout is connected")
        home = self.estimate("scout")[0]
        items = survey_mission(cmd.waypoints, cmd.altitude_m, self.frame, home_m=home, speed_mps=cmd.speed_mps)
        return FlyMission(module="scout", items=tuple(items), speed_mps=cmd.speed_mps, timeout_s=cmd.timeout_s)

    def _check_can_start(self, command: Command) -> None:
        self._life.check_idle(command)
        if isinstance(command, FlyMission):
            if command.module not in self.clients or not self.link_ok(command.module):
                raise CommandRejected(f"fly_mission rejected: {command.module} is not connected")
            return
        if type(command) not in _BEHAVIOURS:
            raise CommandRejected(f"unknown command {type(command).__name__}")
        if not self.team:
            raise CommandRejected(
                f"{command.kind} needs the whole team; this adapter connects {', '.join(self.clients)}"
            )
        lost = [m for m in TEAM if not self.link_ok(m)]
        if lost:
            raise CommandRejected(f"{command.kind} rejected: no link to {', '.join(lost)}")
        check_mode(command, all_assembled=self.assembled, any_assembled=self.assembled)
        if isinstance(command, DriveAssembled):
            here = self.estimate("payload")[0][:2]
            away = float(np.hypot(*(command.path[0, :2] - here)))
            if away > self.control.start_tolerance_m:
                raise CommandRejected(
                    f"drive_assembled rejected: the team is {away:.1f} m from the drive's start "
                    f"(at most {self.control.start_tolerance_m} m); move it there first"
                )

    def _new_run(self, handle: CommandHandle, modules: tuple[str, ...]) -> _Run:
        command = handle.command
        bound = self._time_bound(command)
        return _Run(handle.id, command, self.t_s, bound, self._energy_by_module(), modules, handle=handle)

    def _start_task(self, run: _Run, behaviour: Behaviour) -> None:
        assert self._loop is not None
        run.task = self._loop.create_task(self._execute(run, behaviour), name=f"harp-mavlink-{run.command.kind}")

    async def _execute(self, run: _Run, behaviour: Behaviour) -> None:
        failure: CommandFailure | None = None
        data: dict[str, Any] = {}
        try:
            data = await behaviour(self, run.command) or {}
        except asyncio.CancelledError:
            failure = run.failure or CommandAborted(f"{run.command.kind} aborted", t_s=self.t_s)
        except CommandFailure as exc:
            failure = exc
        except Exception as exc:  # a bug must end the command, not leave its caller waiting
            log.exception("MAVLink behaviour %s failed", run.command.kind)
            failure = CommandFailure(f"the MAVLink adapter failed: {type(exc).__name__}: {exc}")
        if failure is not None and failure.t_s == 0.0:
            failure.t_s = self.t_s
        self._hold_all()
        result = self._life.finish(run, failure, data)
        assert run.handle is not None
        run.handle.finish(result)

    def _fail(self, run: _Run, failure: CommandFailure) -> None:
        """End ``run`` with ``failure``: its task is cancelled and finishes it."""
        if run.failure is None and run.task is not None and not run.task.done():
            run.failure = failure
            run.task.cancel()

    def _instant(self, handle: CommandHandle, data: dict[str, Any]) -> CommandHandle:
        handle.finish(self._life.instant(handle.id, handle.command, data))
        return handle

    def _hold(self, handle: CommandHandle) -> CommandHandle:
        if self._life.hold() is not None:
            self._hold_all()
        run = self._run
        return self._instant(handle, {"held": None if run is None else run.id})

    def _resume(self, handle: CommandHandle) -> CommandHandle:
        return self._instant(handle, {"resumed": self._life.resume().id})

    def _abort(self, handle: CommandHandle) -> CommandHandle:
        safe_stop = self._new_run(handle, TEAM)
        self._life.abort(safe_stop, self._fail)
        self._start_task(safe_stop, _safe_stop)
        return handle

    def _hold_all(self) -> None:
        """Flying modules hover where they are; the assembled vehicle stands still."""
        for name, client in self.clients.items():
            if client.flying:
                p, _, yaw = self.estimate(name)
                self.hold_target(name, p, yaw)
            elif self.assembled and name in ROVERS:
                self.targets[name] = DriveTarget(0.0, 0.0)

    def _time_bound(self, command: Command) -> float:
        nominal = None
        if isinstance(command, FlyMission):
            nominal = mission_length_m(list(command.items), self.frame) / command.speed_mps + 60.0
        return time_bound_s(
            command, self.energy, self.control, max_attempts=self.docking.max_attempts, nominal_s=nominal
        )

    async def _fly_mission(self, ctl: MavlinkFleetAdapter, cmd: FlyMission) -> dict[str, Any]:
        """Upload, arm, MISSION_START, and follow MISSION_CURRENT / MISSION_ITEM_REACHED to the end."""
        client = self.clients[cmd.module]
        self.set_phase("uploading", 0.0)
        await client.upload_mission(list(cmd.items))
        client.reached.clear()
        self.set_phase("arming", 0.0)
        await _arm_when_ready(client)  # PX4 refuses for a while after boot, until its estimator has converged
        last = len(cmd.items) - 1
        await client.command_ok(MAV.MAV_CMD_MISSION_START, (0.0, float(last)))
        lands = cmd.items[-1].command in (MAV.MAV_CMD_NAV_LAND, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        while True:
            await self.tick()
            self.set_phase(f"item {max(0, min(client.mission_current, last))}", len(client.reached) / len(cmd.items))
            if last in client.reached and (not lands or client.on_ground):
                return {"items_reached": sorted(client.reached), "items": len(cmd.items)}

    # ======================================================================================================
    # links, control loop, watchdogs, telemetry
    # ======================================================================================================
    def _open_links(self) -> None:
        for client in self.clients.values():
            client.link.open()

    def _close_links(self) -> None:
        for client in self.clients.values():
            client.link.close()

    def _from_link(self, name: str, messages: list[Any]) -> None:
        """On a link's I/O thread: hand the batch to the loop."""
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(self._receive, name, messages)

    def _receive(self, name: str, messages: list[Any]) -> None:
        client = self.clients.get(name)
        if client is None or self._closed:
            return
        for msg in messages:
            client.receive(msg)

    async def _await_modules(self) -> None:
        """Wait (at most ``connect_timeout_s``) for every module's heartbeat, position, state, EKF origin and home."""
        deadline = time.monotonic() + self.connect_timeout_s
        asked_at: dict[str, float] = {}
        while time.monotonic() < deadline:
            now = time.monotonic()
            for name, client in self.clients.items():
                heard = client.heartbeat_wall is not None
                unknown = client.local is None or client.home is None
                if not heard or not unknown or now < asked_at.get(name, now):
                    continue
                asked_at[name] = now + ASK_AGAIN_S
                task = asyncio.get_running_loop().create_task(self._ask_origin(client))
                task.add_done_callback(lambda t: t.exception() if not t.cancelled() else None)
            ready = all(
                c.heartbeat_wall is not None
                and c.position is not None
                and c.landed_state != MAV.MAV_LANDED_STATE_UNDEFINED
                and c.local is not None
                and c.home is not None
                for c in self.clients.values()
            )
            if ready:
                return
            await asyncio.sleep(0.05)
        quiet = [n for n, c in self.clients.items() if c.heartbeat_wall is None]
        if quiet:
            log.warning("no heartbeat from %s within %.1f s", ", ".join(quiet), self.connect_timeout_s)

    async def _hand_over_offboard(self) -> None:
        """Before the links close, modules still under offboard control are switched to hold (AUTO.LOITER): a
        closing adapter must not leave them to PX4's offboard-loss failsafe."""
        held = [m for m in self.offboard if m in self.clients and self.link_ok(m)]
        self.offboard.clear()
        if held and self._task is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(
                    asyncio.gather(*(self.clients[m].set_mode("AUTO.LOITER") for m in held), return_exceptions=True),
                    timeout=2.0 * self.clients[held[0]].ack_timeout_s,
                )

    async def _read_events_metadata(self) -> None:
        """Read each PX4's events metadata (once per firmware: the others find it cached), so that refusals
        quote the vehicle's own reasons. A vehicle without it still flies; its refusals quote STATUSTEXT only."""
        for client in self.clients.values():
            if client.autopilot != MAV.MAV_AUTOPILOT_PX4:
                continue
            for attempt in range(1, METADATA_ATTEMPTS + 1):  # a busy or lossy link misses an answer now and then
                try:
                    catalog = await client.load_events_metadata()
                    log.info("%s: events metadata read (%d events)", client.name, len(catalog))
                    break
                except CommandFailure as exc:
                    if attempt == METADATA_ATTEMPTS:
                        log.info("%s: no events metadata (%s); its refusals quote STATUSTEXT only", client.name, exc)

    async def _set_parameters(self) -> None:
        """Set :attr:`parameters` on every PX4 module, each read back; refuse to start when one does not take."""
        refused = []
        for client in self.clients.values():
            if client.autopilot != MAV.MAV_AUTOPILOT_PX4:
                continue
            for name, want in self.parameters.items():
                value = await client.read_param(name)
                if value is None or value == want:
                    continue  # no such parameter on this firmware, or already so
                echoed = await client.set_param(name, want)
                if echoed != want:
                    refused.append(f"{client.name} kept {name} = {'no answer' if echoed is None else f'{echoed:g}'}")
                else:
                    log.info("%s: set %s = %g (was %g)", client.name, name, want, value)
        if refused:
            raise ParametersNotSet(
                f"the team needs {', '.join(f'{n} = {v:g}' for n, v in self.parameters.items())}, but "
                + "; ".join(refused),
                detail={"refused": refused, "needed": self.parameters},
            )

    async def _upload_fence(self) -> None:
        """Upload the site's fence to every module (MAV_MISSION_TYPE_FENCE) and read it back; refuse to start,
        naming the module, when one refuses it or holds another. Without a site fence the vehicles' own stay."""
        if self.fence is None:
            return
        items = fence_items(self.fence, self.frame)
        for client in self.clients.values():
            try:
                await client.upload_mission(items, mission_type=MAV.MAV_MISSION_TYPE_FENCE)
                stored = await client.download_mission(mission_type=MAV.MAV_MISSION_TYPE_FENCE)
            except CommandFailure as exc:
                message = f"{client.name} did not take the site's geofence: {exc}"
                raise FenceNotSet(message, module=client.name) from None
            if not fence_matches(items, stored):
                raise FenceNotSet(
                    f"{client.name} read back another geofence ({len(stored)} items for the {len(items)} sent)",
                    module=client.name,
                )
            log.info("%s: geofence uploaded and read back (%d vertices)", client.name, len(items))

    async def _check_lock_parameters(self) -> None:
        """Refuse to start when a lock host's parameters disable the locks as wired (a host that has no such
        parameter, not a PX4, is not judged). The adapter sets them, but PX4 reads them when it boots: the
        operator reboots the hosts and connects again."""
        needed = self.locks.px4_parameters()
        hosts = sorted({self.locks.host_of(r) for r in ROVERS} & set(self.clients))
        wrong, set_now = [], []
        for host in hosts:
            for name, want in needed.items():
                value = await self.clients[host].read_param(name)
                if value is not None and value != want:
                    wrong.append(f"{host} has {name} = {value:g}")
                    if await self.clients[host].set_param(name, want) == want:
                        set_now.append(host)
        if wrong:
            done = (
                f"the adapter set it on {', '.join(set_now)}, which take it when they boot: reboot them (disarmed) "
                "and connect again"
                if set_now
                else "set " + ", ".join(f"{n} = {v:g}" for n, v in needed.items()) + " on the lock hosts"
            )
            raise LocksNotReady(
                f"the docking locks are wired as {self.locks.command}s, but {', '.join(wrong)} (PX4's gripper is "
                f"off by default): {done}",
                detail={"wrong": wrong, "needed": needed, "set": set_now},
            )

    def _check_armable(self) -> None:
        """Refuse to start when a disarmed module's pre-arm checks fail, naming it and quoting its reasons."""
        failing = {n: c for n, c in self.clients.items() if c.prearm_ok is False and not c.armed}
        if not failing:
            return
        why = {n: c.said_since(0.0)[-2:] for n, c in failing.items()}
        told = "; ".join(
            f"{n}: {' / '.join(t) if t else 'no reason given (see its ground station)'}" for n, t in why.items()
        )
        raise NotArmable(
            f"{', '.join(failing)} report failing pre-arm checks, so the team cannot start ({told})",
            module=next(iter(failing)),
            detail={"modules": list(failing), "vehicle_said": why},
        )

    async def _ask_origin(self, client: ModuleClient) -> None:
        """GPS_GLOBAL_ORIGIN and HOME_POSITION, whichever is still unknown: a vehicle whose estimator has no
        global position yet refuses both (PX4 under load can take a minute), so they are asked again."""
        with contextlib.suppress(CommandFailure):
            if client.local is None:
                await client.request_message(MAV.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            if client.home is None:
                await client.request_message(MAV.MAVLINK_MSG_ID_HOME_POSITION)

    def _read_assembly(self) -> None:
        """Assembled at start when told so, or when every module is down and the rovers sit in the docking
        geometry of the payload (within 0.15 m)."""
        if not self.team:
            self.assembled = False
            self.lock_state = [False] * 4
            self._hold_all()
            return
        if self._assembled_option is not None:
            self.assembled = bool(self._assembled_option)
        elif all(self.clients[m].on_ground for m in TEAM):
            p, _, yaw = self.estimate("payload")
            places = docking_positions(p[:2], yaw, self.geometry)
            rovers = np.array([self.estimate(r)[0][:2] for r in ROVERS])
            self.assembled = float(np.hypot(*(rovers - places).T).max()) < 0.15
        self.lock_state = [self.assembled] * 4
        p, _, _ = self.estimate("payload")
        self.ground_ref_m = float(p[2]) - (self.geometry.payload_support_height_m if self.assembled else 0.0)
        self._hold_all()

    async def _control_loop(self) -> None:
        period = 1.0 / self.setpoint_hz
        next_t = last = time.monotonic()
        while True:
            now = time.monotonic()
            self._tick_dt = min(now - last, 3.0 * period) * self.time_scale
            last = now
            try:
                self._send_heartbeat(now)
                self._watchdogs(now)
                self._stream_targets()
                self._publish(now)
            except Exception:  # one bad tick must not stop the stream the vehicles depend on
                log.exception("MAVLink control tick failed")
            assert self._loop is not None and self._tick_future is not None
            done, self._tick_future = self._tick_future, self._loop.create_future()
            if not done.done():
                done.set_result(None)
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -1.0:
                next_t, delay = time.monotonic(), 0.0
            await asyncio.sleep(max(0.0, delay))

    def _send_heartbeat(self, now: float) -> None:
        if now < self._next_heartbeat:
            return
        self._next_heartbeat = now + 1.0
        beat = MAV.MAVLink_heartbeat_message(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, MAV.MAV_STATE_ACTIVE, 3)
        for client in self.clients.values():
            client.send(beat)

    def _stream_targets(self) -> None:
        for name, target in self.targets.items():
            client = self.clients.get(name)
            if client is not None and client.heartbeat_wall is not None:
                client.send_target(target)

    def _watchdogs(self, now: float) -> None:
        self._watch_fence()
        for name, client in self.clients.items():
            failure = self._module_failure(name, client, now)
            if failure is None:
                self._raised = {key for key in self._raised if key[1] != name}
                continue
            key = (failure.code, name)
            if key not in self._raised:
                self._raised.add(key)
                self.emit("fault_raised", name, failure.to_dict())
            run = self._run
            if run is not None and not isinstance(run.command, Abort) and name in run.modules:
                self._fail(run, failure)

    def _watch_fence(self) -> None:
        """The site's fence against the positions the vehicles report (:mod:`fleet.geofence`): a breach fails
        the running command, so the team holds and an operator decides (PX4 acts on its own copy as well)."""
        if self._fence_watch is None:
            return
        bodies = []
        for name, client in self.clients.items():
            p = client.position
            parked_scout = name == "scout" and not client.flying  # as the simulated team: judged when it flies
            if p is not None and client.heartbeat_wall is not None and not parked_scout:
                x, y, z = (float(v) for v in p)
                bodies.append((name, x, y, z, self.ground_z(x, y)))
        breach = self._fence_watch.check(self.t_s, bodies)
        if breach is None:
            return
        self.emit("fence_breach", breach.module, breach.to_dict())
        run = self._run
        if run is not None and not isinstance(run.command, Abort):
            self._fail(run, breach.failure(self.t_s))

    def _module_failure(self, name: str, client: ModuleClient, now: float) -> CommandFailure | None:
        hb = client.heartbeat_wall
        if hb is None or now - hb > self.link_timeout_s:
            return link_lost(name, None if hb is None else now - hb, self.t_s, self.link_timeout_s)
        if client.soc < self.control.battery_reserve_soc:
            return low_battery(name, client.soc, self.control.battery_reserve_soc, self.t_s)
        engaged = self.offboard.get(name)
        if engaged is not None and client.heartbeats > engaged and client.mode != "OFFBOARD":
            said = client.said_since(now - 5.0)
            return LeftOffboard(
                f"{name} left OFFBOARD on its own (now {client.mode}){': ' + '; '.join(said) if said else ''}",
                module=name,
                t_s=self.t_s,
                detail={"mode": client.mode, "vehicle_said": said},
            )
        return None

    def _publish(self, now: float) -> None:
        run, progress = self._run, self._life.progress_if_changed()
        if run is not None and run.handle is not None and progress is not None:
            run.handle.update(progress)
        if now < self._next_frame:
            return
        self._next_frame = now + 1.0 / self.telemetry_hz
        self._telemetry.publish(self._frame())

    def _frame(self) -> TeamTelemetry:
        t = self.t_s
        frames = []
        for name in MODULES:
            client = self.clients.get(name)
            if client is None:
                continue
            p = client.position if client.position is not None else np.zeros(3)
            lat, lon, alt = local_to_geodetic(p[0], p[1], p[2], self.frame.origin)
            frames.append(
                ModuleTelemetry(
                    module=name,
                    t_s=t,
                    position_m=(float(p[0]), float(p[1]), float(p[2])),
                    yaw_deg=math.degrees(client.yaw_rad),
                    velocity_mps=(float(client.velocity[0]), float(client.velocity[1]), float(client.velocity[2])),
                    mode=self._mode_of(name, client),
                    locks=self._locks_of(name),
                    battery_soc=float(client.soc),
                    energy_used_wh=float(client.energy_wh),
                    link="ok" if self.link_ok(name) else "lost",
                    geo=(float(lat), float(lon), float(alt)),
                )
            )
        return TeamTelemetry(t, tuple(frames))

    def _mode_of(self, name: str, client: ModuleClient) -> ModuleMode:
        if client.flying:
            return "flying"
        if self.assembled and name in TEAM:
            return "assembled"
        return "landed"

    def _locks_of(self, name: str) -> tuple[bool, ...]:
        if name == "payload":
            return tuple(self.lock_state)
        if name in ROVERS:
            return (self.lock_state[ROVERS.index(name)],)
        return ()


async def _safe_stop(ctl: MavlinkFleetAdapter, command: Command) -> dict[str, Any]:
    return await behaviours.safe_stop(ctl)


def _parameters(values: Mapping[str, float]) -> dict[str, float]:
    """The ``parameters`` option checked: PX4 names (at most 16 characters) to finite numbers."""
    checked = {}
    for name, value in dict(values).items():
        if not (isinstance(name, str) and 0 < len(name) <= 16 and name.isascii()):
            raise ValueError(f"parameter names are PX4's (up to 16 ASCII characters), got {name!r}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"parameter {name} must be a number, got {value!r}")
        checked[name] = float(value)
    return checked


async def _arm_when_ready(client: ModuleClient) -> None:
    """Arm ``client``'s module, retrying for ``ARM_WAIT_S`` while it answers TEMPORARILY_REJECTED (PX4 does
    until its estimator is ready, seconds after boot); any other refusal fails at once, quoting the vehicle."""
    deadline = time.monotonic() + ARM_WAIT_S
    while time.monotonic() < deadline:
        result = await client.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
        if result == MAV.MAV_RESULT_ACCEPTED:
            return
        if result != MAV.MAV_RESULT_TEMPORARILY_REJECTED:
            break
        await asyncio.sleep(0.5)
    await client.command_ok(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), what="arming")
