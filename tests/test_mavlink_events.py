"""PX4's events channel: EVENT packets decoded and checked, their texts filled in from the metadata, the
arming-check report, and events arriving over a live link (the real PX4 case is in ``test_px4_sitl.py``)."""

from __future__ import annotations

import asyncio
import struct
import tempfile
from pathlib import Path

from pymavlink.generator import mavparse

from fleet.mavlink.events import (
    COMPONENT_METADATA,
    CURRENT_EVENT_SEQUENCE,
    DEFINITIONS,
    EVENT,
    ArmingReport,
    EventCatalog,
    decode_packet,
    encode_packet,
)
from fleet.mavlink.frames import px4_custom_mode
from fleet.sim.team import StartPose
from tests.mavlink_fixtures import adapter_for, sim_vehicles

# the three messages as MAVLink's common.xml defines them (extension fields left out: they are not in the CRC)
_XML = """<?xml version="1.0"?><mavlink><version>3</version><dialect>0</dialect><messages>
<message id="410" name="EVENT"><description>e</description>
 <field type="uint8_t" name="destination_component">f</field><field type="uint8_t" name="destination_system">f</field>
 <field type="uint32_t" name="id">f</field><field type="uint32_t" name="event_time_boot_ms">f</field>
 <field type="uint16_t" name="sequence">f</field><field type="uint8_t" name="log_levels">f</field>
 <field type="uint8_t[40]" name="arguments">f</field></message>
<message id="411" name="CURRENT_EVENT_SEQUENCE"><description>e</description>
 <field type="uint16_t" name="sequence">f</field><field type="uint8_t" name="flags">f</field></message>
<message id="397" name="COMPONENT_METADATA"><description>e</description>
 <field type="uint32_t" name="time_boot_ms">f</field><field type="uint32_t" name="file_crc">f</field>
 <field type="char[100]" name="uri">f</field></message>
</messages></mavlink>"""

PX4 = 1 << 24
SUMMARY, NO_OFFBOARD, NO_RC, BATTERY, MODE_SET = (PX4 | n for n in (100, 101, 102, 200, 201))
HOLD_BIT, OFFBOARD_BIT = 4, 14
METADATA = {
    "version": 2,
    "components": {
        "1": {
            "namespace": "px4",
            "enums": {
                "navigation_mode_group_t": {
                    "type": "uint32_t",
                    "is_bitfield": True,
                    "entries": {
                        "1": {"description": "Manual"},
                        "16": {"description": "Hold"},
                        "16384": {"description": "Offboard"},
                    },
                },
                "health_component_t": {"type": "uint32_t", "is_bitfield": True, "entries": {}},
            },
            "navigation_mode_groups": {
                "groups": {
                    str(HOLD_BIT): [px4_custom_mode("AUTO.LOITER")],
                    str(OFFBOARD_BIT): [px4_custom_mode("OFFBOARD")],
                }
            },
            "event_groups": {
                "arming_check": {
                    "events": {
                        "100": {
                            "name": "commander_arming_check_summary",
                            "message": "Arming check summary event",
                            "arguments": [
                                {"type": "uint8_t"},
                                {"type": "px4::health_component_t"},
                                {"type": "px4::health_component_t"},
                                {"type": "px4::navigation_mode_group_t"},
                                {"type": "px4::navigation_mode_group_t"},
                            ],
                        },
                        "101": {
                            "name": "check_modes_offboard_signal",
                            "message": "No offboard signal",
                            "arguments": [{"type": "navigation_mode_group_t"}, {"type": "uint8_t"}],
                        },
                        "102": {
                            "name": "check_modes_manual_control",
                            "message": "No manual control input",
                            "arguments": [{"type": "navigation_mode_group_t"}, {"type": "uint8_t"}],
                        },
                    }
                },
                "default": {
                    "events": {
                        "200": {
                            "name": "battery_low",
                            "message": "Battery at {1:.1}, land within {2:.0m}",
                            "arguments": [{"type": "float"}, {"type": "float"}],
                        },
                        "201": {
                            "name": "mode_set",
                            "message": "<param>COM_MODE</param> allows {1} \\> none",
                            "arguments": [{"type": "navigation_mode_group_t"}],
                        },
                    }
                },
            },
        }
    },
}
ERROR, WARNING = 0x33, 0x44  # log_levels: the external level in the low nibble (3 error, 4 warning)


def _summary(can_arm_bits: int) -> bytes:
    return struct.pack("<BIIII", 0, 0, 0, can_arm_bits, can_arm_bits)


def test_the_crc_extras_are_the_ones_mavgen_computes():
    with tempfile.TemporaryDirectory() as folder:
        xml = Path(folder) / "events.xml"
        xml.write_text(_XML)
        parsed = mavparse.MAVXML(str(xml), mavparse.PROTOCOL_2_0)
    expected = {m.id: m.crc_extra for m in parsed.message}
    assert {k: d.crc_extra for k, d in DEFINITIONS.items()} == expected
    assert set(expected) == {EVENT, CURRENT_EVENT_SEQUENCE, COMPONENT_METADATA}


