"""The simulated vehicles as a ground station sees a PX4: parameters, streams, status text and commands.

Each test is a plain pymavlink ground station (system 255, QGroundControl's id) on a real UDP socket, as
MAVProxy and QGroundControl are: nothing of the project's own MAVLink client is used.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink import mavutil

from fleet.geometry import MODULES
from fleet.mavlink.params import INT32, PX4_PARAMETERS, decode, encode
from fleet.mavlink.protocol import MAV
from fleet.sim.team import StartPose
from tests.mavlink_fixtures import sim_vehicles


class Gcs:
    """A pymavlink ground station on ``udpin:127.0.0.1:port`` (where one simulated vehicle sends)."""

    def __init__(self, port: int, target: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        self.target = target
        self.seen: list[Any] = []
        self.recv("HEARTBEAT")  # the vehicle's first heartbeat tells the socket where to answer

    def close(self) -> None:
        self.conn.close()

    def recv(self, kind: str, where: Callable[[Any], bool] = lambda m: True, timeout_s: float = 5.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            self.seen.append(msg)
            if msg.get_type() == kind and where(msg):
                return msg
        raise AssertionError(f"no {kind} within {timeout_s} s")

    def heard(self, kind: str) -> list[Any]:
        return [m for m in self.seen if m.get_type() == kind]

    def answer(self, kind: str) -> Any:
        """A requested message: it may have come before the command's ACK."""
        earlier = self.heard(kind)
        return earlier[-1] if earlier else self.recv(kind)

    def command(self, command: int, *params: float) -> int:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.conn.mav.command_long_send(self.target, 1, command, 0, *p)
        return int(self.recv("COMMAND_ACK", lambda m: m.command == command).result)

    def param(self, name: str, timeout_s: float = 2.0) -> Any:
        self.conn.mav.param_request_read_send(self.target, 1, name.encode(), -1)
        return self.recv("PARAM_VALUE", lambda m: m.param_id == name, timeout_s)

    def position(self) -> Any:
        return self.recv("GLOBAL_POSITION_INT")


@pytest.fixture
def scout():
    """A ground station on the scout (system 1) of a running simulated team."""
    with sim_vehicles(start=StartPose(0.0, 0.0, 0.0, 0.0)) as (vehicles, base):
        gcs = Gcs(base, target=1)
        try:
            yield vehicles, gcs
        finally:
            gcs.close()


def test_the_parameters_are_px4s_with_bytewise_integers(scout):
    _, gcs = scout
    gcs.conn.mav.param_request_list_send(1, 1)
    values = [gcs.recv("PARAM_VALUE") for _ in PX4_PARAMETERS]
    assert sorted(m.param_index for m in values) == list(range(len(PX4_PARAMETERS)))
    assert {m.param_count for m in values} == {len(PX4_PARAMETERS)}
    by_name = {m.param_id: m for m in values}
    assert {"MIS_TAKEOFF_ALT", "MPC_XY_CRUISE", "NAV_RCL_ACT", "COM_OF_LOSS_T", "RTL_RETURN_ALT"} <= set(by_name)
    sysid = by_name["MAV_SYS_ID"]
    assert sysid.param_type == INT32 and decode(sysid.param_value, INT32) == 1.0
    assert sysid.param_value != 1.0  # PX4 sends the int's bytes, not a float cast
    assert decode(by_name["HARP_MODULE"].param_value, INT32) == MODULES.index("scout")
    assert by_name["MIS_TAKEOFF_ALT"].param_value == pytest.approx(2.5)

    by_index = gcs.conn.mav.param_request_read_send(1, 1, b"", 3)
    assert by_index is None and gcs.recv("PARAM_VALUE", lambda m: m.param_index == 3).param_id == values[3].param_id
    gcs.conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    with pytest.raises(AssertionError):  # PX4 does not answer for a parameter it does not have
        gcs.recv("PARAM_VALUE", lambda m: m.param_id == "NO_SUCH_PARAM", timeout_s=0.5)


