"""One module as the fleet adapter sees it over MAVLink: its latest telemetry, commands and mission transfers.

A :class:`ModuleClient` lives on the event loop's thread: its link's I/O thread hands it messages through
``loop.call_soon_threadsafe``. Everything here is non-blocking; the coroutines wait on asyncio futures with
timeouts, never on sockets.

- Telemetry into the map frame (:mod:`fleet.mavlink.frames`): LOCAL_POSITION_NED through the vehicle's EKF
  origin (GPS_GLOBAL_ORIGIN) when it is known, else GLOBAL_POSITION_INT; ATTITUDE yaw; velocity NED to ENU;
  EXTENDED_SYS_STATE landed state; BATTERY_STATUS (else SYS_STATUS) charge and energy: ``energy_consumed``
  where the autopilot fills it, else (PX4 always sends -1) the drawn charge ``current_consumed`` (mAh) times
  the pack voltage of each report, summed, else (no current sensor: PX4 SITL counts no charge) the charge
  fraction lost times the pack's ``capacity_wh``; SYS_STATUS pre-arm check; HOME_POSITION; STATUSTEXT and
  PX4's events (:mod:`fleet.mavlink.events`, once :meth:`ModuleClient.load_events_metadata` read the vehicle's
  metadata over MAVLink FTP): the vehicle's reasons, quoted when it refuses a command, and its arming-check
  report. Position (local and global apart) or attitude messages whose ``time_boot_ms`` runs backwards (by
  less than a reboot would) are stale and ignored.
- :meth:`ModuleClient.command` sends COMMAND_LONG and waits for the matching COMMAND_ACK, resending after
  ``ack_timeout_s`` (``confirmation`` counts the resends) up to ``retries`` times; ``IN_PROGRESS`` extends
  the wait. No answer at all is :class:`~fleet.errors.ModuleUnresponsive`.
- :meth:`upload_mission` and :meth:`download_mission` follow the MAVLink mission protocol (MISSION_COUNT,
  MISSION_REQUEST_INT, MISSION_ITEM_INT, MISSION_ACK) with its timeout (1.5 s) and retries (5): a lost message
  is re-sent or re-requested; an item with the wrong sequence number or an out-of-range request is ignored.
- Messages that fit nothing (an ack nobody waits for, mission messages outside a transfer...) are ignored and
  counted in the link's :class:`~fleet.mavlink.transport.LinkStats`.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import lzma
import math
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fleet.errors import CommandFailure, ModuleUnresponsive
from fleet.mavlink.events import COMPONENT_METADATA, METADATA_TYPE_EVENTS, ArmingReport, EventCatalog
from fleet.mavlink.frames import (
    LocalFrame,
    MapFrame,
    enu_to_ned,
    ned_to_enu,
    px4_custom_mode,
    px4_mode_name,
    px4_mode_numbers,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
    yaw_rate_enu_to_ned,
)
from fleet.mavlink.params import FLOAT, INT32, decode, encode, param_name
from fleet.mavlink.protocol import MAV, POSITION_VELOCITY_YAW, VELOCITY_YAW_RATE, MissionItem, command_name, result_name
from fleet.mavlink.transport import LinkStats, MavlinkLink

FloatArray = NDArray[np.float64]
FLYING_STATES = (MAV.MAV_LANDED_STATE_IN_AIR, MAV.MAV_LANDED_STATE_TAKEOFF, MAV.MAV_LANDED_STATE_LANDING)
REBOOT_JUMP_MS = 10_000
"""A ``time_boot_ms`` that falls back by more than this is a reboot, not a late packet."""
IN_PROGRESS_TIMEOUT_S = 10.0
"""How long a command acknowledged IN_PROGRESS may take to give its final result (wall s)."""
FTP_CHUNK = 239
"""Data bytes in one MAVLink FTP payload."""
_CATALOGS: dict[tuple[str, int], EventCatalog] = {}
"""Events metadata already read, by file and CRC: a team of one firmware reads it once."""


class MissionTransferFailed(CommandFailure):
    """A mission upload or download that the vehicle refused or that ran out of retries."""

    code = "mission_transfer_failed"


@dataclass(frozen=True)
class FlightTarget:
    """A flight setpoint in the map frame: position (m), velocity feed-forward (m/s), yaw (rad, map)."""

    position: FloatArray
    velocity: FloatArray | None = None
    yaw_rad: float | None = None


@dataclass(frozen=True)
class DriveTarget:
    """A ground-drive setpoint: forward speed along the rover's axis (m/s) and yaw rate (rad/s, counter-clockwise)."""

    forward_mps: float
    yaw_rate_rps: float


Target = FlightTarget | DriveTarget


