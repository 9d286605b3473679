"""Exports: CSV, JSON Lines and MCAP written from stored rows and read back (SQLite and PostgreSQL)."""

from __future__ import annotations

import csv
import io
import json
import math
import tracemalloc
import zipfile
from datetime import UTC, datetime, timedelta
from typing import Any

import pytest
from mcap.decoder import DecoderFactory
from mcap.reader import make_reader
from sqlalchemy import Float, case, cast, event, insert, literal, select

from planner.geo import geoid_height_m
from storage import log_exports
from storage.db import transaction
from storage.log_exports import TABLES, ExportFilter, export_mission, export_table, write_chunks
from storage.mcap_schemas import SCHEMAS
from storage.metrics import MissionNotFound, store_mission_metrics
from storage.models import (
    AlertRecord,
    Base,
    DockingAttemptRecord,
    EventRecord,
    Intervention,
    MapRecord,
    MissionRecord,
    SegmentExecution,
    TelemetrySample,
)

T0 = datetime(2026, 5, 1, 10, 0, tzinfo=UTC)
T0_NS = 1_777_629_600 * 1_000_000_000  # 2026-05-01T10:00:00Z
GEO_ORIGIN = {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0}
ROUTE = {
    "team_energy_wh": 12.0,
    "payload_energy_wh": 3.0,
    "segments": [
        {"mode": "ground", "points": [[0.0, 0.0, 1.0], [2.0, 0.0, 1.0]]},
        {"mode": "air", "points": [[2.0, 0.0, 3.0], [6.0, 4.0, 3.0]]},
    ],
}
MODULES = ("scout", "rover1", "payload")
TIMES = (0.0, 0.5, 1.0, 1.5, 2.0)


class JsonDecoderFactory(DecoderFactory):
    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def sample(mission_id: int, t_s: float, module: str, **fields: Any) -> TelemetrySample:
    geo = {} if module == "scout" else {"lat_deg": 47.0 + t_s * 1e-5, "lon_deg": 8.0, "alt_m": 401.0}
    values = dict(
        mission_id=mission_id,
        t_s=t_s,
        module=module,
        x_m=t_s,
        y_m=MODULES.index(module) * 1.0,
        z_m=0.5,
        yaw_deg=90.0,
        mode="flying",
        battery_fraction=0.9,
        energy_used_wh=t_s * 2,
        link_ok=module != "rover1",
        locks=[True, False] if module == "payload" else None,
        **geo,
    )
    values.update(fields)
    return TelemetrySample(**values)


def write_missions(session, add_mission) -> tuple[int, int]:
    """Mission A (completed, geo map, 15 telemetry rows...) and mission B (aborted, never started, a day later)."""
    a = add_mission(
        session,
        routes=[ROUTE],
        geo_origin=GEO_ORIGIN,
        mission_time_s=2.5,
        ended_at=T0 + timedelta(seconds=3),
        fleet_options={"speed": 20, "password": "hunter2", "link": {"api_key": "k-123", "port": 14550}},
    )
    # newest first, so the id order differs from the time order the exports must follow
    session.add_all([sample(a.id, t, m) for t in reversed(TIMES) for m in MODULES])
    session.add_all(
        [
            EventRecord(mission_id=a.id, t_s=t, wall_at=T0 + timedelta(seconds=t), kind=k, module=m, data=d)
            for t, k, m, d in [
                (1.5, "docking_attempt", "payload", {"touchdown_error_m": 0.1}),
                (0.1, "segment_started", None, {"command_id": 1}),
                (1.0, "intervention_requested", None, {"reason": "align"}),
                (2.5, "segment_completed", None, {"command_id": 1}),
            ]
        ]
    )
    session.add(Intervention(mission_id=a.id, started_t_s=1.0, ended_t_s=1.5, reason="align", operator="ana"))
    session.add(
        AlertRecord(
            mission_id=a.id, key="docking", level="critical", module="payload", text="Docking is failing",
            consequences=[{"t_s": 1.0, "text": "the team holds and asks for an operator (align)"}], raised_t_s=0.9,
            cleared_t_s=1.5, acked_by="ana",
        )
    )  # fmt: skip
    session.add_all(
        [
            DockingAttemptRecord(
                mission_id=a.id,
                segment_index=1,
                attempt=n,
                t_s=t,
                touchdown_error_m=e,
                locks_engaged=locks,
                success=ok,
            )
            for n, t, e, locks, ok in [(1, 1.2, 0.2, [True] * 3 + [False], False), (2, 1.8, 0.1, [True] * 4, True)]
        ]
    )
    session.add_all(
        [
            SegmentExecution(
                mission_id=a.id,
                index=i,
                kind=kind,
                mode=mode,
                state="succeeded",
                started_t_s=start,
                ended_t_s=end,
                length_m=length,
                planned_energy_wh=1.0,
                energy_wh={"rover1": 0.5, "payload": 0.25},
            )
            for i, kind, mode, start, end, length in [
                (0, "drive", "ground", 0.0, 1.0, 2.0),
                (1, "dock", None, 1.0, 2.0, 0.0),
                (2, "fly", "air", 2.0, 2.5, 5.6),
            ]
        ]
    )
    session.flush()
    store_mission_metrics(session, a.id)
    b = add_mission(session, state="aborted", created_at=T0 + timedelta(days=1), started_at=None)
    session.add_all([sample(b.id, t, "scout") for t in (0.0, 1.0)])
    session.add(EventRecord(mission_id=b.id, t_s=0.0, wall_at=T0 + timedelta(days=1), kind="aborted", data={}))
    session.flush()
    return a.id, b.id


