"""One session of the MAVLink fleet adapter with a real PX4 (SITL, SIH): run inside the instances' network
namespace by ``tests/test_px4_sitl.py`` (``px4-sitl exec python -m tests.px4_session ...``); prints one JSON
object of what it saw, which the test judges.

``single``: instance 0 as the scout. Telemetry and energy from real battery messages, the home position,
the events metadata, the site's geofence uploaded at connect and read back, a mission round trip, an arming
refusal with PX4's reason, arming from the mode PX4 left it in, a takeoff confirmed by its climb, an offboard
move, landing. ``survey``: instance 0 flies a scout survey mission to its own landing. ``formation``: PX4
instances 1 and 5 are rover 1 and the payload of a team whose other modules are simulated; the team flies
one formation leg over a wall. ``homes`` prints where the formation's PX4 instances start.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time
from typing import Any

import numpy as np

from fleet.errors import CommandFailure
from fleet.mavlink import MavlinkFleetAdapter
from fleet.mavlink.client import FlightTarget
from fleet.mavlink.protocol import MAV, MissionItem
from planner.fence import Fence, Zone
from planner.geo import GeoOrigin

HOME = GeoOrigin(47.397742, 8.545594, 489.4)
"""Where the SIH vehicle starts (px4-sitl's default home)."""


async def _until(condition, timeout_s: float, what: str) -> float:
    start = time.monotonic()
    while not condition():
        if time.monotonic() - start > timeout_s:
            raise TimeoutError(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)
    return time.monotonic() - start


def _box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


SITE_FENCE = Fence(Zone("keep_in", _box(-60, -60, 60, 60), 40.0), (Zone("keep_out", _box(20, 20, 30, 30)),))
"""A site fence around the home (map frame, metres from it): a keep-in and a keep-out clear of the flight."""


def _adapter(fence: Fence | None = None) -> MavlinkFleetAdapter:
    return MavlinkFleetAdapter(
        fence=fence,
        connections={"scout": "udpin:127.0.0.1:14540"},
        systems={"scout": 1},
        geo_origin=HOME,
        connect_timeout_s=30.0,
        link_timeout_s=3.0,
        ack_timeout_s=1.5,
        team=False,
    )


async def single() -> dict[str, Any]:
    out: dict[str, Any] = {}
    async with _adapter(SITE_FENCE) as fleet:  # the fence is uploaded and read back as the adapter starts
        scout = fleet.client("scout")
        fence = await scout.download_mission(mission_type=MAV.MAV_MISSION_TYPE_FENCE)
        out["fence_commands"] = [item.command for item in fence]
        await _until(lambda: scout.prearm_ok is not False and scout.home is not None, 40.0, "pre-arm checks and home")
        out["mode_at_connect"] = scout.mode
        out["events_known"] = 0 if scout.events is None else len(scout.events)  # read over MAVLink FTP
        out["offboard_loss_action"] = await scout.read_param("COM_OBL_RC_ACT")  # set by the adapter (PX4's is 0)
        out["home"] = None if scout.home is None else scout.home.tolist()
        ground = float(fleet.estimate("scout")[0][2])
        items = [
            MissionItem(MAV.MAV_CMD_NAV_TAKEOFF, z=5.0, x=HOME.lat_deg, y=HOME.lon_deg),
            MissionItem(MAV.MAV_CMD_NAV_WAYPOINT, z=5.0, x=HOME.lat_deg + 8e-5, y=HOME.lon_deg),
            MissionItem(MAV.MAV_CMD_NAV_LAND, z=0.0, x=HOME.lat_deg + 8e-5, y=HOME.lon_deg),
        ]
        await fleet.upload_mission("scout", items)
        back = await fleet.download_mission("scout")
        out["mission_round_trip"] = [(i.command, round(i.x, 7), round(i.y, 7), round(i.z, 2)) for i in back] == [
            (i.command, round(i.x, 7), round(i.y, 7), round(i.z, 2)) for i in items
        ]
        out["energy_before_wh"] = scout.energy_wh
        await fleet.arm("scout")
        await fleet.takeoff("scout", ground + 4.0)
        out["climbed"] = True
        await _until(lambda: fleet.estimate("scout")[0][2] > ground + 3.5, 40.0, "the takeoff altitude")
        p, _, yaw = fleet.estimate("scout")
        goal = p + np.array([6.0, 0.0, 0.0])
        fleet.set_target("scout", FlightTarget(goal, None, yaw))
        await fleet.engage_offboard(["scout"])  # setpoints stream a moment first, as PX4 needs
        out["offboard_s"] = await _until(
            lambda: float(np.linalg.norm(fleet.estimate("scout")[0] - goal)) < 1.0, 40.0, "the offboard move"
        )
        fleet.clear_target("scout")
        await fleet.land("scout")
        await _until(lambda: scout.on_ground, 60.0, "the landing")
        await _until(lambda: not scout.armed, 30.0, "the auto-disarm")
        await asyncio.sleep(1.5)  # the next battery reports
        out["energy_after_wh"] = scout.energy_wh
        out["energy_source"] = scout.energy_source
        out["soc"] = scout.soc
        out["mode_after_landing"] = scout.mode
        try:  # arming where PX4 left it (OFFBOARD, no setpoints): refused, and the events say why
            await scout.command_ok(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), what="arming")
            out["refusal"] = None
        except CommandFailure as exc:
            out["refusal"] = str(exc)
        await fleet.arm("scout")  # from whatever mode PX4 went to after the landing (it returns to OFFBOARD)
        out["rearmed"] = scout.armed or await _until(lambda: scout.armed, 5.0, "the re-arm") >= 0
        await fleet.arm("scout", False)
        out["stats"] = fleet.link_stats()["scout"]
    return out