class ModuleClient:
    """The adapter's view of, and handle on, one module (see the module docstring)."""

    def __init__(
        self,
        name: str,
        system: int,
        link: MavlinkLink,
        frame: MapFrame,
        *,
        ack_timeout_s: float = 1.0,
        retries: int = 3,
        mission_timeout_s: float = 1.5,
        mission_retries: int = 5,
        clock: Callable[[], float] = time.monotonic,
        capacity_wh: float | None = None,
    ) -> None:
        self.name = name
        self.system = system
        self.component = MAV.MAV_COMP_ID_AUTOPILOT1
        self.link = link
        self.frame = frame
        self.ack_timeout_s = ack_timeout_s
        self.retries = retries
        self.mission_timeout_s = mission_timeout_s
        self.mission_retries = mission_retries
        self._clock = clock
        # telemetry
        self.heartbeat_wall: float | None = None
        self.heartbeats = 0
        self.autopilot = MAV.MAV_AUTOPILOT_INVALID
        self.armed = False
        self.mode = "UNKNOWN"
        self.custom_mode: int | None = None
        self.landed_state = MAV.MAV_LANDED_STATE_UNDEFINED
        self.position: FloatArray | None = None
        self.velocity = np.zeros(3)
        self.yaw_rad = 0.0
        self.position_wall = 0.0
        self.local: LocalFrame | None = None
        self.soc = 1.0
        self.energy_wh = 0.0
        self._energy_base_wh: float | None = None
        self._charge_mah: float | None = None
        self._charge_energy_wh = 0.0
        self._soc_base: float | None = None
        self.capacity_wh = capacity_wh
        """The pack's energy (Wh): with neither an energy nor a charge counter, energy is the charge fraction lost
        times this."""
        self.energy_source = "none"
        """Where ``energy_wh`` comes from: ``energy_consumed``, ``current_consumed`` (charge at the pack
        voltage), ``battery_remaining`` (the fraction lost, times ``capacity_wh``) or ``none`` yet."""
        self._battery_seen = False
        self.prearm_ok: bool | None = None
        """The SYS_STATUS pre-arm check: True passing, False failing, None when the vehicle does not report it."""
        self.home: FloatArray | None = None
        """HOME_POSITION in the map frame (m), once the vehicle has said it."""
        self._status_id = 0
        self.status_texts: list[tuple[float, int, str]] = []
        """The latest STATUSTEXT s: ``(wall s, MAV_SEVERITY, text)``, newest last (the last 20)."""
        self._boot_ms: dict[str, int] = {}
        self.events: EventCatalog | None = None
        """The vehicle's events metadata, once read; events arriving before it are counted, not decoded."""
        self.arming = ArmingReport()
        self.arming_report_wall: float | None = None
        self._ftp_inbox: asyncio.Queue[Any] | None = None
        self._ftp_lock = asyncio.Lock()
        self._ftp_seq = 0
        self._metadata: asyncio.Future[Any] | None = None
        # commands and missions
        self._pending: dict[int, asyncio.Future[int]] = {}
        self._in_progress: set[int] = set()
        self._params: dict[str, asyncio.Future[float]] = {}
        self.param_types: dict[str, int] = {}
        """MAV_PARAM_TYPE of each parameter the vehicle sent (what a PARAM_SET of it must carry)."""
        self._mission_inbox: asyncio.Queue[Any] | None = None
        self._mission_lock = asyncio.Lock()
        self.mission_current = -1
        self.mission_total = 0
        self.reached: set[int] = set()
        self.progress_changed = asyncio.Event()

    @property
    def stats(self) -> LinkStats:
        return self.link.stats

    # ======================================================================================================
    # what the module says
    # ======================================================================================================
    @property
    def flying(self) -> bool:
        return self.landed_state in FLYING_STATES

    @property
    def on_ground(self) -> bool:
        return self.landed_state == MAV.MAV_LANDED_STATE_ON_GROUND

    def estimate(self, *, scale: float = 1.0) -> tuple[FloatArray, FloatArray, float]:
        """Position extrapolated to now with the velocity (m), velocity (m/s), yaw (rad); map frame.

        ``scale`` is vehicle seconds per wall second (the adapter's time scale).
        """
        if self.position is None:
            return np.zeros(3), np.zeros(3), self.yaw_rad
        age = min(0.5, max(0.0, self._clock() - self.position_wall)) * scale
        return self.position + self.velocity * age, self.velocity.copy(), self.yaw_rad

    def receive(self, msg: Any) -> None:
        """Take one message from the link (on the loop's thread)."""
        handler = _HANDLERS.get(msg.get_type())
        if handler is not None:
            handler(self, msg)

    def _fresh(self, kind: str, boot_ms: int) -> bool:
        """Whether a timestamped message is newer than the last of its kind (late packets are stale)."""
        last = self._boot_ms.get(kind)
        if last is not None and boot_ms < last and last - boot_ms < REBOOT_JUMP_MS:
            self.stats.ignore("stale")
            return False
        self._boot_ms[kind] = boot_ms
        return True

    def _on_heartbeat(self, msg: Any) -> None:
        if msg.autopilot == MAV.MAV_AUTOPILOT_INVALID or msg.get_srcComponent() != self.component:
            return  # another component of the vehicle (camera, companion), not its autopilot
        self.heartbeat_wall = self._clock()
        self.heartbeats += 1
        self.autopilot = int(msg.autopilot)
        self.armed = bool(msg.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
        custom = bool(msg.base_mode & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        self.mode = px4_mode_name(msg.custom_mode) if custom else f"BASE({msg.base_mode})"
        self.custom_mode = int(msg.custom_mode) if custom else None

    def _on_global_position(self, msg: Any) -> None:
        if not self._fresh("global_position", int(msg.time_boot_ms)):
            return
        if self.local is None:
            self.position = np.array(self.frame.from_global_int(msg.lat, msg.lon, msg.alt / 1000.0))
            self.velocity = np.array(ned_to_enu((msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0)))
            self.position_wall = self._clock()
        if "attitude" not in self._boot_ms and msg.hdg != 65535:
            self.yaw_rad = yaw_ned_to_enu(math.radians(msg.hdg / 100.0))

    def _on_local_position(self, msg: Any) -> None:
        if self.local is None or not self._fresh("local_position", int(msg.time_boot_ms)):
            return
        values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        if not all(math.isfinite(v) for v in values):
            self.stats.ignore("not_finite")
            return
        self.position = np.array(self.local.to_map((msg.x, msg.y, msg.z)))
        self.velocity = np.array(ned_to_enu((msg.vx, msg.vy, msg.vz)))
        self.position_wall = self._clock()

    def _on_origin(self, msg: Any) -> None:
        self.local = LocalFrame(self.frame.from_global_int(msg.latitude, msg.longitude, msg.altitude / 1000.0))

    def _on_attitude(self, msg: Any) -> None:
        if math.isfinite(msg.yaw) and self._fresh("attitude", int(msg.time_boot_ms)):
            self.yaw_rad = yaw_ned_to_enu(float(msg.yaw))

    def _on_extended_state(self, msg: Any) -> None:
        self.landed_state = int(msg.landed_state)

    def _on_battery(self, msg: Any) -> None:
        self._battery_seen = True
        if msg.battery_remaining >= 0:
            self.soc = msg.battery_remaining / 100.0
        if msg.energy_consumed >= 0:
            wh = msg.energy_consumed * 100.0 / 3600.0
            if self._energy_base_wh is None:
                self._energy_base_wh = wh
            self.energy_wh = wh - self._energy_base_wh
            self.energy_source = "energy_consumed"
            return
        if msg.current_consumed >= 0:
            self._integrate_charge(float(msg.current_consumed), _pack_voltage(msg))
        if self._charge_energy_wh > 0.0:
            self.energy_wh, self.energy_source = self._charge_energy_wh, "current_consumed"
        elif self.capacity_wh is not None and msg.battery_remaining >= 0:
            # no charge counter (PX4 SITL, a pack without a current sensor): the charge fraction it lost
            soc = msg.battery_remaining / 100.0
            self._soc_base = soc if self._soc_base is None else max(self._soc_base, soc)
            self.energy_wh, self.energy_source = (self._soc_base - soc) * self.capacity_wh, "battery_remaining"

    def _integrate_charge(self, charge_mah: float, volts: float | None) -> None:
        """Energy (Wh) from drawn charge: each report's new charge at that report's pack voltage."""
        last, self._charge_mah = self._charge_mah, charge_mah
        if last is None or volts is None or charge_mah < last:  # the first report, or a counter reset
            return
        self._charge_energy_wh += (charge_mah - last) / 1000.0 * volts

    def _on_sys_status(self, msg: Any) -> None:
        if not self._battery_seen and msg.battery_remaining >= 0:
            self.soc = msg.battery_remaining / 100.0
        prearm = MAV.MAV_SYS_STATUS_PREARM_CHECK
        if msg.onboard_control_sensors_present & prearm:
            self.prearm_ok = bool(msg.onboard_control_sensors_health & prearm)

    def _on_home(self, msg: Any) -> None:
        self.home = np.array(self.frame.from_global_int(msg.latitude, msg.longitude, msg.altitude / 1000.0))

    def _on_statustext(self, msg: Any) -> None:
        text = msg.text.decode("utf-8", "replace") if isinstance(msg.text, bytes) else str(msg.text)
        text = text.split("\x00", 1)[0]
        chunk_id, chunk = int(getattr(msg, "id", 0) or 0), int(getattr(msg, "chunk_seq", 0) or 0)
        if chunk_id and chunk and self.status_texts and self._status_id == chunk_id:
            t, severity, head = self.status_texts[-1]  # the next 50 characters of a longer text
            self.status_texts[-1] = (t, severity, head + text)
            return
        self._status_id = chunk_id
        self.status_texts = [*self.status_texts[-19:], (self._clock(), int(msg.severity), text)]

    def said_since(self, wall_s: float) -> list[str]:
        """What the vehicle said (STATUSTEXT and events, a text said both ways once) since wall time ``wall_s``."""
        said: list[str] = []
        for t, _, text in self.status_texts:
            if t >= wall_s and text.strip() not in said:
                said.append(text.strip())
        return said

    def _on_event(self, msg: Any) -> None:
        if self.events is None or msg.destination_system not in (0, self.link.encoder.srcSystem):
            self.stats.ignore("event_undecoded" if self.events is None else "event_not_mine")
            return
        event = self.events.describe(int(msg.id), bytes(msg.arguments), int(msg.log_levels))
        if event is None:
            self.stats.ignore("event_unknown_id")
        elif event.group == "arming_check":
            self.arming.take(event)
            self.arming_report_wall = self._clock()
        elif event.group != "health" and event.text:
            self.status_texts = [*self.status_texts[-19:], (self._clock(), event.level, event.text)]

    def _mode_group(self, custom_mode: int | None) -> int | None:
        """The arming report's mode group of a HEARTBEAT ``custom_mode`` (from the events metadata)."""
        if self.events is None or custom_mode is None:
            return None
        return self.events.mode_groups.get(custom_mode)

    def arming_blockers(self, mode: str | None = None) -> list[str]:
        """The failing arming checks of the vehicle's last report that block ``mode`` (a PX4 mode name; the
        mode it is in when None; every failing check when the mode's group is not known)."""
        return self.arming.blocking(self._mode_group(px4_custom_mode(mode) if mode else self.custom_mode))

    def armable_in(self, mode: str) -> bool | None:
        """Whether the vehicle's last arming report lets it arm in ``mode`` (a PX4 mode name); None when it
        has not reported (no events metadata, or no report yet)."""
        bit = self._mode_group(px4_custom_mode(mode))
        return None if bit is None else self.arming.can_arm(bit)

    def _on_ack(self, msg: Any) -> None:
        future = self._pending.get(int(msg.command))
        mine = msg.target_system in (0, self.link.encoder.srcSystem)
        if future is None or future.done() or not mine:
            self.stats.ignore("ack_unexpected")
            return
        if msg.result == MAV.MAV_RESULT_IN_PROGRESS:
            self._in_progress.add(int(msg.command))  # the final answer follows: wait for it, do not resend
            return
        future.set_result(int(msg.result))

    def _on_mission(self, msg: Any) -> None:
        if self._mission_inbox is None:
            self.stats.ignore("mission_unexpected")
            return
        self._mission_inbox.put_nowait(msg)

    def _on_mission_current(self, msg: Any) -> None:
        self.mission_current = int(msg.seq)
        self.mission_total = int(getattr(msg, "total", 0) or 0)
        self.progress_changed.set()

    def _on_item_reached(self, msg: Any) -> None:
        self.reached.add(int(msg.seq))
        self.progress_changed.set()

    # ======================================================================================================
    # telling the module
    # ======================================================================================================
    def send(self, message: Any) -> None:
        self.link.send(message)

    async def command(
        self, command: int, params: Sequence[float] = (), *, timeout_s: float | None = None, retries: int | None = None
    ) -> int:
        """Send COMMAND_LONG ``command`` with ``params`` (up to 7) and return the acknowledged MAV_RESULT.

        Raises :class:`ModuleUnresponsive` when no acknowledgement comes after the retries.
        """
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        timeout = self.ack_timeout_s if timeout_s is None else timeout_s
        tries = (self.retries if retries is None else retries) + 1
        if command in self._pending and not self._pending[command].done():
            self._pending[command].cancel()  # one outstanding command of each kind: the newer one wins
        future: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        self._pending[command] = future
        self._in_progress.discard(command)
        try:
            for attempt in range(tries):
                self.send(
                    MAV.MAVLink_command_long_message(
                        self.system, self.component, command, min(attempt, 255), *values[:7]
                    )
                )
                try:
                    return await asyncio.wait_for(asyncio.shield(future), timeout)
                except TimeoutError:
                    if command not in self._in_progress:
                        continue
                try:  # IN_PROGRESS (PX4's gripper answers so, then its result after PD_GRIPPER_TO)
                    return await asyncio.wait_for(asyncio.shield(future), IN_PROGRESS_TIMEOUT_S)
                except TimeoutError:
                    # the result may be what a lossy link lost: asked again, the vehicle answers again
                    self._in_progress.discard(command)
        finally:
            self._in_progress.discard(command)
            if self._pending.get(command) is future:
                del self._pending[command]
        raise ModuleUnresponsive(
            f"{self.name} did not acknowledge {command_name(command)} ({tries} tries, {timeout:.1f} s each)",
            module=self.name,
            detail={"command": command_name(command), "tries": tries},
        )

    async def command_ok(self, command: int, params: Sequence[float] = (), *, what: str | None = None) -> None:
        """:meth:`command` that must be ACCEPTED; any other result is a :class:`CommandFailure` that quotes
        what the vehicle said about it (STATUSTEXT, e.g. PX4's "Arming denied: ...")."""
        sent = self._clock()
        result = await self.command(command, params)
        if result != MAV.MAV_RESULT_ACCEPTED:
            await asyncio.sleep(0.05)  # a reason sent just after the ack
            said = self.said_since(sent)
            if command == MAV.MAV_CMD_COMPONENT_ARM_DISARM and self.events is not None:
                said += await self._fresh_arming_blockers(sent)
            because = f" ({'; '.join(said)})" if said else ""
            raise CommandFailure(
                f"{self.name} refused {what or command_name(command)}: {result_name(result)}{because}",
                module=self.name,
                detail={"command": command_name(command), "result": result_name(result), "vehicle_said": said},
            )

    async def _fresh_arming_blockers(self, since: float, wait_s: float = 0.5) -> list[str]:
        """The failing checks of an arming report sent after ``since`` (PX4 re-sends it on a refusal)."""
        deadline = self._clock() + wait_s
        while (self.arming_report_wall or -math.inf) < since and self._clock() < deadline:
            await asyncio.sleep(0.05)
        return [f"arming check: {text}" for text in self.arming_blockers()]

    async def set_mode(self, mode: str) -> int:
        main, sub = px4_mode_numbers(mode)
        return await self.command(MAV.MAV_CMD_DO_SET_MODE, (MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub))

    async def arm(self, arm: bool = True) -> int:
        return await self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0,))

    async def read_param(self, name: str, *, timeout_s: float | None = None) -> float | None:
        """The value of parameter ``name`` (PARAM_REQUEST_READ; PX4's bytewise integers decoded), or None when
        the vehicle does not answer (it has no such parameter)."""
        future: asyncio.Future[float] = asyncio.get_running_loop().create_future()
        self._params[name] = future
        request = MAV.MAVLink_param_request_read_message(self.system, self.component, name.encode("ascii"), -1)
        try:
            for _ in range(self.retries + 1):
                self.send(request)
                try:
                    return await asyncio.wait_for(asyncio.shield(future), timeout_s or self.ack_timeout_s)
                except TimeoutError:
                    continue
            return None
        finally:
            self._params.pop(name, None)

    async def set_param(self, name: str, value: float) -> float | None:
        """Set parameter ``name`` (PARAM_SET, of the type the vehicle gave it, PX4's integers bytewise) and
        return the value the vehicle echoes (it keeps its own when it refuses one); None when it does not
        answer (it has no such parameter)."""
        if name not in self.param_types and await self.read_param(name) is None:
            return None
        kind = self.param_types[name]
        bytewise = kind == INT32 and self.autopilot == MAV.MAV_AUTOPILOT_PX4
        carried = encode(value, INT32) if bytewise else float(value)
        request = MAV.MAVLink_param_set_message(self.system, self.component, name.encode("ascii"), carried, kind)
        future: asyncio.Future[float] = asyncio.get_running_loop().create_future()
        self._params[name] = future
        try:
            for _ in range(self.retries + 1):
                self.send(request)
                try:
                    return await asyncio.wait_for(asyncio.shield(future), self.ack_timeout_s)
                except TimeoutError:
                    continue
            return None
        finally:
            self._params.pop(name, None)

    def _on_param_value(self, msg: Any) -> None:
        name = param_name(msg.param_id)
        self.param_types[name] = int(msg.param_type)
        future = self._params.get(name)
        if future is None or future.done():
            return
        carried = float(msg.param_value)
        # PX4 sends an INT32's bytes; a small integer's bytes read as a float are a denormal, which a C-cast
        # integer never is: that tells the encoding even before the vehicle's heartbeat named its autopilot
        denormal = carried != 0.0 and abs(carried) < 1.2e-38
        bytewise = int(msg.param_type) == INT32 and (self.autopilot == MAV.MAV_AUTOPILOT_PX4 or denormal)
        future.set_result(decode(carried, INT32 if bytewise else FLOAT))

    async def request_message(self, message_id: int) -> int:
        return await self.command(MAV.MAV_CMD_REQUEST_MESSAGE, (float(message_id),))

    def send_target(self, target: Target, *, time_boot_ms: int = 0) -> None:
        """Stream one setpoint: flight targets in the vehicle's local NED frame when its origin is known (else
        as global coordinates), drive targets in its body frame."""
        if isinstance(target, DriveTarget):
            self.send(
                MAV.MAVLink_set_position_target_local_ned_message(
                    time_boot_ms, self.system, self.component, MAV.MAV_FRAME_BODY_NED, VELOCITY_YAW_RATE,
                    0.0, 0.0, 0.0, target.forward_mps, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    yaw_rate_enu_to_ned(target.yaw_rate_rps),
                )
            )  # fmt: skip
            return
        p = target.position
        v = target.velocity if target.velocity is not None else np.zeros(3)
        vn, ve, vd = enu_to_ned((float(v[0]), float(v[1]), float(v[2])))
        yaw = yaw_enu_to_ned(target.yaw_rad) if target.yaw_rad is not None else math.nan
        mask = POSITION_VELOCITY_YAW | (MAV.POSITION_TARGET_TYPEMASK_YAW_IGNORE if target.yaw_rad is None else 0)
        if self.local is not None:
            n, e, d = self.local.from_map((float(p[0]), float(p[1]), float(p[2])))
            message = MAV.MAVLink_set_position_target_local_ned_message(
                time_boot_ms, self.system, self.component, MAV.MAV_FRAME_LOCAL_NED, mask,
                n, e, d, vn, ve, vd, 0.0, 0.0, 0.0, yaw, 0.0,
            )  # fmt: skip
        else:
            lat, lon, alt = self.frame.to_global_int((float(p[0]), float(p[1]), float(p[2])))
            message = MAV.MAVLink_set_position_target_global_int_message(
                time_boot_ms, self.system, self.component, MAV.MAV_FRAME_GLOBAL_INT, mask,
                lat, lon, alt, vn, ve, vd, 0.0, 0.0, 0.0, yaw, 0.0,
            )  # fmt: skip
        self.send(message)

    # ======================================================================================================
    # the vehicle's files (MAVLink FTP) and its events metadata
    # ======================================================================================================
    async def load_events_metadata(self) -> EventCatalog:
        """Read the vehicle's events metadata as QGroundControl does: COMPONENT_METADATA names the general
        metadata file, which names the events file; both are read over MAVLink FTP. Raises
        :class:`CommandFailure` (the step that failed named) when the vehicle has none or a file cannot be read."""
        general_uri = (await self._component_metadata()).split("\x00", 1)[0]
        try:
            general = json.loads(_maybe_xz(await self.ftp_read(_mftp_path(general_uri, self.name))))
            entry = next(e for e in general.get("metadataTypes", []) if e.get("type") == METADATA_TYPE_EVENTS)
        except (ValueError, StopIteration, AttributeError, lzma.LZMAError) as exc:
            raise CommandFailure(f"{self.name}'s general metadata ({general_uri}) names no events file: {exc}") from exc
        key = (str(entry.get("uri")), int(entry.get("fileCrc", 0)))
        if key not in _CATALOGS:
            data = await self.ftp_read(_mftp_path(key[0], self.name))
            try:
                _CATALOGS[key] = EventCatalog.from_file_bytes(data)
            except ValueError as exc:
                raise CommandFailure(f"{self.name}'s events metadata ({key[0]}) is unreadable: {exc}") from exc
        self.events = _CATALOGS[key]
        return self.events

    async def _component_metadata(self) -> str:
        self._metadata = asyncio.get_running_loop().create_future()
        try:
            result = await self.request_message(COMPONENT_METADATA)
            if result != MAV.MAV_RESULT_ACCEPTED:
                raise CommandFailure(f"{self.name} has no component metadata: {result_name(result)}", module=self.name)
            msg = await asyncio.wait_for(self._metadata, 2.0 * self.ack_timeout_s)
        except TimeoutError:
            raise CommandFailure(f"{self.name} accepted but sent no COMPONENT_METADATA", module=self.name) from None
        finally:
            self._metadata = None
        uri = msg.uri
        return uri.decode("ascii", "replace") if isinstance(uri, bytes) else str(uri)

    def _on_component_metadata(self, msg: Any) -> None:
        if self._metadata is not None and not self._metadata.done():
            self._metadata.set_result(msg)

    async def ftp_read(self, path: str) -> bytes:
        """The whole file ``path`` from the vehicle (MAVLink FTP: OpenFileRO, ReadFile until its size,
        TerminateSession); a refusal or no answer is a :class:`CommandFailure` naming the file."""
        async with self._ftp_lock:
            self._ftp_inbox = asyncio.Queue()
            session = None
            try:
                opened = await self._ftp(_FTP_OPEN_RO, path, data=path.encode("utf-8"))
                session, size = opened[1], struct.unpack_from("<I", opened[4].ljust(4, b"\x00"))[0]
                content = bytearray()
                while len(content) < size:
                    chunk = await self._ftp(_FTP_READ, path, session=session, offset=len(content), size=FTP_CHUNK)
                    if not chunk[4]:
                        break
                    content += chunk[4]
                if len(content) != size:
                    raise CommandFailure(f"{self.name}: {path} ended at {len(content)} of {size} bytes")
                return bytes(content)
            finally:
                if session is not None:
                    with contextlib.suppress(CommandFailure):
                        await self._ftp(_FTP_TERMINATE, path, session=session)
                self._ftp_inbox = None

    async def _ftp(
        self, opcode: int, path: str, *, session: int = 0, offset: int = 0, size: int = 0, data: bytes = b""
    ) -> tuple[int, int, int, int, bytes]:
        """One FTP request and its answer ``(seq, session, opcode, req_opcode, data)``, resent on silence."""
        assert self._ftp_inbox is not None
        self._ftp_seq = (self._ftp_seq + 1) & 0xFFFF
        seq = self._ftp_seq
        header = struct.pack("<HBBBBBBI", seq, session, opcode, size or len(data), 0, 0, 0, offset)
        request = MAV.MAVLink_file_transfer_protocol_message(
            0, self.system, self.component, list((header + data).ljust(251, b"\x00"))
        )
        for _ in range(self.retries + 1):
            self.send(request)
            deadline = self._clock() + self.ack_timeout_s
            while (left := deadline - self._clock()) > 0:
                try:
                    answer = _ftp_answer(await asyncio.wait_for(self._ftp_inbox.get(), left))
                except TimeoutError:
                    break
                if answer[0] != (seq + 1) & 0xFFFF or answer[3] != opcode:
                    self.stats.ignore("ftp_unexpected")
                    continue
                if answer[2] == _FTP_NAK:
                    error = answer[4][0] if answer[4] else 0
                    raise CommandFailure(f"{self.name} refused to read {path}: {_FTP_ERRORS.get(error, error)}")
                return answer
        raise CommandFailure(f"{self.name} did not answer the file transfer of {path}", module=self.name)

    def _on_ftp(self, msg: Any) -> None:
        if self._ftp_inbox is None or msg.target_system not in (0, self.link.encoder.srcSystem):
            self.stats.ignore("ftp_unexpected")
            return
        self._ftp_inbox.put_nowait(bytes(msg.payload))

    # ======================================================================================================
    # the mission protocol (the ground side)
    # ======================================================================================================
    async def upload_mission(
        self, items: Sequence[MissionItem], *, mission_type: int = MAV.MAV_MISSION_TYPE_MISSION
    ) -> None:
        """Upload ``items`` (replacing the vehicle's mission); raises :class:`MissionTransferFailed`."""
        async with self._mission_lock:
            inbox = self._open_transfer()
            try:
                await self._upload(inbox, list(items), mission_type)
            finally:
                self._mission_inbox = None

    async def _upload(self, inbox: asyncio.Queue[Any], items: list[MissionItem], mission_type: int) -> None:
        last: Any = MAV.MAVLink_mission_count_message(self.system, self.component, len(items), mission_type)
        self.send(last)
        sent: set[int] = set()
        misses = 0
        while True:
            msg = await self._next_mission_message(inbox)
            if msg is None:
                misses += 1
                if misses > self.mission_retries:
                    raise self._transfer_failure("upload", f"no answer after {misses - 1} retries")
                self.send(last)
                continue
            kind = msg.get_type()
            if getattr(msg, "mission_type", mission_type) != mission_type:
                self.stats.ignore("mission_type_mismatch")
            elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                seq = int(msg.seq)
                if not 0 <= seq < len(items):
                    self.stats.ignore("mission_request_out_of_range")
                    continue
                last = items[seq].to_message(self.system, self.component, seq, current=seq == 0)
                self.send(last)
                sent.add(seq)
                misses = 0
            elif kind == "MISSION_ACK":
                if msg.type != MAV.MAV_MISSION_ACCEPTED:
                    raise self._transfer_failure("upload", f"the vehicle answered {_mission_result(msg.type)}")
                if len(sent) == len(items):
                    return
                self.stats.ignore("mission_ack_early")
            else:
                self.stats.ignore("mission_unexpected")

    async def download_mission(self, *, mission_type: int = MAV.MAV_MISSION_TYPE_MISSION) -> list[MissionItem]:
        """The vehicle's mission items, in order; raises :class:`MissionTransferFailed`."""
        async with self._mission_lock:
            inbox = self._open_transfer()
            try:
                count = await self._download_count(inbox, mission_type)
                items = [await self._download_item(inbox, seq, mission_type) for seq in range(count)]
                self.send(
                    MAV.MAVLink_mission_ack_message(self.system, self.component, MAV.MAV_MISSION_ACCEPTED, mission_type)
                )
                return items
            finally:
                self._mission_inbox = None

    async def _download_count(self, inbox: asyncio.Queue[Any], mission_type: int) -> int:
        request = MAV.MAVLink_mission_request_list_message(self.system, self.component, mission_type)
        for _ in range(self.mission_retries + 1):
            self.send(request)
            while (msg := await self._next_mission_message(inbox)) is not None:
                if msg.get_type() == "MISSION_COUNT" and msg.mission_type == mission_type:
                    return int(msg.count)
                self.stats.ignore("mission_unexpected")
        raise self._transfer_failure("download", "no MISSION_COUNT")

    async def _download_item(self, inbox: asyncio.Queue[Any], seq: int, mission_type: int) -> MissionItem:
        request = MAV.MAVLink_mission_request_int_message(self.system, self.component, seq, mission_type)
        for _ in range(self.mission_retries + 1):
            self.send(request)
            while (msg := await self._next_mission_message(inbox)) is not None:
                if msg.get_type() != "MISSION_ITEM_INT" or msg.mission_type != mission_type:
                    self.stats.ignore("mission_unexpected")
                elif int(msg.seq) != seq:
                    self.stats.ignore("mission_item_wrong_seq")
                else:
                    return MissionItem.from_message(msg)
        raise self._transfer_failure("download", f"no item {seq}")

    def _open_transfer(self) -> asyncio.Queue[Any]:
        self._mission_inbox = asyncio.Queue()
        return self._mission_inbox

    async def _next_mission_message(self, inbox: asyncio.Queue[Any]) -> Any:
        """The next mission message, or ``None`` after the protocol's timeout."""
        try:
            return await asyncio.wait_for(inbox.get(), self.mission_timeout_s)
        except TimeoutError:
            return None

    def _transfer_failure(self, what: str, why: str) -> MissionTransferFailed:
        return MissionTransferFailed(f"mission {what} to {self.name} failed: {why}", module=self.name)