@pytest.fixture
def missions(db_session_factory, add_mission) -> tuple[int, int]:
    with transaction(db_session_factory) as session:
        return write_missions(session, add_mission)


def read(chunks) -> bytes:
    return b"".join(chunks)


def csv_rows(data: bytes) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(data.decode(), newline="")))


def jsonl_rows(data: bytes) -> list[dict[str, Any]]:
    return [json.loads(line) for line in data.decode().splitlines()]


def columns(table: str) -> list[str]:
    return [c.key for c in Base.metadata.tables[table].columns]


# --- per table -----------------------------------------------------------------------------------------------


def test_table_csv_has_every_column_and_follows_mission_time(db_session_factory, missions):
    _, b = missions
    data = read(export_table(db_session_factory, "telemetry", "csv"))
    assert data.splitlines()[0].decode().split(",") == columns("telemetry")
    assert b"\r\n" in data
    rows = csv_rows(data)
    assert len(rows) == len(TIMES) * len(MODULES) + 2
    keys = [(int(r["mission_id"]), float(r["t_s"]), int(r["id"])) for r in rows]
    assert keys == sorted(keys)
    assert [int(r["mission_id"]) for r in rows].count(b) == 2
    assert [r["module"] for r in rows[:3]] == list(MODULES)  # rows of one instant: insertion order
    payload, rover1 = rows[2], rows[1]
    assert (payload["link_ok"], rover1["link_ok"]) == ("true", "false")
    assert json.loads(payload["locks"]) == [True, False]
    assert float(payload["lat_deg"]) == 47.0
    scout = rows[0]
    assert scout["lat_deg"] == "" and scout["locks"] == ""


def test_table_jsonl_keeps_json_columns_nested_and_times_in_utc(db_session_factory, missions):
    a, _ = missions
    rows = jsonl_rows(read(export_table(db_session_factory, "events", "jsonl", ExportFilter(mission_id=a))))
    assert [r["kind"] for r in rows] == [
        "segment_started",
        "intervention_requested",
        "docking_attempt",
        "segment_completed",
    ]
    assert set(rows[0]) == set(columns("events"))
    assert rows[2]["data"] == {"touchdown_error_m": 0.1}
    assert rows[0]["wall_at"] == "2026-05-01T10:00:00.100000+00:00"
    assert rows[0]["module"] is None


