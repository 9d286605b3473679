"""The MAVLink fleet adapter reads vehicles as PX4 reports: energy from charge, pre-arm checks, reasons, modes.

Against the simulated vehicles (which report as PX4 does: ``energy_consumed`` -1, the drawn charge and cell
voltages, the SYS_STATUS pre-arm check, STATUSTEXT reasons) over loopback UDP.
"""

from __future__ import annotations

import asyncio
import threading

import numpy as np
import pytest

from fleet.commands import DriveAssembled, FlyFormation
from fleet.errors import CommandFailure, CommandRejected, LeftOffboard, LocksNotReady, NotArmable, ParametersNotSet
from fleet.geometry import TEAM
from fleet.mavlink import SimVehicles
from fleet.mavlink.adapter import TEAM_PX4_PARAMETERS
from fleet.mavlink.autopilot import AutopilotTeam
from fleet.mavlink.protocol import MAV, ProtocolVersionMessage
from fleet.sim.team import StartPose
from planner.synthetic import DEMO_GEO_ORIGIN
from tests.mavlink_fixtures import SPEED, STEADY, adapter_for, free_udp_base, mavlink_threads, sim_vehicles

START = StartPose(2.0, 1.5, 0.0, 0.0)


def test_energy_comes_from_the_drawn_charge_when_the_autopilot_reports_none():
    """PX4 sends ``energy_consumed`` -1: the adapter sums charge times voltage and meets the pack's own energy."""

    async def scenario():
        with sim_vehicles(start=START) as (vehicles, base):
            async with adapter_for(base) as fleet:
                await asyncio.sleep(0.3)
                before = fleet.telemetry().module("payload").energy_used_wh
                result = await fleet.run(DriveAssembled(path=np.array([[2.0, 1.5, 0.0], [4.0, 1.5, 0.0]])))
                await asyncio.sleep(1.0)  # the next battery reports
                seen = {m.module: m.energy_used_wh for m in fleet.telemetry().modules}
                drawn = vehicles.call(lambda t: {m: t.battery(m)[1] for m in seen})
        return before, result, seen, drawn

    before, result, seen, drawn = asyncio.run(scenario())
    assert result.ok, result.failure
    assert seen["rover1"] > 0.05  # a 2 m drive is not free
    assert sum(result.energy_wh.values()) > 0.1
    for module, wh in seen.items():  # within the 1 mAh resolution of the reports and their latency
        assert wh == pytest.approx(drawn[module], abs=0.04), module
    assert before < 0.05


def test_a_vehicle_failing_its_pre_arm_checks_stops_the_start_and_says_why():
    async def scenario():
        with sim_vehicles(start=START) as (vehicles, base):
            rover = vehicles.team.autopilots["rover3"]
            vehicles.call(lambda t: setattr(rover, "prearm_failure", "Compass 0 uncalibrated"))
            vehicles.call(lambda t: t.arm("rover3", True))  # its refusal says why (STATUSTEXT), as on PX4
            with pytest.raises(NotArmable) as refused:
                async with adapter_for(base):
                    pass
        return refused.value

    refused = asyncio.run(scenario())
    assert refused.module == "rover3" and refused.detail["modules"] == ["rover3"]
    assert "rover3 report failing pre-arm checks" in str(refused)
    assert mavlink_threads() == []  # the refusing adapter closed its links


def test_a_refused_command_quotes_what_the_vehicle_said():
    async def scenario():
        with sim_vehicles(start=START) as (_, base):
            async with adapter_for(base) as fleet:
                with pytest.raises(CommandFailure) as refused:  # the payload is locked onto the rovers
                    await fleet.client("payload").command_ok(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), what="arming")
        return refused.value

    refused = asyncio.run(scenario())
    assert "payload refused arming: MAV_RESULT_DENIED (Arming denied: locked onto the rovers)" in str(refused)
    assert refused.detail["vehicle_said"]


