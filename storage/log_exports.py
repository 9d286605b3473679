"""Streaming exports for analysts: CSV and JSON Lines per table and per mission, MCAP per mission.

Every exporter returns an iterator of ``bytes`` chunks (about :data:`CHUNK_BYTES` each) to hand to a
streaming HTTP response or to :func:`write_chunks`. Rows are read :data:`BATCH_ROWS` at a time with
``yield_per`` (a server-side cursor on PostgreSQL, SQLite's lazy stepping otherwise), so memory stays flat
however long the mission. An exporter takes a *session factory* and opens its own session when iteration
starts and closes it when iteration ends, so the stream does not depend on a web framework keeping a
request's session open; on PostgreSQL that session reads one REPEATABLE READ snapshot, so a mission export
is consistent across its tables while the mission is still running. Arguments are checked when the
exporter is called (``ValueError`` naming the parameter; :class:`~storage.metrics.MissionNotFound`), not
when the stream is first read, so a caller can answer 4xx before sending anything.

Layouts
-------
- **Table, CSV** (:func:`export_table`): RFC 4180 (``\\r\\n`` rows), a header of the table's column names in
  schema order, then one row per record. Empty cell: NULL. Booleans ``true``/``false``; times ISO 8601 UTC
  (``2026-05-01T10:00:00+00:00``); JSON columns as compact JSON text.
- **Table, JSON Lines**: one JSON object per record, keys = column names, same value conventions (JSON
  columns nested, NULL as ``null``).
- **Mission, CSV** (:func:`export_mission` ``fmt="csv"``): a ZIP archive (streamed, data descriptors, ZIP64)
  of one CSV per table, ``<table>.csv`` in :data:`TABLES` order, each laid out as a table CSV; a table with
  no rows is a header only. The mission's map and plan rows are included (``maps.csv``, ``plans.csv``).
  A single table of one mission is ``export_table(..., filters=ExportFilter(mission_id=...))``.
- **Mission, JSON Lines**: every row of the mission across :data:`TABLES`, table after table, each line
  ``{"table": "<table>", "row": {...}}``.
- **Mission, MCAP** (zstd chunks, indexed, JSON messages with ``jsonschema`` schemas; see
  :mod:`storage.mcap_schemas`): log and publish times are the mission's wall start (``started_at``, else
  ``created_at``) plus ``t_s``, in ns since the Unix epoch. Topics:

  ============================  ========================  ====================================================
  topic                         schema                    one message per
  ============================  ========================  ====================================================
  ``/harp/telemetry/<module>``  ``harp.ModuleTelemetry``  telemetry row (the fleet's frame: ``position_m``...)
  ``/harp/pose/<module>``       ``foxglove.PoseInFrame``  telemetry row, frame ``map``, yaw about +z
  ``/harp/location/<module>``   ``foxglove.LocationFix``  telemetry row with a latitude and longitude
  ``/harp/events``              ``harp.Event``            event
  ``/harp/segments``            ``harp.SegmentExecution`` segment execution, at its start
  ``/harp/interventions``       ``harp.Intervention``     intervention, at its start (end inside)
  ``/harp/docking``             ``harp.DockingAttempt``   docking attempt
  ``/harp/alerts``              ``harp.Alert``            alert, at its raising (consequences inside)
  ``/harp/plan/route``          ``foxglove.PosesInFrame`` the planned route's points, once at the start
  ============================  ========================  ====================================================

  Messages are written in log-time order (ties: route, telemetry, events, segments, interventions, docking,
  alerts).
  A metadata record ``harp.mission`` holds the mission's ids, fleet, state, times, time origin and the map's
  geo origin.

Secrets: no table holds credentials today. As a guard for fleet backends whose options may one day carry
them, JSON values of maps, plans and missions whose key names a secret (password, token, secret, api key,
credential, private key) are replaced by ``"[redacted]"`` in every export.
"""

from __future__ import annotations