def test_filters_by_state_map_and_time(db_session_factory, missions):
    a, b = missions

    def mission_ids(table, **filters):
        rows = jsonl_rows(read(export_table(db_session_factory, table, "jsonl", ExportFilter(**filters))))
        return sorted({r["id"] if table == "missions" else r["mission_id"] for r in rows})

    with db_session_factory() as session:
        map_of = {m.id: m.plan.map_id for m in session.scalars(select(MissionRecord))}
    assert mission_ids("missions", state="aborted") == [b]
    assert mission_ids("telemetry", state="completed") == [a]
    assert mission_ids("events", map_id=map_of[b]) == [b]
    assert mission_ids("missions", since=T0 + timedelta(hours=1)) == [b]
    assert mission_ids("missions", until=T0 + timedelta(hours=1)) == [a]
    assert mission_ids("telemetry", since=T0 - timedelta(hours=1), time_field="started_at") == [a]
    naive = (T0 + timedelta(hours=1)).replace(tzinfo=None)  # naive means UTC
    assert mission_ids("interventions", until=naive) == [a]
    assert mission_ids("docking_attempts", state="aborted") == []
    maps = jsonl_rows(read(export_table(db_session_factory, "maps", "jsonl", ExportFilter(mission_id=b))))
    assert [m["id"] for m in maps] == [map_of[b]]
    plans = jsonl_rows(read(export_table(db_session_factory, "plans", "jsonl", ExportFilter(map_id=map_of[a]))))
    assert len(plans) == 1 and "routes" not in plans[0]
    routes = jsonl_rows(read(export_table(db_session_factory, "plan_routes", "jsonl", ExportFilter(map_id=map_of[a]))))
    assert [(r["plan_id"], r["index"], r["route"]) for r in routes] == [(plans[0]["id"], 0, ROUTE)]
    by_mission = jsonl_rows(read(export_table(db_session_factory, "plan_routes", "jsonl", ExportFilter(mission_id=b))))
    assert {r["plan_id"] for r in by_mission} <= {
        p["id"]
        for p in jsonl_rows(read(export_table(db_session_factory, "plans", "jsonl", ExportFilter(mission_id=b))))
    }


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda f: export_table(f, "secrets", "csv"), "table must be one of"),
        (lambda f: export_table(f, "events", "xlsx"), "fmt must be one of"),
        (lambda f: export_table(f, "maps", "csv", ExportFilter(state="completed")), "state filters missions"),
        (lambda f: export_table(f, "plans", "csv", ExportFilter(time_field="started_at")), "time_field"),
        (lambda f: ExportFilter(since=T0, until=T0), "until must be later"),
        (lambda f: ExportFilter(time_field="ended_at"), "time_field"),
        (lambda f: export_mission(f, 1, "parquet"), "fmt must be one of"),
    ],
)
def test_bad_arguments_raise_before_streaming(db_session_factory, call, message):
    with pytest.raises(ValueError, match=message):
        call(db_session_factory)


def test_missing_mission_raises_before_streaming(db_session_factory):
    for fmt in ("csv", "jsonl", "mcap"):
        with pytest.raises(MissionNotFound, match="mission 999"):
            export_mission(db_session_factory, 999, fmt)


def test_secrets_never_leave_in_an_export(db_session_factory, missions):
    a, _ = missions
    outputs = [read(export_table(db_session_factory, "missions", fmt)) for fmt in ("csv", "jsonl")]
    outputs += [read(export_mission(db_session_factory, a, fmt)) for fmt in ("jsonl", "mcap")]
    with zipfile.ZipFile(io.BytesIO(read(export_mission(db_session_factory, a, "csv")))) as archive:
        outputs.append(archive.read("missions.csv"))
    for data in outputs:
        assert b"hunter2" not in data and b"k-123" not in data
    row = jsonl_rows(outputs[1])[0]
    assert row["fleet_options"] == {
        "speed": 20,
        "password": "[redacted]",
        "link": {"api_key": "[redacted]", "port": 14550},
    }
    with db_session_factory() as session:  # the database itself keeps what the operator gave
        assert session.get_one(MissionRecord, a).fleet_options["password"] == "hunter2"


# --- per mission ---------------------------------------------------------------------------------------------

EXPECTED_COUNTS = {
    "maps": 1,
    "plans": 1,
    "plan_routes": 1,
    "missions": 1,
    "segment_executions": 3,
    "docking_attempts": 2,
    "interventions": 1,
    "alerts": 1,
    "events": 4,
    "telemetry": 15,
    "mission_metrics": 1,
}


def test_mission_csv_is_a_zip_of_one_csv_per_table(db_session_factory, missions):
    a, _ = missions
    with zipfile.ZipFile(io.BytesIO(read(export_mission(db_session_factory, a, "csv")))) as archive:
        assert archive.testzip() is None
        assert archive.namelist() == [f"{name}.csv" for name in TABLES]
        tables = {name: csv_rows(archive.read(f"{name}.csv")) for name in TABLES}
        headers = {name: archive.read(f"{name}.csv").decode().splitlines()[0].split(",") for name in TABLES}
    assert {name: len(rows) for name, rows in tables.items()} == EXPECTED_COUNTS
    assert all(headers[name] == columns(name) for name in TABLES)
    assert all(int(r["mission_id"]) == a for r in tables["telemetry"])
    metrics = json.loads(tables["mission_metrics"][0]["metrics"])
    assert metrics["autonomy_ratio"] == pytest.approx(1 - 0.5 / 2.5)
    assert tables["missions"][0]["started_at"] == "2026-05-01T10:00:00+00:00"


