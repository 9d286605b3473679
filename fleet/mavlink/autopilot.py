"""PX4-like autopilots on the simulated team: what the MAVLink face of :mod:`fleet.mavlink.sim_vehicles` drives.

:class:`AutopilotTeam` flies the simulated team's physics (:class:`~fleet.sim.physics.TeamPhysics`: the same
dynamics, estimates, wind, energy, touchdown dispersion and lock capture as :class:`~fleet.sim.team.SimTeam`)
and its faults (:class:`~fleet.sim.health.TeamHealth`), with one autopilot per module in place of the team
behaviours, as on the real Pixhawks: each module is armed, switched between flight modes and fed setpoints
from outside, and flies itself. The scout, which SimTeam keeps parked, gets the same multirotor dynamics
(the shared flight kernel) so it can fly missions and scan.

Autopilot behaviour, per module (map frame, ENU; positions in metres):

- ``OFFBOARD``: tracks the latest position/velocity/yaw setpoint with the simulation's position controller
  (``a = a_ff + kp (p_sp - p) + kd (v_sp - v)``). A landed, armed module takes off when its setpoint lies
  above it. Entering needs a setpoint younger than ``COM_OF_LOSS_T``; when none arrived for that long the
  module falls back to ``AUTO.LOITER`` (PX4's offboard-loss failsafe). On the ground, assembled rovers
  take body-frame velocity and yaw-rate setpoints: each rover's command becomes its two track speeds, and
  the rigid body moves by the twist that best explains all four (:func:`fleet.ground.twist_from_track_speeds`).
- ``AUTO.TAKEOFF`` climbs to its altitude (never less than ``MIS_TAKEOFF_ALT`` above the module, as PX4)
  and loiters; ``AUTO.LAND`` descends where it is and lands; ``AUTO.LOITER`` holds position, or flies to a
  DO_REPOSITION target at ``MPC_XY_CRUISE`` and holds there; ``POSCTL`` holds; ``AUTO.RTL`` climbs to
  ``RTL_RETURN_ALT`` above home (or stays higher), flies over home and lands; ``POSCTL.ORBIT`` circles a
  DO_ORBIT's centre (:class:`Orbit`) and holds after its orbits; ``AUTO.MISSION`` flies the
  uploaded mission (NAV_TAKEOFF, NAV_WAYPOINT with hold time and acceptance radius, NAV_LAND,
  NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED) at ``MPC_XY_CRUISE`` unless a DO_CHANGE_SPEED says otherwise.
- A module locked into the assembled vehicle refuses takeoff and return; refusals are said in ``status``
  (STATUSTEXT), as PX4 says them.
- A module that touches its floor after being airborne lands and disarms; the payload's floor is the rovers'
  supports when it is over a landed rover formation, and the ground elsewhere.
- Electromagnetic locks engage only with the payload sitting on the supports and each arm within the capture
  radius of its rover (and no injected lock fault); with all four engaged the team snaps into the assembled
  geometry. Releasing any lock disassembles it.

Faults (:class:`~fleet.sim.faults.Fault`) count from the simulation's start (``after_s``); a ``link_loss``
silences the module's radio. :meth:`AutopilotTeam.cut_link` silences one at once.

Times: physics runs on simulated time (``t``); setpoint freshness is judged on the wall clock
(``wall_s``, set by the server before each step), because it is about the network.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fleet.docking import formation_centre
from fleet.geometry import MODULES, ROVERS, TEAM
from fleet.ground import twist_from_track_speeds
from fleet.mavlink.frames import LocalFrame, MapFrame
from fleet.mavlink.params import ParamStore
from fleet.mavlink.protocol import MAV, RELATIVE_ALT_FRAMES, MissionItem
from fleet.sim.faults import Fault
from fleet.sim.health import TeamHealth
from fleet.sim.params import SimParams
from fleet.sim.physics import StartPose, TeamPhysics
from fleet.sim.scout import ScanPose, ScoutBody
from planner.geo import GeoOrigin
from planner.manoeuvres import BELOW_FLOOR_M
from planner.terrain import TerrainMap

FloatArray = NDArray[np.float64]
PAYLOAD = 0
SCOUT = "scout"
_TEAM_INDEX = {name: k for k, name in enumerate(TEAM)}
TAKEOFF_MARGIN_M = 0.2
"""A landed, armed module takes off for a setpoint at least this far above it (less only presses it down)."""
LANDING_ARMED_AFTER_S = 0.5
"""After a takeoff, touching the floor counts as a landing once the module climbed 0.15 m or after this long."""
SUPPORT_CAPTURE_M = 0.35
"""The payload lands on the supports when its centre is within this of the rover formation's centre."""
ACCEPTED = MAV.MAV_RESULT_ACCEPTED
DENIED = MAV.MAV_RESULT_DENIED
FAILED = MAV.MAV_RESULT_FAILED
TEMPORARILY_REJECTED = MAV.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = MAV.MAV_RESULT_UNSUPPORTED


@dataclass
class Setpoint:
    """A received setpoint, in the map frame. ``body``: ``velocity`` is body Forward-Left-Up (ground drive)."""

    wall_s: float
    position: FloatArray | None = None
    velocity: FloatArray | None = None
    accel: FloatArray | None = None
    yaw_rad: float | None = None
    yaw_rate_rps: float | None = None
    body: bool = False


@dataclass
class Orbit:
    """A DO_ORBIT: circle ``centre_m`` (map frame; its height is the orbit's) at ``radius_m`` (positive
    clockwise seen from above, as MAVLink and PX4 have it) and ``speed_mps``, ``orbits`` times (0: until told
    otherwise); ``yaw_behaviour`` as ORBIT_YAW_BEHAVIOUR (0 front to the centre, 1 initial heading, 3 along
    the circle; others keep the heading)."""

    centre_m: FloatArray
    radius_m: float
    speed_mps: float
    yaw_behaviour: int = 0
    orbits: float = 0.0
    angle_rad: float = 0.0
    """Where the reference is on the circle (ENU, from east about the centre)."""
    turned_rad: float = 0.0
    speed_now_mps: float = 0.0
    """The reference's speed on the circle: it speeds up to ``speed_mps`` at the path acceleration."""
    on_circle: bool = False
    initial_yaw_rad: float = 0.0