import csv
import heapq
import io
import json
import math
import os
import re
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from mcap.writer import CompressionType, Writer
from sqlalchemy import (
    JSON,
    Boolean,
    Column,
    ColumnElement,
    Connection,
    DateTime,
    Row,
    Select,
    String,
    Table,
    TypeDecorator,
    select,
)
from sqlalchemy.orm import Session, sessionmaker

from storage.mcap_schemas import SCHEMAS
from storage.metrics import MissionNotFound
from storage.models import Base, MissionRecord

BATCH_ROWS = 2000
"""Rows fetched per round trip."""
CHUNK_BYTES = 256 * 1024
"""Approximate size of each yielded chunk (bytes)."""
MCAP_CHUNK_BYTES = 1024 * 1024
"""Uncompressed size of an MCAP chunk (bytes): the writer holds one chunk in memory."""

TableFormat = Literal["csv", "jsonl"]
MissionFormat = Literal["csv", "jsonl", "mcap"]
TimeField = Literal["created_at", "started_at"]

TABLES: tuple[str, ...] = (
    "maps",
    "plans",
    "plan_routes",
    "missions",
    "segment_executions",
    "docking_attempts",
    "interventions",
    "alerts",
    "events",
    "telemetry",
    "mission_metrics",
)
"""Exportable tables, in export order."""

ORDER_BY: dict[str, tuple[str, ...]] = {
    "maps": ("id",),
    "plans": ("id",),
    "plan_routes": ("plan_id", "index"),
    "missions": ("id",),
    "segment_executions": ("mission_id", "index", "attempt", "id"),
    "docking_attempts": ("mission_id", "t_s", "id"),
    "interventions": ("mission_id", "started_t_s", "id"),
    "alerts": ("mission_id", "raised_t_s", "id"),
    "events": ("mission_id", "t_s", "id"),
    "telemetry": ("mission_id", "t_s", "id"),
    "mission_metrics": ("mission_id",),
}
"""Row order of each table's export."""

MEDIA_TYPES: dict[str, str] = {
    "csv": "text/csv",
    "jsonl": "application/x-ndjson",
    "zip": "application/zip",
    "mcap": "application/octet-stream",
}

REDACTED = "[redacted]"
SECRET_KEY = re.compile(r"pass(word|wd)?|secret|token|api[_-]?key|credential|private[_-]?key", re.IGNORECASE)
REDACTED_TABLES = frozenset({"maps", "plans", "missions"})
PLAN_TABLES = ("maps", "plans", "plan_routes")
"""Tables that missions hang from: filtered by their own ``created_at``, not by mission state."""
MAP_FRAME = "map"
MISSIONS = Base.metadata.tables["missions"]
PLANS = Base.metadata.tables["plans"]


@dataclass(frozen=True)
class ExportFilter:
    """Which rows a table export keeps; every field is optional and the fields combine with AND.

    - ``since`` (inclusive) / ``until`` (exclusive), wall-clock times (naive ones are taken as UTC): on
      maps and plans their ``created_at``; on missions and their rows the mission's ``time_field``
      (``created_at`` or ``started_at``; a mission that has not started has no ``started_at``).
    - ``map_id``: the map; its plans; missions of its plans and their rows.
    - ``state``: missions in that state and their rows (not applicable to maps and plans).
    - ``mission_id``: one mission and its rows; on maps and plans, that mission's map or plan.
    """

    since: datetime | None = None
    until: datetime | None = None
    time_field: TimeField = "created_at"
    map_id: int | None = None
    state: str | None = None
    mission_id: int | None = None

    def __post_init__(self) -> None:
        if self.time_field not in ("created_at", "started_at"):
            raise ValueError(f"time_field must be 'created_at' or 'started_at', got {self.time_field!r}")
        if self.since is not None and self.until is not None and _utc(self.until) <= _utc(self.since):
            raise ValueError("until must be later than since")

    def has_mission_filters(self) -> bool:
        return self.state is not None or self.map_id is not None or self._has_time()

    def _has_time(self) -> bool:
        return self.since is not None or self.until is not None


