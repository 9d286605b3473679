"""Ground stations nobody here wrote, against the simulated vehicles on free loopback ports.

MAVSDK-Python (its own C++ ``mavsdk_server``, over gRPC) and MAVProxy (a real process, driven through its
command line) connect to ``SimVehicles`` as field teams connect to PX4: health, home, parameters, missions,
fences, arming, takeoff, go-to, return and offboard.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import queue
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fleet.mavlink.params import PX4_PARAMETERS
from fleet.sim.team import StartPose
from tests.mavlink_fixtures import sim_vehicles

mavsdk = pytest.importorskip("mavsdk_grpc", reason="MAVSDK-Python (mavsdk-grpc) is a dev dependency")
M_PER_DEG_LAT = 111_320.0


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _first(stream, where=lambda x: True, timeout_s: float = 10.0):
    async def scan():
        async for item in stream:
            if where(item):
                return item
        raise AssertionError("stream ended")

    return await asyncio.wait_for(scan(), timeout_s)


async def _connect(port: int):
    """A MAVSDK system with its own mavsdk_server on a free gRPC port, listening where the vehicle sends."""
    drone = mavsdk.System(port=_free_tcp_port())
    await drone.connect(system_address=f"udpin://127.0.0.1:{port}")
    await _first(drone.core.connection_state(), lambda s: s.is_connected)
    return drone


async def _orbit_track(drone, lat: float, lon: float) -> tuple[float, list[tuple[float, float]]]:
    """The clockwise angle (rad) the drone sweeps about ``lat, lon`` once within 0.6 m of its 3 m circle, and
    where it was (east, north, m) after its first quarter turn (it is still settling onto the circle before);
    three quarters of a turn or 30 s."""
    swept, last, points = 0.0, None, []

    async def watch() -> None:
        nonlocal swept, last
        async for p in drone.telemetry.position():
            east = (p.longitude_deg - lon) * M_PER_DEG_LAT * math.cos(math.radians(lat))
            north = (p.latitude_deg - lat) * M_PER_DEG_LAT
            if last is None and abs(math.hypot(east, north) - 3.0) > 0.6:
                continue  # still flying to the circle
            angle = math.atan2(north, east)
            if last is not None:
                swept += -math.remainder(angle - last, 2.0 * math.pi)
            last = angle
            if swept > 0.5 * math.pi:
                points.append((east, north))
            if swept > 1.5 * math.pi:
                return

    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(watch(), 30.0)
    return swept, points


def _circle(points: list[tuple[float, float]]) -> tuple[float, float]:
    """Least-squares circle through ``points``: its radius and the largest distance of a point from it (m)."""
    xy = np.array(points)
    a = np.column_stack([2.0 * xy, np.ones(len(xy))])
    (cx, cy, c), *_ = np.linalg.lstsq(a, (xy**2).sum(axis=1), rcond=None)
    radius = math.sqrt(c + cx**2 + cy**2)
    return radius, float(np.abs(np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) - radius).max())


def test_mavsdk_flies_the_scout_as_it_flies_a_px4():
    from mavsdk_grpc.action import OrbitYawBehavior
    from mavsdk_grpc.geofence import FenceType, GeofenceData, Point, Polygon
    from mavsdk_grpc.mission_raw import MissionItem

    async def scenario(base: int) -> dict:
        drone = await _connect(base)  # the scout
        out: dict = {}
        out["health"] = await _first(drone.telemetry.health(), lambda h: h.is_armable and h.is_home_position_ok)
        home = await _first(drone.telemetry.home())
        out["home"] = home
        await drone.action.set_takeoff_altitude(4.0)
        out["takeoff_alt"] = await drone.action.get_takeoff_altitude()
        await drone.param.set_param_int("NAV_DLL_ACT", 1)
        out["dll"] = await drone.param.get_param_int("NAV_DLL_ACT")
        out["gps"] = await _first(drone.telemetry.gps_info())
        lat, lon = home.latitude_deg, home.longitude_deg
        x, y, x5 = int(lat * 1e7), int(lon * 1e7), int((lat + 5 / M_PER_DEG_LAT) * 1e7)
        items = [  # takeoff to 4 m, a waypoint 5 m north, land where it started (relative-altitude frame 6)
            MissionItem(0, 6, 22, 1, 1, 0, 0, 0, math.nan, x, y, 4.0, 0),
            MissionItem(1, 6, 16, 0, 1, 0, 0.5, 0, math.nan, x5, y, 4.0, 0),
            MissionItem(2, 6, 21, 0, 1, 0, 0, 0, math.nan, x, y, 0.0, 0),
        ]
        await drone.mission_raw.upload_mission(items)
        out["mission"] = await drone.mission_raw.download_mission()
        d = 20.0 / M_PER_DEG_LAT
        corners = [Point(lat - d, lon - d), Point(lat - d, lon + d), Point(lat + d, lon + d), Point(lat + d, lon - d)]
        await drone.geofence.upload_geofence(GeofenceData([Polygon(corners, FenceType.INCLUSION)], []))
        out["fence"] = await drone.mission_raw.download_geofence()
        await drone.action.arm()
        await drone.action.takeoff()
        await _first(drone.telemetry.flight_mode(), lambda m: str(m) == "HOLD", 15.0)  # takeoff done: it holds
        await asyncio.sleep(1.0)  # past its overshoot (a fast-forward second of the sim's dynamics)
        out["up"] = await _first(drone.telemetry.position())
        north = lat + 3.0 / M_PER_DEG_LAT
        await drone.action.goto_location(north, lon, home.absolute_altitude_m + 4.0, 0.0)
        out["there"] = await _first(
            drone.telemetry.position(), lambda p: abs(p.latitude_deg - north) * M_PER_DEG_LAT < 0.3, 15.0
        )
        # QGC's "orbit at location": 3 m about home at 1.5 m/s, facing the centre; watched for 3/4 of a turn
        await drone.action.do_orbit(
            3.0, 1.5, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat, lon, home.absolute_altitude_m + 4.0
        )
        out["orbit"] = await _orbit_track(drone, lat, lon)
        await drone.action.return_to_launch()
        await _first(drone.telemetry.in_air(), lambda air: air is False, 30.0)
        out["back"] = await _first(drone.telemetry.position())
        out["disarmed"] = await _first(drone.telemetry.armed(), lambda a: a is False, 10.0)
        return out

    with sim_vehicles(start=StartPose(0.0, 0.0, 0.0, 0.0)) as (vehicles, base):
        out = asyncio.run(scenario(base))
        held = vehicles.call(
            lambda t: (t.autopilots["scout"].params.get("MIS_TAKEOFF_ALT"), len(t.autopilots["scout"].mission))
        )
    h = out["health"]
    assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok and h.is_magnetometer_calibration_ok
    assert h.is_global_position_ok and h.is_local_position_ok
    assert out["takeoff_alt"] == pytest.approx(4.0) and held == (4.0, 3)
    assert out["dll"] == 1
    assert out["gps"].num_satellites > 0 and str(out["gps"].fix_type) == "RTK_FIXED"
    assert [(m.seq, m.command, m.z) for m in out["mission"]] == [(0, 22, 4.0), (1, 16, 4.0), (2, 21, 0.0)]
    fence = out["fence"]  # the inclusion polygon as its four vertices (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)
    assert [m.command for m in fence] == [5001] * 4 and all(m.param1 == 4 for m in fence)
    assert out["up"].relative_altitude_m == pytest.approx(4.0, abs=0.2)
    swept, points = out["orbit"]
    assert swept > math.pi  # it went round (clockwise: the positive radius), not to a point
    # a circle of 3 m; its centre may sit ~0.4 m off home: COMMAND_LONG carries MAVSDK's latitude as a float32
    radius, off = _circle(points)
    assert radius == pytest.approx(3.0, abs=0.15) and off < 0.2
    back, home = out["back"], out["home"]
    assert abs(back.latitude_deg - home.latitude_deg) * M_PER_DEG_LAT < 0.4
    assert abs(back.relative_altitude_m) < 0.2


def test_mavsdk_offboard_set_then_start_works_on_fresh_vehicles():
    """MAVSDK's usual order: one setpoint, then ``start()`` (which then streams it): on every fresh vehicle."""
    from mavsdk_grpc.offboard import PositionNedYaw

    async def scenario(base: int) -> list[str]:
        outcomes = []
        for port in (base, base + 5):  # the scout and the payload, hovering in formation
            drone = await _connect(port)
            await _first(drone.telemetry.health(), lambda h: h.is_armable)
            await drone.action.arm()
            await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
            await drone.offboard.start()
            outcomes.append(str(await _first(drone.telemetry.flight_mode(), lambda m: str(m) == "OFFBOARD")))
            await drone.offboard.stop()
        return outcomes

    with sim_vehicles(start=StartPose(0.0, 0.0, 0.0, 0.0, flying_altitude_m=2.0)) as (_, base):
        assert asyncio.run(scenario(base)) == ["OFFBOARD", "OFFBOARD"]


