"""Garbage bytes and wrong-sequence messages on a live link change nothing: each is dropped and counted."""

from __future__ import annotations

import asyncio

import numpy as np

from fleet.commands import DriveAssembled
from fleet.mavlink.protocol import MAV
from fleet.sim.team import StartPose
from tests.mavlink_fixtures import adapter_for, mavlink_threads, sim_vehicles


def _packet(system: int, seq: int, message) -> bytes:
    """``message`` encoded as if sent by ``system`` with packet sequence number ``seq``."""
    encoder = MAV.MAVLink(None, srcSystem=system, srcComponent=1)
    encoder.seq = seq % 256
    return bytes(message.pack(encoder))


def test_garbage_and_wrong_sequence_messages_change_nothing():
    rng = np.random.default_rng(11)
    far = MAV.MAVLink_local_position_ned_message(0, 50.0, 50.0, -30.0, 5.0, 5.0, 0.0)

    async def scenario():
        with sim_vehicles(start=StartPose(2.0, 1.5, 0.0, 0.0)) as (vehicles, base):
            async with adapter_for(base) as fleet:
                await asyncio.sleep(0.3)
                before = fleet.telemetry().module("payload")
                link = vehicles.vehicles["payload"].link
                seq = link.encoder.seq
                boot_ms = vehicles.call(lambda t: int((t.t + vehicles.vehicles["payload"].boot_offset_s) * 1000))
                good = _packet(6, seq, MAV.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
                # an id no dialect knows, numbered as the vehicle's last packet (a real one never reuses a number)
                unknown = _packet(6, seq - 1, MAV.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
                sends = [
                    bytes(rng.integers(0, 256, 300, dtype=np.uint8)),  # noise
                    good[:-1] + bytes([good[-1] ^ 0xFF]),  # a checksum that does not match
                    good[: len(good) // 2],  # a packet cut short
                    unknown[:7] + bytes([0x60, 0xEA, 0x00]) + unknown[10:],
                    _packet(6, seq - 40, far),  # an old packet delivered late
                    _packet(42, 0, far),  # another system on this link
                ]
                for data in sends:
                    vehicles.send_raw("payload", data)
                stale = MAV.MAVLink_local_position_ned_message(boot_ms - 3000, 50.0, 50.0, -30.0, 5.0, 5.0, 0.0)
                vehicles.send_as("payload", stale)  # a valid packet whose timestamp runs backwards
                vehicles.send_as("payload", MAV.MAVLink_command_ack_message(400, 0, 0, 0, 245, 190))  # asked by nobody
                vehicles.send_as(
                    "payload", MAV.MAVLink_mission_item_int_message(245, 190, 3, 6, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
                )
                replay = _packet(6, link.encoder.seq - 1, far)  # the number of the vehicle's last packet again
                vehicles.send_raw("payload", replay)
                await asyncio.sleep(0.5)
                after = fleet.telemetry().module("payload")
                stats = fleet.link_stats()["payload"]
                result = await fleet.run(DriveAssembled(path=np.array([[2.0, 1.5, 0.0], [2.6, 1.5, 0.0]])))
        return before, after, stats, result

    before, after, stats, result = asyncio.run(scenario())
    assert after.link == "ok" and after.mode == "assembled"
    assert np.hypot(*(np.array(after.position_m) - before.position_m)[:2]) < 0.02
    assert abs(after.yaw_deg - before.yaw_deg) < 2.0
    assert stats["malformed"] >= 3 and stats["unknown"] >= 1 and stats["foreign"] >= 1
    assert stats["out_of_order"] + stats["duplicate"] >= 2  # the late packet and the replay (late or duplicate)
    assert stats["ignored"]["stale"] >= 1
    # (a real acknowledgement of a command re-sent under load would add to ack_unexpected: hence >=)
    assert stats["ignored"]["ack_unexpected"] >= 1 and stats["ignored"]["mission_unexpected"] == 1
    assert result.ok, result.failure  # and the team still does what it is told
    assert mavlink_threads() == []