def export_table(
    factory: sessionmaker[Session], table: str, fmt: TableFormat = "csv", filters: ExportFilter | None = None
) -> Iterator[bytes]:
    """One table as CSV or JSON Lines, filtered (see :class:`ExportFilter`), as a stream of byte chunks."""
    filters = filters or ExportFilter()
    selected = _table(table)
    _check_format(fmt, ("csv", "jsonl"))
    _check_applicable(selected, filters)
    return _table_chunks(factory, selected, fmt, filters)


def export_mission(factory: sessionmaker[Session], mission_id: int, fmt: MissionFormat) -> Iterator[bytes]:
    """All of one mission as a CSV ZIP, JSON Lines or MCAP stream of byte chunks (layouts: module docstring).

    Raises :class:`~storage.metrics.MissionNotFound` at once when the mission does not exist.
    """
    _check_format(fmt, ("csv", "jsonl", "mcap"))
    with factory() as session:
        if session.get(MissionRecord, mission_id) is None:
            raise MissionNotFound(f"mission {mission_id} not found")
    if fmt == "csv":
        return _mission_zip_chunks(factory, mission_id)
    if fmt == "jsonl":
        return _mission_jsonl_chunks(factory, mission_id)
    return _mission_mcap_chunks(factory, mission_id)


def mission_export_filename(mission_id: int, fmt: MissionFormat) -> str:
    """``harp-mission-<id>.zip`` (CSV), ``.jsonl`` or ``.mcap``."""
    return f"harp-mission-{mission_id}.{'zip' if fmt == 'csv' else fmt}"


def mission_export_media_type(fmt: MissionFormat) -> str:
    return MEDIA_TYPES["zip" if fmt == "csv" else fmt]


def table_export_filename(table: str, fmt: TableFormat) -> str:
    return f"harp-{table}.{fmt}"


def write_chunks(chunks: Iterable[bytes], path: str | os.PathLike[str]) -> int:
    """Write an export stream to ``path`` atomically (a temporary file renamed at the end); returns its bytes."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    size = 0
    fd, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    try:
        with os.fdopen(fd, "wb") as out:
            for chunk in chunks:
                out.write(chunk)
                size += len(chunk)
        os.replace(temporary, target)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return size


# --- validation ---------------------------------------------------------------------------------------------


def _table(name: str) -> Table:
    if name not in TABLES:
        raise ValueError(f"table must be one of {', '.join(TABLES)}; got {name!r}")
    return Base.metadata.tables[name]


def _check_format(fmt: str, allowed: Sequence[str]) -> None:
    if fmt not in allowed:
        raise ValueError(f"fmt must be one of {', '.join(allowed)}; got {fmt!r}")


def _check_applicable(table: Table, filters: ExportFilter) -> None:
    if table.name in PLAN_TABLES:
        if filters.state is not None:
            raise ValueError(f"state filters missions and their rows, not {table.name}")
        if filters.time_field != "created_at":
            raise ValueError(f"time_field 'started_at' applies to missions and their rows, not {table.name}")


# --- reading ------------------------------------------------------------------------------------------------


@contextmanager
def _reading(factory: sessionmaker[Session]) -> Iterator[Connection]:
    """A connection in one read transaction (a REPEATABLE READ snapshot on PostgreSQL), rolled back after."""
    with factory() as session:
        options = {"isolation_level": "REPEATABLE READ"} if session.get_bind().dialect.name == "postgresql" else {}
        connection = session.connection(execution_options=options)
        try:
            yield connection
        finally:
            session.rollback()


@contextmanager
def _rows(connection: Connection, stmt: Select[Any]) -> Iterator[Iterator[Row[Any]]]:
    """The statement's rows, fetched ``BATCH_ROWS`` at a time; the cursor is closed on leaving the block."""
    result = connection.execute(stmt, execution_options={"yield_per": BATCH_ROWS})
    try:
        yield iter(result)
    finally:
        result.close()


def _utc(value: datetime) -> datetime:
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def _time_conditions(column: Column[Any], filters: ExportFilter) -> list[ColumnElement[bool]]:
    conditions = []
    if filters.since is not None:
        conditions.append(column >= _utc(filters.since))
    if filters.until is not None:
        conditions.append(column < _utc(filters.until))
    return conditions


