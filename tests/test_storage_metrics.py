"""Mission metrics: pure functions on hand-made intervals and figures, then over stored rows (both backends)."""

from __future__ import annotations

import itertools
import math
from datetime import UTC, datetime

import pytest
from hypothesis import given
from hypothesis import strategies as st
from sqlalchemy import select

from storage.db import transaction
from storage.metrics import (
    MissionNotFound,
    autonomy_ratio,
    autonomy_ratio_by_module,
    compute_mission_metrics,
    docking_statistics,
    energy_by_phase,
    energy_totals,
    held_for_operator,
    intervention_counts,
    intervention_time_s,
    mean_time_between_interventions,
    merge_intervals,
    mode_totals,
    store_mission_metrics,
)
from storage.models import (
    DockingAttemptRecord,
    EventRecord,
    Intervention,
    MissionMetrics,
    MissionRecord,
    SegmentExecution,
    TelemetrySample,
)


def as_utc(value: datetime) -> datetime:
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value


# --- autonomy ratio ------------------------------------------------------------------------------------------


def test_overlapping_team_interventions_merge():
    assert merge_intervals([(15.0, 30.0), (10.0, 20.0)], 100.0) == [(10.0, 30.0)]
    assert autonomy_ratio(100.0, [(10.0, 20.0), (15.0, 30.0)]) == pytest.approx(0.8, abs=1e-12)


def test_open_intervention_counts_to_mission_time():
    assert intervention_time_s(100.0, [(90.0, None)]) == pytest.approx(10.0)
    assert autonomy_ratio(100.0, [(90.0, None)]) == pytest.approx(0.9, abs=1e-12)


def test_interventions_are_clipped_to_the_mission():
    assert merge_intervals([(-5.0, 5.0), (95.0, 120.0), (130.0, 140.0)], 100.0) == [(0.0, 5.0), (95.0, 100.0)]
    assert autonomy_ratio(100.0, [(-5.0, 5.0), (95.0, 120.0)]) == pytest.approx(0.9, abs=1e-12)


def test_whole_mission_under_intervention_has_zero_autonomy():
    assert autonomy_ratio(50.0, [(0.0, None)]) == 0.0


def test_no_intervention_and_no_mission_time():
    assert autonomy_ratio(100.0, []) == 1.0
    assert autonomy_ratio(0.0, [(0.0, None)]) == 1.0
    assert mean_time_between_interventions(100.0, []) is None


def test_touching_interventions_are_one_span():
    assert merge_intervals([(10.0, 20.0), (20.0, 30.0)], 100.0) == [(10.0, 30.0)]
    assert mean_time_between_interventions(100.0, [(10.0, 20.0), (20.0, 30.0)]) == pytest.approx(80.0)


def test_mean_time_between_interventions_divides_autonomous_time_by_spans():
    assert mean_time_between_interventions(100.0, [(10.0, 20.0), (50.0, 60.0)]) == pytest.approx(40.0)


@pytest.mark.parametrize(
    ("mission_time_s", "intervals", "message"),
    [
        (-1.0, [], "mission_time_s"),
        (math.nan, [], "mission_time_s"),
        (100.0, [(20.0, 10.0)], "before it starts"),
        (100.0, [(math.nan, 10.0)], "finite"),
        (100.0, [(10.0, math.inf)], "finite"),
    ],
)
def test_bad_inputs_raise_value_error(mission_time_s, intervals, message):
    with pytest.raises(ValueError, match=message):
        autonomy_ratio(mission_time_s, intervals)


def test_team_interventions_count_for_every_module():
    interventions = [(None, 0.0, 10.0), ("rover1", 5.0, 25.0), ("rover9", 50.0, 60.0)]
    by_module = autonomy_ratio_by_module(100.0, interventions, ["scout", "rover1", "payload"])
    assert list(by_module) == ["scout", "rover1", "payload", "rover9"]
    assert by_module["scout"] == pytest.approx(0.9)
    assert by_module["payload"] == pytest.approx(0.9)
    assert by_module["rover1"] == pytest.approx(0.75)
    assert by_module["rover9"] == pytest.approx(0.8)
    team = autonomy_ratio(100.0, [(start, end) for _, start, end in interventions])
    assert team == pytest.approx(0.65)


def test_intervention_counts_name_team_interventions_team():
    assert intervention_counts([None, "rover1", None, "payload"]) == {"team": 2, "rover1": 1, "payload": 1}


interval = st.tuples(st.integers(-10, 60), st.integers(0, 40) | st.none()).map(
    lambda t: (t[0], None if t[1] is None else t[0] + t[1])
)


