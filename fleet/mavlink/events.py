"""PX4's events channel: EVENT messages decoded with the vehicle's own metadata, and its arming-check report.

PX4 says why it refuses to arm on the events channel (MAVLink EVENT, id 410), not in STATUSTEXT, which only
carries "Arming denied: Resolve system health failures first". An event is an id and up to 40 bytes of
arguments; its text, argument types and enums are in the vehicle's events metadata (``all_events.json.xz``,
named by the vehicle's COMPONENT_METADATA and read over MAVLink FTP, as QGroundControl does).

pymavlink's dialects (2.4.50) do not define EVENT, CURRENT_EVENT_SEQUENCE or COMPONENT_METADATA, so
:func:`decode_packet` decodes them here, checking each packet's CRC with the message's ``crc_extra`` computed
from its field list the way mavgen does.

The arming-check report (libevents' "health and arming checks" protocol) is a summary event followed by one
event per failing check, each naming the flight-mode groups the check blocks; PX4 sends it when a check changes
and again after refusing to arm. :class:`ArmingReport` keeps the latest one.
"""

from __future__ import annotations

import json
import lzma
import re
import struct
from dataclasses import dataclass, field
from typing import Any

from pymavlink.generator.mavcrc import x25crc

EVENT = 410
CURRENT_EVENT_SEQUENCE = 411
COMPONENT_METADATA = 397
METADATA_TYPE_EVENTS = 4
"""COMP_METADATA_TYPE_EVENTS: the general metadata's entry that names the events file."""

_WIRE_SIZE = {"uint64_t": 8, "int64_t": 8, "double": 8, "uint32_t": 4, "int32_t": 4, "float": 4}
_WIRE_SIZE |= {"uint16_t": 2, "int16_t": 2, "uint8_t": 1, "int8_t": 1, "char": 1}
_STRUCT = {"uint64_t": "Q", "int64_t": "q", "double": "d", "uint32_t": "I", "int32_t": "i", "float": "f"}
_STRUCT |= {"uint16_t": "H", "int16_t": "h", "uint8_t": "B", "int8_t": "b", "char": "s"}


@dataclass(frozen=True)
class _Definition:
    name: str
    fields: tuple[tuple[str, str, int], ...]
    """``(type, name, array length or 0)`` in the XML's order (no extension fields)."""

    @property
    def wire(self) -> tuple[tuple[str, str, int], ...]:
        """Fields in wire order: by element size, largest first, the XML order kept within a size."""
        return tuple(sorted(self.fields, key=lambda f: -_WIRE_SIZE[f[0]]))

    @property
    def crc_extra(self) -> int:
        crc = x25crc()
        crc.accumulate_str(self.name + " ")
        for kind, name, length in self.wire:
            crc.accumulate_str(kind + " ")
            crc.accumulate_str(name + " ")
            if length:
                crc.accumulate([length])
        return (crc.crc & 0xFF) ^ (crc.crc >> 8)

    @property
    def layout(self) -> struct.Struct:
        codes = "".join(f"{length}s" if length else _STRUCT[kind] for kind, _, length in self.wire)
        return struct.Struct("<" + codes)


DEFINITIONS = {
    EVENT: _Definition(
        "EVENT",
        (
            ("uint8_t", "destination_component", 0),
            ("uint8_t", "destination_system", 0),
            ("uint32_t", "id", 0),
            ("uint32_t", "event_time_boot_ms", 0),
            ("uint16_t", "sequence", 0),
            ("uint8_t", "log_levels", 0),
            ("uint8_t", "arguments", 40),
        ),
    ),
    CURRENT_EVENT_SEQUENCE: _Definition(
        "CURRENT_EVENT_SEQUENCE", (("uint16_t", "sequence", 0), ("uint8_t", "flags", 0))
    ),
    COMPONENT_METADATA: _Definition(
        "COMPONENT_METADATA", (("uint32_t", "time_boot_ms", 0), ("uint32_t", "file_crc", 0), ("char", "uri", 100))
    ),
}