def _mission_conditions(filters: ExportFilter) -> list[ColumnElement[bool]]:
    conditions = _time_conditions(MISSIONS.c[filters.time_field], filters)
    if filters.state is not None:
        conditions.append(MISSIONS.c.state == filters.state)
    if filters.map_id is not None:
        conditions.append(MISSIONS.c.map_id == filters.map_id)
    if filters.mission_id is not None:
        conditions.append(MISSIONS.c.id == filters.mission_id)
    return conditions


def _map_conditions(table: Table, filters: ExportFilter) -> list[ColumnElement[bool]]:
    conditions = _time_conditions(table.c.created_at, filters)
    if filters.map_id is not None:
        conditions.append(table.c.id == filters.map_id)
    if filters.mission_id is not None:
        of_mission = MISSIONS.c.id == filters.mission_id  # the map it flew over, and the map a survey made
        flown = select(MISSIONS.c.map_id).where(of_mission)
        conditions.append(table.c.id.in_(flown.union(select(MISSIONS.c.result_map_id).where(of_mission))))
    return conditions


def _plan_conditions(table: Table, filters: ExportFilter) -> list[ColumnElement[bool]]:
    conditions = _time_conditions(table.c.created_at, filters)
    if filters.map_id is not None:
        conditions.append(table.c.map_id == filters.map_id)
    if filters.mission_id is not None:
        conditions.append(table.c.id.in_(select(MISSIONS.c.plan_id).where(MISSIONS.c.id == filters.mission_id)))
    return conditions


def _plan_route_conditions(table: Table, filters: ExportFilter) -> list[ColumnElement[bool]]:
    """A plan's routes follow their plan: the same map and mission filters, their own ``created_at``."""
    conditions = _time_conditions(table.c.created_at, filters)
    plan_filters = replace(filters, since=None, until=None)
    if filters.map_id is not None or filters.mission_id is not None:
        conditions.append(table.c.plan_id.in_(select(PLANS.c.id).where(*_plan_conditions(PLANS, plan_filters))))
    return conditions


def _child_conditions(table: Table, filters: ExportFilter) -> list[ColumnElement[bool]]:
    conditions: list[ColumnElement[bool]] = []
    if filters.mission_id is not None:
        conditions.append(table.c.mission_id == filters.mission_id)
    if filters.has_mission_filters():
        conditions.append(table.c.mission_id.in_(select(MISSIONS.c.id).where(*_mission_conditions(filters))))
    return conditions


def _table_select(table: Table, filters: ExportFilter) -> Select[Any]:
    if table.name == "maps":
        conditions = _map_conditions(table, filters)
    elif table.name == "plans":
        conditions = _plan_conditions(table, filters)
    elif table.name == "plan_routes":
        conditions = _plan_route_conditions(table, filters)
    elif table.name == "missions":
        conditions = _mission_conditions(filters)
    else:
        conditions = _child_conditions(table, filters)
    return select(table).where(*conditions).order_by(*(table.c[name] for name in ORDER_BY[table.name]))


# --- value conventions --------------------------------------------------------------------------------------

Converter = Callable[[Any], Any] | None


def _iso(value: datetime) -> str:
    """ISO 8601 in UTC; SQLite hands back naive datetimes, which are UTC by the models' convention."""
    return _utc(value).isoformat()


def _bool_text(value: bool) -> str:
    return "true" if value else "false"


_JSON = json.JSONEncoder(separators=(",", ":"), ensure_ascii=False, check_circular=False)


def _json_text(value: Any) -> str:
    """Compact JSON (UTF-8 text, not ASCII-escaped)."""
    return _JSON.encode(value)


def redact_secrets(value: Any) -> Any:
    """A copy of a JSON value with the values of secret-looking keys replaced by ``"[redacted]"``."""
    if isinstance(value, dict):
        return {k: REDACTED if SECRET_KEY.search(str(k)) else redact_secrets(v) for k, v in value.items()}
    if isinstance(value, list):
        return [redact_secrets(v) for v in value]
    return value