@given(st.integers(1, 50), st.lists(interval, max_size=8))
def test_autonomy_ratio_matches_counting_covered_seconds(mission_time_s, intervals):
    """On integer times, AR is the share of the mission's unit seconds that no interval covers."""
    covered = sum(
        any(start <= k and k + 1 <= (mission_time_s if end is None else end) for start, end in intervals)
        for k in range(mission_time_s)
    )
    assert autonomy_ratio(float(mission_time_s), intervals) == pytest.approx(1 - covered / mission_time_s)
    spans = merge_intervals(intervals, float(mission_time_s))
    assert all(a < b < c < d for (a, b), (c, d) in itertools.pairwise(spans))


# --- docking, modes, energy ----------------------------------------------------------------------------------


def test_docking_statistics():
    stats = docking_statistics([(0.10, True), (0.20, False), (0.15, True)])
    assert stats["attempts"] == 3
    assert stats["successes"] == 2
    assert stats["success_rate"] == pytest.approx(2 / 3)
    error = stats["touchdown_error_m"]
    assert error["mean"] == pytest.approx(0.15)
    assert error["std"] == pytest.approx(0.05)  # sample standard deviation
    assert (error["min"], error["max"]) == (0.10, 0.20)


def test_docking_statistics_without_enough_attempts():
    assert docking_statistics([]) == {
        "attempts": 0,
        "successes": 0,
        "success_rate": None,
        "touchdown_error_m": {"mean": None, "std": None, "min": None, "max": None},
    }
    one = docking_statistics([(0.12, True)])
    assert one["touchdown_error_m"] == {"mean": 0.12, "std": None, "min": 0.12, "max": 0.12}


def segment(index, mode, length_m, energy, *, attempt=1, planned=0.0, state="succeeded", t=(0.0, 1.0)):
    return SegmentExecution(
        index=index,
        kind={"ground": "drive", "air": "fly", None: "dock"}[mode],
        mode=mode,
        state=state,
        attempt=attempt,
        started_t_s=t[0],
        ended_t_s=t[1],
        length_m=length_m,
        planned_energy_wh=planned,
        energy_wh=energy,
    )


SEGMENTS = [
    segment(0, "ground", 10.0, {"rover1": 1.0, "payload": 0.5}, planned=1.2, t=(0.0, 20.0)),
    segment(1, None, 0.0, {"payload": 0.25, "rover1": 0.125}, planned=0.5, t=(20.0, 30.0)),
    segment(2, "air", 30.0, {"rover1": 2.0, "payload": 3.0}, planned=4.0, t=(30.0, 60.0)),
    segment(3, None, 0.0, {"payload": 0.5}, planned=0.75, state="failed", t=(60.0, 70.0)),
    segment(3, None, 0.0, {"payload": 0.5}, planned=0.75, attempt=2, t=(70.0, 80.0)),
    segment(4, "ground", 5.0, {"rover1": 0.5}, planned=0.5, state="running", t=(80.0, None)),
]


def test_mode_totals():
    totals = mode_totals(SEGMENTS)
    assert set(totals) == {"ground", "air", "transition"}
    assert totals["ground"] == {
        "executions": 2,
        "distance_m": 15.0,
        "duration_s": 20.0,
        "energy_wh": 2.0,
        "energy_wh_by_module": {"rover1": 1.5, "payload": 0.5},
    }
    assert totals["air"]["distance_m"] == 30.0
    assert totals["air"]["energy_wh"] == 5.0
    assert totals["transition"]["executions"] == 3
    assert totals["transition"]["duration_s"] == 30.0
    assert totals["transition"]["energy_wh_by_module"] == {"payload": 1.25, "rover1": 0.125}


def test_mode_totals_always_report_ground_and_air():
    empty = mode_totals([])
    assert set(empty) == {"ground", "air"}
    assert empty["air"]["distance_m"] == 0.0


def test_energy_totals_count_retries_once_in_the_plan_and_fully_in_the_execution():
    energy = energy_totals(SEGMENTS, planned_route={"team_energy_wh": 9.0, "payload_energy_wh": 4.0})
    assert energy["segments_planned_team_wh"] == pytest.approx(1.2 + 0.5 + 4.0 + 0.75 + 0.5)
    assert energy["executed_team_wh"] == pytest.approx(8.375)
    assert energy["executed_payload_wh"] == pytest.approx(4.75)
    assert energy["executed_by_module_wh"] == pytest.approx({"rover1": 3.625, "payload": 4.75})
    assert energy["planned_team_wh"] == 9.0
    assert energy["planned_payload_wh"] == 4.0
    assert energy["executed_over_planned"] == pytest.approx(8.375 / 6.95)