def test_messages_of_a_dialect_the_adapter_does_not_speak_are_not_counted_as_lost():
    """PX4 streams messages outside pymavlink's common dialect; their sequence numbers are not gaps."""

    async def scenario():
        with sim_vehicles(start=START) as (vehicles, base):
            async with adapter_for(base) as fleet:
                await asyncio.sleep(0.3)
                link = vehicles.vehicles["payload"].link
                for _ in range(30):  # PROTOCOL_VERSION is not in the common dialect: unknown to the adapter
                    vehicles.call(lambda t: link.send(ProtocolVersionMessage()))
                    await asyncio.sleep(0.01)
                await asyncio.sleep(0.3)
                stats = fleet.link_stats()["payload"]
        return stats

    stats = asyncio.run(scenario())
    assert stats["unknown"] >= 30
    assert stats["lost"] == 0


def test_a_module_that_leaves_offboard_on_its_own_fails_the_leg_and_is_held_on_close():
    """A PX4 failsafe switching a rover to hold mid-leg ends the leg at once (not at its time limit); a
    closing adapter hands the modules it flew in offboard to hold, not to PX4's offboard-loss failsafe."""
    start = StartPose(4.0, 2.0, 0.0, 15.0, flying_altitude_m=2.0)
    path = np.array([[4.0, 2.0, 2.0], [12.0, 4.0, 2.0]])

    async def scenario():
        with sim_vehicles(start=start) as (vehicles, base):
            async with adapter_for(base) as fleet:
                handle = await fleet.submit(FlyFormation(path=path, heading_deg=15.0))
                while handle.progress.fraction < 0.2:
                    await asyncio.sleep(0.05)
                rover = vehicles.team.autopilots["rover2"]
                vehicles.call(lambda t: t._enter(rover, "AUTO.LOITER"))  # as a PX4 failsafe would
                result = await handle.wait(10.0)
                in_offboard = sorted(fleet.offboard)
            modes = vehicles.call(lambda t: {m: t.autopilots[m].mode for m in TEAM})
        return result, in_offboard, modes

    result, in_offboard, modes = asyncio.run(scenario())
    assert isinstance(result.failure, LeftOffboard) and result.failure.module == "rover2"
    assert "rover2 left OFFBOARD on its own (now AUTO.LOITER)" in result.failure.message
    assert "payload" in in_offboard  # the others hovered under the adapter's setpoints until it closed
    assert all(modes[m] == "AUTO.LOITER" for m in TEAM), modes


def test_a_drive_far_from_the_teams_position_is_refused():
    async def scenario():
        with sim_vehicles(start=START) as (_, base):
            async with adapter_for(base) as fleet:
                await asyncio.sleep(0.3)
                with pytest.raises(CommandRejected, match=r"the team is 16\.\d m from the drive's start"):
                    await fleet.submit(DriveAssembled(path=np.array([[18.0, 1.5, 0.0], [20.0, 1.5, 0.0]])))

    asyncio.run(scenario())


def test_locks_wired_as_grippers_need_the_gripper_enabled_on_their_hosts():
    """PX4's gripper is off by default (PD_GRIPPER_EN 0): the adapter says so at connect, not at the first dock."""

    async def scenario():
        with sim_vehicles(start=START) as (vehicles, base):
            rover = vehicles.team.autopilots["rover2"]
            vehicles.call(lambda t: rover.params.set("PD_GRIPPER_EN", 0))
            with pytest.raises(LocksNotReady) as refused:
                async with adapter_for(base):
                    pass
            after = vehicles.call(lambda t: rover.params.get("PD_GRIPPER_EN"))
        return refused.value, after

    refused, after = asyncio.run(scenario())
    assert "rover2 has PD_GRIPPER_EN = 0" in str(refused)
    # the adapter set it (PX4 keeps it, and applies it when it boots) and says what is left to do
    assert "set it on rover2" in str(refused) and "reboot them" in str(refused)
    assert refused.detail["set"] == ["rover2"] and after == 1
    assert mavlink_threads() == []