def _redacted_json_text(value: Any) -> str:
    return _json_text(redact_secrets(value))


def _converters(table: Table, fmt: TableFormat) -> list[Converter]:
    return [_converter(table.name, column, fmt) for column in table.columns]


def _converter(table: str, column: Column[Any], fmt: TableFormat) -> Converter:
    kind = column.type.impl if isinstance(column.type, TypeDecorator) else column.type
    redact = table in REDACTED_TABLES
    if isinstance(kind, DateTime):
        return _iso
    if isinstance(kind, JSON):
        if fmt == "csv":
            return _redacted_json_text if redact else _json_text
        return redact_secrets if redact else None
    if isinstance(kind, Boolean) and fmt == "csv":
        return _bool_text
    if isinstance(kind, String) and fmt == "csv":
        return spreadsheet_safe
    return None


FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
"""What a spreadsheet reads as the start of a formula (CSV injection): a name like ``=HYPERLINK(...)``."""


def spreadsheet_safe(text: str) -> str:
    """Text for a CSV cell that a spreadsheet shows as text: a leading ``'`` before a formula's first
    character (OWASP's advice); numbers are other columns and are left alone."""
    return "'" + text if text.startswith(FORMULA_STARTS) else text


def _encode(row: Sequence[Any], converters: Sequence[Converter]) -> list[Any]:
    return [v if c is None or v is None else c(v) for v, c in zip(row, converters, strict=True)]


# --- CSV and JSON Lines -------------------------------------------------------------------------------------


def _take(buffer: io.StringIO) -> bytes:
    data = buffer.getvalue().encode()
    buffer.seek(0)
    buffer.truncate()
    return data


def _csv_chunks(table: Table, rows: Iterable[Sequence[Any]]) -> Iterator[bytes]:
    converters = _converters(table, "csv")
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(table.columns.keys())
    for row in rows:
        writer.writerow(_encode(row, converters))
        if buffer.tell() >= CHUNK_BYTES:
            yield _take(buffer)
    if buffer.tell():
        yield _take(buffer)


def _jsonl_chunks(table: Table, rows: Iterable[Sequence[Any]], *, wrap: bool = False) -> Iterator[bytes]:
    converters = _converters(table, "jsonl")
    names = table.columns.keys()
    buffer = io.StringIO()
    for row in rows:
        record: dict[str, Any] = dict(zip(names, _encode(row, converters), strict=True))
        buffer.write(_json_text({"table": table.name, "row": record} if wrap else record))
        buffer.write("\n")
        if buffer.tell() >= CHUNK_BYTES:
            yield _take(buffer)
    if buffer.tell():
        yield _take(buffer)


def _table_chunks(
    factory: sessionmaker[Session], table: Table, fmt: TableFormat, filters: ExportFilter
) -> Iterator[bytes]:
    with _reading(factory) as connection, _rows(connection, _table_select(table, filters)) as rows:
        yield from _csv_chunks(table, rows) if fmt == "csv" else _jsonl_chunks(table, rows)


def _mission_jsonl_chunks(factory: sessionmaker[Session], mission_id: int) -> Iterator[bytes]:
    filters = ExportFilter(mission_id=mission_id)
    with _reading(factory) as connection:
        for name in TABLES:
            table = Base.metadata.tables[name]
            with _rows(connection, _table_select(table, filters)) as rows:
                yield from _jsonl_chunks(table, rows, wrap=True)