async def survey() -> dict[str, Any]:
    """A survey mission's command as the executor submits it (``FlySurvey``): the adapter makes it PX4 mission
    items from where the scout stands, uploads them, arms, starts the mission and follows it to the landing."""
    from fleet.commands import FlySurvey
    from planner.survey import survey_pattern

    out: dict[str, Any] = {}
    async with _adapter(SITE_FENCE) as fleet:  # the fence is uploaded and read back as the adapter starts
        scout = fleet.client("scout")
        fence = await scout.download_mission(mission_type=MAV.MAV_MISSION_TYPE_FENCE)
        out["fence_commands"] = [item.command for item in fence]
        await _until(lambda: scout.prearm_ok is not False and scout.home is not None, 40.0, "pre-arm checks and home")
        home = fleet.estimate("scout")[0]
        x, y = float(home[0]), float(home[1])
        area = [[x, y], [x + 10.0, y], [x + 10.0, y + 6.0], [x, y + 6.0]]
        pattern = survey_pattern(area, overlap=0.3, altitude_m=5.0)
        command = FlySurvey(waypoints=pattern.waypoints, altitude_m=pattern.altitude_m, speed_mps=3.0, home_xy_m=(x, y))
        started = time.monotonic()
        handle = await fleet.submit(command)
        result = await handle.wait(300.0)
        out["flight_s"] = time.monotonic() - started
        out["ok"], out["failure"] = result.ok, str(result.failure)
        out["reached"] = result.data.get("items_reached", [])
        out["items"] = result.data.get("items", 0)
        out["on_ground"] = scout.on_ground
        out["energy_wh"] = result.energy_wh.get("scout", 0.0)
    return out


def formation_homes() -> dict[str, tuple[float, float, float]]:
    """Where the PX4 instances of the formation session start (``PX4_HOME_*``): the payload at the map origin,
    rover 1 at its docking place around it, both on the ground."""
    from fleet.docking import docking_positions
    from fleet.geometry import AssemblyGeometry
    from planner.geo import local_to_geodetic

    rover1 = docking_positions((0.0, 0.0), 0.0, AssemblyGeometry())[0]
    lat, lon, _ = local_to_geodetic(np.array([0.0, rover1[0]]), np.array([0.0, rover1[1]]), np.zeros(2), HOME)
    return {"payload": (float(lat[0]), float(lon[0]), HOME.alt_m), "rover1": (float(lat[1]), float(lon[1]), HOME.alt_m)}