def test_the_adapter_sets_the_parameters_the_team_depends_on_and_says_when_one_does_not_take():
    async def scenario():
        with sim_vehicles(start=START) as (vehicles, base):
            payload = vehicles.team.autopilots["payload"]
            vehicles.call(lambda t: payload.params.set("COM_OBL_RC_ACT", 0))  # PX4's default
            async with adapter_for(base):
                pass
            held = vehicles.call(lambda t: payload.params.get("COM_OBL_RC_ACT"))
            with pytest.raises(ParametersNotSet) as refused:
                async with adapter_for(base, parameters={"COM_OBL_RC_ACT": 9, "NO_SUCH_PARAM": 1}):
                    pass
        return held, refused.value

    held, refused = asyncio.run(scenario())
    assert held == TEAM_PX4_PARAMETERS["COM_OBL_RC_ACT"] == 5  # hold on offboard loss
    # 9 is out of PX4's range: every module keeps its value and is named; a parameter it lacks is no failure
    assert "payload kept COM_OBL_RC_ACT = 5" in str(refused) and "NO_SUCH_PARAM" not in str(refused.detail["refused"])
    assert len(refused.detail["refused"]) == 6
    with pytest.raises(ValueError, match="must be a number"):
        adapter_for(1, parameters={"COM_OBL_RC_ACT": "hold"})
    assert mavlink_threads() == []


class _SlowGrippers(SimVehicles):
    """Grippers that answer as PX4's does: IN_PROGRESS at once, the result after a while (PD_GRIPPER_TO)."""

    delay_s = 1.6  # beyond the adapter's 1 s acknowledgement timeout

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.gripper_commands = 0

    def _command(self, vehicle, msg, link, command, params):
        if command != MAV.MAV_CMD_DO_GRIPPER:
            return super()._command(vehicle, msg, link, command, params)
        self.gripper_commands += 1
        peer = (msg.get_srcSystem(), msg.get_srcComponent())

        def ack(result: int) -> None:
            self._reply(vehicle, link, MAV.MAVLink_command_ack_message(command, result, 0, 0, *peer))

        ack(MAV.MAV_RESULT_IN_PROGRESS)
        result = self._execute(vehicle, link, command, params)
        threading.Timer(self.delay_s, ack, args=(result,)).start()


def test_a_lock_that_answers_in_progress_is_waited_for_not_commanded_again():
    async def scenario():
        base = free_udp_base()
        team = AutopilotTeam(STEADY, seed=3, start=START, geo_origin=DEMO_GEO_ORIGIN)
        with _SlowGrippers(team, base_port=base, speed_factor=SPEED, telemetry_hz=20.0, heartbeat_hz=5.0) as vehicles:
            async with adapter_for(base) as fleet:
                released = await fleet.set_all_locks(False)
                engaged = await fleet.set_all_locks(True)
        return released, engaged, vehicles.gripper_commands

    released, engaged, commands = asyncio.run(scenario())
    assert released == (False,) * 4 and engaged == (True,) * 4
    assert commands == 8  # one command per lock and way: no resend while the gripper works


def test_the_site_fence_is_uploaded_read_back_and_watched():
    """The adapter gives every vehicle the site's fence at connect (MAV_MISSION_TYPE_FENCE, read back), and a
    module that leaves it fails the leg as a fence breach: the team holds and an operator decides."""
    from planner.fence import Fence, Zone

    start = StartPose(4.0, 2.0, 0.0, 15.0, flying_altitude_m=2.0)
    path = np.array([[4.0, 2.0, 2.0], [12.0, 4.0, 2.0]])
    box = np.array([[8.0, -5.0], [9.0, -5.0], [9.0, 10.0], [8.0, 10.0]])
    fence = Fence(keep_out=(Zone("keep_out", box, None, "crane"),))

    async def scenario():
        with sim_vehicles(start=start) as (vehicles, base):
            async with adapter_for(base, fence=fence) as fleet:
                stored = vehicles.call(
                    lambda t: {
                        m: len(v.stored.get(MAV.MAV_MISSION_TYPE_FENCE, [])) for m, v in vehicles.vehicles.items()
                    }
                )
                events = fleet.subscribe_events()
                result = await fleet.run(FlyFormation(path=path, heading_deg=15.0))
                await asyncio.sleep(0.2)
                kinds = [e.kind for e in events.pending()]
        return stored, result, kinds

    stored, result, kinds = asyncio.run(scenario())
    assert set(stored.values()) == {4}, stored  # every module, the keep-out's four vertices
    assert result.failure is not None and result.failure.code == "fence_breach", result.failure
    assert "keep-out 'crane'" in result.failure.message
    assert kinds.count("fence_breach") == 1 and "intervention_requested" in kinds