def test_a_set_parameter_is_answered_and_a_refused_one_keeps_its_value_and_says_why(scout):
    vehicles, gcs = scout
    gcs.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 4.0, MAV.MAV_PARAM_TYPE_REAL32)
    assert gcs.recv("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT").param_value == pytest.approx(4.0)
    gcs.conn.mav.param_set_send(1, 1, b"NAV_DLL_ACT", encode(1, INT32), INT32)
    assert decode(gcs.recv("PARAM_VALUE", lambda m: m.param_id == "NAV_DLL_ACT").param_value, INT32) == 1
    gcs.conn.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 500.0, MAV.MAV_PARAM_TYPE_REAL32)
    answer = gcs.recv("PARAM_VALUE", lambda m: m.param_id == "MPC_XY_CRUISE")
    assert answer.param_value == pytest.approx(2.0)
    why = gcs.recv("STATUSTEXT", lambda m: "MPC_XY_CRUISE" in m.text)
    assert "500 refused" in why.text and why.severity == MAV.MAV_SEVERITY_WARNING
    held = vehicles.call(
        lambda t: (t.autopilots["scout"].params.get("MIS_TAKEOFF_ALT"), t.autopilots["scout"].cruise_mps)
    )
    assert held == (4.0, 2.0)


def test_a_takeoff_below_the_minimum_climbs_to_mis_takeoff_alt_as_px4_does(scout):
    """MAVProxy's ``takeoff 5`` sends 5 m (AMSL, far below the field): PX4 climbs to MIS_TAKEOFF_ALT instead."""
    _, gcs = scout
    gcs.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 3.0, MAV.MAV_PARAM_TYPE_REAL32)
    gcs.recv("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    ground_mm = gcs.position().alt
    assert gcs.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 5.0) == MAV.MAV_RESULT_DENIED
    assert "disarmed" in gcs.recv("STATUSTEXT").text
    assert gcs.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    assert gcs.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 5.0) == MAV.MAV_RESULT_ACCEPTED
    assert "Using minimum takeoff altitude: 3.00 m" in gcs.recv("STATUSTEXT").text
    top = gcs.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2900, timeout_s=8.0)
    assert (top.alt - ground_mm) / 1000.0 == pytest.approx(3.0, abs=0.15)
    assert gcs.recv("EXTENDED_SYS_STATE", lambda m: m.landed_state == MAV.MAV_LANDED_STATE_IN_AIR)