@dataclass(frozen=True)
class ExtraMessage:
    """A decoded message of :data:`DEFINITIONS`, with the accessors the link and the client use on pymavlink's."""

    type: str
    system: int
    component: int
    seq: int
    fields: dict[str, Any]

    def get_type(self) -> str:
        return self.type

    def get_srcSystem(self) -> int:  # noqa: N802 (pymavlink's name)
        return self.system

    def get_srcComponent(self) -> int:  # noqa: N802
        return self.component

    def get_seq(self) -> int:
        return self.seq

    def __getattr__(self, name: str) -> Any:
        try:
            return self.fields[name]
        except KeyError:
            raise AttributeError(name) from None


def decode_packet(packet: bytes) -> ExtraMessage | None:
    """Decode a MAVLink 2 packet of one of :data:`DEFINITIONS`; None when it is another id, is cut short or
    fails its CRC."""
    if len(packet) < 12 or packet[0] != 0xFD:
        return None
    length = packet[1]
    message_id = int.from_bytes(packet[7:10], "little")
    definition = DEFINITIONS.get(message_id)
    if definition is None or len(packet) < 12 + length:
        return None
    crc = x25crc(packet[1 : 10 + length])
    crc.accumulate([definition.crc_extra])
    if crc.crc != int.from_bytes(packet[10 + length : 12 + length], "little"):
        return None
    layout = definition.layout
    payload = packet[10 : 10 + length][: layout.size].ljust(layout.size, b"\x00")  # MAVLink 2 cuts trailing zeros
    values = dict(zip((name for _, name, _ in definition.wire), layout.unpack(payload), strict=True))
    return ExtraMessage(definition.name, packet[5], packet[6], packet[4], values)


def encode_packet(message_id: int, values: dict[str, Any], *, system: int, component: int, seq: int) -> bytes:
    """A MAVLink 2 packet of one of :data:`DEFINITIONS` (what a vehicle sends; the tests stand in for one)."""
    definition = DEFINITIONS[message_id]
    payload = definition.layout.pack(*(values.get(name, b"" if n else 0) for _, name, n in definition.wire))
    payload = payload.rstrip(b"\x00") or b"\x00"
    header = bytes([len(payload), 0, 0, seq & 0xFF, system, component]) + message_id.to_bytes(3, "little")
    crc = x25crc(header + payload)
    crc.accumulate([definition.crc_extra])
    return b"\xfd" + header + payload + crc.crc.to_bytes(2, "little")


# ==========================================================================================================
# the metadata: what an event id means
# ==========================================================================================================
@dataclass(frozen=True)
class Event:
    """One decoded event: its name and group in the metadata, its text with the arguments filled in, the log
    level (0 emergency ... 7 debug, MAV_SEVERITY's scale) and the raw argument values."""

    name: str
    group: str
    text: str
    level: int
    values: tuple[Any, ...]


_PLACEHOLDER = re.compile(r"\{(\d+)(?::\.(\d+))?(m/s|m_v|m)?\}")
_TAG = re.compile(r"</?[a-z]+(?: [^>]*)?>")