async def formation() -> dict[str, Any]:
    """One formation leg of the whole team: the payload and rover 1 are PX4 instances 5 and 1 (system ids 6 and
    2, the project's defaults), the scout and rovers 2-4 simulated vehicles beside them, all disassembled on
    the ground at their docking places. The adapter lifts them, flies the leg and holds."""
    from fleet.commands import FlyFormation
    from fleet.mavlink import SimVehicles, default_connections
    from fleet.mavlink.autopilot import AutopilotTeam
    from fleet.mavlink.control import TeamControlParams
    from fleet.sim.physics import StartPose

    simulated = ("scout", "rover2", "rover3", "rover4")
    team = AutopilotTeam(seed=4, start=StartPose(0.0, 0.0, 0.0, 0.0), geo_origin=HOME)
    for rover in ("rover1", "rover2", "rover3", "rover4"):
        team.set_lock(rover, False)  # disassembled: each rover on the ground at its docking place
    connections = {m: url for m, url in default_connections().items() if m in simulated}
    out: dict[str, Any] = {}
    loose = TeamControlParams(converge_position_m=0.5, converge_height_m=0.3)  # PX4 positions wander ~0.4 m
    with SimVehicles(team, connections=connections):
        fleet = MavlinkFleetAdapter(geo_origin=HOME, assembled=False, control=loose, connect_timeout_s=40.0)
        async with fleet:
            payload = fleet.client("payload")
            await _until(lambda: payload.home is not None and fleet.client("rover1").home is not None, 120.0, "homes")
            start = fleet.estimate("payload")[0]
            out["rover1_offset_start"] = (fleet.estimate("rover1")[0] - start).tolist()
            # over a 2 m wall at x 4..6 m: the leg climbs to 3.5 m before it, at the climb rate, and comes down after
            path = start + np.array(
                [[0.0, 0.0, 1.5], [2.0, 0.0, 1.5], [4.0, 0.0, 3.5], [6.0, 0.0, 3.5], [8.0, 0.0, 1.5]]
            )
            frames = fleet.subscribe_telemetry(maxsize=0)
            result = await fleet.run(FlyFormation(path=path, heading_deg=0.0))
            flown = [f.module("payload") for f in frames.pending()]
            over = [m.position_m[2] - start[2] for m in flown if 4.0 <= m.position_m[0] - start[0] <= 6.0]
            out["lowest_over_wall_m"] = min(over) if over else None
            out["fastest_climb_mps"] = max(m.velocity_mps[2] for m in flown)
            out["ok"] = result.ok
            out["failure"] = None if result.failure is None else result.failure.message
            out["duration_s"] = result.duration_s
            end = {m: fleet.estimate(m)[0].tolist() for m in ("payload", "rover1", "rover2")}
            out["payload_end"] = end["payload"]
            out["goal"] = path[-1].tolist()
            offsets = np.array(fleet.estimate("rover1")[0]) - np.array(end["payload"])
            out["rover1_offset"] = offsets.tolist()
            out["energy_wh"] = result.energy_wh
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("session", choices=("single", "survey", "formation", "homes"))
    args = parser.parse_args()
    if args.session == "homes":
        print(json.dumps(formation_homes()))
        return
    sessions = {"single": single, "survey": survey, "formation": formation}
    try:
        out = asyncio.run(sessions[args.session]())
    except Exception as exc:  # the test reports it as one line, with the type
        out = {"error": f"{type(exc).__name__}: {exc}"}
    print(json.dumps(out, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


if __name__ == "__main__":
    main()