@dataclass
class Autopilot:
    """One module's autopilot state."""

    module: str
    armed: bool = False
    mode: str = "POSCTL"
    setpoint: Setpoint | None = None
    setpoint_gap_s: float = math.inf
    """Wall time between the last two setpoints (the stream's rate check)."""
    setpoints: int = 0
    longest_offboard_gap_s: float = 0.0
    """Longest wall time between two setpoints while in OFFBOARD (PX4 needs them at more than 2 Hz)."""
    hold_m: FloatArray | None = None
    hold_yaw_rad: float = 0.0
    airborne: bool = False
    took_off_s: float = -math.inf
    target_z_m: float = 0.0
    ref_m: FloatArray | None = None
    mission: list[MissionItem] = field(default_factory=list)
    mission_seq: int = 0
    speed_mps: float | None = None
    """Speed a DO_CHANGE_SPEED set for missions, go-to and return (None: the MPC_XY_CRUISE parameter)."""
    hold_until_s: float | None = None
    landed_at_s: float | None = None
    descending: bool = False
    """A NAV_LAND item is over its spot and coming down."""
    events: list[tuple[str, int]] = field(default_factory=list)
    """``("reached", seq)`` and ``("current", seq)`` for the MAVLink face to report."""
    home_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    origin: LocalFrame = field(default_factory=lambda: LocalFrame((0.0, 0.0, 0.0)))
    lock_engaged: bool = False
    params: ParamStore = field(default_factory=ParamStore)
    """The vehicle's PX4 parameters; the autopilot reads those of :data:`~fleet.mavlink.params.PX4_PARAMETERS`
    marked as read by the simulation."""
    status: list[tuple[int, str]] = field(default_factory=list)
    """``(MAV_SEVERITY, text)`` the vehicle has to say (STATUSTEXT), e.g. why it refused a command."""
    rtl_stage: str = "climb"
    orbit: Orbit | None = None
    paused_mission: bool = False
    prearm_failure: str | None = None
    """Why the pre-arm check fails (None: it passes): SYS_STATUS reports it and arming is refused, as on PX4."""
    """A DO_PAUSE_CONTINUE paused the mission (a continue resumes it)."""
    """Where a return is: ``climb`` to the return altitude, ``home`` (fly over home), ``land``."""

    @property
    def cruise_mps(self) -> float:
        return self.speed_mps if self.speed_mps is not None else self.params.get("MPC_XY_CRUISE")

    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (MAVLink carries 50 characters; PX4's texts are short)."""
        self.status.append((severity, text))


class AutopilotTeam:
    """The simulated team flown by per-module autopilots; see the module docstring."""

    def __init__(
        self,
        params: SimParams | None = None,
        *,
        seed: int = 0,
        start: StartPose | None = None,
        faults: Sequence[Fault] = (),
        terrain: TerrainMap | None = None,
        geo_origin: GeoOrigin | None = None,
        geoid_height_m: float = 0.0,
        offboard_loss_s: float = 1.0,
        auto_disarm_s: float = 1.0,
        scan_period_s: float = 0.2,
    ) -> None:
        if any(f.during is not None for f in faults):
            raise ValueError("faults of MAVLink vehicles count from the simulation's start: leave 'during' unset")
        self.params = params or SimParams()
        self.seed = int(seed)
        self.terrain = terrain
        self.geo_origin = geo_origin if geo_origin is not None else (terrain.geo_origin if terrain else None)
        self.physics = TeamPhysics(self.params, seed=self.seed, start=start, terrain=terrain)
        self.health = TeamHealth(self.physics, faults)
        origin = self.geo_origin or GeoOrigin(0.0, 0.0, 0.0)
        self.frame = MapFrame(origin, geoid_height_m)
        self.scan_period_s = float(scan_period_s)
        self.wall_s = 0.0
        self.autopilots = {
            name: Autopilot(name, params=_vehicle_params(name, self.params, offboard_loss_s, auto_disarm_s))
            for name in MODULES
        }
        self.scan: list[ScanPose] = []
        self._link_back_at: dict[str, float | None] = {}
        self._scan_next_t = 0.0
        self._scout = ScoutBody(self.physics.scout_pos.copy(), self.physics.scout_yaw)
        self._scout_rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(3)[2])
        self._payload_on_supports = self.physics.mode[PAYLOAD] == "assembled"
        for name in MODULES:
            ap = self.autopilots[name]
            here = self.module_estimate(name)[0]
            ap.home_m = here.copy()
            ap.origin = LocalFrame((float(here[0]), float(here[1]), float(here[2])))
            ap.hold_m = here.copy()
            ap.hold_yaw_rad = self.module_estimate(name)[2]
            ap.lock_engaged = name in ROVERS and bool(self.physics.locks[ROVERS.index(name)])
        if self.physics.mode[PAYLOAD] == "flying":
            for name in TEAM:
                self.autopilots[name].armed = True
                self.autopilots[name].mode = "AUTO.LOITER"
                self.autopilots[name].airborne = True

    # ======================================================================================================
    # what the vehicles report
    # ======================================================================================================
    def module_estimate(self, name: str) -> tuple[FloatArray, FloatArray, float]:
        """The module's own estimate: position (m), velocity (m/s) in the map frame, yaw (rad)."""
        if name == SCOUT:
            return self._scout.est_pos, self._scout.est_vel, self._scout.est_yaw
        k = _TEAM_INDEX[name]
        return self.physics.est_pos[k], self.physics.est_vel[k], float(self.physics.est_yaw[k])

    def module_acceleration(self, name: str) -> FloatArray:
        """The module's achieved acceleration (m/s^2, map frame): what tilts a multirotor."""
        if name == SCOUT:
            return self._scout.acc
        return self.physics.acc[_TEAM_INDEX[name]]

    def module_mode(self, name: str) -> str:
        """``flying``, ``landed`` or ``assembled``."""
        if name == SCOUT:
            return "flying" if self._scout.flying else "landed"
        return self.physics.mode[_TEAM_INDEX[name]]

    def landed_state(self, name: str) -> int:
        """MAV_LANDED_STATE of the module (EXTENDED_SYS_STATE)."""
        if self.module_mode(name) != "flying":
            return MAV.MAV_LANDED_STATE_ON_GROUND
        ap = self.autopilots[name]
        if not ap.airborne:
            return MAV.MAV_LANDED_STATE_TAKEOFF
        if ap.mode == "AUTO.LAND":
            return MAV.MAV_LANDED_STATE_LANDING
        return MAV.MAV_LANDED_STATE_IN_AIR

    def battery(self, name: str) -> tuple[float, float]:
        """State of charge in ``[0, 1]`` and energy drawn (Wh) of the module's pack."""
        mi = MODULES.index(name)
        soc = max(0.0, float(self.physics.remaining_wh[mi] / self.physics.capacity_wh[mi]))
        return soc, float(self.physics.energy_used_wh[mi])

    # ======================================================================================================
    # what the vehicles are told (MAV_RESULT codes)
    # ======================================================================================================
    def arm(self, name: str, arm: bool, *, force: bool = False) -> int:
        ap = self.autopilots[name]
        flying = self.module_mode(name) == "flying"
        if not arm:
            if flying and not force:
                return DENIED
            ap.armed = False
            return ACCEPTED
        if ap.prearm_failure is not None:
            ap.say(MAV.MAV_SEVERITY_CRITICAL, "Arming denied: Resolve system health failures first")
            ap.say(MAV.MAV_SEVERITY_CRITICAL, f"Preflight Fail: {ap.prearm_failure}")
            return DENIED
        if name == "payload" and self.physics.mode[PAYLOAD] == "assembled":
            ap.say(MAV.MAV_SEVERITY_CRITICAL, "Arming denied: locked onto the rovers")
            return DENIED
        ap.armed = True
        ap.landed_at_s = None
        return ACCEPTED

    def set_mode(self, name: str, mode: str) -> int:
        ap = self.autopilots[name]
        if mode == "OFFBOARD" and not self._offboard_stream_ok(ap):
            ap.say(MAV.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
            return TEMPORARILY_REJECTED
        if mode == "AUTO.MISSION" and not ap.mission:
            ap.say(MAV.MAV_SEVERITY_CRITICAL, "Switching to Mission is currently not available")
            return DENIED
        if mode not in ("POSCTL", "OFFBOARD", "AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LAND", "AUTO.MISSION", "AUTO.RTL"):
            return UNSUPPORTED
        if mode in ("AUTO.TAKEOFF", "AUTO.RTL") and not self._can_fly(name):
            return DENIED
        if mode == "AUTO.TAKEOFF":
            self._set_takeoff_altitude(ap, None)
        self._enter(ap, mode)
        return ACCEPTED

    def takeoff(self, name: str, altitude_m: float | None) -> int:
        """NAV_TAKEOFF to map height ``altitude_m``, as PX4 takes off: never lower than ``MIS_TAKEOFF_ALT``
        above the module (a lower or missing altitude climbs to that, and says so)."""
        ap = self.autopilots[name]
        if not self._can_fly(name):
            return DENIED
        if not ap.armed:
            ap.say(MAV.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return DENIED
        self._set_takeoff_altitude(ap, altitude_m)
        self._enter(ap, "AUTO.TAKEOFF")
        return ACCEPTED

    def go_to(self, name: str, target_m: FloatArray, speed_mps: float | None = None) -> int:
        """DO_REPOSITION: fly to ``target_m`` (map frame; a NaN coordinate keeps the current one) and hold."""
        ap = self.autopilots[name]
        if self.module_mode(name) != "flying":
            ap.say(MAV.MAV_SEVERITY_CRITICAL, "Reposition denied: not flying")
            return DENIED
        here = self.module_estimate(name)[0]
        goal = np.where(np.isfinite(target_m), target_m, here)
        self._enter(ap, "AUTO.LOITER")
        ap.hold_m = goal
        if speed_mps is not None and math.isfinite(speed_mps) and speed_mps > 0:
            ap.speed_mps = float(speed_mps)
        return ACCEPTED

    def start_orbit(self, name: str, orbit: Orbit) -> int:
        """DO_ORBIT: fly to the nearest point of the circle, then around it (POSCTL.ORBIT, as PX4 reports it)."""
        ap = self.autopilots[name]
        if self.module_mode(name) != "flying":
            ap.say(MAV.MAV_SEVERITY_CRITICAL, "Orbit denied: not flying")
            return DENIED
        values = (*orbit.centre_m, orbit.radius_m, orbit.speed_mps)
        if not all(math.isfinite(float(x)) for x in values) or not 1.0 <= abs(orbit.radius_m) <= 1000.0:
            ap.say(MAV.MAV_SEVERITY_CRITICAL, "Orbit denied: radius must be 1 to 1000 m")
            return DENIED
        self._enter(ap, "POSCTL.ORBIT")
        orbit.initial_yaw_rad = ap.hold_yaw_rad
        ap.orbit = orbit
        return ACCEPTED

    def pause(self, name: str, pause: bool) -> int:
        """DO_PAUSE_CONTINUE: hold where the module is (a mission keeps its place), or go on with the mission."""
        ap = self.autopilots[name]
        if pause:
            if ap.mode == "AUTO.MISSION":
                ap.paused_mission = True
            self._enter(ap, "AUTO.LOITER")
            return ACCEPTED
        if not ap.paused_mission:
            return DENIED
        ap.paused_mission = False
        self._enter(ap, "AUTO.MISSION")
        return ACCEPTED

    def set_home(self, name: str, home_m: FloatArray | None) -> int:
        """DO_SET_HOME at ``home_m`` (map frame), or where the module is when None."""
        ap = self.autopilots[name]
        here = self.module_estimate(name)[0]
        home = here.copy() if home_m is None else np.asarray(home_m, dtype=np.float64)
        if not np.all(np.isfinite(home)):
            return DENIED
        ap.home_m = home
        return ACCEPTED

    def reboot(self, name: str) -> int:
        """PREFLIGHT_REBOOT_SHUTDOWN: a disarmed autopilot restarts (mode, setpoints and speed reset; its mission
        and parameters are kept, as PX4 keeps them on its SD card); an armed one refuses."""
        ap = self.autopilots[name]
        if ap.armed:
            ap.say(MAV.MAV_SEVERITY_CRITICAL, "Reboot denied: disarm first")
            return DENIED
        ap.mode, ap.setpoint, ap.setpoint_gap_s, ap.speed_mps = "POSCTL", None, math.inf, None
        ap.mission_seq = 0
        return ACCEPTED

    def _can_fly(self, name: str) -> bool:
        """Whether the module can leave the ground on its own (not locked into the assembled vehicle)."""
        if self.module_mode(name) == "assembled":
            self.autopilots[name].say(MAV.MAV_SEVERITY_CRITICAL, "Takeoff denied: locked in the assembled vehicle")
            return False
        return True

    def _set_takeoff_altitude(self, ap: Autopilot, altitude_m: float | None) -> None:
        here = self.module_estimate(ap.module)[0]
        least = float(here[2]) + ap.params.get("MIS_TAKEOFF_ALT")
        asked = altitude_m is not None and math.isfinite(altitude_m)
        ap.target_z_m = max(least, float(altitude_m)) if asked and altitude_m is not None else least
        if not asked or (altitude_m is not None and altitude_m < least - 0.1):
            ap.say(MAV.MAV_SEVERITY_INFO, f"Using minimum takeoff altitude: {ap.params.get('MIS_TAKEOFF_ALT'):.2f} m")

    def land(self, name: str) -> int:
        if self.module_mode(name) != "flying":
            return ACCEPTED
        self._enter(self.autopilots[name], "AUTO.LAND")
        return ACCEPTED

    def start_mission(self, name: str, first: int = 0) -> int:
        ap = self.autopilots[name]
        if not ap.mission or not 0 <= first < len(ap.mission):
            return DENIED
        if not ap.armed:
            return DENIED
        ap.mission_seq = first
        ap.events.append(("current", first))
        self._enter(ap, "AUTO.MISSION")
        return ACCEPTED

    def set_setpoint(self, name: str, setpoint: Setpoint) -> None:
        ap = self.autopilots[name]
        if ap.setpoint is not None:
            ap.setpoint_gap_s = setpoint.wall_s - ap.setpoint.wall_s
            if ap.mode == "OFFBOARD":
                ap.longest_offboard_gap_s = max(ap.longest_offboard_gap_s, ap.setpoint_gap_s)
        ap.setpoint = setpoint
        ap.setpoints += 1

    def set_mission(self, name: str, items: list[MissionItem]) -> None:
        ap = self.autopilots[name]
        ap.mission = list(items)
        ap.mission_seq = 0
        ap.events.append(("current", 0))

    def set_lock(self, rover: str, engage: bool) -> int:
        """Power (``engage``) or release the lock between ``rover`` and its payload arm: ACCEPTED when the lock
        ends in the asked state, FAILED when it was powered but did not capture."""
        k = ROVERS.index(rover)
        if not engage:
            self.physics.locks[k] = False
            self.autopilots[rover].lock_engaged = False
            if self.physics.mode[PAYLOAD] == "assembled":
                self._disassemble()
            return ACCEPTED
        if self.physics.locks[k] and self.autopilots[rover].lock_engaged:
            return ACCEPTED
        engaged = self._capture(k)
        self.physics.locks[k] = engaged
        self.autopilots[rover].lock_engaged = engaged
        if engaged and all(self.autopilots[r].lock_engaged for r in ROVERS) and self.physics.mode[PAYLOAD] == "landed":
            self.physics.ground_ref = float(np.mean(self.physics.pos[1:, 2]))
            self.physics.assemble()
            for name in TEAM:
                self.autopilots[name].armed = False
        return ACCEPTED if engaged else FAILED

    def cut_link(self, name: str, duration_s: float | None = None) -> None:
        """The module's radio goes silent (no heartbeats, no commands) and it holds where it is; it comes back
        after ``duration_s`` of simulated time (never when None)."""
        self.health.cut_link(name)
        if name == SCOUT:
            self._scout.freeze = self._scout.est_pos.copy()
        self._link_back_at[name] = None if duration_s is None else self.t + duration_s

    # ======================================================================================================
    # stepping
    # ======================================================================================================
    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self.physics.t

    def step(self) -> None:
        """Advance the simulation by one time step."""
        ph, health = self.physics, self.health
        before = list(ph.mode)
        for name, back in list(self._link_back_at.items()):
            if back is not None and self.t >= back:
                health.restore_link(name)
                del self._link_back_at[name]
        health.update_faults({})  # faults of MAVLink vehicles count from the simulation's start
        ph.sense()
        health.heartbeats(commanding=False)
        self._control()
        health.hold_failed()
        ph.dynamics()
        ph.account_energy()
        ph.tick()
        for k, name in enumerate(TEAM):
            if before[k] == "flying" and self.physics.mode[k] == "landed":
                self._touched_down(name, k)
        self._step_scout()
        self._auto_disarm()

    def _control(self) -> None:
        """Every team module's command from its autopilot."""
        self.physics.twist[:] = 0.0
        for k, name in enumerate(TEAM):
            ap = self.autopilots[name]
            if self.physics.mode[k] == "assembled":
                self.physics.u[k] = 0.0
                continue
            floor = self._floor_for(k)
            self.physics.floor[k] = floor
            p, v, yaw = self.physics.est_pos[k], self.physics.est_vel[k], float(self.physics.est_yaw[k])
            if self.physics.mode[k] == "landed":
                self.physics.u[k] = 0.0
                if ap.armed and self._wants_takeoff(ap, p):
                    self.physics.take_off(k)
                    ap.airborne, ap.took_off_s = False, self.t
                continue
            u, yaw_ref = self._command(ap, p, v, yaw, floor)
            self.physics.u[k] = u
            self.physics.yaw_ref[k] = yaw_ref
            ap.airborne = bool(ap.airborne or p[2] - floor > 0.15)
            self.physics.landing[k] = ap.airborne or self.t - ap.took_off_s > LANDING_ARMED_AFTER_S
        if self.physics.mode[PAYLOAD] == "assembled":
            self._drive_command()

    # --- per-module autopilot --------------------------------------------------------------------------------
    def _enter(self, ap: Autopilot, mode: str) -> None:
        p, _, yaw = self.module_estimate(ap.module)
        ap.mode = mode
        ap.hold_m = p.copy()
        ap.hold_yaw_rad = yaw
        ap.ref_m = p.copy()
        ap.hold_until_s = None
        ap.descending = False
        ap.rtl_stage = "climb"
        ap.orbit = None

    def _offboard_stream_ok(self, ap: Autopilot) -> bool:
        """PX4 enters offboard when a setpoint arrived within COM_OF_LOSS_T (the stream must then keep up)."""
        sp = ap.setpoint
        return sp is not None and self.wall_s - sp.wall_s < ap.params.get("COM_OF_LOSS_T")

    def _wants_takeoff(self, ap: Autopilot, p: FloatArray) -> bool:
        if ap.mode == "OFFBOARD":
            sp = ap.setpoint
            if sp is None or sp.body or self.wall_s - sp.wall_s > ap.params.get("COM_OF_LOSS_T"):
                return False
            climbing = sp.velocity is not None and sp.velocity[2] > 0.1
            above = sp.position is not None and sp.position[2] > p[2] + TAKEOFF_MARGIN_M
            return climbing or above
        if ap.mode == "AUTO.TAKEOFF":
            return ap.target_z_m > p[2] + TAKEOFF_MARGIN_M
        if ap.mode == "AUTO.MISSION" and ap.mission_seq < len(ap.mission):
            return ap.mission[ap.mission_seq].command in (MAV.MAV_CMD_NAV_TAKEOFF, MAV.MAV_CMD_NAV_WAYPOINT)
        return False

    def _command(
        self, ap: Autopilot, p: FloatArray, v: FloatArray, yaw: float, floor: float
    ) -> tuple[FloatArray, float]:
        """Acceleration command (m/s^2) and yaw reference (rad) of a flying module."""
        if ap.mode == "OFFBOARD":
            sp = ap.setpoint
            if sp is None or sp.body or self.wall_s - sp.wall_s > ap.params.get("COM_OF_LOSS_T"):
                self._enter(ap, "AUTO.LOITER")  # offboard-loss failsafe: hold position
            else:
                return self._track(sp, p, v, yaw)
        if ap.mode == "AUTO.TAKEOFF":
            return self._climb(ap, p, v)
        if ap.mode == "AUTO.LAND":
            return self._descend(ap, p, v, floor)
        if ap.mode == "AUTO.MISSION":
            return self._mission(ap, p, v, yaw, floor)
        if ap.mode == "AUTO.RTL":
            return self._return(ap, p, v, yaw, floor)
        if ap.mode == "POSCTL.ORBIT" and ap.orbit is not None:
            return self._orbit(ap, ap.orbit, p, v, yaw)
        if ap.mode == "AUTO.LOITER":
            return self._follow_ref(
                ap, p, v, self._ramp_to(ap, self._hold_target(ap, p), ap.cruise_mps)
            ), ap.hold_yaw_rad
        return self._hold(ap, p, v)

    def _hold_target(self, ap: Autopilot, p: FloatArray) -> FloatArray:
        return ap.hold_m if ap.hold_m is not None else p

    def _return(
        self, ap: Autopilot, p: FloatArray, v: FloatArray, yaw: float, floor: float
    ) -> tuple[FloatArray, float]:
        """RTL as PX4 flies it: climb to RTL_RETURN_ALT above home (or stay higher), fly over home, land."""
        home = ap.home_m
        cruise_z = max(
            float(p[2]) if ap.rtl_stage == "climb" else float(ap.target_z_m), home[2] + ap.params.get("RTL_RETURN_ALT")
        )
        if ap.rtl_stage == "climb":
            ap.target_z_m = cruise_z
            ap.hold_m = np.array([p[0], p[1], cruise_z]) if ap.hold_m is None else ap.hold_m
            goal = np.array([ap.hold_m[0], ap.hold_m[1], cruise_z])
            v_ref = self._ramp_to(ap, goal, self.params.energy.climb_rate_m_s)
            if abs(p[2] - cruise_z) < 0.2:
                ap.rtl_stage = "home"
            return self._follow_ref(ap, p, v, v_ref), yaw
        if ap.rtl_stage == "home":
            over = np.array([home[0], home[1], ap.target_z_m])
            v_ref = self._ramp_to(ap, over, ap.cruise_mps)
            if float(np.hypot(*(p[:2] - home[:2]))) < 0.3:
                ap.rtl_stage = "land"
                ap.hold_m = np.array([home[0], home[1], p[2]])
            heading = math.atan2(v_ref[1], v_ref[0]) if np.hypot(v_ref[0], v_ref[1]) > 0.1 else yaw
            return self._follow_ref(ap, p, v, v_ref), heading
        return self._descend(ap, p, v, floor)[0], yaw

    def _orbit(self, ap: Autopilot, o: Orbit, p: FloatArray, v: FloatArray, yaw: float) -> tuple[FloatArray, float]:
        """An orbit as PX4 flies it: to the circle's nearest point at cruise speed, then around at the orbit's
        speed (a reference moving on the circle, speeding up at the path acceleration, its velocity and
        centripetal acceleration fed forward); done after ``orbits``."""
        r, centre = abs(o.radius_m), o.centre_m
        if not o.on_circle:
            away = p[:2] - centre[:2]
            o.angle_rad = math.atan2(away[1], away[0]) if float(np.hypot(*away)) > 1e-6 else 0.0
            entry = centre + np.array([r * math.cos(o.angle_rad), r * math.sin(o.angle_rad), 0.0])
            v_ref = self._ramp_to(ap, entry, ap.cruise_mps)
            o.on_circle = float(np.linalg.norm(p - entry)) < 0.2 and float(np.linalg.norm(v)) < 0.3  # arrived
            return self._follow_ref(ap, p, v, v_ref), self._orbit_yaw(o, p, yaw)
        o.speed_now_mps = min(o.speed_mps, o.speed_now_mps + self.params.flight.path_accel_mps2 * self.physics.dt)
        omega = -math.copysign(o.speed_now_mps / r, o.radius_m)  # clockwise from above: negative about ENU up
        o.angle_rad += omega * self.physics.dt
        o.turned_rad += abs(omega) * self.physics.dt
        c, s_ = math.cos(o.angle_rad), math.sin(o.angle_rad)
        ap.ref_m = centre + np.array([r * c, r * s_, 0.0])
        v_ref = np.array([-r * omega * s_, r * omega * c, 0.0])
        if o.orbits > 0 and o.turned_rad >= 2.0 * math.pi * o.orbits:
            self._enter(ap, "AUTO.LOITER")  # PX4 holds where the last orbit ends
            ap.hold_m, ap.ref_m, ap.orbit = ap.ref_m.copy(), ap.ref_m.copy(), None
            ap.say(MAV.MAV_SEVERITY_INFO, "Orbit completed")
            return self._hold(ap, p, v)
        toward_centre = -(omega**2) * r * np.array([c, s_, 0.0])  # the centripetal acceleration, fed forward
        return self._follow_ref(ap, p, v, v_ref) + toward_centre, self._orbit_yaw(o, p, yaw)

    @staticmethod
    def _orbit_yaw(o: Orbit, p: FloatArray, yaw: float) -> float:
        if o.yaw_behaviour == 0:
            return math.atan2(o.centre_m[1] - p[1], o.centre_m[0] - p[0])
        if o.yaw_behaviour == 1:
            return o.initial_yaw_rad
        if o.yaw_behaviour == 3:
            return o.angle_rad - math.copysign(math.pi / 2.0, o.radius_m)
        return yaw

    def _track(self, sp: Setpoint, p: FloatArray, v: FloatArray, yaw: float) -> tuple[FloatArray, float]:
        fp = self.params.flight
        u = np.zeros(3) if sp.accel is None else sp.accel.copy()
        if sp.position is not None:
            u += fp.kp * (sp.position - p)
        u += fp.kd * ((np.zeros(3) if sp.velocity is None else sp.velocity) - v)
        if sp.yaw_rad is not None:
            return u, sp.yaw_rad
        if sp.yaw_rate_rps is not None:
            return u, yaw + sp.yaw_rate_rps * self.physics.dt
        return u, yaw

    def _hold(self, ap: Autopilot, p: FloatArray, v: FloatArray) -> tuple[FloatArray, float]:
        fp = self.params.flight
        target = ap.hold_m if ap.hold_m is not None else p
        return fp.kp * (target - p) - fp.kd * v, ap.hold_yaw_rad

    def _ramp_to(self, ap: Autopilot, target: FloatArray, speed: float) -> FloatArray:
        """Move ``ap.ref_m`` toward ``target`` at ``speed`` (m/s); returns the reference's velocity."""
        ref = ap.ref_m if ap.ref_m is not None else target.copy()
        delta = target - ref
        dist = float(np.linalg.norm(delta))
        step = speed * self.physics.dt
        if dist <= step or dist < 1e-9:
            ap.ref_m = target.copy()
            return np.zeros(3)
        ap.ref_m = ref + delta / dist * step
        return delta / dist * speed

    def _follow_ref(self, ap: Autopilot, p: FloatArray, v: FloatArray, v_ref: FloatArray) -> FloatArray:
        fp = self.params.flight
        assert ap.ref_m is not None
        return fp.kp * (ap.ref_m - p) + fp.kd * (v_ref - v)

    def _climb(self, ap: Autopilot, p: FloatArray, v: FloatArray) -> tuple[FloatArray, float]:
        assert ap.hold_m is not None
        target = np.array([ap.hold_m[0], ap.hold_m[1], ap.target_z_m])
        v_ref = self._ramp_to(ap, target, self.params.energy.climb_rate_m_s)
        if abs(p[2] - ap.target_z_m) < 0.1:
            self._enter(ap, "AUTO.LOITER")
        return self._follow_ref(ap, p, v, v_ref), ap.hold_yaw_rad

    def _descend(self, ap: Autopilot, p: FloatArray, v: FloatArray, floor: float) -> tuple[FloatArray, float]:
        fp, e = self.params.flight, self.params.energy
        assert ap.hold_m is not None and ap.ref_m is not None
        rate = fp.final_descent_mps if ap.ref_m[2] - floor < fp.final_height_m else e.descent_rate_m_s
        v_ref = self._ramp_to(ap, np.array([ap.hold_m[0], ap.hold_m[1], floor - BELOW_FLOOR_M]), rate)
        return self._follow_ref(ap, p, v, v_ref), ap.hold_yaw_rad

    # --- missions --------------------------------------------------------------------------------------------
    def _item_target(self, ap: Autopilot, item: MissionItem, p: FloatArray) -> FloatArray:
        """Where a mission item points, in the map frame (its horizontal position falls back to ``p``)."""
        if item.frame == MAV.MAV_FRAME_LOCAL_NED:
            return np.array(ap.origin.to_map((item.x, item.y, item.z)))
        has_xy = math.isfinite(item.x) and math.isfinite(item.y) and (item.x != 0.0 or item.y != 0.0)
        lat, lon = (item.x, item.y) if has_xy else self.frame.to_global((float(p[0]), float(p[1]), 0.0))[:2]
        if item.frame in RELATIVE_ALT_FRAMES:
            x, y, _ = self.frame.from_global(lat, lon, 0.0)
            return np.array([x, y, ap.home_m[2] + item.z])
        return np.array(self.frame.from_global(lat, lon, item.z))

    def _mission(
        self, ap: Autopilot, p: FloatArray, v: FloatArray, yaw: float, floor: float
    ) -> tuple[FloatArray, float]:
        while ap.mission_seq < len(ap.mission):
            item = ap.mission[ap.mission_seq]
            cmd = item.command
            if cmd == MAV.MAV_CMD_DO_CHANGE_SPEED:
                if item.param2 > 0:
                    ap.speed_mps = float(item.param2)
                self._item_done(ap)
                continue
            if cmd not in (
                MAV.MAV_CMD_NAV_TAKEOFF,
                MAV.MAV_CMD_NAV_WAYPOINT,
                MAV.MAV_CMD_NAV_LAND,
                MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH,
            ):
                self._item_done(ap)  # an item this autopilot does not fly: skipped, as PX4 skips unsupported ones
                continue
            return self._fly_item(ap, item, p, v, yaw, floor)
        return self._hold(ap, p, v)

    def _fly_item(
        self, ap: Autopilot, item: MissionItem, p: FloatArray, v: FloatArray, yaw: float, floor: float
    ) -> tuple[FloatArray, float]:
        cmd = item.command
        if cmd == MAV.MAV_CMD_NAV_TAKEOFF:
            target = self._item_target(ap, item, p)
            ap.hold_m = np.array([p[0], p[1], target[2]]) if ap.hold_m is None else ap.hold_m
            goal = np.array([ap.hold_m[0], ap.hold_m[1], target[2]])
            v_ref = self._ramp_to(ap, goal, self.params.energy.climb_rate_m_s)
            if abs(p[2] - target[2]) < 0.2:
                self._item_done(ap)
            return self._follow_ref(ap, p, v, v_ref), yaw
        if cmd == MAV.MAV_CMD_NAV_WAYPOINT:
            target = self._item_target(ap, item, p)
            v_ref = self._ramp_to(ap, target, ap.cruise_mps)
            radius = item.param2 if item.param2 > 0 else 0.5
            if float(np.linalg.norm(p - target)) < radius:
                if ap.hold_until_s is None:
                    ap.hold_until_s = self.t + max(0.0, item.param1)
                if self.t >= ap.hold_until_s:
                    self._item_done(ap)
            heading = math.atan2(v_ref[1], v_ref[0]) if np.hypot(v_ref[0], v_ref[1]) > 0.1 else yaw
            return self._follow_ref(ap, p, v, v_ref), heading
        # landing (NAV_LAND at a position, or back home for RTL): fly over the spot, then descend
        spot = ap.home_m if cmd == MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH else self._item_target(ap, item, p)
        over = np.array([spot[0], spot[1], max(p[2], floor + 1.0)])
        if not ap.descending and float(np.hypot(*(p[:2] - spot[:2]))) > 0.3:
            v_ref = self._ramp_to(ap, over, ap.cruise_mps)
            return self._follow_ref(ap, p, v, v_ref), yaw
        ap.descending = True
        ap.hold_m = np.array([spot[0], spot[1], p[2]])
        return self._descend(ap, p, v, floor)[0], yaw

    def _landing_item_done(self, ap: Autopilot) -> None:
        """A touchdown completes the mission's current landing item."""
        landing = (MAV.MAV_CMD_NAV_LAND, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        current = ap.mission[ap.mission_seq] if ap.mission_seq < len(ap.mission) else None
        if ap.mode == "AUTO.MISSION" and current is not None and current.command in landing:
            self._item_done(ap)

    def _item_done(self, ap: Autopilot) -> None:
        ap.events.append(("reached", ap.mission_seq))
        ap.mission_seq += 1
        ap.hold_until_s = None
        ap.descending = False
        if ap.mission_seq < len(ap.mission):
            ap.events.append(("current", ap.mission_seq))

    # --- touchdown, locks, assembly --------------------------------------------------------------------------
    def _floor_for(self, k: int) -> float:
        x, y = float(self.physics.pos[k, 0]), float(self.physics.pos[k, 1])
        if k == PAYLOAD:
            on = self._over_supports()
            if on:
                return float(np.mean(self.physics.pos[1:, 2])) + self.physics.geom.payload_support_height_m
        return self.physics.ground_z(x, y)

    def _over_supports(self) -> bool:
        rovers_down = all(self.physics.mode[j] == "landed" for j in range(1, len(TEAM)))
        centre = formation_centre(self.physics.pos[1:, :2])
        return rovers_down and float(np.hypot(*(self.physics.pos[PAYLOAD, :2] - centre))) < SUPPORT_CAPTURE_M

    def _touched_down(self, name: str, k: int) -> None:
        ap = self.autopilots[name]
        ap.airborne = False
        ap.landed_at_s = self.t
        self._landing_item_done(ap)
        if k == PAYLOAD:
            self._payload_on_supports = self._over_supports()
            if self._payload_on_supports:
                miss = self.health.spoils("docking_miss")
                self.physics.touchdown_slide(None if miss is None else miss.miss_m)

    def _capture(self, k: int) -> bool:
        """Whether rover ``k``'s lock captures the payload arm now."""
        if self.physics.mode[PAYLOAD] != "landed" or not self._payload_on_supports:
            return False
        misalign = self.physics.lock_misalignment_m()
        chance = self.physics.rng.random() >= self.params.lock_fault_probability
        spoiled = self.health.spoils("lock_failure", ROVERS[k]) is not None
        return bool(misalign[k] < self.physics.geom.lock_capture_radius_m and chance and not spoiled)

    def _disassemble(self) -> None:
        self.physics.ground_ref = self.physics.drive_z
        self.physics.set_mode(None, "landed")
        self.physics.vel[:] = 0.0
        self.physics.acc[:] = 0.0
        self._payload_on_supports = True
        for name in TEAM:
            ap = self.autopilots[name]
            ap.airborne = False
            ap.hold_m = self.module_estimate(name)[0].copy()

    def _auto_disarm(self) -> None:
        for name in MODULES:
            ap = self.autopilots[name]
            wait_s = ap.params.get("COM_DISARM_LAND")
            if ap.armed and ap.landed_at_s is not None and wait_s >= 0 and self.t - ap.landed_at_s >= wait_s:
                if self.module_mode(name) != "flying":
                    ap.armed = False
                ap.landed_at_s = None

    # --- assembled driving ------------------------------------------------------------------------------------
    def _drive_command(self) -> None:
        """The rigid body's twist from the rovers' own velocity setpoints (through their track speeds)."""
        geom = self.physics.geom
        tracks = np.zeros((geom.rovers, 2))
        for i, name in enumerate(ROVERS):
            ap = self.autopilots[name]
            sp = ap.setpoint
            live = (
                ap.armed
                and ap.mode == "OFFBOARD"
                and sp is not None
                and sp.body
                and self.wall_s - sp.wall_s <= ap.params.get("COM_OF_LOSS_T")
            )
            if not live or not self.health.link_up[MODULES.index(name)]:
                continue
            assert sp is not None
            forward = 0.0 if sp.velocity is None else float(sp.velocity[0])
            w = 0.0 if sp.yaw_rate_rps is None else float(sp.yaw_rate_rps)
            tracks[i] = (forward - 0.5 * w * geom.track_spacing_m, forward + 0.5 * w * geom.track_spacing_m)
        if not tracks.any():
            return
        twist = twist_from_track_speeds(tracks, geom)
        self.physics.twist = twist
        z_new = (
            self.physics.ground_z(float(self.physics.pose[0]), float(self.physics.pose[1]))
            if self.terrain is not None
            else self.physics.drive_z
        )
        dl = abs(float(twist[0])) * self.physics.dt
        self.physics.drive_grade = math.atan2(z_new - self.physics.drive_z, dl) if dl > 1e-9 else 0.0
        self.physics.drive_z = z_new

    # --- the scout ----------------------------------------------------------------------------------------------
    def _step_scout(self) -> None:
        body, ap = self._scout, self.autopilots[SCOUT]
        mi = MODULES.index(SCOUT)
        floor = self.physics.ground_z(float(body.pos[0]), float(body.pos[1]))
        if self.health.link_up[mi] or body.flying:
            if not body.flying:
                if ap.armed and self._wants_takeoff(ap, body.est_pos):
                    body.flying = True
                    ap.airborne, ap.took_off_s = False, self.t
                u, yaw_ref = np.zeros(3), body.yaw
            else:
                if not self.health.link_up[mi]:  # no link: the scout's own failsafe holds where the link went
                    fp = self.params.flight
                    u, yaw_ref = fp.kp * (body.freeze - body.est_pos) - fp.kd * body.est_vel, body.yaw
                else:
                    u, yaw_ref = self._command(ap, body.est_pos, body.est_vel, body.est_yaw, floor)
                ap.airborne = bool(ap.airborne or body.pos[2] - floor > 0.15)
            landing = ap.airborne or self.t - ap.took_off_s > LANDING_ARMED_AFTER_S
            touched = body.step(self.physics, u, yaw_ref, floor, landing)
            if touched:
                self._touched_down_scout(ap, floor)
        body.sense(self._scout_rng, self.params, self.physics.dt)
        body.report(self.physics)
        body.draw_energy(self.physics)
        self._record_scan(body)

    def _touched_down_scout(self, ap: Autopilot, floor: float) -> None:
        ap.airborne = False
        ap.landed_at_s = self.t
        self._landing_item_done(ap)

    def _record_scan(self, body: ScoutBody) -> None:
        if body.flying and self.autopilots[SCOUT].mode == "AUTO.MISSION" and self.t >= self._scan_next_t:
            self.scan.append(body.scan_pose(self.t))
            self._scan_next_t = self.t + self.scan_period_s


def _vehicle_params(name: str, sim: SimParams, offboard_loss_s: float, auto_disarm_s: float) -> ParamStore:
    """A module's parameters: the PX4 set, with what the simulated module really does filled in."""
    return ParamStore(
        {
            "MAV_SYS_ID": MODULES.index(name) + 1,
            "HARP_MODULE": MODULES.index(name),
            "MPC_TKO_SPEED": sim.energy.climb_rate_m_s,
            "MPC_LAND_SPEED": sim.flight.final_descent_mps,
            "COM_OF_LOSS_T": offboard_loss_s,
            "COM_DISARM_LAND": auto_disarm_s,
        }
    )