_FTP_TERMINATE, _FTP_OPEN_RO, _FTP_READ, _FTP_ACK, _FTP_NAK = 1, 4, 5, 128, 129
_FTP_ERRORS = {1: "failed", 2: "failed (errno)", 3: "invalid data size", 4: "invalid session", 5: "no sessions left",
               6: "end of file", 7: "unknown command", 8: "file exists", 9: "file is write-protected",
               10: "file not found"}  # fmt: skip


def _ftp_answer(payload: bytes) -> tuple[int, int, int, int, bytes]:
    """``(seq, session, opcode, req_opcode, data)`` of an FTP payload."""
    seq, session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", payload.ljust(12, b"\x00"))
    return seq, session, opcode, req_opcode, payload[12 : 12 + size]


def _mftp_path(uri: str, module: str) -> str:
    """The file path of an ``mftp://[;comp=N]path`` URI (the component part dropped: we read the autopilot's)."""
    if not uri.startswith("mftp://"):
        raise CommandFailure(f"{module}'s metadata is at {uri!r}, not on the vehicle (mftp://)", module=module)
    path = uri[len("mftp://") :]
    return path.split("]", 1)[1] if path.startswith("[") else path


def _maybe_xz(data: bytes) -> bytes:
    return lzma.decompress(data) if data[:6] == b"\xfd7zXZ\x00" else data


