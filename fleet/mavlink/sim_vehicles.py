"""The simulated team as MAVLink vehicles on loopback sockets: what ``harp sim-vehicles`` runs.

Module ``k`` of :data:`fleet.geometry.MODULES` (0 scout, 1..4 rovers, 5 payload) is MAVLink system ``k + 1``,
component 1, and by default sends to UDP ``127.0.0.1:(14540 + k)``, the ports where PX4 SITL's vehicles
send to their offboard API (connect with ``udpin:127.0.0.1:14541`` for rover 1, and so on). An optional
ground-station link (``gcs="udpout:127.0.0.1:14550"``) carries all six systems, so QGroundControl or
MAVProxy sees the whole team.

Each vehicle answers like a PX4 autopilot, through :class:`~fleet.mavlink.autopilot.AutopilotTeam`:

- HEARTBEAT (PX4 custom modes, armed flag), GLOBAL_POSITION_INT, LOCAL_POSITION_NED (around its own EKF
  origin), ATTITUDE (roll and pitch from the tilt its acceleration needs, and rates), EXTENDED_SYS_STATE,
  BATTERY_STATUS, SYS_STATUS (a PX4 multirotor's sensors and its pre-arm check), GPS_RAW_INT (RTK fixed),
  VFR_HUD, HOME_POSITION, MISSION_CURRENT, GPS_GLOBAL_ORIGIN and STATUSTEXT (what it refused, and why);
  AUTOPILOT_VERSION (honest capabilities, PX4 v1.15) and PROTOCOL_VERSION on request; TIMESYNC answered;
- the parameter protocol with PX4's bytewise encoding over :data:`~fleet.mavlink.params.PX4_PARAMETERS`
  (list, read by name or index, set; the autopilot reads takeoff altitude, cruise speed, return altitude,
  offboard-loss timeout and auto-disarm from them);
- COMMAND_LONG / COMMAND_INT with COMMAND_ACK: ARM_DISARM, DO_SET_MODE, NAV_TAKEOFF, NAV_LAND,
  NAV_RETURN_TO_LAUNCH, MISSION_START, DO_REPOSITION (go to), DO_PAUSE_CONTINUE, DO_SET_HOME,
  DO_CHANGE_SPEED, PREFLIGHT_REBOOT_SHUTDOWN (reboot), the lock command of its
  :class:`~fleet.mavlink.protocol.LockWiring` (DO_GRIPPER by default), REQUEST_MESSAGE,
  REQUEST_AUTOPILOT_CAPABILITIES, REQUEST_PROTOCOL_VERSION, GET_HOME_POSITION, SET_MESSAGE_INTERVAL;
  DO_ORBIT (a flying module circles, reported as POSCTL.ORBIT); anything else is MAV_RESULT_UNSUPPORTED;
- messages to system 0 on the ground-station link reach every vehicle;
- SET_POSITION_TARGET_LOCAL_NED (local NED or body frame) and SET_POSITION_TARGET_GLOBAL_INT;
- the mission protocol as the vehicle's side (upload, download, clear, set current; missions, fences and
  rally points are stored, missions are flown) with the protocol's timeouts and retries.

Time: the physics advances ``speed_factor`` simulated seconds per wall second (1 for a ground station,
more for tests); every network rate and timeout (telemetry, heartbeats, setpoint freshness, mission
retries) is in wall seconds. One thread steps the simulation and answers; each vehicle's socket has the I/O
thread of its :class:`~fleet.mavlink.transport.MavlinkLink`.
"""

from __future__ import annotations

import functools
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from fleet.geometry import MODULES
from fleet.mavlink.autopilot import ACCEPTED, DENIED, UNSUPPORTED, AutopilotTeam, Orbit, Setpoint
from fleet.mavlink.frames import (
    DEG_E7,
    PX4_AUTO_SUB_MODES,
    PX4_MAIN_MODES,
    ned_to_enu,
    px4_custom_mode,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)
from fleet.mavlink.params import INT32, decode, encode, param_name
from fleet.mavlink.protocol import (
    DEFAULT_BASE_PORT,
    FORCE_DISARM,
    FORCE_SETPOINT,
    GLOBAL_FRAMES,
    IGNORE_ACCEL,
    IGNORE_POSITION,
    IGNORE_VELOCITY,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    MAV,
    LockWiring,
    MissionItem,
    ProtocolVersionMessage,
    adapter_connections,
    default_connections,
    system_id,
)
from fleet.mavlink.transport import MavlinkLink

log = logging.getLogger(__name__)
T = TypeVar("T")
__all__ = ["SimVehicles", "adapter_connections", "default_connections", "system_id"]
COMPONENT = MAV.MAV_COMP_ID_AUTOPILOT1
MISSION_TIMEOUT_S = 1.5
"""The mission protocol's timeout for the next message of a transfer (wall s)."""
MISSION_RETRIES = 5
BATTERY_CELLS = 6
DEFAULT_ORBIT_RADIUS_M = 10.0
"""A DO_ORBIT without a radius circles at this (m)."""
CELL_FULL_V, CELL_EMPTY_V = 4.2, 3.5


@dataclass
class _Transfer:
    """A mission transfer in progress on one vehicle (the vehicle's side)."""

    direction: str
    """``upload`` (the vehicle receives items) or ``download`` (the vehicle sends them)."""
    mission_type: int
    count: int
    peer: tuple[int, int]
    link: MavlinkLink
    items: list[MissionItem] = field(default_factory=list)
    deadline: float = 0.0
    retries: int = 0