class _MavProxy:
    """MAVProxy as a process on one vehicle's port: commands on its stdin, its console lines read back."""

    def __init__(self, port: int, state_dir: Path) -> None:
        exe = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable))
        if exe is None:
            pytest.skip("MAVProxy is not installed (scripts/setup.sh installs requirements-field-tools.txt)")
        self.proc = subprocess.Popen(
            [sys.executable, exe, f"--master=udpin:127.0.0.1:{port}", f"--state-basedir={state_dir}"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=state_dir,
        )
        self.lines: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.log: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, text: str, timeout_s: float = 15.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.log.append(line)
            if text in line:
                return line
        raise AssertionError(f"MAVProxy never said {text!r}; it said:\n" + "\n".join(self.log[-30:]))

    def shown(self, name: str, value: str, timeout_s: float = 5.0) -> str:
        """``param show NAME`` until MAVProxy's copy holds ``value`` (a set is answered asynchronously)."""
        deadline = time.monotonic() + timeout_s
        line = ""
        while time.monotonic() < deadline:
            self.send(f"param show {name}")
            line = self.expect(name)
            if self.value(line, name) == value:
                return line
            time.sleep(0.3)
        return line

    @staticmethod
    def value(line: str, name: str) -> str | None:
        """The value in MAVProxy's ``NAME VALUE`` line (its prompt can land right behind it, as in ``1POSCTL>``)."""
        match = re.search(rf"{name}\s+(-?[0-9.]+)", line)
        return match.group(1) if match else None

    def close(self) -> None:
        if self.proc.poll() is None:
            self.send("exit")
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for stream in (self.proc.stdin, self.proc.stdout):
            if stream is not None:
                stream.close()


def test_mavproxy_sets_parameters_loads_and_lists_waypoints_and_takes_off(tmp_path):
    wpl = tmp_path / "survey.txt"
    wpl.write_text(
        "QGC WPL 110\n"
        "0\t1\t0\t16\t0\t0\t0\t0\t36.0014135\t-78.9382166\t120.0\t1\n"
        "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t4.0\t1\n"
        "2\t0\t3\t16\t0\t0.5\t0\t0\t36.0014585\t-78.9382166\t4.0\t1\n"
        "3\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1\n"
    )
    with sim_vehicles(start=StartPose(0.0, 0.0, 0.0, 0.0)) as (vehicles, base):
        proxy = _MavProxy(base, tmp_path)
        try:
            proxy.expect(f"Received {len(PX4_PARAMETERS)} parameters")  # after its FTP attempt is refused at once
            proxy.send("param set MIS_TAKEOFF_ALT 3.5")
            shown = proxy.shown("MIS_TAKEOFF_ALT", "3.5")
            proxy.send("param show MAV_SYS_ID")
            sysid = proxy.expect("MAV_SYS_ID")
            proxy.send(f"wp load {wpl}")
            proxy.expect("Sent all 4 waypoints")
            proxy.send("wp list")
            proxy.expect("Saved 4 waypoints")
            proxy.send("arm throttle")
            proxy.expect("ARMED")
            proxy.send("takeoff 5")  # 5 m AMSL on a field at 120 m: PX4 climbs to MIS_TAKEOFF_ALT instead
            proxy.expect("NAV_TAKEOFF: ACCEPTED")
            proxy.expect("Mode LOITER", timeout_s=20.0)  # PX4 loiters once the takeoff altitude is reached
            scout = vehicles.team.autopilots["scout"]
            state = vehicles.call(
                lambda t: (scout.params.get("MIS_TAKEOFF_ALT"), len(scout.mission), t.module_estimate("scout")[0][2])
            )
        finally:
            proxy.close()
    assert proxy.value(shown, "MIS_TAKEOFF_ALT") == "3.5"
    assert proxy.value(sysid, "MAV_SYS_ID") == "1"  # PX4's bytewise integer, decoded
    assert state[0] == 3.5 and state[1] == 4
    assert state[2] == pytest.approx(3.5, abs=0.2)