def test_an_event_packet_decodes_and_a_corrupt_or_cut_one_is_dropped():
    arguments = struct.pack("<ff", 12.5, 300.0)
    values = {"id": BATTERY, "event_time_boot_ms": 5000, "sequence": 7, "log_levels": WARNING, "arguments": arguments}
    packet = encode_packet(EVENT, values, system=3, component=1, seq=42)
    assert packet[1] < DEFINITIONS[EVENT].layout.size  # MAVLink 2 cut the trailing zero bytes
    msg = decode_packet(packet)
    assert msg is not None and msg.get_type() == "EVENT"
    assert (msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq()) == (3, 1, 42)
    assert (msg.id, msg.sequence, msg.log_levels) == (BATTERY, 7, WARNING)
    assert msg.arguments == arguments.ljust(40, b"\x00")
    corrupt = packet[:12] + bytes([packet[12] ^ 0x01]) + packet[13:]
    assert decode_packet(corrupt) is None
    assert decode_packet(packet[:-3]) is None
    heartbeat_id = packet[:7] + b"\x00\x00\x00" + packet[10:]
    assert decode_packet(heartbeat_id) is None  # not one of ours (pymavlink decodes those)


def test_event_texts_fill_in_their_arguments_from_the_metadata():
    catalog = EventCatalog(METADATA)
    assert len(catalog) == 5
    battery = catalog.describe(BATTERY, struct.pack("<ff", 12.46, 300.4), WARNING)
    assert battery is not None
    assert battery.text == "Battery at 12.5, land within 300 m" and battery.level == 4 and battery.group == "default"
    modes = catalog.describe(MODE_SET, struct.pack("<I", 1 | 16384), 0x66)
    assert modes is not None and modes.text == "COM_MODE allows Manual, Offboard > none"  # tags and escapes gone
    assert catalog.describe(PX4 | 999, b"", ERROR) is None
    assert catalog.mode_groups[px4_custom_mode("OFFBOARD")] == OFFBOARD_BIT


def test_the_arming_report_says_which_modes_are_blocked_and_why():
    catalog = EventCatalog(METADATA)
    report = ArmingReport()
    assert report.can_arm(HOLD_BIT) is None  # nothing reported yet
    for event_id, arguments, level in [
        (SUMMARY, _summary(1 << HOLD_BIT), 0x88),
        (NO_OFFBOARD, struct.pack("<IB", 1 << OFFBOARD_BIT, 0), ERROR),
        (NO_RC, struct.pack("<IB", 0xFFFFFFFF, 0), WARNING),
        (BATTERY, struct.pack("<ff", 50.0, 1.0), WARNING),  # not part of the report
    ]:
        event = catalog.describe(event_id, arguments, level)
        assert event is not None
        report.take(event)
    assert report.can_arm(HOLD_BIT) is True and report.can_arm(OFFBOARD_BIT) is False
    assert report.blocking(OFFBOARD_BIT) == ["No offboard signal"]
    assert report.blocking(HOLD_BIT) == []  # the manual-control check only warns
    assert report.blocking() == ["No offboard signal"]
    summary = catalog.describe(SUMMARY, _summary(1 << HOLD_BIT | 1 << OFFBOARD_BIT), 0x88)
    assert summary is not None
    report.take(summary)  # a new report, with no failing checks
    assert report.blocking() == [] and report.can_arm(OFFBOARD_BIT) is True


def test_events_from_a_vehicle_reach_its_client_over_the_link():
    async def scenario():
        with sim_vehicles(start=StartPose(2.0, 1.5, 0.0, 0.0)) as (vehicles, base):
            async with adapter_for(base) as fleet:
                await asyncio.sleep(0.3)
                client = fleet.client("payload")
                link = vehicles.vehicles["payload"].link

                def send(event_id: int, arguments: bytes, level: int, *, to: int = 0) -> None:
                    values = {"id": event_id, "log_levels": level, "arguments": arguments, "destination_system": to}
                    # in its place in the vehicle's own packet count, whatever the vehicle sends meanwhile
                    link.send_with_seq(lambda seq: encode_packet(EVENT, values, system=6, component=1, seq=seq))

                send(BATTERY, struct.pack("<ff", 20.0, 5.0), WARNING)  # before the metadata: counted, not decoded
                await asyncio.sleep(0.2)
                undecoded = fleet.link_stats()["payload"]["ignored"].get("event_undecoded", 0)
                client.events = EventCatalog(METADATA)
                send(SUMMARY, _summary(1 << HOLD_BIT), 0x88)
                send(NO_OFFBOARD, struct.pack("<IB", 1 << OFFBOARD_BIT, 0), ERROR)
                send(BATTERY, struct.pack("<ff", 20.0, 5.0), WARNING)
                send(BATTERY, struct.pack("<ff", 9.0, 1.0), WARNING, to=77)  # meant for another ground station
                await asyncio.sleep(0.3)
                return client, undecoded, fleet.link_stats()["payload"]

    client, undecoded, stats = asyncio.run(scenario())
    assert undecoded == 1
    assert client.armable_in("AUTO.LOITER") is True and client.armable_in("OFFBOARD") is False
    assert client.arming_blockers("OFFBOARD") == ["No offboard signal"]
    assert client.arming_blockers("AUTO.LOITER") == []
    assert client.said_since(0.0)[-1] == "Battery at 20.0, land within 5 m"
    assert stats["ignored"]["event_not_mine"] == 1
    assert stats["unknown"] == 0 and stats["lost"] == 0  # decoded, and each packet in its place in the count