def _mission_result(value: int) -> str:
    entry = MAV.enums["MAV_MISSION_RESULT"].get(int(value))
    return entry.name if entry is not None else str(value)


_HANDLERS: dict[str, Callable[[ModuleClient, Any], None]] = {
    "HEARTBEAT": ModuleClient._on_heartbeat,
    "GLOBAL_POSITION_INT": ModuleClient._on_global_position,
    "LOCAL_POSITION_NED": ModuleClient._on_local_position,
    "GPS_GLOBAL_ORIGIN": ModuleClient._on_origin,
    "ATTITUDE": ModuleClient._on_attitude,
    "EXTENDED_SYS_STATE": ModuleClient._on_extended_state,
    "BATTERY_STATUS": ModuleClient._on_battery,
    "SYS_STATUS": ModuleClient._on_sys_status,
    "HOME_POSITION": ModuleClient._on_home,
    "EVENT": ModuleClient._on_event,
    "COMPONENT_METADATA": ModuleClient._on_component_metadata,
    "FILE_TRANSFER_PROTOCOL": ModuleClient._on_ftp,
    "STATUSTEXT": ModuleClient._on_statustext,
    "PARAM_VALUE": ModuleClient._on_param_value,
    "COMMAND_ACK": ModuleClient._on_ack,
    "MISSION_COUNT": ModuleClient._on_mission,
    "MISSION_REQUEST_INT": ModuleClient._on_mission,
    "MISSION_REQUEST": ModuleClient._on_mission,
    "MISSION_ITEM_INT": ModuleClient._on_mission,
    "MISSION_ACK": ModuleClient._on_mission,
    "MISSION_CURRENT": ModuleClient._on_mission_current,
    "MISSION_ITEM_REACHED": ModuleClient._on_item_reached,
}


def _pack_voltage(msg: Any) -> float | None:
    """The pack voltage (V) of a BATTERY_STATUS: its cells summed (UINT16_MAX marks a cell not reported)."""
    cells = [v for v in list(msg.voltages) + list(getattr(msg, "voltages_ext", []) or []) if 0 < v < 65535]
    return sum(cells) / 1000.0 if cells else None