def test_energy_totals_without_a_route_use_the_segment_plans():
    energy = energy_totals(SEGMENTS[:1])
    assert energy["planned_team_wh"] == pytest.approx(1.2)
    assert energy["planned_payload_wh"] is None
    assert energy_totals([])["executed_over_planned"] is None


def test_energy_by_phase_sets_each_command_against_its_part_of_the_route():
    def part(mode, x0, x1, team, payload):
        return {"mode": mode, "length_m": x1 - x0, "team_energy_wh": team, "payload_energy_wh": payload,
                "points": [[x0, 0.0, 0.0], [x1, 0.0, 0.0]]}  # fmt: skip

    route = {
        "start": [0.0, 0.0],
        "feasible": True,
        "segments": [part("ground", 0, 2, 1.0, 0.1), part("air", 2, 8, 6.0, 1.5), part("ground", 8, 10, 1.0, 0.1)],
        "transitions": [
            {"kind": "undock", "x": 2.0, "y": 0.0, "heading_deg": 0.0, "team_energy_wh": 3.0, "payload_energy_wh": 0.8},
            {"kind": "dock", "x": 8.0, "y": 0.0, "heading_deg": 0.0, "team_energy_wh": 4.0, "payload_energy_wh": 2.0},
        ],
    }
    rows = [
        SegmentExecution(index=k, kind=kind, mode=None, state="succeeded", attempt=a, started_t_s=0.0, ended_t_s=1.0,
                         length_m=0.0, planned_energy_wh=0.0, energy_wh=energy)
        for k, kind, a, energy in [
            (0, "drive_assembled", 1, {"rover1": 1.0, "payload": 0.1}),
            (1, "undock", 1, {"rover1": 2.0, "payload": 1.0}),
            (2, "fly_formation", 1, {"rover1": 4.5, "payload": 1.5}),
            (3, "dock", 1, {"rover1": 2.0, "payload": 1.5}),
            (3, "dock", 2, {"rover1": 1.0, "payload": 1.5}),
        ]
    ]  # fmt: skip
    breakdown = energy_by_phase(rows, route)
    assert [(r["phase"], r["planned_team_wh"]) for r in breakdown["by_segment"]] == [
        ("ground", 1.0), ("undock", 3.0), ("flight", 6.0), ("dock", 4.0)
    ]  # fmt: skip
    dock = breakdown["by_phase"]["dock"]
    assert (dock["executed_team_wh"], dock["executed_payload_wh"], dock["commands"]) == (6.0, 3.0, 1)
    assert (dock["team_ratio"], dock["payload_ratio"]) == (1.5, 1.5)
    assert breakdown["by_phase"]["flight"]["team_ratio"] == 1.0
    assert breakdown["by_phase"]["undock"]["payload_ratio"] == pytest.approx(1.25)
    assert "ground" in breakdown["by_phase"] and breakdown["by_phase"]["ground"]["commands"] == 1
    unplanned = energy_by_phase(rows, None)["by_phase"]["dock"]
    assert unplanned["planned_team_wh"] == 0.0 and unplanned["team_ratio"] is None


def test_a_dock_that_retried_is_also_set_against_its_price_at_the_attempts_it_took():
    """The plan prices 0.25 retries (p = 0.8), each 0.8 Wh team and 0.4 Wh payload; this dock took 3 attempts."""
    dock = {"kind": "dock", "x": 2.0, "y": 0.0, "heading_deg": 0.0, "team_energy_wh": 4.0, "payload_energy_wh": 2.0,
            "expected_retries": 0.25, "retry_team_energy_wh": 0.8, "retry_payload_energy_wh": 0.4}  # fmt: skip
    undock = {"kind": "undock", "x": 0.0, "y": 0.0, "heading_deg": 0.0, "team_energy_wh": 3.0, "payload_energy_wh": 1.0}
    route = {
        "start": [0.0, 0.0],
        "feasible": True,
        "segments": [
            {"mode": "air", "length_m": 2.0, "team_energy_wh": 2.0, "payload_energy_wh": 0.5, "points": [[0, 0, 0]]}
        ],
        "transitions": [undock, dock],
    }
    rows = [
        SegmentExecution(index=k, kind=kind, mode=None, state="succeeded", attempt=1, started_t_s=0.0, ended_t_s=1.0,
                         length_m=0.0, planned_energy_wh=0.0, energy_wh={"rover1": 4.0, "payload": 3.0})
        for k, kind in enumerate(["undock", "fly_formation", "dock"])
    ]  # fmt: skip
    breakdown = energy_by_phase(rows, route, {2: 3})
    assert [r["kind"] for r in breakdown["by_segment"]] == ["undock", "fly_formation", "dock"]
    row = breakdown["by_segment"][2]
    assert row["attempts"] == 3
    assert row["planned_at_attempts_team_wh"] == pytest.approx(4.0 + 1.75 * 0.8)  # two retries, 0.25 priced
    assert row["planned_at_attempts_payload_wh"] == pytest.approx(2.0 + 1.75 * 0.4)
    phase = breakdown["by_phase"]["dock"]
    assert phase["payload_ratio"] == pytest.approx(1.5)
    assert phase["payload_ratio_at_attempts"] == pytest.approx(3.0 / 2.7)
    flight = breakdown["by_phase"]["flight"]  # nothing to retry: planned at its attempts as planned
    assert "attempts" not in breakdown["by_segment"][1] and flight["planned_at_attempts_team_wh"] == 2.0
    first_time = energy_by_phase(rows, route, {2: 1})["by_segment"][2]  # one attempt: below the expected price
    assert first_time["planned_at_attempts_payload_wh"] == pytest.approx(2.0 - 0.25 * 0.4)


