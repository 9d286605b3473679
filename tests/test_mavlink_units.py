"""The MAVLink room's pure parts: frames, PX4 modes, connection strings, consensus setpoints, lock wiring."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.formation import formation_errors
from fleet.mavlink.behaviours import consensus_setpoints, flight_formation
from fleet.mavlink.control import TeamControlParams
from fleet.mavlink.frames import (
    LocalFrame,
    MapFrame,
    enu_to_ned,
    ned_to_enu,
    px4_custom_mode,
    px4_mode_name,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)
from fleet.mavlink.protocol import MAV, LockWiring, MissionItem
from fleet.mavlink.transport import Endpoint, _SequenceCheck
from planner.synthetic import DEMO_GEO_ORIGIN


def test_ned_enu_and_yaw_conversions_are_inverse_and_oriented():
    assert ned_to_enu((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert enu_to_ned(ned_to_enu((1.0, 2.0, 3.0))) == (1.0, 2.0, 3.0)
    # heading north (NED yaw 0) is 90 deg counter-clockwise from east in the map frame; east is 0
    assert yaw_ned_to_enu(0.0) == pytest.approx(math.pi / 2)
    assert yaw_ned_to_enu(math.pi / 2) == pytest.approx(0.0)
    for yaw in np.linspace(-3.0, 3.0, 7):
        assert yaw_enu_to_ned(yaw_ned_to_enu(yaw)) == pytest.approx(yaw)


def test_map_frame_round_trip_and_geoid_height():
    frame = MapFrame(DEMO_GEO_ORIGIN, geoid_height_m=-33.0)
    lat, lon, amsl = frame.to_global((12.0, -7.0, 3.0))
    assert amsl == pytest.approx(DEMO_GEO_ORIGIN.alt_m + 3.0 + 33.0, abs=1e-3)
    assert frame.from_global(lat, lon, amsl) == pytest.approx((12.0, -7.0, 3.0), abs=1e-6)
    lat_i, lon_i, _ = frame.to_global_int((12.0, -7.0, 3.0))
    assert frame.from_global_int(lat_i, lon_i, amsl) == pytest.approx((12.0, -7.0, 3.0), abs=0.012)
    local = LocalFrame((1.0, 2.0, 0.5))
    assert local.from_map((4.0, 2.0, 1.5)) == pytest.approx((0.0, 3.0, -1.0))
    assert local.to_map(local.from_map((4.0, 2.0, 1.5))) == pytest.approx((4.0, 2.0, 1.5))
    with pytest.raises(ValueError, match="geoid_height_m"):
        MapFrame(DEMO_GEO_ORIGIN, geoid_height_m=500.0)


def test_px4_modes_encode_like_px4():
    assert px4_custom_mode("OFFBOARD") == 6 << 16
    assert px4_custom_mode("AUTO.MISSION") == (4 << 16) | (4 << 24)
    assert px4_custom_mode("POSCTL.ORBIT") == (3 << 16) | (1 << 24)  # PX4's orbit: POSCTL, sub-mode 1
    for name in ("POSCTL", "POSCTL.ORBIT", "OFFBOARD", "AUTO.LOITER", "AUTO.LAND", "AUTO.TAKEOFF", "AUTO.MISSION"):
        assert px4_mode_name(px4_custom_mode(name)) == name
    with pytest.raises(ValueError, match="unknown PX4 mode"):
        px4_custom_mode("AUTO.DANCE")


def test_connection_strings():
    assert Endpoint.parse("udpin:0.0.0.0:14540") == Endpoint("udpin", host="0.0.0.0", port=14540)
    assert Endpoint.parse("udp:127.0.0.1:14541").scheme == "udpin"
    assert Endpoint.parse("udpout:127.0.0.1:14550").scheme == "udpout"
    assert Endpoint.parse("tcp:localhost:5760") == Endpoint("tcp", host="localhost", port=5760)
    assert Endpoint.parse("serial:/dev/ttyACM0:921600") == Endpoint("serial", device="/dev/ttyACM0", baud=921600)
    assert Endpoint.parse("serial:/dev/ttyUSB0").baud == 57600
    for bad in ("udpin:14540", "carrier-pigeon:1.2.3.4:5", "tcp:host:70000", "nothing"):
        with pytest.raises(ValueError):
            Endpoint.parse(bad)


def test_sequence_check_drops_repeats_hands_on_late_packets_and_counts_what_never_came():
    check = _SequenceCheck()
    key = (6, 1)
    assert check.verdict(key, 10) == ("ok", 0)
    assert check.verdict(key, 10) == ("duplicate", 0)
    assert check.verdict(key, 5) == ("late", 0)  # before the count began: nothing was counted lost for it
    assert check.verdict(key, 14) == ("ok", 3)  # 11, 12, 13 lost so far
    assert check.verdict(key, 12) == ("late", -1)  # ...but 12 came late: handed on, off the lost count
    assert check.verdict(key, 12) == ("duplicate", 0)  # and once is enough
    assert check.verdict(key, 100) == ("ok", 85)
    assert check.verdict(key, 200) == ("ok", 99)
    assert check.verdict(key, 5) == ("ok", 60)  # 8 bits wrap: 5 comes 61 numbers after 200
    assert check.verdict(key, 201) == ("late", -1)  # late across the wrap, and off the lost count
    assert check.verdict(key, 201) == ("duplicate", 0)
    assert check.verdict(key, 6) == ("ok", 0)
    # far behind three times in a row (a reordering link scatters late packets among new ones): a new count
    assert [check.verdict(key, s) for s in (150, 151)] == [("late", -1)] * 2
    assert check.verdict(key, 152) == ("ok", 0)
    assert check.verdict(key, 153) == ("ok", 0)
    assert [check.verdict(key, s)[0] for s in (140, 154, 141, 155, 142)] == ["late", "ok"] * 2 + ["late"]


def test_a_sender_that_reconnects_with_the_same_ids_loses_nothing():
    """A client restarts its counter at 0 after a silence: its first packets are its own, not late ones."""
    check = _SequenceCheck()
    key = (255, 190)
    assert all(check.verdict(key, seq) == ("ok", 0) for seq in range(100, 140))
    assert check.verdict(key, 0, silent=True) == ("ok", 0)  # back after a silence, counting from 0
    assert [check.verdict(key, seq) for seq in (1, 2)] == [("ok", 0)] * 2
    assert check.verdict(key, 1) == ("duplicate", 0)  # ... and a repeat right after is still one


def test_consensus_setpoints_are_the_paper_law_as_positions():
    ctrl = flight_formation(math.radians(30.0), TeamControlParams())
    rng = np.random.default_rng(4)
    pf, vf = rng.normal(0, 2, (4, 3)), rng.normal(0, 1, (4, 3))
    p0, v0 = rng.normal(0, 2, 3), rng.normal(0, 1, 3)
    positions, velocities = consensus_setpoints(ctrl, pf, vf, p0, v0)
    e, de = formation_errors(pf, vf, p0, v0, ctrl.offsets, ctrl.h)
    weight = np.diag(ctrl.h)[:, None]
    np.testing.assert_allclose(positions, pf - e / weight, atol=1e-12)
    np.testing.assert_allclose(velocities, vf - de / weight, atol=1e-12)
    # in formation, every rover is told to stay where it is
    in_place = p0 + ctrl.offsets
    held, _ = consensus_setpoints(ctrl, in_place, np.tile(v0, (4, 1)), p0, v0)
    np.testing.assert_allclose(held, in_place, atol=1e-12)


@pytest.mark.parametrize("command", ["gripper", "servo", "relay"])
@pytest.mark.parametrize("host", ["rover", "payload"])
def test_lock_wiring_round_trips(command, host):
    wiring = LockWiring(command=command, host=host, channels=(1, 2, 3, 4) if host == "payload" else (1, 1, 1, 1))
    for k, rover in enumerate(("rover1", "rover2", "rover3", "rover4")):
        for engage in (True, False):
            cmd, params = wiring.command_for(k, engage)
            assert wiring.decode(wiring.host_of(rover), cmd, params) == (k, engage)
    assert wiring.decode("scout", MAV.MAV_CMD_DO_GRIPPER, (1, 1, 0, 0, 0, 0, 0)) is None
    with pytest.raises(ValueError, match="unknown lock option"):
        LockWiring.from_value({"comand": "relay"})


def test_mission_item_int_encoding_round_trips():
    item = MissionItem(MAV.MAV_CMD_NAV_WAYPOINT, x=36.0012345678, y=-78.9381234567, z=4.5, param1=2.0, param2=0.5)
    back = MissionItem.from_message(item.to_message(1, 1, 3))
    assert back.same_as(item)
    assert abs(back.x - item.x) <= 0.5e-7 and back.param4 != back.param4  # NaN yaw stays NaN
    assert MissionItem.from_dict(item.to_dict()).same_as(item)


def test_a_settle_time_of_zero_still_needs_the_condition():
    """``settle_s: 0`` means 'holds now', not 'always passes' (it once turned every convergence check off)."""
    from fleet.mavlink.behaviours import Settle

    assert Settle(0.0).update(False, 0.02) is False
    assert Settle(0.0).update(True, 0.02) is True
    settle = Settle(0.05)
    assert [settle.update(ok, 0.02) for ok in (True, True, False, True, True, True)] == [
        False, False, False, False, False, True
    ]  # fmt: skip


def test_an_orbit_circles_its_centre_the_way_its_radius_says_and_holds_after_its_turns():
    from fleet.mavlink.autopilot import DENIED, AutopilotTeam, Orbit
    from fleet.sim.team import StartPose

    team = AutopilotTeam(seed=3, geo_origin=DEMO_GEO_ORIGIN, start=StartPose(0.0, 0.0, 0.0, 0.0))
    centre = team.module_estimate("scout")[0] + np.array([0.0, 0.0, 4.0])
    assert team.start_orbit("scout", Orbit(centre, 3.0, 1.5)) == DENIED  # on the ground: nothing to circle
    team.arm("scout", True)
    team.takeoff("scout", float(centre[2]))
    while team.autopilots["scout"].mode != "AUTO.LOITER":
        team.step()
    assert team.start_orbit("scout", Orbit(centre, 0.5, 1.5)) == DENIED  # PX4's orbits are 1 m or wider
    team.start_orbit("scout", Orbit(centre, -3.0, 1.5, orbits=1.0))  # negative: counter-clockwise
    ap, seen = team.autopilots["scout"], []
    while ap.mode == "POSCTL.ORBIT":
        team.step()
        if ap.orbit is not None and ap.orbit.turned_rad > 0.5 * np.pi:  # settled onto the circle
            seen.append(team.physics.scout_pos[:2] - centre[:2])
    xy = np.array(seen)
    swept = np.unwrap(np.arctan2(xy[:, 1], xy[:, 0]))
    assert ap.mode == "AUTO.LOITER" and ap.status[-1][1] == "Orbit completed"
    assert swept[-1] - swept[0] == pytest.approx(1.5 * np.pi, abs=0.1)  # counter-clockwise, one turn in all
    np.testing.assert_allclose(np.hypot(xy[:, 0], xy[:, 1]), 3.0, atol=0.15)