class _Sink:
    """A write-only, non-seekable byte stream that keeps what was written until :meth:`drain`."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []
        self._position = 0
        self.pending = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        chunk = bytes(data)
        self._parts.append(chunk)
        self._position += len(chunk)
        self.pending += len(chunk)
        return len(chunk)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        """Nothing to flush: :meth:`drain` hands the bytes on."""

    def drain(self) -> bytes:
        data = b"".join(self._parts)
        self._parts.clear()
        self.pending = 0
        return data


def _mission_zip_chunks(factory: sessionmaker[Session], mission_id: int) -> Iterator[bytes]:
    filters = ExportFilter(mission_id=mission_id)
    sink = _Sink()
    now = datetime.now(UTC).timetuple()[:6]
    with _reading(factory) as connection, zipfile.ZipFile(sink, "w", zipfile.ZIP_DEFLATED) as archive:  # type: ignore[arg-type]
        for name in TABLES:
            table = Base.metadata.tables[name]
            info = zipfile.ZipInfo(f"{name}.csv", date_time=now)
            info.compress_type = zipfile.ZIP_DEFLATED
            with (
                archive.open(info, "w", force_zip64=True) as member,
                _rows(connection, _table_select(table, filters)) as rows,
            ):
                for chunk in _csv_chunks(table, rows):
                    member.write(chunk)
                    if sink.pending >= CHUNK_BYTES:
                        yield sink.drain()
    yield sink.drain()


# --- MCAP ---------------------------------------------------------------------------------------------------

_DROP = frozenset({"id", "mission_id"})
Message = tuple[int, str, str, bytes]
"""``(log_time_ns, topic, schema_name, json_bytes)``."""


class _McapOut:
    """Registers schemas and channels on first use and numbers each channel's messages."""

    def __init__(self, writer: Writer) -> None:
        self._writer = writer
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}

    def write(self, message: Message) -> None:
        log_time, topic, schema, data = message
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._register(topic, schema)
        self._sequence[channel] += 1
        self._writer.add_message(
            channel, log_time=log_time, data=data, publish_time=log_time, sequence=self._sequence[channel]
        )

    def _register(self, topic: str, schema: str) -> int:
        if schema not in self._schemas:
            body = json.dumps(SCHEMAS[schema]).encode()
            self._schemas[schema] = self._writer.register_schema(name=schema, encoding="jsonschema", data=body)
        channel = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=self._schemas[schema])
        self._channels[topic] = channel
        self._sequence[channel] = 0
        return channel


def _ns(value: datetime) -> int:
    """Nanoseconds since the Unix epoch of a wall time (naive = UTC), exact to the microsecond."""
    delta = _utc(value) - datetime(1970, 1, 1, tzinfo=UTC)
    return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1_000


def _stamp(log_time_ns: int) -> dict[str, int]:
    return {"sec": log_time_ns // 1_000_000_000, "nsec": log_time_ns % 1_000_000_000}


def _log_time(origin_ns: int, t_s: float) -> int:
    return origin_ns + round(t_s * 1e9)


def _dumps(value: Any) -> bytes:
    return _JSON.encode(value).encode()


def _ellipsoid_lift_m(connection: Connection, mission: Row[Any]) -> float:
    """What to add to a telemetry altitude (the map's heights, as the fleets report them) for one above the
    WGS 84 ellipsoid, as ``foxglove.LocationFix`` (after ROS's NavSatFix) means it: EGM96's N less the map's
    own offset (:func:`planner.geo.amsl_tie`); 0 where the map's tie is not known here."""
    from planner.geo import GeoOrigin, amsl_tie

    if mission.map_id is None:
        return 0.0
    maps = Base.metadata.tables["maps"]
    found = connection.execute(select(maps.c.geo_origin, maps.c.meta).where(maps.c.id == mission.map_id)).one_or_none()
    if found is None or not found.geo_origin:
        return 0.0
    tie = amsl_tie(GeoOrigin.from_dict(found.geo_origin), (found.meta or {}).get("source_vertical_datum"))
    if tie.geoid_height_m is None or tie.offset_m is None:
        return 0.0
    return tie.geoid_height_m - tie.offset_m


def _telemetry_messages(rows: Iterable[Row[Any]], origin_ns: int, lift_m: float = 0.0) -> Iterator[Message]:
    for r in rows:
        log_time = _log_time(origin_ns, r.t_s)
        stamp = _stamp(log_time)
        has_geo = r.lat_deg is not None and r.lon_deg is not None
        yield log_time, f"/harp/telemetry/{r.module}", "harp.ModuleTelemetry", _dumps(_telemetry_frame(r, has_geo))
        yield log_time, f"/harp/pose/{r.module}", "foxglove.PoseInFrame", _dumps(_pose(r, stamp))
        if has_geo:
            fix = _location(r, stamp, lift_m)
            yield log_time, f"/harp/location/{r.module}", "foxglove.LocationFix", _dumps(fix)


def _telemetry_frame(r: Row[Any], has_geo: bool) -> dict[str, Any]:
    """The telemetry row in the fleet's frame layout (:meth:`fleet.telemetry.ModuleTelemetry.to_dict`)."""
    return {
        "module": r.module,
        "t_s": r.t_s,
        "position_m": [r.x_m, r.y_m, r.z_m],
        "geo": [r.lat_deg, r.lon_deg, r.alt_m] if has_geo else None,
        "yaw_deg": r.yaw_deg,
        "velocity_mps": [r.vx_mps, r.vy_mps, r.vz_mps],
        "mode": r.mode,
        "locks": r.locks,
        "battery_soc": r.battery_fraction,
        "energy_used_wh": r.energy_used_wh,
        "link": "ok" if r.link_ok else "lost",
    }


def _pose(r: Row[Any], stamp: dict[str, int]) -> dict[str, Any]:
    """``foxglove.PoseInFrame`` in the map frame; yaw (degrees CCW from +x) as a rotation about +z."""
    half_yaw = math.radians(r.yaw_deg) / 2.0
    return {
        "timestamp": stamp,
        "frame_id": MAP_FRAME,
        "pose": {
            "position": {"x": r.x_m, "y": r.y_m, "z": r.z_m},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half_yaw), "w": math.cos(half_yaw)},
        },
    }