# --- over stored rows ----------------------------------------------------------------------------------------

ROUTE = {"team_energy_wh": 20.0, "payload_energy_wh": 5.0, "segments": []}


def telemetry(mission_id, t_s, module):
    return TelemetrySample(
        mission_id=mission_id,
        t_s=t_s,
        module=module,
        x_m=0.0,
        y_m=0.0,
        z_m=0.0,
        yaw_deg=0.0,
        mode="landed",
        battery_fraction=1.0,
        energy_used_wh=0.0,
    )


def write_mission(session, add_mission):
    mission = add_mission(session, routes=[ROUTE], mission_time_s=100.0)
    session.add_all(
        [
            Intervention(mission_id=mission.id, started_t_s=10.0, ended_t_s=20.0, reason="adjust", operator="ana"),
            Intervention(
                mission_id=mission.id,
                started_t_s=15.0,
                ended_t_s=30.0,
                module="rover1",
                reason="docking retries exhausted",
                operator="ana",
                requested_by_system=True,
            ),
            Intervention(mission_id=mission.id, started_t_s=90.0, module="payload", reason="hold", operator="bo"),
            DockingAttemptRecord(
                mission_id=mission.id,
                segment_index=3,
                attempt=1,
                t_s=65.0,
                touchdown_error_m=0.2,
                locks_engaged=[True, True, False, True],
                success=False,
            ),
            DockingAttemptRecord(
                mission_id=mission.id,
                segment_index=3,
                attempt=2,
                t_s=75.0,
                touchdown_error_m=0.1,
                locks_engaged=[True] * 4,
                success=True,
            ),
            *(telemetry(mission.id, float(t), m) for t in range(3) for m in ("scout", "rover1", "payload")),
        ]
    )
    for seg in SEGMENTS:
        columns = {c.key: getattr(seg, c.key) for c in SegmentExecution.__table__.columns if c.key != "id"}
        session.add(SegmentExecution(**{**columns, "mission_id": mission.id}))
    session.flush()
    return mission


def test_compute_mission_metrics_from_stored_rows(db_session_factory, add_mission):
    with transaction(db_session_factory) as session:
        mission_id = write_mission(session, add_mission).id
    with db_session_factory() as session:
        metrics = compute_mission_metrics(session, mission_id)
    assert metrics["mission_time_s"] == 100.0
    # union of [10, 20], [15, 30] and [90, open) within 100 s: 30 s
    assert metrics["intervention_time_s"] == pytest.approx(30.0)
    assert metrics["autonomy_ratio"] == pytest.approx(0.7)
    assert metrics["autonomy_ratio_by_module"] == pytest.approx({"payload": 0.8, "rover1": 0.8, "scout": 0.9})
    assert metrics["interventions"] == 3
    assert metrics["interventions_by_module"] == {"team": 1, "rover1": 1, "payload": 1}
    assert metrics["interventions_requested_by_system"] == 1
    assert metrics["mean_time_between_interventions_s"] == pytest.approx(35.0)
    assert metrics["docking"]["success_rate"] == 0.5
    assert metrics["docking"]["touchdown_error_m"]["mean"] == pytest.approx(0.15)
    assert metrics["by_mode"]["ground"]["distance_m"] == 15.0
    assert metrics["by_mode"]["air"]["energy_wh"] == 5.0
    assert metrics["energy"]["planned_team_wh"] == 20.0
    assert metrics["energy"]["planned_payload_wh"] == 5.0
    assert metrics["energy"]["executed_team_wh"] == pytest.approx(8.375)
    assert metrics["segments"] == {"executions": 6, "by_state": {"succeeded": 4, "failed": 1, "running": 1}}