def test_go_to_then_return_to_launch_flies_home_and_lands(scout):
    vehicles, gcs = scout
    home = gcs.recv("HOME_POSITION")  # streamed, as PX4 does
    assert gcs.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    assert gcs.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
    gcs.recv("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2300, timeout_s=8.0)
    lat, lon = home.latitude / 1e7 + 4.0 / 111_320.0, home.longitude / 1e7
    assert gcs.command(MAV.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat, lon, math.nan) == 0
    far = gcs.recv("GLOBAL_POSITION_INT", lambda m: abs(m.lat / 1e7 - lat) * 111_320 < 0.3, timeout_s=10.0)
    assert abs(far.lon / 1e7 - lon) * 111_320 * math.cos(math.radians(lat)) < 0.3
    tilted = [m for m in gcs.heard("ATTITUDE") if abs(m.pitch) > math.radians(1.0)]
    assert tilted, "a module accelerating north pitches (its attitude is not a constant level)"
    assert gcs.command(MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH) == MAV.MAV_RESULT_ACCEPTED
    rtl = gcs.recv("HEARTBEAT", lambda m: m.custom_mode == (4 << 16 | 5 << 24))
    assert rtl.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    down = gcs.recv("EXTENDED_SYS_STATE", lambda m: m.landed_state == MAV.MAV_LANDED_STATE_ON_GROUND, timeout_s=20)
    assert down is not None
    here = gcs.position()
    assert abs(here.lat - home.latitude) / 1e7 * 111_320 < 0.4 and abs(here.relative_alt) < 200
    assert vehicles.call(lambda t: t.module_mode("scout")) == "landed"


def test_status_capabilities_and_time_are_what_px4_clients_read(scout):
    _, gcs = scout
    status = gcs.recv("SYS_STATUS")
    needed = MAV.MAV_SYS_STATUS_SENSOR_3D_ACCEL | MAV.MAV_SYS_STATUS_SENSOR_3D_MAG | MAV.MAV_SYS_STATUS_PREARM_CHECK
    assert status.onboard_control_sensors_health & needed == needed  # MAVSDK's "armable"
    assert gcs.recv("GPS_RAW_INT").fix_type == MAV.GPS_FIX_TYPE_RTK_FIXED
    assert gcs.recv("VFR_HUD") is not None
    assert gcs.command(MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == MAV.MAV_RESULT_ACCEPTED
    version = gcs.answer("AUTOPILOT_VERSION")
    for cap in ("PARAM_ENCODE_BYTEWISE", "MISSION_FENCE", "MISSION_RALLY", "MISSION_INT", "MAVLINK2"):
        assert version.capabilities & getattr(MAV, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    assert version.flight_sw_version >> 24 == 1 and (version.flight_sw_version >> 16) & 0xFF == 15
    assert gcs.command(MAV.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1) == MAV.MAV_RESULT_ACCEPTED
    assert gcs.answer("UNKNOWN_300") is not None  # PROTOCOL_VERSION, which pymavlink's common dialect lacks
    assert gcs.command(MAV.MAV_CMD_GET_HOME_POSITION) == MAV.MAV_RESULT_ACCEPTED
    gcs.conn.mav.timesync_send(0, 123456789)
    assert gcs.recv("TIMESYNC", lambda m: m.ts1 == 123456789).tc1 > 0


def test_an_assembled_rover_refuses_takeoff_and_says_why():
    with sim_vehicles(start=StartPose(0.0, 0.0, 0.0, 0.0)) as (_, base):
        gcs = Gcs(base + 1, target=2)  # rover 1, locked under the payload
        try:
            assert gcs.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
            nan = math.nan
            assert gcs.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan) == MAV.MAV_RESULT_DENIED
            assert "locked in the assembled vehicle" in gcs.recv("STATUSTEXT").text
            assert gcs.command(MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH) == MAV.MAV_RESULT_DENIED
        finally:
            gcs.close()


def test_offboard_starts_on_one_fresh_setpoint_as_mavsdk_sends_it(scout):
    """MAVSDK's ``set_position_ned`` then ``start()``: one setpoint before the mode switch is enough on PX4."""
    _, gcs = scout
    assert gcs.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    mode = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert gcs.command(MAV.MAV_CMD_DO_SET_MODE, mode, 6) == MAV.MAV_RESULT_TEMPORARILY_REJECTED  # no setpoint yet
    assert "Offboard is currently not available" in gcs.recv("STATUSTEXT").text
    gcs.conn.mav.set_position_target_local_ned_send(0, 1, 1, MAV.MAV_FRAME_LOCAL_NED, 0b110111111000, 0, 0, -2.0,
                                                    0, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip
    assert gcs.command(MAV.MAV_CMD_DO_SET_MODE, mode, 6) == MAV.MAV_RESULT_ACCEPTED


def test_a_broadcast_on_the_ground_station_link_reaches_every_vehicle():
    from tests.mavlink_fixtures import free_udp_base

    gcs_port = free_udp_base(1)
    with sim_vehicles(gcs=f"udpout:127.0.0.1:{gcs_port}") as _:
        gcs = Gcs(gcs_port, target=0)
        try:
            gcs.conn.mav.param_request_read_send(0, 0, b"MAV_SYS_ID", -1)
            answers = set()
            deadline = time.monotonic() + 5.0
            while len(answers) < len(MODULES) and time.monotonic() < deadline:
                msg = gcs.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
                if msg is not None and msg.param_id == "MAV_SYS_ID":
                    answers.add((msg.get_srcSystem(), decode(msg.param_value, INT32)))
        finally:
            gcs.close()
    assert answers == {(k + 1, float(k + 1)) for k in range(len(MODULES))}