def test_mission_jsonl_tags_each_row_with_its_table(db_session_factory, missions):
    a, _ = missions
    lines = jsonl_rows(read(export_mission(db_session_factory, a, "jsonl")))
    order = list(dict.fromkeys(line["table"] for line in lines))
    assert order == list(TABLES)
    counts = {name: sum(1 for line in lines if line["table"] == name) for name in TABLES}
    assert counts == EXPECTED_COUNTS
    telemetry = [line["row"] for line in lines if line["table"] == "telemetry"]
    assert [r["t_s"] for r in telemetry] == sorted(r["t_s"] for r in telemetry)
    assert {line["row"]["mission_id"] for line in lines if "mission_id" in line["row"]} == {a}


def test_write_chunks_writes_the_whole_stream(db_session_factory, missions, tmp_path):
    a, _ = missions
    target = tmp_path / "logs" / "mission.jsonl"
    size = write_chunks(export_mission(db_session_factory, a, "jsonl"), target)
    assert size == target.stat().st_size
    assert target.read_bytes() == read(export_mission(db_session_factory, a, "jsonl"))
    assert [p.name for p in target.parent.iterdir()] == ["mission.jsonl"]


# --- MCAP ----------------------------------------------------------------------------------------------------


def read_mcap(data: bytes):
    reader = make_reader(io.BytesIO(data), decoder_factories=[JsonDecoderFactory()])
    messages = list(reader.iter_decoded_messages(log_time_order=False))
    return reader, messages


def test_mcap_topics_schemas_and_counts(db_session_factory, missions):
    a, _ = missions
    reader, messages = read_mcap(read(export_mission(db_session_factory, a, "mcap")))
    topics: dict[str, tuple[str, str, str, int]] = {}
    for schema, channel, _message, _decoded in messages:
        count = topics.get(channel.topic, ("", "", "", 0))[3]
        topics[channel.topic] = (schema.name, schema.encoding, channel.message_encoding, count + 1)
    expected = {
        "/harp/plan/route": ("foxglove.PosesInFrame", 1),
        "/harp/events": ("harp.Event", 4),
        "/harp/segments": ("harp.SegmentExecution", 3),
        "/harp/interventions": ("harp.Intervention", 1),
        "/harp/alerts": ("harp.Alert", 1),
        "/harp/docking": ("harp.DockingAttempt", 2),
    }
    for module in MODULES:
        expected[f"/harp/telemetry/{module}"] = ("harp.ModuleTelemetry", len(TIMES))
        expected[f"/harp/pose/{module}"] = ("foxglove.PoseInFrame", len(TIMES))
        if module != "scout":  # the scout's rows have no latitude and longitude
            expected[f"/harp/location/{module}"] = ("foxglove.LocationFix", len(TIMES))
    assert topics == {t: (name, "jsonschema", "json", n) for t, (name, n) in expected.items()}
    summary = reader.get_summary()
    assert summary.statistics.message_count == len(messages) == sum(n for _, n in expected.values())


def test_mcap_messages_are_in_log_time_from_the_mission_start(db_session_factory, missions):
    a, _ = missions
    _, messages = read_mcap(read(export_mission(db_session_factory, a, "mcap")))
    log_times = [m.log_time for _, _, m, _ in messages]
    assert log_times == sorted(log_times)
    assert log_times[0] == T0_NS
    for _, _, message, decoded in messages:
        assert message.publish_time == message.log_time
        t_s = decoded.get("t_s", decoded.get("started_t_s"))
        if t_s is not None:
            assert message.log_time == T0_NS + round(t_s * 1e9)
        if "timestamp" in decoded:
            stamp = decoded["timestamp"]
            assert stamp["sec"] * 1_000_000_000 + stamp["nsec"] == message.log_time
    sequences = [m.sequence for _, c, m, _ in messages if c.topic == "/harp/telemetry/rover1"]
    assert sequences == [1, 2, 3, 4, 5]