def test_held_for_operator_spans_run_from_the_request_or_pause_to_the_operator_acting():
    events = [
        (40.0, "intervention_requested"), (42.0, "intervention_requested"),  # asked twice: one hold
        (50.0, "intervention_begin"), (60.0, "paused_by_operator"), (61.0, "resumed_by_operator"),
        (70.0, "resumed_by_operator"),  # nothing held: ends nothing
        (80.0, "intervention_requested"),
    ]  # fmt: skip
    assert held_for_operator(events) == [(40.0, 50.0), (60.0, 61.0), (80.0, None)]
    assert held_for_operator([]) == []
    # interrupted while it held: the resumed run goes on by itself, and asks again if it must
    resumed = [(80.0, "intervention_requested"), (90.0, "mission_resumed"), (90.0, "intervention_requested")]
    assert held_for_operator(resumed) == [(80.0, 90.0), (90.0, None)]


def test_waiting_for_an_operator_is_not_autonomy(db_session_factory, add_mission):
    """The issue's case: the team asks at 40 s, waits 10 s for a take-over of 20 s, in a 100 s mission."""
    with transaction(db_session_factory) as session:
        mission = add_mission(session, routes=[ROUTE], mission_time_s=100.0)
        session.add_all(
            [
                EventRecord(mission_id=mission.id, t_s=40.0, kind="intervention_requested", module="payload", data={}),
                EventRecord(mission_id=mission.id, t_s=50.0, kind="intervention_begin", data={}),
                Intervention(mission_id=mission.id, started_t_s=50.0, ended_t_s=70.0, reason="dock", operator="ana"),
                *(telemetry(mission.id, float(t), m) for t in range(3) for m in ("rover1", "payload")),
            ]
        )
        mission_id = mission.id
    with db_session_factory() as session:
        metrics = compute_mission_metrics(session, mission_id)
    assert metrics["intervention_time_s"] == pytest.approx(20.0)
    assert metrics["held_for_operator_s"] == pytest.approx(10.0)
    assert metrics["autonomy_ratio"] == pytest.approx(0.7)  # 1 - (10 waiting + 20 taken over) / 100
    assert metrics["autonomy_ratio_by_module"] == pytest.approx({"payload": 0.7, "rover1": 0.7})


def test_store_mission_metrics_inserts_then_updates(db_session_factory, add_mission):
    with transaction(db_session_factory) as session:
        mission_id = write_mission(session, add_mission).id
    with transaction(db_session_factory) as session:
        first = store_mission_metrics(session, mission_id)
        first_at = first.computed_at
    with transaction(db_session_factory) as session:
        session.add(Intervention(mission_id=mission_id, started_t_s=40.0, ended_t_s=50.0, reason="x", operator="y"))
        session.flush()
        store_mission_metrics(session, mission_id)
    with db_session_factory() as session:
        rows = session.scalars(select(MissionMetrics)).all()
    assert len(rows) == 1
    assert rows[0].metrics["autonomy_ratio"] == pytest.approx(0.6)
    assert rows[0].metrics["interventions"] == 4
    assert as_utc(rows[0].computed_at) >= as_utc(first_at)


def test_metrics_of_a_mission_that_has_not_run(db_session_factory, add_mission):
    with transaction(db_session_factory) as session:
        mission = add_mission(session, state="created", started_at=None)
        metrics = compute_mission_metrics(session, mission.id)
    assert metrics["autonomy_ratio"] == 1.0
    assert metrics["autonomy_ratio_by_module"] == {}
    assert metrics["docking"]["attempts"] == 0
    assert metrics["energy"]["planned_team_wh"] == 0.0


def test_metrics_of_a_missing_mission(db_session_factory):
    with db_session_factory() as session, pytest.raises(MissionNotFound, match="mission 404"):
        compute_mission_metrics(session, 404)


def test_timestamps_round_trip_as_utc(db_session_factory, add_mission):
    """SQLite drops the offset of timezone-aware columns; the wall time itself must survive on both."""
    started = datetime(2026, 5, 1, 12, 30, 15, 250000, tzinfo=UTC)
    with transaction(db_session_factory) as session:
        mission_id = add_mission(session, started_at=started).id
    with db_session_factory() as session:
        stored = session.get_one(MissionRecord, mission_id).started_at
    assert as_utc(stored) == started