def _location(r: Row[Any], stamp: dict[str, int], lift_m: float) -> dict[str, Any]:
    """``foxglove.LocationFix`` of the module: altitude above the ellipsoid (``lift_m`` added to the map's;
    0 when unknown); covariance unknown."""
    return {
        "timestamp": stamp,
        "frame_id": r.module,
        "latitude": r.lat_deg,
        "longitude": r.lon_deg,
        "altitude": 0.0 if r.alt_m is None else r.alt_m + lift_m,
        "position_covariance": [0.0] * 9,
        "position_covariance_type": 0,
    }


def _row_messages(rows: Iterable[Row[Any]], origin_ns: int, *, time: str, topic: str, schema: str) -> Iterator[Message]:
    """One JSON message per row (its columns but ``id`` and ``mission_id``), at the row's ``time`` column."""
    for r in rows:
        record = {k: (_iso(v) if isinstance(v, datetime) else v) for k, v in r._mapping.items() if k not in _DROP}
        yield _log_time(origin_ns, getattr(r, time)), topic, schema, _dumps(record)


def _route_message(route: dict[str, Any] | None, origin_ns: int) -> list[Message]:
    if not isinstance(route, dict):
        return []
    points = [p for segment in route.get("segments", []) for p in segment.get("points", [])]
    if not points:
        return []
    identity = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    poses = [
        {"position": {"x": p[0], "y": p[1], "z": p[2] if len(p) > 2 else 0.0}, "orientation": identity} for p in points
    ]
    body = {"timestamp": _stamp(origin_ns), "frame_id": MAP_FRAME, "poses": poses}
    return [(origin_ns, "/harp/plan/route", "foxglove.PosesInFrame", _dumps(body))]


def _ordered(stack: ExitStack, connection: Connection, table: str, mission_id: int, *order: str) -> Iterator[Row[Any]]:
    """One mission's rows of ``table`` in export order, or by the ``order`` columns then id; closed by ``stack``."""
    t = Base.metadata.tables[table]
    stmt = _table_select(t, ExportFilter(mission_id=mission_id))
    if order:
        stmt = stmt.order_by(None).order_by(*(t.c[name] for name in (*order, "id")))
    return stack.enter_context(_rows(connection, stmt))


