"""The MAVLink mission protocol against the simulated vehicles: round trips, a lossy link, a vehicle that misbehaves."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from fleet.mavlink import MissionTransferFailed, SimVehicles
from fleet.mavlink.missions import survey_mission
from fleet.mavlink.protocol import MAV, MissionItem
from planner.survey import survey_pattern
from tests.mavlink_fixtures import adapter_for, sim_vehicles


def _survey(fleet) -> list[MissionItem]:
    pattern = survey_pattern([[0, 0], [40, 0], [40, 25], [0, 25]], overlap=0.3, altitude_m=4.0)
    home = fleet.estimate("scout")[0]
    return survey_mission(pattern.waypoints, pattern.altitude_m, fleet.frame, home_m=home, speed_mps=3.0)


def _same(a: list[MissionItem], b: list[MissionItem]) -> bool:
    return len(a) == len(b) and all(x.same_as(y) for x, y in zip(a, b, strict=True))


def test_upload_download_round_trip_on_several_vehicles_at_once():
    async def scenario():
        with sim_vehicles(speed=1.0) as (vehicles, base):
            async with adapter_for(base, speed=1.0) as fleet:
                survey = _survey(fleet)
                odd = [MissionItem(MAV.MAV_CMD_NAV_LOITER_TIME, param1=12.5, param4=math.nan, x=36.0, y=-78.9, z=3.0)]
                await asyncio.gather(
                    fleet.upload_mission("scout", survey),
                    fleet.upload_mission("payload", odd),
                    fleet.upload_mission("rover2", []),
                )
                back = await asyncio.gather(*(fleet.download_mission(m) for m in ("scout", "payload", "rover2")))
                stored = vehicles.call(lambda t: len(t.autopilots["scout"].mission))
                stats = fleet.link_stats()
        return survey, odd, back, stored, stats

    survey, odd, (scout, payload, rover2), stored, stats = asyncio.run(scenario())
    assert len(survey) > 8 and _same(survey, scout) and stored == len(survey)
    assert _same(odd, payload) and math.isnan(payload[0].param4)
    assert rover2 == []
    assert all(s["malformed"] + s["foreign"] + s["out_of_order"] + s["lost"] == 0 for s in stats.values())
    assert not any("mission" in reason for s in stats.values() for reason in s["ignored"])


def test_lost_messages_are_re_sent_and_a_silent_vehicle_fails_the_transfer():
    async def scenario():
        with sim_vehicles(speed=1.0) as (vehicles, base):
            async with adapter_for(base, speed=1.0, mission_timeout_s=0.25) as fleet:
                survey = _survey(fleet)
                # the scout's radio drops out for 0.6 s as the upload starts: the protocol's retries carry it
                vehicles.call(lambda t: t.cut_link("scout", duration_s=0.6))
                await fleet.upload_mission("scout", survey)
                back = await fleet.download_mission("scout")
                sent = fleet.link_stats()["scout"]["sent"]
                vehicles.call(lambda t: t.cut_link("scout"))
                with pytest.raises(MissionTransferFailed, match="no answer after 5 retries"):
                    await fleet.upload_mission("scout", survey)
        return survey, back, sent

    survey, back, sent = asyncio.run(scenario())
    assert _same(survey, back)
    assert sent > 2 * len(survey) + 2  # items and requests went more than once


class _ConfusedVehicles(SimVehicles):
    """A vehicle that, before each right answer of the mission protocol, sends a wrong one."""

    def _on_mission_request(self, vehicle, msg, link):
        tr = vehicle.transfer
        if tr is not None and tr.direction == "download":
            wrong = (int(msg.seq) + 1) % tr.count
            self._reply(vehicle, link, tr.items[wrong].to_message(tr.peer[0], tr.peer[1], wrong))
        super()._on_mission_request(vehicle, msg, link)

    def _request_item(self, vehicle, seq):
        tr = vehicle.transfer
        beyond = MAV.MAVLink_mission_request_int_message(tr.peer[0], tr.peer[1], tr.count + 3, tr.mission_type)
        self._reply(vehicle, tr.link, beyond)
        self._reply(vehicle, tr.link, MAV.MAVLink_mission_ack_message(tr.peer[0], tr.peer[1], 0, tr.mission_type))
        super()._request_item(vehicle, seq)


def test_wrong_sequence_mission_messages_change_nothing():
    from fleet.mavlink.autopilot import AutopilotTeam
    from planner.synthetic import DEMO_GEO_ORIGIN
    from tests.mavlink_fixtures import free_udp_base

    async def scenario():
        base = free_udp_base()
        team = AutopilotTeam(seed=1, geo_origin=DEMO_GEO_ORIGIN)
        with _ConfusedVehicles(team, base_port=base, heartbeat_hz=5.0, telemetry_hz=20.0):
            async with adapter_for(base, speed=1.0) as fleet:
                survey = _survey(fleet)
                await fleet.upload_mission("scout", survey)
                back = await fleet.download_mission("scout")
                ignored = fleet.link_stats()["scout"]["ignored"]
        return survey, back, ignored

    survey, back, ignored = asyncio.run(scenario())
    assert _same(survey, back)
    n = len(survey)
    assert ignored["mission_request_out_of_range"] >= n
    assert ignored["mission_ack_early"] >= n - 1
    assert ignored["mission_item_wrong_seq"] >= n - 1
    np.testing.assert_allclose([i.z for i in back], [i.z for i in survey])


def test_arm_takeoff_land_by_hand_and_locks_through_relays():
    from fleet.mavlink import LockWiring

    relays = LockWiring(command="relay", host="payload", channels=(0, 1, 2, 3))

    async def wait_for(condition, timeout_s=5.0):
        deadline = asyncio.get_running_loop().time() + timeout_s
        while not condition():
            assert asyncio.get_running_loop().time() < deadline, "timed out"
            await asyncio.sleep(0.05)

    async def scenario():
        with sim_vehicles(locks=relays) as (vehicles, base):
            async with adapter_for(base, locks=relays) as fleet:
                scout = fleet.client("scout")
                await fleet.arm("scout")
                ground = float(fleet.estimate("scout")[0][2])
                await fleet.takeoff("scout", ground + 3.0)
                await wait_for(lambda: scout.flying and abs(fleet.estimate("scout")[0][2] - ground - 3.0) < 0.15)
                modes = [scout.mode]
                await fleet.set_mode("scout", "AUTO.LOITER")
                await fleet.land("scout")
                await wait_for(lambda: scout.on_ground and not scout.armed)
                modes.append(vehicles.call(lambda t: t.autopilots["scout"].mode))
                released = await fleet.set_all_locks(False)
                team_after_release = vehicles.call(lambda t: t.physics.mode[0])
                engaged = await fleet.set_all_locks(True)
                team_after_engage = vehicles.call(lambda t: t.physics.mode[0])
        return modes, released, team_after_release, engaged, team_after_engage

    modes, released, after_release, engaged, after_engage = asyncio.run(scenario())
    assert modes[0] in ("AUTO.TAKEOFF", "AUTO.LOITER") and modes[1] == "AUTO.LAND"
    assert released == (False,) * 4 and after_release == "landed"
    assert engaged == (True,) * 4 and after_engage == "assembled"