def test_mcap_poses_locations_and_telemetry_frames(db_session_factory, missions):
    a, _ = missions
    _, messages = read_mcap(read(export_mission(db_session_factory, a, "mcap")))
    by_topic: dict[str, list[Any]] = {}
    for _, channel, _, decoded in messages:
        by_topic.setdefault(channel.topic, []).append(decoded)
    pose = by_topic["/harp/pose/rover1"][2]
    assert pose["frame_id"] == "map"
    assert pose["pose"]["position"] == {"x": 1.0, "y": 1.0, "z": 0.5}
    q = pose["pose"]["orientation"]  # yaw 90 degrees about +z
    assert (q["x"], q["y"]) == (0.0, 0.0)
    assert (q["z"], q["w"]) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)))
    fix = by_topic["/harp/location/payload"][4]
    assert fix["latitude"] == pytest.approx(47.00002) and fix["longitude"] == 8.0
    # above the ellipsoid, as LocationFix means it: the map's heights are AMSL (a geo origin as the vehicles
    # give it), so EGM96's N at the origin is added to the stored 401 m
    n = geoid_height_m(GEO_ORIGIN["lat_deg"], GEO_ORIGIN["lon_deg"])
    assert 45.0 < n < 52.0 and fix["altitude"] == pytest.approx(401.0 + n)
    frame = by_topic["/harp/telemetry/rover1"][0]
    assert frame["position_m"] == [0.0, 1.0, 0.5] and frame["link"] == "lost" and frame["battery_soc"] == 0.9
    assert by_topic["/harp/telemetry/scout"][0]["geo"] is None
    route = by_topic["/harp/plan/route"][0]
    assert [p["position"]["x"] for p in route["poses"]] == [0.0, 2.0, 2.0, 6.0]
    intervention = by_topic["/harp/interventions"][0]
    assert intervention["ended_t_s"] == 1.5 and intervention["module"] is None
    assert [e["kind"] for e in by_topic["/harp/events"]] == [
        "segment_started",
        "intervention_requested",
        "docking_attempt",
        "segment_completed",
    ]


def test_mcap_messages_match_their_json_schemas(db_session_factory, missions):
    jsonschema = pytest.importorskip("jsonschema")
    a, _ = missions
    _, messages = read_mcap(read(export_mission(db_session_factory, a, "mcap")))
    seen = set()
    for schema, _, _, decoded in messages:
        jsonschema.validate(decoded, json.loads(schema.data))
        assert json.loads(schema.data) == SCHEMAS[schema.name]
        seen.add(schema.name)
    assert seen == set(SCHEMAS)


def test_mcap_metadata_describes_the_mission(db_session_factory, missions):
    a, _ = missions
    reader = make_reader(io.BytesIO(read(export_mission(db_session_factory, a, "mcap"))))
    (metadata,) = list(reader.iter_metadata())
    assert metadata.name == "harp.mission"
    assert metadata.metadata["mission_id"] == str(a)
    assert metadata.metadata["state"] == "completed"
    assert metadata.metadata["time_origin_ns"] == str(T0_NS)
    assert json.loads(metadata.metadata["geo_origin"]) == GEO_ORIGIN
    assert json.loads(metadata.metadata["fleet_options"])["password"] == "[redacted]"


def test_mcap_of_a_mission_that_never_started(db_session_factory, missions):
    _, b = missions
    _, messages = read_mcap(read(export_mission(db_session_factory, b, "mcap")))
    assert [c.topic for _, c, _, _ in messages].count("/harp/telemetry/scout") == 2
    assert messages[0][2].log_time == T0_NS + 86_400 * 1_000_000_000  # the creation time stands in


# --- streaming -----------------------------------------------------------------------------------------------


def insert_telemetry(connection, mission_id: int, n: int) -> None:
    """``n`` telemetry rows of one mission written by the database itself (a recursive CTE), 6 modules at 20 Hz."""
    seq = select(literal(0).label("n")).cte("seq", recursive=True)
    seq = seq.union_all(select(seq.c.n + 1).where(seq.c.n < n - 1))
    k = seq.c.n
    module = case(*((k % 6 == i, name) for i, name in enumerate(MODULES[:-1])), else_="payload")
    values = {
        "mission_id": literal(mission_id),
        "t_s": cast(k / 6, Float) * 0.05,
        "module": module,
        "x_m": cast(k, Float) * 0.001,
        "y_m": literal(1.0),
        "z_m": literal(2.0),
        "yaw_deg": literal(45.0),
        "mode": literal("flying"),
        "battery_fraction": literal(0.5),
        "energy_used_wh": cast(k, Float) * 1e-4,
        "link_ok": literal(True),
        "lat_deg": literal(47.0),
        "lon_deg": literal(8.0),
        "alt_m": literal(400.0),
    }
    table = TelemetrySample.__table__
    connection.execute(insert(table).from_select(list(values), select(*values.values())))