@dataclass
class _Vehicle:
    module: str
    sysid: int
    link: MavlinkLink
    boot_offset_s: float
    stored: dict[int, list[MissionItem]] = field(default_factory=dict)
    transfer: _Transfer | None = None
    intervals_s: dict[str, float] = field(default_factory=dict)
    due: dict[str, float] = field(default_factory=dict)
    last_mission_current: int = -1
    charge_mah: float = 0.0
    charge_wh: float = 0.0
    """Charge drawn (mAh) as BATTERY_STATUS reports it, and the energy (Wh) it accounts for."""
    last_attitude: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """``(t, roll, pitch, yaw)`` of the last ATTITUDE sent (for its rates)."""
    ignored: dict[str, int] = field(default_factory=dict)

    def ignore(self, reason: str) -> None:
        self.ignored[reason] = self.ignored.get(reason, 0) + 1


class SimVehicles:
    """The simulated team behind six MAVLink systems; ``with SimVehicles(team) as vehicles: ...``.

    ``team`` (an :class:`AutopilotTeam`) is stepped only by this object's thread: use :meth:`call` to look at
    it or change it from another thread. ``connections`` maps modules to connection strings (default
    :func:`default_connections` of ``host``/``base_port``); modules left out are not served.
    """

    def __init__(
        self,
        team: AutopilotTeam,
        *,
        connections: Mapping[str, str] | None = None,
        host: str = "127.0.0.1",
        base_port: int = DEFAULT_BASE_PORT,
        gcs: str | None = None,
        speed_factor: float = 1.0,
        tick_hz: float = 50.0,
        telemetry_hz: float = 10.0,
        status_hz: float = 2.0,
        heartbeat_hz: float = 1.0,
        locks: LockWiring | None = None,
    ) -> None:
        if not (math.isfinite(speed_factor) and speed_factor > 0):
            raise ValueError(f"speed_factor must be a positive number, got {speed_factor}")
        for name, value in (("tick_hz", tick_hz), ("telemetry_hz", telemetry_hz), ("heartbeat_hz", heartbeat_hz)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive rate, got {value}")
        self.team = team
        self.speed_factor = float(speed_factor)
        self.tick_s = 1.0 / tick_hz
        self.locks = locks or LockWiring()
        self.default_intervals = {
            "HEARTBEAT": 1.0 / heartbeat_hz,
            "GLOBAL_POSITION_INT": 1.0 / telemetry_hz,
            "LOCAL_POSITION_NED": 1.0 / telemetry_hz,
            "ATTITUDE": 1.0 / telemetry_hz,
            "EXTENDED_SYS_STATE": 1.0 / status_hz,
            "BATTERY_STATUS": 1.0 / status_hz,
            "SYS_STATUS": 1.0 / status_hz,
            "MISSION_CURRENT": 1.0,
            "GPS_GLOBAL_ORIGIN": 5.0,
            "HOME_POSITION": 2.0,
            "GPS_RAW_INT": 1.0 / status_hz,
            "VFR_HUD": 1.0 / status_hz,
        }
        chosen = dict(connections) if connections is not None else default_connections(host, base_port)
        unknown = sorted(set(chosen) - set(MODULES))
        if unknown:
            raise ValueError(f"unknown module(s) {', '.join(unknown)}; modules are {', '.join(MODULES)}")
        self._inbox: queue.SimpleQueue[tuple[str | None, Any, MavlinkLink]] = queue.SimpleQueue()
        self._calls: queue.SimpleQueue[tuple[Callable[[AutopilotTeam], Any], Future[Any]]] = queue.SimpleQueue()
        self.vehicles: dict[str, _Vehicle] = {}
        for k, name in enumerate(MODULES):
            if name in chosen:
                self.vehicles[name] = self._vehicle(name, chosen[name], boot_offset_s=12.0 + 3.5 * k)
        self.gcs = None if gcs is None else self._gcs_link(gcs)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._step_credit = 0.0

    def _vehicle(self, name: str, url: str, boot_offset_s: float) -> _Vehicle:
        sysid = system_id(name)
        link = MavlinkLink(
            url,
            source_system=sysid,
            source_component=COMPONENT,
            on_messages=functools.partial(self._deliver, name),
            name=f"sim-{name}",
        )
        vehicle = _Vehicle(name, sysid, link, boot_offset_s, intervals_s=dict(self.default_intervals))
        vehicle.due = dict.fromkeys(vehicle.intervals_s, 0.0)
        return vehicle

    def _gcs_link(self, url: str) -> MavlinkLink:
        return MavlinkLink(
            url,
            source_system=0,
            source_component=COMPONENT,
            on_messages=lambda msgs: self._deliver(None, msgs),
            name="sim-gcs",
        )

    # --- life ----------------------------------------------------------------------------------------------
    def start(self) -> SimVehicles:
        if self._thread is not None:
            return self
        for vehicle in self.vehicles.values():
            vehicle.link.open()
        if self.gcs is not None:
            self.gcs.open()
        self._thread = threading.Thread(target=self._run, name="harp-sim-vehicles", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for vehicle in self.vehicles.values():
            vehicle.link.close()
        if self.gcs is not None:
            self.gcs.close()

    def __enter__(self) -> SimVehicles:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def call(self, fn: Callable[[AutopilotTeam], T], timeout_s: float = 5.0) -> T:
        """Run ``fn(team)`` on the simulation thread between two steps and return its result."""
        future: Future[T] = Future()
        self._calls.put((fn, future))
        return future.result(timeout=timeout_s)

    def send_raw(self, module: str, data: bytes) -> None:
        """Put raw bytes on ``module``'s link, from the vehicle's own socket (garbage, replays...)."""
        self.vehicles[module].link.send_raw(data)

    def send_as(self, module: str, message: Any) -> None:
        """Send a message from ``module``'s vehicle (with its system id and packet sequence)."""
        self.vehicles[module].link.send(message)

    def ignored(self) -> dict[str, dict[str, int]]:
        return {name: dict(v.ignored) for name, v in self.vehicles.items()}

    # --- the simulation thread ------------------------------------------------------------------------------
    def _deliver(self, module: str | None, messages: list[Any]) -> None:
        link = self.vehicles[module].link if module is not None else self.gcs
        assert link is not None
        for msg in messages:
            self._inbox.put((module, msg, link))

    def _run(self) -> None:
        next_tick = time.monotonic()
        try:
            while not self._stop.is_set():
                self._drain(next_tick)
                now = time.monotonic()
                if now < next_tick:
                    continue
                self._tick(now)
                next_tick += self.tick_s
                if now - next_tick > 1.0:  # the machine cannot keep up: go on from here
                    next_tick = now + self.tick_s
        except Exception:
            log.exception("simulated vehicles stopped")
            raise

    def _drain(self, until: float) -> None:
        """Answer messages and calls until the wall clock reaches ``until``."""
        while True:
            self._run_calls()
            timeout = until - time.monotonic()
            try:
                if timeout > 0:
                    module, msg, link = self._inbox.get(timeout=min(timeout, 0.01))
                else:
                    module, msg, link = self._inbox.get_nowait()
            except queue.Empty:
                if time.monotonic() >= until:
                    return
                continue
            self.team.wall_s = time.monotonic()
            try:
                self._dispatch(module, msg, link)
            except Exception:  # one message a handler cannot take must not stop six vehicles
                log.exception("simulated vehicles: %s from system %s not handled", msg.get_type(), msg.get_srcSystem())

    def _run_calls(self) -> None:
        while True:
            try:
                fn, future = self._calls.get_nowait()
            except queue.Empty:
                return
            try:
                future.set_result(fn(self.team))
            except Exception as exc:
                future.set_exception(exc)

    def _tick(self, now: float) -> None:
        team = self.team
        team.wall_s = now
        self._step_credit += self.speed_factor * self.tick_s / team.params.dt_s
        steps = int(self._step_credit)
        self._step_credit -= steps
        for _ in range(steps):
            team.step()
        self._check_transfers(now)
        for vehicle in self.vehicles.values():
            self._stream(vehicle, now)

    # --- receiving ----------------------------------------------------------------------------------------------
    def _dispatch(self, module: str | None, msg: Any, link: MavlinkLink) -> None:
        target = getattr(msg, "target_system", None)
        if module is None:  # the shared ground-station link: route by target system (0: every vehicle)
            if target == 0:
                for each in list(self.vehicles.values()):
                    self._dispatch_to(each, msg, link)
                return
            vehicle = next((v for v in self.vehicles.values() if v.sysid == target), None)
            if vehicle is None:
                return
        else:
            vehicle = self.vehicles[module]
            if target is not None and target not in (0, vehicle.sysid):
                vehicle.ignore("other_target")
                return
        self._dispatch_to(vehicle, msg, link)

    def _dispatch_to(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        if not self.team.health.link_up[MODULES.index(vehicle.module)]:
            vehicle.ignore("radio_silent")
            return
        handler = _HANDLERS.get(msg.get_type())
        if handler is None:
            return  # heartbeats of the controller, and messages a PX4 vehicle would not act on
        getattr(self, handler)(vehicle, msg, link)

    def _reply(self, vehicle: _Vehicle, link: MavlinkLink, message: Any) -> None:
        if link is self.gcs:
            link.send(message, source=(vehicle.sysid, COMPONENT))
        else:
            link.send(message)

    def _on_command_long(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(vehicle, msg, link, int(msg.command), params)

    def _on_command_int(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / DEG_E7, msg.y / DEG_E7, msg.z)
        self._command(vehicle, msg, link, int(msg.command), params)

    def _command(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink, command: int, params: tuple[float, ...]) -> None:
        result = self._execute(vehicle, link, command, params)
        ack = MAV.MAVLink_command_ack_message(
            command=command,
            result=result,
            progress=0,
            result_param2=0,
            target_system=msg.get_srcSystem(),
            target_component=msg.get_srcComponent(),
        )
        self._reply(vehicle, link, ack)

    def _execute(self, vehicle: _Vehicle, link: MavlinkLink, command: int, params: tuple[float, ...]) -> int:
        team, name = self.team, vehicle.module
        lock = self.locks.decode(name, command, params)
        if lock is not None:
            return team.set_lock(f"rover{lock[0] + 1}", lock[1])
        if command == MAV.MAV_CMD_COMPONENT_ARM_DISARM:
            return team.arm(name, params[0] >= 0.5, force=abs(params[1] - FORCE_DISARM) < 0.5)
        if command == MAV.MAV_CMD_DO_SET_MODE:
            return self._set_mode(name, params)
        if command == MAV.MAV_CMD_NAV_TAKEOFF:
            altitude = params[6]
            return team.takeoff(name, self._amsl_to_map_z(name, altitude) if math.isfinite(altitude) else None)
        if command == MAV.MAV_CMD_NAV_LAND:
            return team.land(name)
        if command == MAV.MAV_CMD_MISSION_START:
            return team.start_mission(name, int(params[0]) if params[0] >= 0 else 0)
        if command == MAV.MAV_CMD_DO_CHANGE_SPEED:
            if params[1] > 0:
                team.autopilots[name].speed_mps = float(params[1])
            return ACCEPTED
        if command == MAV.MAV_CMD_DO_REPOSITION:
            target = self._global_to_map(name, params[4], params[5], params[6])
            return team.go_to(name, target, params[0] if params[0] > 0 else None)
        if command == MAV.MAV_CMD_DO_ORBIT:
            return team.start_orbit(name, self._orbit(name, params))
        if command == MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return team.set_mode(name, "AUTO.RTL")
        if command == MAV.MAV_CMD_DO_PAUSE_CONTINUE:
            return team.pause(name, params[0] < 0.5)
        if command == MAV.MAV_CMD_DO_SET_HOME:
            here = params[0] >= 0.5
            return team.set_home(name, None if here else self._global_to_map(name, params[4], params[5], params[6]))
        if command == MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            return team.reboot(name) if round(params[0]) == 1 else UNSUPPORTED
        if command == MAV.MAV_CMD_REQUEST_MESSAGE:
            return self._send_requested(vehicle, link, int(params[0]))
        if command == MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._send_requested(vehicle, link, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        if command == MAV.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            return self._send_requested(vehicle, link, ProtocolVersionMessage.id)
        if command == MAV.MAV_CMD_GET_HOME_POSITION:
            return self._send_requested(vehicle, link, MAV.MAVLINK_MSG_ID_HOME_POSITION)
        if command == MAV.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(vehicle, int(params[0]), params[1])
        return UNSUPPORTED

    def _global_to_map(self, name: str, lat: float, lon: float, alt_amsl: float) -> np.ndarray:
        """A command's WGS84 point in the map frame; NaN (or, for lat/lon, 0) parts stay NaN (keep current)."""
        here = self.team.module_estimate(name)[0]
        h_lat, h_lon, h_alt = self.team.frame.to_global((float(here[0]), float(here[1]), float(here[2])))
        has_xy = math.isfinite(lat) and math.isfinite(lon) and (lat != 0.0 or lon != 0.0)
        x, y, z = self.team.frame.from_global(
            lat if has_xy else h_lat, lon if has_xy else h_lon, alt_amsl if math.isfinite(alt_amsl) else h_alt
        )
        return np.array(
            [x if has_xy else math.nan, y if has_xy else math.nan, z if math.isfinite(alt_amsl) else math.nan]
        )

    def _amsl_to_map_z(self, name: str, altitude_amsl_m: float) -> float:
        p = self.team.module_estimate(name)[0]
        lat, lon, _ = self.team.frame.to_global((float(p[0]), float(p[1]), float(p[2])))
        return self.team.frame.from_global(lat, lon, altitude_amsl_m)[2]

    def _orbit(self, name: str, params: tuple[float, ...]) -> Orbit:
        """A DO_ORBIT's parameters: radius (m, signed; NaN: ``DEFAULT_ORBIT_RADIUS_M``), speed (m/s; NaN or 0:
        the cruise speed), yaw behaviour (NaN: front to the centre), orbits (NaN or 0: until told otherwise),
        centre (NaN parts keep the vehicle's position)."""
        here = self.team.module_estimate(name)[0]
        centre = self._global_to_map(name, params[4], params[5], params[6])
        centre = np.where(np.isfinite(centre), centre, here)
        speed = params[1] if math.isfinite(params[1]) and params[1] != 0 else self.team.autopilots[name].cruise_mps
        return Orbit(
            centre_m=centre,
            radius_m=float(params[0]) if math.isfinite(params[0]) else DEFAULT_ORBIT_RADIUS_M,
            speed_mps=abs(float(speed)),
            yaw_behaviour=int(params[2]) if math.isfinite(params[2]) else 0,
            orbits=float(params[3]) if math.isfinite(params[3]) and params[3] > 0 else 0.0,
        )

    def _set_mode(self, name: str, params: tuple[float, ...]) -> int:
        if not int(params[0]) & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return UNSUPPORTED
        mains = {v: k for k, v in PX4_MAIN_MODES.items()}
        subs = {v: k for k, v in PX4_AUTO_SUB_MODES.items()}
        main = mains.get(round(params[1]))
        if main is None:
            return UNSUPPORTED
        mode = main if main != "AUTO" else f"AUTO.{subs.get(round(params[2]), 'LOITER')}"
        return self.team.set_mode(name, mode)

    def _set_interval(self, vehicle: _Vehicle, message_id: int, interval_us: float) -> int:
        entry = MAV.mavlink_map.get(message_id)
        if entry is None:
            return DENIED
        kind = entry.msgname
        if kind not in self.default_intervals:
            return UNSUPPORTED
        if interval_us == 0:
            vehicle.intervals_s[kind] = self.default_intervals[kind]
        elif interval_us < 0:
            vehicle.intervals_s[kind] = math.inf
        else:
            vehicle.intervals_s[kind] = max(interval_us / 1e6, 0.005)
        return ACCEPTED

    def _on_setpoint_local(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        frame = int(msg.coordinate_frame)
        mask = int(msg.type_mask)
        body = frame in (MAV.MAV_FRAME_BODY_NED, MAV.MAV_FRAME_BODY_FRD, MAV.MAV_FRAME_BODY_OFFSET_NED)
        if frame not in (MAV.MAV_FRAME_LOCAL_NED, MAV.MAV_FRAME_LOCAL_FRD) and not body:
            vehicle.ignore("setpoint_frame")
            return
        origin = self.team.autopilots[vehicle.module].origin
        position = None
        if not mask & IGNORE_POSITION and not body:
            position = np.array(origin.to_map((msg.x, msg.y, msg.z)))
        velocity = None
        if not mask & IGNORE_VELOCITY:
            velocity = np.array([msg.vx, -msg.vy, -msg.vz]) if body else np.array(ned_to_enu((msg.vx, msg.vy, msg.vz)))
        self._take_setpoint(vehicle, msg, mask, position, velocity, body)

    def _on_setpoint_global(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        mask = int(msg.type_mask)
        if int(msg.coordinate_frame) not in (MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            vehicle.ignore("setpoint_frame")
            return
        position = None
        if not mask & IGNORE_POSITION:
            xyz = self.team.frame.from_global_int(msg.lat_int, msg.lon_int, msg.alt)
            if int(msg.coordinate_frame) == MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
                xyz = (xyz[0], xyz[1], float(self.team.autopilots[vehicle.module].home_m[2] + msg.alt))
            position = np.array(xyz)
        velocity = None if mask & IGNORE_VELOCITY else np.array(ned_to_enu((msg.vx, msg.vy, msg.vz)))
        self._take_setpoint(vehicle, msg, mask, position, velocity, False)

    def _take_setpoint(
        self,
        vehicle: _Vehicle,
        msg: Any,
        mask: int,
        position: np.ndarray | None,
        velocity: np.ndarray | None,
        body: bool,
    ) -> None:
        accel = None if mask & (IGNORE_ACCEL | FORCE_SETPOINT) else np.array(ned_to_enu((msg.afx, msg.afy, msg.afz)))
        yaw = None if mask & IGNORE_YAW else yaw_ned_to_enu(float(msg.yaw))
        yaw_rate = None if mask & IGNORE_YAW_RATE else -float(msg.yaw_rate)
        used = [a for a in (position, velocity, accel) if a is not None]
        if not used or not all(np.all(np.isfinite(a)) for a in used):
            vehicle.ignore("setpoint_invalid")
            return
        if yaw is not None and not math.isfinite(yaw):
            yaw = None
        setpoint = Setpoint(time.monotonic(), position, velocity, accel, yaw, yaw_rate, body)
        self.team.set_setpoint(vehicle.module, setpoint)

    # --- the mission protocol (vehicle's side) ------------------------------------------------------------------
    def _on_mission_count(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        kind, count, peer = int(msg.mission_type), int(msg.count), (msg.get_srcSystem(), msg.get_srcComponent())
        if count == 0:
            self._store(vehicle, kind, [])
            self._mission_ack(vehicle, link, peer, MAV.MAV_MISSION_ACCEPTED, kind)
            return
        vehicle.transfer = _Transfer("upload", kind, count, peer, link, deadline=time.monotonic() + MISSION_TIMEOUT_S)
        self._request_item(vehicle, 0)

    def _on_mission_item_int(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        tr = vehicle.transfer
        if tr is None or tr.direction != "upload" or int(msg.mission_type) != tr.mission_type:
            vehicle.ignore("mission_item_unexpected")
            return
        if int(msg.seq) != len(tr.items):
            vehicle.ignore("mission_item_wrong_seq")
            self._request_item(vehicle, len(tr.items))
            return
        tr.items.append(MissionItem.from_message(msg))
        tr.retries = 0
        if len(tr.items) < tr.count:
            self._request_item(vehicle, len(tr.items))
            return
        self._store(vehicle, tr.mission_type, tr.items)
        vehicle.transfer = None
        self._mission_ack(vehicle, link, tr.peer, MAV.MAV_MISSION_ACCEPTED, tr.mission_type)

    def _on_mission_item_float(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        """MISSION_ITEM (float positions): PX4 asks for MISSION_ITEM_INT instead and so do we."""
        vehicle.ignore("mission_item_float")
        tr = vehicle.transfer
        if tr is not None and tr.direction == "upload":
            self._request_item(vehicle, len(tr.items))

    def _request_item(self, vehicle: _Vehicle, seq: int) -> None:
        tr = vehicle.transfer
        assert tr is not None
        tr.deadline = time.monotonic() + MISSION_TIMEOUT_S
        request = MAV.MAVLink_mission_request_int_message(tr.peer[0], tr.peer[1], seq, tr.mission_type)
        self._reply(vehicle, tr.link, request)

    def _store(self, vehicle: _Vehicle, kind: int, items: list[MissionItem]) -> None:
        vehicle.stored[kind] = list(items)
        if kind == MAV.MAV_MISSION_TYPE_MISSION:
            self.team.set_mission(vehicle.module, list(items))

    def _mission_ack(self, vehicle: _Vehicle, link: MavlinkLink, peer: tuple[int, int], result: int, kind: int) -> None:
        self._reply(vehicle, link, MAV.MAVLink_mission_ack_message(peer[0], peer[1], result, kind))

    def _on_mission_request_list(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        kind, peer = int(msg.mission_type), (msg.get_srcSystem(), msg.get_srcComponent())
        items = vehicle.stored.get(kind, [])
        vehicle.transfer = (
            _Transfer("download", kind, len(items), peer, link, list(items), time.monotonic() + MISSION_TIMEOUT_S)
            if items
            else None
        )
        self._reply(vehicle, link, MAV.MAVLink_mission_count_message(peer[0], peer[1], len(items), kind))

    def _on_mission_request(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        tr = vehicle.transfer
        seq = int(msg.seq)
        if tr is None or tr.direction != "download" or not 0 <= seq < tr.count:
            vehicle.ignore("mission_request_unexpected")
            return
        tr.deadline = time.monotonic() + MISSION_TIMEOUT_S
        item = tr.items[seq]
        current = seq == self.team.autopilots[vehicle.module].mission_seq
        message = item.to_message(tr.peer[0], tr.peer[1], seq, current=current)
        if msg.get_type() == "MISSION_REQUEST":  # the old float form asked for the old float item
            message = _float_item(message)
        self._reply(vehicle, link, message)

    def _on_mission_ack(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        tr = vehicle.transfer
        if tr is not None and tr.direction == "download":
            vehicle.transfer = None
        elif tr is not None and tr.direction == "upload" and int(msg.type) != MAV.MAV_MISSION_ACCEPTED:
            vehicle.transfer = None  # the sender cancelled
        else:
            vehicle.ignore("mission_ack_unexpected")

    def _on_mission_clear_all(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        kind = int(msg.mission_type)
        self._store(vehicle, kind, [])
        self._mission_ack(vehicle, link, (msg.get_srcSystem(), msg.get_srcComponent()), MAV.MAV_MISSION_ACCEPTED, kind)

    def _on_mission_set_current(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        ap = self.team.autopilots[vehicle.module]
        if 0 <= int(msg.seq) < len(ap.mission):
            ap.mission_seq = int(msg.seq)
            ap.events.append(("current", ap.mission_seq))
        else:
            vehicle.ignore("mission_set_current_out_of_range")

    def _check_transfers(self, now: float) -> None:
        """The vehicle's side of the protocol's timeouts: re-request an item, or give the transfer up."""
        for vehicle in self.vehicles.values():
            tr = vehicle.transfer
            if tr is None or now < tr.deadline:
                continue
            if tr.direction == "download" or tr.retries >= MISSION_RETRIES:
                if tr.direction == "upload":
                    self._mission_ack(vehicle, tr.link, tr.peer, MAV.MAV_MISSION_OPERATION_CANCELLED, tr.mission_type)
                vehicle.transfer = None
                continue
            tr.retries += 1
            self._request_item(vehicle, len(tr.items))

    # --- requests for single messages ---------------------------------------------------------------------------
    def _send_requested(self, vehicle: _Vehicle, link: MavlinkLink, message_id: int) -> int:
        builders = {
            MAV.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._gps_origin,
            MAV.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            MAV.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw,
            ProtocolVersionMessage.id: self._protocol_version,
        }
        build = builders.get(message_id)
        if build is None:
            return UNSUPPORTED
        self._reply(vehicle, link, build(vehicle))
        return ACCEPTED

    # --- the parameter protocol (PX4's: bytewise INT32 encoding) ---------------------------------------------
    def _param_value(self, vehicle: _Vehicle, name: str) -> Any:
        store = self.team.autopilots[vehicle.module].params
        spec = store.specs[name]
        carried = encode(store.get(name), spec.type)
        index = store.index(name)
        return MAV.MAVLink_param_value_message(name.encode("ascii"), carried, spec.type, len(store), index)

    def _on_param_request_list(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        for name in self.team.autopilots[vehicle.module].params.names:
            self._reply(vehicle, link, self._param_value(vehicle, name))

    def _on_param_request_read(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        """By name (``param_index`` -1) or by index; an unknown one gets no answer, as on PX4."""
        store = self.team.autopilots[vehicle.module].params
        index = int(msg.param_index)
        name = param_name(msg.param_id) if index < 0 else (store.names[index] if index < len(store) else "")
        if name not in store.specs:
            vehicle.ignore("param_unknown")
            return
        self._reply(vehicle, link, self._param_value(vehicle, name))

    def _on_param_set(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        """Set and answer with the value now held: the new one, or the old one (and why) when refused."""
        ap = self.team.autopilots[vehicle.module]
        name = param_name(msg.param_id)
        spec = ap.params.specs.get(name)
        if spec is None:
            vehicle.ignore("param_unknown")
            return
        declared = int(msg.param_type)
        value = decode(float(msg.param_value), INT32 if declared == INT32 else declared)
        if not ap.params.set(name, value):
            ap.say(
                MAV.MAV_SEVERITY_WARNING, f"{name}: {value:g} refused (allowed {spec.minimum:g} to {spec.maximum:g})"
            )
        self._reply(vehicle, link, self._param_value(vehicle, name))

    def _on_ftp(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        """MAVLink FTP: these vehicles have no file system, so every request is refused at once (NAK, file not
        found) and a client falls back to the message protocols (MAVProxy fetches parameters by FTP first)."""
        request = bytes(msg.payload)
        seq, session, opcode = int.from_bytes(request[0:2], "little"), request[2], request[3]
        if opcode in (FTP_ACK, FTP_NAK):
            return
        nak = bytearray(251)
        nak[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        nak[2], nak[3], nak[4], nak[5] = session, FTP_NAK, 1, opcode
        nak[12] = FTP_FILE_NOT_FOUND
        reply = MAV.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(), list(nak))
        self._reply(vehicle, link, reply)

    def _on_timesync(self, vehicle: _Vehicle, msg: Any, link: MavlinkLink) -> None:
        """A TIMESYNC request (``tc1`` 0) is answered with this vehicle's clock; responses are not ours."""
        if int(msg.tc1) == 0:
            self._reply(vehicle, link, MAV.MAVLink_timesync_message(time.monotonic_ns(), int(msg.ts1)))

    # --- streaming ---------------------------------------------------------------------------------------------
    def _stream(self, vehicle: _Vehicle, now: float) -> None:
        team = self.team
        ap = team.autopilots[vehicle.module]
        links = [vehicle.link] + ([self.gcs] if self.gcs is not None else [])
        if not team.health.link_up[MODULES.index(vehicle.module)]:
            ap.events.clear()
            ap.status.clear()
            return
        messages = []
        for kind, interval in vehicle.intervals_s.items():
            if now >= vehicle.due.get(kind, 0.0) and math.isfinite(interval):
                vehicle.due[kind] = now + interval
                messages.append(_BUILDERS[kind](self, vehicle))
        for severity, text in ap.status:
            messages.append(MAV.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50]))
        ap.status.clear()
        for event, seq in ap.events:
            if event == "reached":
                messages.append(MAV.MAVLink_mission_item_reached_message(seq))
            elif seq != vehicle.last_mission_current:
                vehicle.last_mission_current = seq
                messages.append(self._mission_current(vehicle))
        ap.events.clear()
        for link in links:
            for message in messages:
                self._reply(vehicle, link, message)

    def _time_boot_ms(self, vehicle: _Vehicle) -> int:
        return int((self.team.t + vehicle.boot_offset_s) * 1000.0) & 0xFFFFFFFF

    def _heartbeat(self, vehicle: _Vehicle) -> Any:
        ap = self.team.autopilots[vehicle.module]
        base = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV.MAV_MODE_FLAG_SAFETY_ARMED if ap.armed else 0)
        status = MAV.MAV_STATE_ACTIVE if ap.armed else MAV.MAV_STATE_STANDBY
        return MAV.MAVLink_heartbeat_message(
            MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_PX4, base, px4_custom_mode(ap.mode), status, 3
        )

    def _global_position(self, vehicle: _Vehicle) -> Any:
        p, v, yaw = self.team.module_estimate(vehicle.module)
        lat, lon, alt = self.team.frame.to_global((float(p[0]), float(p[1]), float(p[2])))
        home = self.team.autopilots[vehicle.module].home_m
        heading = math.degrees(yaw_enu_to_ned(yaw)) % 360.0
        return MAV.MAVLink_global_position_int_message(
            self._time_boot_ms(vehicle),
            round(lat * DEG_E7),
            round(lon * DEG_E7),
            round(alt * 1000.0),
            round((p[2] - home[2]) * 1000.0),
            round(v[1] * 100.0),
            round(v[0] * 100.0),
            round(-v[2] * 100.0),
            round(heading * 100.0) % 36000,
        )

    def _local_position(self, vehicle: _Vehicle) -> Any:
        p, v, _ = self.team.module_estimate(vehicle.module)
        origin = self.team.autopilots[vehicle.module].origin
        n, e, d = origin.from_map((float(p[0]), float(p[1]), float(p[2])))
        return MAV.MAVLink_local_position_ned_message(
            self._time_boot_ms(vehicle), n, e, d, float(v[1]), float(v[0]), float(-v[2])
        )

    def _attitude(self, vehicle: _Vehicle) -> Any:
        """Roll and pitch are the tilt that makes the module's achieved acceleration (a multirotor tilts its
        thrust); rates are their change since the last ATTITUDE (rad, rad/s, NED body frame)."""
        _, _, yaw = self.team.module_estimate(vehicle.module)
        roll, pitch = _tilt(self.team.module_acceleration(vehicle.module), yaw)
        if self.team.module_mode(vehicle.module) != "flying":
            roll = pitch = 0.0
        yaw_ned = yaw_enu_to_ned(yaw)
        t = self.team.t
        last = vehicle.last_attitude
        dt = t - last[0]
        rates = (
            (0.0, 0.0, 0.0)
            if dt <= 0
            else ((roll - last[1]) / dt, (pitch - last[2]) / dt, _wrap(yaw_ned - last[3]) / dt)
        )
        vehicle.last_attitude = (t, roll, pitch, yaw_ned)
        return MAV.MAVLink_attitude_message(self._time_boot_ms(vehicle), roll, pitch, yaw_ned, *rates)

    def _gps_raw(self, vehicle: _Vehicle) -> Any:
        """An RTK-fixed receiver (fix type 6) at the module's estimate."""
        p, v, _ = self.team.module_estimate(vehicle.module)
        lat, lon, alt = self.team.frame.to_global((float(p[0]), float(p[1]), float(p[2])))
        speed = float(np.hypot(v[0], v[1]))
        cog = (math.degrees(math.atan2(v[0], v[1])) % 360.0) if speed > 0.1 else 0.0
        return MAV.MAVLink_gps_raw_int_message(
            int(time.time() * 1e6), MAV.GPS_FIX_TYPE_RTK_FIXED, round(lat * DEG_E7), round(lon * DEG_E7),
            round(alt * 1000.0), 70, 120, round(speed * 100.0), round(cog * 100.0) % 36000, 24,
            h_acc=20, v_acc=30, vel_acc=50,
        )  # fmt: skip

    def _vfr_hud(self, vehicle: _Vehicle) -> Any:
        p, v, yaw = self.team.module_estimate(vehicle.module)
        _, _, alt = self.team.frame.to_global((float(p[0]), float(p[1]), float(p[2])))
        speed = float(np.hypot(v[0], v[1]))
        heading = round(math.degrees(yaw_enu_to_ned(yaw))) % 360
        throttle = 50 if self.team.module_mode(vehicle.module) == "flying" else 0
        return MAV.MAVLink_vfr_hud_message(speed, speed, heading, throttle, alt, float(v[2]))

    def _protocol_version(self, vehicle: _Vehicle) -> Any:
        return ProtocolVersionMessage()

    def _extended_sys_state(self, vehicle: _Vehicle) -> Any:
        return MAV.MAVLink_extended_sys_state_message(
            MAV.MAV_VTOL_STATE_UNDEFINED, self.team.landed_state(vehicle.module)
        )

    def _battery_figures(self, vehicle: _Vehicle) -> tuple[float, int, int]:
        """Pack voltage (V), charge drawn (mAh) and remaining (%). The charge is the energy drawn since the last
        report at this report's voltage, summed, so a client's charge times voltage gives the energy back."""
        soc, used_wh = self.team.battery(vehicle.module)
        volts = BATTERY_CELLS * (CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * soc)
        vehicle.charge_mah += 1000.0 * max(0.0, used_wh - vehicle.charge_wh) / volts
        vehicle.charge_wh = max(vehicle.charge_wh, used_wh)
        return volts, round(vehicle.charge_mah), max(0, min(100, round(100.0 * soc)))

    def _battery_status(self, vehicle: _Vehicle) -> Any:
        """As PX4 sends it: ``energy_consumed`` -1 (not measured), the drawn charge, cell voltages, remaining."""
        volts, consumed_mah, remaining = self._battery_figures(vehicle)
        cells = [round(1000.0 * volts / BATTERY_CELLS)] * BATTERY_CELLS + [65535] * (10 - BATTERY_CELLS)
        return MAV.MAVLink_battery_status_message(
            id=0,
            battery_function=MAV.MAV_BATTERY_FUNCTION_ALL,
            type=MAV.MAV_BATTERY_TYPE_LIPO,
            temperature=32767,
            voltages=cells,
            current_battery=-1,
            current_consumed=consumed_mah,
            energy_consumed=-1,
            battery_remaining=remaining,
        )

    def _sys_status(self, vehicle: _Vehicle) -> Any:
        """The sensors a PX4 multirotor reports, all present, enabled and healthy, and its pre-arm check:
        passing unless a pre-arm failure was set on the autopilot."""
        volts, _, remaining = self._battery_figures(vehicle)
        sensors = _SENSORS
        healthy = sensors
        if self.team.autopilots[vehicle.module].prearm_failure is not None:
            healthy &= ~MAV.MAV_SYS_STATUS_PREARM_CHECK
        dropped = sum(vehicle.link.stats.to_dict()[k] for k in ("malformed", "unknown", "duplicate", "out_of_order"))
        return MAV.MAVLink_sys_status_message(
            sensors, sensors, healthy, 250, round(volts * 1000.0), -1, remaining, 0, min(dropped, 65535), 0, 0, 0, 0
        )

    def _mission_current(self, vehicle: _Vehicle) -> Any:
        ap = self.team.autopilots[vehicle.module]
        total = len(ap.mission)
        state = MAV.MISSION_STATE_NO_MISSION if not total else MAV.MISSION_STATE_NOT_STARTED
        if total and ap.mode == "AUTO.MISSION":
            state = MAV.MISSION_STATE_ACTIVE if ap.mission_seq < total else MAV.MISSION_STATE_COMPLETE
        return MAV.MAVLink_mission_current_message(
            seq=min(ap.mission_seq, max(0, total - 1)), total=total, mission_state=state, mission_mode=0
        )

    def _gps_origin(self, vehicle: _Vehicle) -> Any:
        origin = self.team.autopilots[vehicle.module].origin.origin_m
        lat, lon, alt = self.team.frame.to_global(origin)
        return MAV.MAVLink_gps_global_origin_message(
            round(lat * DEG_E7), round(lon * DEG_E7), round(alt * 1000.0), int(time.time() * 1e6)
        )

    def _home_position(self, vehicle: _Vehicle) -> Any:
        ap = self.team.autopilots[vehicle.module]
        home = ap.home_m
        lat, lon, alt = self.team.frame.to_global((float(home[0]), float(home[1]), float(home[2])))
        n, e, d = ap.origin.from_map((float(home[0]), float(home[1]), float(home[2])))
        return MAV.MAVLink_home_position_message(
            round(lat * DEG_E7), round(lon * DEG_E7), round(alt * 1000.0), n, e, d, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0
        )

    def _autopilot_version(self, vehicle: _Vehicle) -> Any:
        """What the vehicle really does: mission, fence and rally storage, COMMAND_INT, position targets,
        MAVLink 2 and PX4's bytewise parameter encoding; the protocol subset of PX4 v1.15."""
        caps = (
            MAV.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | MAV.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | MAV.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
            | MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | MAV.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | MAV.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | MAV.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        )
        return MAV.MAVLink_autopilot_version_message(
            caps, PX4_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, vehicle.sysid, [0] * 18
        )


def _float_item(item_int: Any) -> Any:
    """A MISSION_ITEM_INT as the old MISSION_ITEM (float latitude/longitude)."""
    scale = DEG_E7 if item_int.frame in GLOBAL_FRAMES else 1e4
    return MAV.MAVLink_mission_item_message(
        item_int.target_system,
        item_int.target_component,
        item_int.seq,
        item_int.frame,
        item_int.command,
        item_int.current,
        item_int.autocontinue,
        item_int.param1,
        item_int.param2,
        item_int.param3,
        item_int.param4,
        item_int.x / scale,
        item_int.y / scale,
        item_int.z,
        item_int.mission_type,
    )


_HANDLERS: dict[str, str] = {  # message type -> handler method (looked up on the instance: subclasses override)
    "COMMAND_LONG": "_on_command_long",
    "COMMAND_INT": "_on_command_int",
    "SET_POSITION_TARGET_LOCAL_NED": "_on_setpoint_local",
    "SET_POSITION_TARGET_GLOBAL_INT": "_on_setpoint_global",
    "MISSION_COUNT": "_on_mission_count",
    "MISSION_ITEM_INT": "_on_mission_item_int",
    "MISSION_ITEM": "_on_mission_item_float",
    "MISSION_REQUEST_LIST": "_on_mission_request_list",
    "MISSION_REQUEST_INT": "_on_mission_request",
    "MISSION_REQUEST": "_on_mission_request",
    "MISSION_ACK": "_on_mission_ack",
    "MISSION_CLEAR_ALL": "_on_mission_clear_all",
    "MISSION_SET_CURRENT": "_on_mission_set_current",
    "PARAM_REQUEST_LIST": "_on_param_request_list",
    "PARAM_REQUEST_READ": "_on_param_request_read",
    "PARAM_SET": "_on_param_set",
    "TIMESYNC": "_on_timesync",
    "FILE_TRANSFER_PROTOCOL": "_on_ftp",
}
_BUILDERS: dict[str, Callable[[SimVehicles, _Vehicle], Any]] = {
    "HEARTBEAT": SimVehicles._heartbeat,
    "GLOBAL_POSITION_INT": SimVehicles._global_position,
    "LOCAL_POSITION_NED": SimVehicles._local_position,
    "ATTITUDE": SimVehicles._attitude,
    "EXTENDED_SYS_STATE": SimVehicles._extended_sys_state,
    "BATTERY_STATUS": SimVehicles._battery_status,
    "SYS_STATUS": SimVehicles._sys_status,
    "MISSION_CURRENT": SimVehicles._mission_current,
    "GPS_GLOBAL_ORIGIN": SimVehicles._gps_origin,
    "HOME_POSITION": SimVehicles._home_position,
    "GPS_RAW_INT": SimVehicles._gps_raw,
    "VFR_HUD": SimVehicles._vfr_hud,
}
_SENSORS = (
    MAV.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | MAV.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | MAV.MAV_SYS_STATUS_SENSOR_3D_MAG
    | MAV.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | MAV.MAV_SYS_STATUS_SENSOR_GPS
    | MAV.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | MAV.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | MAV.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | MAV.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | MAV.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | MAV.MAV_SYS_STATUS_SENSOR_BATTERY
    | MAV.MAV_SYS_STATUS_PREARM_CHECK
)
FTP_ACK, FTP_NAK = 128, 129
FTP_FILE_NOT_FOUND = 10
PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
"""AUTOPILOT_VERSION flight_sw_version: v1.15.0, official release (PX4's major.minor.patch.type bytes)."""
GRAVITY_MPS2 = 9.80665


def _tilt(acc_enu: np.ndarray, yaw_enu: float) -> tuple[float, float]:
    """Roll and pitch (rad, NED body frame) of a multirotor whose thrust makes acceleration ``acc_enu``."""
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    forward = c * acc_enu[0] + s * acc_enu[1]
    left = -s * acc_enu[0] + c * acc_enu[1]
    up = GRAVITY_MPS2 + acc_enu[2]
    return math.atan2(-left, up), math.atan2(-forward, up)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
