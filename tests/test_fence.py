"""Geofences: polygons on the grid, the planner inside them, and bad fences refused with the reason."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import InputError
from planner.fence import Fence, Zone, fence_from_geojson, polygon_cells, polygon_problem, rasterize
from planner.geo import GeoOrigin
from planner.grid import Grid
from planner.plan import plan
from planner.synthetic import scene_map, wall_field
from tests.planner_helpers import make_map


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def test_polygon_cells_are_the_cells_whose_centre_is_inside():
    grid = Grid(rows=4, cols=5, resolution=1.0, origin_x=0.0, origin_y=0.0)
    # a triangle with corners (0, 0), (4, 0), (0, 4): centres (j + 0.5, i + 0.5) with x + y < 4
    cells = polygon_cells(np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]]), grid)
    expected = np.array([[(j + 0.5) + (i + 0.5) < 4 for j in range(5)] for i in range(4)])
    assert np.array_equal(cells, expected)


def test_polygon_problems_are_named():
    assert polygon_problem(_box(0, 0, 2, 1)) is None
    assert "crosses itself" in polygon_problem(np.array([[0, 0], [2, 2], [2, 0], [0, 2]], dtype=float))
    assert "at least 3" in polygon_problem(np.array([[0, 0], [1, 1]], dtype=float))
    assert "no area" in polygon_problem(np.array([[0, 0], [1, 1], [2, 2]], dtype=float))
    assert "finite" in polygon_problem(np.array([[0, 0], [1, np.nan], [2, 0]], dtype=float))
    # a ring that touches itself at a vertex (a figure of eight through (1, 1)) is not simple either
    eight = np.array([[0, 0], [1, 1], [2, 0], [2, 2], [1, 1], [0, 2]], dtype=float)
    assert "crosses itself" in polygon_problem(eight)


def test_breach_names_the_zone_and_respects_ceilings():
    fence = Fence(Zone("keep_in", _box(0, 0, 10, 10), 30.0), (Zone("keep_out", _box(4, 4, 6, 6), 5.0, "mast"),))
    assert fence.breach(1.0, 1.0, 10.0) is None
    assert "left the keep-in" in fence.breach(11.0, 1.0, 2.0)
    assert "ceiling of 30 m" in fence.breach(1.0, 1.0, 31.0)
    assert "keep-out 'mast'" in fence.breach(5.0, 5.0, 4.0)
    assert fence.breach(5.0, 5.0, 6.0) is None  # over the keep-out's top


def test_geojson_round_trips_in_the_map_frame_and_in_wgs84():
    fence = Fence(Zone("keep_in", _box(0, 0, 100, 50), 40.0, "site"), (Zone("keep_out", _box(10, 10, 20, 20)),))
    local = fence_from_geojson(fence.to_geojson())
    assert np.allclose(local.keep_in.vertices, fence.keep_in.vertices) and local.keep_in.ceiling_m == 40.0
    origin = GeoOrigin(47.3977, 8.5456, 488.0)
    wgs84 = fence.to_geojson(origin)
    assert "frame" not in wgs84
    lon, lat = wgs84["features"][0]["geometry"]["coordinates"][0][1]
    assert 8.5456 < lon < 8.548 and lat == pytest.approx(47.3977, abs=1e-6)
    back = fence_from_geojson(wgs84, origin)
    assert np.allclose(back.keep_out[0].vertices, fence.keep_out[0].vertices, atol=1e-3)
    with pytest.raises(InputError, match="no geo origin"):
        fence_from_geojson(wgs84, None)


def test_holes_in_a_keep_in_are_keep_outs():
    ring = [[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]
    hole = [[4, 4], [6, 4], [6, 6], [4, 6], [4, 4]]
    polygon = {"type": "Polygon", "coordinates": [ring, hole]}
    data = {"type": "FeatureCollection", "frame": "map", "features": [
        {"type": "Feature", "properties": {"zone": "keep_in"}, "geometry": polygon},
    ]}  # fmt: skip
    fence = fence_from_geojson(data)
    assert len(fence.keep_out) == 1 and fence.breach(5.0, 5.0, 0.0) is not None


@pytest.mark.parametrize(
    ("feature", "message"),
    [
        ({"type": "Feature", "properties": {"zone": "inside"}, "geometry": None}, "properties.zone"),
        ({"type": "Feature", "properties": {"zone": "keep_out"}, "geometry": {"type": "Point", "coordinates": [0, 0]}},
         "Polygon or MultiPolygon"),
        ({"type": "Feature", "properties": {"zone": "keep_out", "ceiling_m": -3},
          "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]}}, "positive"),
        ({"type": "Feature", "properties": {"zone": "keep_out", "ceiling_m": "high"},
          "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]}}, "number of metres"),
        ({"type": "Feature", "properties": {"zone": "keep_out"},
          "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [2, 2], [2, 0], [0, 2], [0, 0]]]}},
         "crosses itself"),
        ({"type": "Feature", "properties": {"zone": "keep_out"},
          "geometry": {"type": "Polygon", "coordinates": [[["a", 0], [2, 2]]]}}, r"\[x, y\]"),
    ],
)  # fmt: skip
def test_bad_geojson_is_refused_with_the_reason(feature, message):
    with pytest.raises(InputError, match=message):
        fence_from_geojson({"type": "FeatureCollection", "frame": "map", "features": [feature]})


def _route_points(route, mode):
    return np.vstack([s.points for s in route.segments if s.mode == mode] or [np.empty((0, 3))])


def _distance_outside_box(points, box):
    (x0, y0), (x1, y1) = box[0], box[2]
    dx = np.maximum(np.maximum(x0 - points[:, 0], points[:, 0] - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - points[:, 1], points[:, 1] - y1), 0.0)
    return np.hypot(dx, dy)


@pytest.fixture(scope="module")
def wall():
    made = wall_field()
    return made, scene_map(made)


def test_the_route_goes_round_a_keep_out_over_the_wall(wall):
    made, terrain = wall
    free = plan(terrain, made.goal, made.starts).routes[0]
    box = _box(9.0, 3.0, 15.0, 7.0)  # over the middle of the wall, where the free route crosses it
    assert (_distance_outside_box(_route_points(free, "air"), box) == 0).any()
    fence = Fence(keep_out=(Zone("keep_out", box, None, "crane"),))
    result = plan(terrain, made.goal, made.starts, fence=fence)
    (route,) = result.routes
    assert route.feasible and route.team_energy_wh > free.team_energy_wh
    reach = result.planner.model.flight_reach_m
    assert _distance_outside_box(_route_points(route, "air"), box).min() > reach  # the whole formation stays out
    assert _distance_outside_box(_route_points(route, "ground"), box).min() > 0


def test_a_keep_out_with_a_ceiling_is_flown_over_clear_of_its_top(wall):
    made, terrain = wall
    box = _box(9.0, 0.0, 15.0, 10.0)  # wall to wall: the team must fly over it
    fence = Fence(keep_out=(Zone("keep_out", box, 8.0, "power line"),))
    result = plan(terrain, made.goal, made.starts, fence=fence)
    (route,) = result.routes
    air = _route_points(route, "air")
    over = air[_distance_outside_box(air, box) <= result.planner.model.flight_reach_m]
    assert route.feasible and over.size
    clearance = result.planner.model.energy.flight_clearance_m
    assert over[:, 2].min() >= 8.0 + clearance - 0.05  # the scanned ground is 0 to within its 2 cm noise


def test_a_keep_in_ceiling_under_the_wall_leaves_no_way_across(wall):
    made, terrain = wall
    fence = Fence(Zone("keep_in", _box(0.0, 0.0, 24.0, 10.0), 3.0))  # the wall needs 5.5 m
    (route,) = plan(terrain, made.goal, made.starts, fence=fence).routes
    assert not route.feasible


def test_bad_fences_are_refused_before_the_search(wall):
    made, terrain = wall
    inside = Fence(Zone("keep_in", _box(0.0, 0.0, 12.0, 10.0), None, "west half"))
    with pytest.raises(InputError, match=r"goal \(22, 5\) is outside the fence's keep-in 'west half'"):
        plan(terrain, made.goal, made.starts, fence=inside)
    start_out = Fence(keep_out=(Zone("keep_out", _box(1.0, 4.0, 3.0, 6.0), None, "pad"),))
    with pytest.raises(InputError, match=r"start \(2, 5\) is inside the fence's keep-out 'pad'"):
        plan(terrain, made.goal, made.starts, fence=start_out)
    everything = Fence(keep_out=(Zone("keep_out", _box(-5.0, -5.0, 40.0, 20.0)),))
    with pytest.raises(InputError, match="keep-out zones cover the whole map"):
        plan(terrain, made.goal, made.starts, fence=everything)
    elsewhere = Fence(Zone("keep_in", _box(100.0, 100.0, 120.0, 120.0)))
    with pytest.raises(InputError, match="holds no cell of the map"):
        rasterize(elsewhere, terrain.grid)


def test_a_ceiling_below_what_stands_at_the_goal_is_refused():
    z = np.zeros((20, 20))
    surface = z.copy()
    surface[15:18, 15:18] = 5.0  # a canopy over the goal, open ground under it
    terrain = make_map(z, res=0.5, surface=surface)
    fence = Fence(Zone("keep_in", _box(0.0, 0.0, 10.0, 10.0), 4.0))
    with pytest.raises(InputError, match=r"ceiling at the goal \(4 m above ground\) is below what stands there"):
        plan(terrain, (8.25, 8.25), [(1.0, 1.0)], fence=fence)
    with pytest.raises(InputError, match="ceiling at the goal"):
        plan(terrain, (8.25, 8.25), [(1.0, 1.0)], overrides={"lattice": {"ceiling_m": 4.0}})


def test_the_simulated_team_holds_and_asks_when_a_module_leaves_the_fence(wall):
    """A fence drawn after the plan, across its flight: the sim watches it as an autopilot's geofence does."""
    from fleet.commands import commands_from_route
    from fleet.sim.team import SimTeam, start_pose_for_route

    made, terrain = wall
    (route,) = plan(terrain, made.goal, made.starts).routes
    fence = Fence(keep_out=(Zone("keep_out", _box(10.0, -1.0, 14.0, 11.0), None, "new crane"),))
    team = SimTeam(terrain=terrain, start=start_pose_for_route(route), fence=fence)
    results = []
    for command in commands_from_route(route):
        results.append(team.execute(command))
        if not results[-1].ok:
            break
    failed = results[-1]
    assert failed.failure.code == "fence_breach" and "keep-out 'new crane'" in failed.failure.message
    kinds = [e.kind for e in team.events]
    assert kinds.count("fence_breach") == 1 and "collision" not in kinds
    assert kinds.index("fence_breach") < kinds.index("intervention_requested")
    breach = next(e for e in team.events if e.kind == "fence_breach")
    x = breach.data["position_m"][0]
    assert 10.0 <= x <= 14.0 and breach.module in ("payload", "rover1", "rover2", "rover3", "rover4")
    team.advance(3.0)  # the team holds where it stopped: no module drifts on into the zone
    speeds = [np.linalg.norm(m.velocity_mps) for m in team.telemetry().modules if m.module != "scout"]
    assert max(speeds) < 0.2


def test_the_watch_raises_one_breach_per_excursion_not_per_wander_on_the_edge():
    from fleet.geofence import REARM_S, FenceWatch

    watch = FenceWatch(Fence(keep_out=(Zone("keep_out", _box(0.0, 0.0, 1.0, 1.0), None, "pit"),)))
    inside, outside = ("rover1", 2.0, 2.0, 1.0, 0.0), ("rover1", 0.5, 0.5, 1.0, 0.0)
    inside_2 = ("rover2", 2.5, 2.0, 1.0, 0.0)
    assert watch.check(0.0, [inside]) is None
    breach = watch.check(1.0, [outside, ("rover2", 0.6, 0.6, 1.0, 0.0)])
    assert breach.module == "rover1" and "keep-out 'pit'" in breach.reason  # the first out, once
    assert watch.check(2.0, [inside, inside_2]) is None and watch.check(3.0, [outside]) is None  # a wander
    assert watch.check(3.5, [inside]) is None
    assert watch.check(3.5 + REARM_S, [outside]) is not None  # back inside long enough: a new excursion