class EventCatalog:
    """The events metadata of one vehicle (``all_events.json``, version 2): id to name, text and arguments."""

    def __init__(self, metadata: dict[str, Any]) -> None:
        self._events: dict[int, tuple[str, dict[str, Any], dict[str, Any]]] = {}
        for component_id, component in metadata.get("components", {}).items():
            namespace = component.get("namespace", "")
            enums = {f"{namespace}::{k}": v for k, v in component.get("enums", {}).items()}
            enums |= component.get("enums", {})
            for group, content in component.get("event_groups", {}).items():
                for sub_id, event in content.get("events", {}).items():
                    key = int(component_id) << 24 | int(sub_id)
                    self._events[key] = (group, event, enums)
        groups = metadata.get("components", {}).get("1", {}).get("navigation_mode_groups", {}).get("groups", {})
        self.mode_groups = {int(mode): int(bit) for bit, modes in groups.items() for mode in modes}
        """HEARTBEAT ``custom_mode`` to its bit in ``navigation_mode_group_t`` (the arming report's mode groups)."""

    @classmethod
    def from_file_bytes(cls, data: bytes) -> EventCatalog:
        """From the file as the vehicle serves it (xz-compressed JSON, or plain JSON); ``ValueError`` if neither."""
        try:
            text = lzma.decompress(data) if data[:6] == b"\xfd7zXZ\x00" else data
            return cls(json.loads(text))
        except (lzma.LZMAError, json.JSONDecodeError, UnicodeDecodeError, AttributeError, TypeError) as exc:
            raise ValueError(f"not an events metadata file: {exc}") from exc

    def __len__(self) -> int:
        return len(self._events)

    def describe(self, event_id: int, arguments: bytes, log_levels: int) -> Event | None:
        """The event with id ``event_id``; None when the metadata does not know it."""
        entry = self._events.get(event_id)
        if entry is None:
            return None
        group, event, enums = entry
        values: list[Any] = []
        offset = 0
        for argument in event.get("arguments", []):
            kind = argument["type"]
            base = enums[kind]["type"] if kind in enums else kind
            code = "<" + _STRUCT.get(base, "B")
            values.append(struct.unpack_from(code, arguments.ljust(40, b"\x00"), offset)[0])
            offset += struct.calcsize(code)
        text = _PLACEHOLDER.sub(lambda m: self._argument(m, event, enums, values), event.get("message", ""))
        text = _TAG.sub("", text).replace("\\>", ">").replace("\\<", "<")
        return Event(event.get("name", ""), group, text, log_levels & 0x0F, tuple(values))

    @staticmethod
    def _argument(match: re.Match[str], event: dict[str, Any], enums: dict[str, Any], values: list[Any]) -> str:
        index = int(match.group(1)) - 1
        if not 0 <= index < len(values):
            return match.group(0)
        value, kind = values[index], event["arguments"][index]["type"]
        if kind in enums:
            return _enum_text(enums[kind], int(value))
        if isinstance(value, float) and match.group(2) is not None:
            text = f"{value:.{int(match.group(2))}f}"
        else:
            text = str(value)
        unit = {"m_v": " m", "m": " m", "m/s": " m/s"}.get(match.group(3) or "", "")
        return text + unit


def _enum_text(enum: dict[str, Any], value: int) -> str:
    entries = enum.get("entries", {})
    if not enum.get("is_bitfield"):
        return str(entries.get(str(value), {}).get("description", value))
    names = [entry.get("description", key) for key, entry in entries.items() if value & int(key)]
    return ", ".join(names) or "none"


# ==========================================================================================================
# the arming-check report
# ==========================================================================================================
ERROR = 3
"""Log levels at or below this (emergency, alert, critical, error) block; warnings (4) do not."""


@dataclass
class ArmingReport:
    """The latest arming-check report: which mode groups the vehicle can arm in, and its failing checks.

    PX4 sends the summary first, then one event per failing check."""

    can_arm_groups: int | None = None
    """``navigation_mode_group_t`` bits the vehicle can arm in, from the last summary; None before one."""
    checks: list[Event] = field(default_factory=list)

    def take(self, event: Event) -> None:
        """Take one event of the report (a summary starts a new one); other events are not its business."""
        if event.group != "arming_check":
            return
        if event.name.endswith("arming_check_summary"):
            self.can_arm_groups = int(event.values[3]) if len(event.values) > 3 else None
            self.checks = []
        else:
            self.checks.append(event)

    def can_arm(self, group_bit: int) -> bool | None:
        """Whether the last summary allows arming in mode group ``group_bit``; None before any summary."""
        return None if self.can_arm_groups is None else bool(self.can_arm_groups & (1 << group_bit))

    def blocking(self, group_bit: int | None = None) -> list[str]:
        """Texts of the failing checks at error level (those blocking mode group ``group_bit``, when given)."""
        out = []
        for check in self.checks:
            modes = int(check.values[0]) if check.values else 0xFFFFFFFF
            if check.level <= ERROR and (group_bit is None or modes & (1 << group_bit)):
                out.append(check.text)
        return out
