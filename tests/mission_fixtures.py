"""A map and a plan with a hand-checked route on the synthetic field course, for mission tests."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from backend.services.maps import record_map
from planner.route import Route, Segment, Transition
from planner.synthetic import field_course, scene_map
from storage.models import PlanRecord


def _segment(mode: str, points: list[tuple[float, float, float]]) -> Segment:
    pts = np.asarray(points, dtype=np.float64)
    length = float(np.sum(np.hypot(*np.diff(pts[:, :2], axis=0).T)))
    return Segment(mode, pts, length, team_energy_wh=0.5 * length, payload_energy_wh=0.05 * length)  # type: ignore[arg-type]


FIELD_ROUTE = Route(
    start=(1.0, 1.5),
    feasible=True,
    segments=[
        _segment("ground", [(1.0, 1.5, 0.0), (3.0, 1.5, 0.02)]),
        _segment("air", [(3.0, 1.5, 2.0), (8.0, 3.0, 2.0), (13.0, 5.0, 2.0)]),
        _segment("ground", [(13.0, 5.0, 0.1), (16.5, 6.0, 0.1)]),
    ],
    transitions=[Transition("undock", 3.0, 1.5, 0.0), Transition("dock", 13.0, 5.0, 15.0)],
)
"""Drive 2 m, undock, fly over the obstacle band, dock, drive to the goal: 5 segment commands."""


def seed_plan(ctx: Any, route: Route = FIELD_ROUTE) -> int:
    with ctx.sessions() as session, session.begin():
        record = record_map(session, ctx.store, scene_map(field_course()), None, name="field", source_filename="f")
        plan = PlanRecord(
            map_id=record.id,
            platform="harp",
            goal=[16.5, 6.0],
            starts=[list(route.start)],
            params={},
            routes=[route.to_dict()],
        )
        session.add(plan)
        session.flush()
        return plan.id


FIELD_AREA = [[0.0, 0.0], [18.0, 0.0], [18.0, 8.0], [0.0, 8.0]]
"""The whole field course (18 x 8 m)."""


def field_map_with_scan(ctx: Any) -> int:
    """The field course as the demo stores it: its map and its scan (the display cloud)."""
    scene = field_course()
    with ctx.sessions() as session, session.begin():
        record = record_map(
            session, ctx.store, scene_map(scene), scene.points.astype("float32"), name="field", source_filename="f"
        )
        return int(record.id)


def post_survey(client: Any, map_id: int, **fields: Any) -> Any:
    """``POST /missions`` of a survey of the whole field course at 3 m, on the simulated team at 1000x."""
    body = {"kind": "survey", "map_id": map_id, "polygon": FIELD_AREA, "altitude_m": 3.0, "home": [1.0, 1.0],
            "fleet_options": {"speed": 1000, "seed": 0}, "start": True, **fields}  # fmt: skip
    return client.post("/api/v1/missions", json=body)


def wait_for(
    client: Any, mission_id: int, states: tuple[str, ...] | set[str] | list[str], timeout_s: float = 60.0
) -> Any:
    """The mission's body once its state is one of ``states`` (AssertionError after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        body = client.get(f"/api/v1/missions/{mission_id}").json()
        if body["state"] in states:
            return body
        time.sleep(0.02)
    raise AssertionError(f"mission {mission_id} never reached {states}; last {body}")


def create(client: Any, plan_id: int, start: bool = True, **options: Any) -> Any:
    """A mission on the plan's first route, on the simulated team at 1000x (started unless ``start=False``)."""
    options = {"speed": 1000, "seed": 3, **options}
    response = client.post("/api/v1/missions", json={"plan_id": plan_id, "fleet_options": options, "start": start})
    assert response.status_code == 201, response.text
    return response.json()