@pytest.fixture
def long_mission(db_engine, db_session_factory, add_mission, request):
    n = request.param
    with transaction(db_session_factory) as session:
        mission_id = add_mission(session, routes=[ROUTE], mission_time_s=n / 6 * 0.05).id
    with db_engine.begin() as connection:
        insert_telemetry(connection, mission_id, n)
    return mission_id, n


def traced_peak(run) -> int:
    """Peak bytes traced by tracemalloc while ``run()`` runs."""
    tracemalloc.start()
    try:
        run()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize(
    ("fmt", "long_mission"), [("jsonl", 8_000), ("csv", 8_000), ("mcap", 4_000)], indirect=["long_mission"]
)
def test_mission_export_streams_in_bounded_memory(db_session_factory, long_mission, fmt, monkeypatch, tmp_path):
    """An export needs a small fraction of the memory that loading the mission's rows takes.

    Small batch and chunk sizes let a few thousand rows (fast under tracing) stand for a long mission: memory
    follows those sizes, not the number of rows.
    """
    monkeypatch.setattr(log_exports, "BATCH_ROWS", 200)
    monkeypatch.setattr(log_exports, "CHUNK_BYTES", 16 * 1024)
    monkeypatch.setattr(log_exports, "MCAP_CHUNK_BYTES", 64 * 1024)
    mission_id, n = long_mission
    read(export_mission(db_session_factory, mission_id, fmt))  # warm up: imports, compiled statements, pools

    def load_rows():
        with db_session_factory() as session:
            rows = session.execute(select(TelemetrySample.__table__).where(TelemetrySample.mission_id == mission_id))
            assert len(rows.all()) == n

    sizes: list[int] = []

    def export():
        with (tmp_path / f"export.{fmt}").open("wb") as out:
            sizes.extend(out.write(chunk) for chunk in export_mission(db_session_factory, mission_id, fmt))

    rows_size = traced_peak(load_rows)
    export_peak = traced_peak(export)
    assert len(sizes) > 2  # chunks leave before the end
    assert export_peak < rows_size / 6, (export_peak, rows_size)
    print(f"{fmt}: export peak {export_peak / 1e6:.2f} MB, rows loaded {rows_size / 1e6:.2f} MB")


@pytest.mark.parametrize("long_mission", [200_000], indirect=True)
def test_a_200k_row_mission_streams_through_the_database_cursor(db_engine, db_session_factory, long_mission):
    mission_id, n = long_mission
    cursors: list[str] = []

    def remember_cursor(conn, cursor, statement, parameters, context, executemany):
        if "FROM telemetry" in statement:
            cursors.append(type(cursor).__name__)

    event.listen(db_engine, "before_cursor_execute", remember_cursor)
    try:
        chunks = export_table(db_session_factory, "telemetry", "csv", ExportFilter(mission_id=mission_id))
        sizes = []
        rows = 0
        for chunk in chunks:
            sizes.append(len(chunk))
            rows += chunk.count(b"\r\n")
    finally:
        event.remove(db_engine, "before_cursor_execute", remember_cursor)
    assert rows == n + 1  # and the header
    assert len(sizes) > 50 and max(sizes) < log_exports.CHUNK_BYTES + 1024
    if db_engine.dialect.name == "postgresql":
        assert cursors == ["ServerCursor"]  # rows come BATCH_ROWS at a time, not all at once


def test_csv_cells_a_spreadsheet_would_run_as_formulas_are_kept_as_text(db_session_factory, missions):
    formula = '=HYPERLINK("http://evil","open")'
    with transaction(db_session_factory) as session:
        for record in session.scalars(select(MapRecord)):
            record.name = formula
    rows = csv_rows(read(export_table(db_session_factory, "maps", "csv")))
    assert rows and {r["name"] for r in rows} == {"'" + formula}
    assert log_exports.spreadsheet_safe("-3.5 m off") == "'-3.5 m off" and log_exports.spreadsheet_safe("ok") == "ok"
    assert {r["name"] for r in jsonl_rows(read(export_table(db_session_factory, "maps", "jsonl")))} == {formula}