def _mission_messages(
    stack: ExitStack, connection: Connection, mission: Row[Any], plan: Row[Any] | None
) -> Iterator[Message]:
    """Every message of the mission in log-time order: a k-way merge of one ordered stream per table."""
    origin_ns = _ns(mission.started_at or mission.created_at)

    def rows_of(table: str, time: str, topic: str, schema: str) -> Iterator[Message]:
        rows = _ordered(stack, connection, table, mission.id, time)
        return _row_messages(rows, origin_ns, time=time, topic=topic, schema=schema)

    return heapq.merge(
        _route_message(_mission_route(connection, mission), origin_ns),
        _telemetry_messages(
            _ordered(stack, connection, "telemetry", mission.id), origin_ns, _ellipsoid_lift_m(connection, mission)
        ),
        rows_of("events", "t_s", "/harp/events", "harp.Event"),
        rows_of("segment_executions", "started_t_s", "/harp/segments", "harp.SegmentExecution"),
        rows_of("interventions", "started_t_s", "/harp/interventions", "harp.Intervention"),
        rows_of("docking_attempts", "t_s", "/harp/docking", "harp.DockingAttempt"),
        rows_of("alerts", "raised_t_s", "/harp/alerts", "harp.Alert"),
        key=lambda message: message[0],
    )


def _mission_metadata(mission: Row[Any], plan: Row[Any] | None, geo_origin: Any) -> dict[str, str]:
    def text(value: Any) -> str:
        if value is None:
            return ""
        return _iso(value) if isinstance(value, datetime) else str(value)

    origin = mission.started_at or mission.created_at
    return {
        "mission_id": text(mission.id),
        "plan_id": text(mission.plan_id),
        "kind": text(mission.kind),
        "map_id": text(mission.map_id),
        "result_map_id": text(mission.result_map_id),
        "route_index": text(mission.route_index),
        "fleet": text(mission.fleet),
        "fleet_options": _redacted_json_text(mission.fleet_options),
        "state": text(mission.state),
        "created_at": text(mission.created_at),
        "started_at": text(mission.started_at),
        "ended_at": text(mission.ended_at),
        "mission_time_s": text(mission.mission_time_s),
        "time_origin": text(origin),
        "time_origin_ns": text(_ns(origin)),
        "geo_origin": _json_text(geo_origin),
    }


def _mission_route(connection: Connection, mission: Row[Any]) -> dict[str, Any] | None:
    """The route the mission executes (its plan's route number ``route_index``), if stored."""
    routes = Base.metadata.tables["plan_routes"]
    query = select(routes.c.route).where(routes.c.plan_id == mission.plan_id, routes.c.index == mission.route_index)
    return connection.execute(query).scalar_one_or_none()


def _mission_header(connection: Connection, mission_id: int) -> tuple[Row[Any], Row[Any] | None, Any]:
    missions, plans, maps = MISSIONS, PLANS, Base.metadata.tables["maps"]
    mission = connection.execute(select(missions).where(missions.c.id == mission_id)).one_or_none()
    if mission is None:
        raise MissionNotFound(f"mission {mission_id} not found")
    plan = connection.execute(select(plans).where(plans.c.id == mission.plan_id)).one_or_none()
    geo_origin = None
    if mission.map_id is not None:
        geo_origin = connection.execute(
            select(maps.c.geo_origin).where(maps.c.id == mission.map_id)
        ).scalar_one_or_none()
    return mission, plan, geo_origin


def _mission_mcap_chunks(factory: sessionmaker[Session], mission_id: int) -> Iterator[bytes]:
    sink = _Sink()
    with _reading(factory) as connection, ExitStack() as cursors:
        mission, plan, geo_origin = _mission_header(connection, mission_id)
        writer = Writer(sink, chunk_size=MCAP_CHUNK_BYTES, compression=CompressionType.ZSTD)  # type: ignore[arg-type]
        writer.start(profile="", library="harp-mission-control")
        writer.add_metadata("harp.mission", _mission_metadata(mission, plan, geo_origin))
        out = _McapOut(writer)
        for message in _mission_messages(cursors, connection, mission, plan):
            out.write(message)
            if sink.pending >= CHUNK_BYTES:
                yield sink.drain()
        writer.finish()
    yield sink.drain()
