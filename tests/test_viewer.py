"""The 3-D view on the server side: colours, geometry, and the scene checked through viser's own handles."""

from __future__ import annotations

import math

import numpy as np
import pytest
import viser

from backend.viewer import colors
from backend.viewer.geometry import (
    SceneFrame,
    block_reduce,
    dashed_segments,
    heightfield,
    nice_step,
    north_arrow,
    ray_heightfield,
    scale_bar,
    yaw_wxyz,
)
from backend.viewer.glb import mesh_glb, read_glb
from backend.viewer.scene import LOCK_OFF, LOCK_ON, REPLAN, MissionScene
from fleet.telemetry import ModuleTelemetry, TeamTelemetry
from planner.grid import Grid

YELLOW, PURPLE, GRAY = (253, 231, 37), (68, 1, 84), colors.INFEASIBLE_GRAY

# A 20 x 40 map of 0.5 m cells whose origin is far from 0 (UTM-like), so float16/float32 jitter would show.
GRID = Grid(rows=20, cols=40, resolution=0.5, origin_x=350.0, origin_y=1200.0)


def _elevation() -> np.ndarray:
    xs, ys = GRID.axes()
    z = 100.0 + 0.02 * (xs[None, :] - 350.0) + 0.0 * ys[:, None]
    z[8:12, 18:22] += 1.0  # a 2 x 2 m block standing 1 m proud
    z[:3, :3] = np.nan  # unobserved corner
    return z


def _cloud(z: np.ndarray) -> np.ndarray:
    i, j = np.nonzero(np.isfinite(z))
    x, y = GRID.cell_centers(i, j)
    return np.column_stack([x, y, z[i, j]])


def _route(start, ground_a, air, ground_b) -> dict:
    def seg(mode, pts):
        p = np.asarray(pts, float)
        length = float(np.sum(np.hypot(*np.diff(p[:, :2], axis=0).T)))
        return {"mode": mode, "length_m": length, "team_energy_wh": length, "payload_energy_wh": 0.1 * length,
                "points": p.tolist()}  # fmt: skip

    return {
        "start": list(start),
        "feasible": True,
        "reason": None,
        "segments": [seg("ground", ground_a), seg("air", air), seg("ground", ground_b)],
        "transitions": [
            {"kind": "undock", "x": ground_a[-1][0], "y": ground_a[-1][1], "heading_deg": 0.0},
            {"kind": "dock", "x": ground_b[0][0], "y": ground_b[0][1], "heading_deg": 0.0},
        ],
    }


ROUTE_1 = _route((352.0, 1202.0), [(352.0, 1202.0, 100.04), (356.0, 1202.0, 100.12)],
                 [(356.0, 1202.0, 103.0), (362.0, 1206.0, 103.0), (366.0, 1206.0, 103.0)],
                 [(366.0, 1206.0, 100.32), (368.0, 1207.0, 100.36)])  # fmt: skip
ROUTE_2 = _route((352.0, 1208.0), [(352.0, 1208.0, 100.04), (354.0, 1208.0, 100.08)],
                 [(354.0, 1208.0, 103.0), (366.0, 1207.0, 103.0)],
                 [(366.0, 1207.0, 100.32), (368.0, 1207.0, 100.36)])  # fmt: skip
INFEASIBLE = {"start": [351.0, 1209.0], "feasible": False, "reason": "boxed in", "segments": [], "transitions": []}
GOAL = (368.0, 1207.0)


@pytest.fixture
def scene():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        yield MissionScene(server)
    finally:
        server.stop()


@pytest.fixture
def mapped(scene):
    z = _elevation()
    obstacle = np.zeros(GRID.shape, bool)
    obstacle[8:12, 18:22] = True
    scene.show_map(name="far field", grid=GRID, elevation=z, obstacle=obstacle, cloud=_cloud(z))
    return scene


# -- colours and geometry ---------------------------------------------------------------------------------------


def test_cost_to_go_runs_from_yellow_to_blue_purple_with_infeasible_gray():
    rgb = colors.cost_to_go_colors([0.0, 5.0, 10.0, np.inf, np.nan])
    assert tuple(rgb[0]) == YELLOW and tuple(rgb[2]) == PURPLE
    assert tuple(rgb[3]) == GRAY and tuple(rgb[4]) == GRAY
    assert tuple(rgb[1]) == (33, 145, 140)  # viridis' teal in the middle
    assert tuple(colors.cost_to_go_colors([4.0], high=4.0)[0]) == PURPLE


def _cie_lab(rgb) -> np.ndarray:
    """CIE L*a*b* (D65) of sRGB colours (0-255), to measure how far apart two colours look."""
    c = np.asarray(rgb, np.float64) / 255.0
    c = np.where(c > 0.04045, ((c + 0.055) / 1.055) ** 2.4, c / 12.92)
    m = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = c @ m.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > 0.008856, np.cbrt(xyz), 7.787 * xyz + 16 / 116)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], axis=-1)


def test_route_colours_are_red_and_cyan_first_and_never_clash_with_the_layers():
    r, c = colors.route_color(0), colors.route_color(1)
    assert r[0] > 200 and r[1] < 60 and r[2] < 60
    assert c[0] < 30 and c[1] > 200 and c[2] > 200
    assert colors.route_color(6) == colors.route_color(0)
    # every route against every colour a layer can take (cost-to-go scale, infeasible gray, terrain tones)
    layers = np.vstack(
        [
            colors.cost_to_go_colors(np.linspace(0.0, 1.0, 256)),
            [colors.INFEASIBLE_GRAY, colors.TERRAIN_LOW, colors.TERRAIN_HIGH, colors.OBSTACLE_TINT, colors.UNOBSERVED],
        ]
    )
    routes = _cie_lab([*colors.ROUTE_COLORS, colors.REPLAN_GREEN])  # a re-plan in flight among them
    apart = np.linalg.norm(routes[:, None, :] - _cie_lab(layers)[None, :, :], axis=-1)
    assert apart.min() > 35  # CIE76: about 2.3 is a just-noticeable difference
    between = np.linalg.norm(routes[:, None, :] - routes[None, :, :], axis=-1)[np.triu_indices(len(routes), 1)]
    assert between.min() > 40  # and the routes apart from each other


def test_the_palette_gives_the_page_the_views_colours():
    p = colors.palette()
    assert p["routes"][:2] == ["#e61e1e", "#00ffff"] and len(p["routes"]) == len(colors.ROUTE_COLORS)
    assert p["cost_to_go"][0] == colors.hex_color(colors.cost_to_go_colors(np.array([0.0]))[0])  # V = 0: yellow
    assert p["infeasible"] == "#969696" and len(p["elevation"]) == 9


def test_glb_round_trip_keeps_vertices_colours_faces_and_opacity():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    c = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
    back = read_glb(mesh_glb(v, [[0, 1, 2]], c, opacity=0.5, unlit=True))
    np.testing.assert_array_equal(back["positions"], v.astype(np.float32))
    np.testing.assert_array_equal(back["colors"][:, :3], c)
    np.testing.assert_array_equal(back["faces"], [[0, 1, 2]])
    assert back["opacity"] == 0.5
    with pytest.raises(ValueError, match="colors"):
        mesh_glb(v, [[0, 1, 2]], c[:2])
    with pytest.raises(ValueError, match="faces"):
        mesh_glb(v, [[0, 1, 3]], c)


def test_scene_frame_keeps_utm_scale_coordinates_exact_in_float32():
    grid = Grid(rows=100, cols=100, resolution=1.0, origin_x=500_000.0, origin_y=4_000_000.0)
    frame = SceneFrame.around(grid, 120.4)
    assert frame.offset == (500_050.0, 4_000_050.0, 120.0)
    p = np.array([[500_012.3456, 4_000_087.6543, 121.2345]])
    naive = np.abs(p.astype(np.float32).astype(np.float64) - p).max()
    kept = np.abs(frame.to_map(frame.to_scene(p)) - p).max()
    assert naive > 0.01 and kept < 1e-5


def test_block_reduce_ignores_nan_for_means_and_keeps_blocked_blocks_blocked():
    a = np.array([[1.0, 3.0, np.nan, np.nan], [5.0, np.nan, np.nan, np.nan], [2.0, 2.0, 9.0, 7.0]])
    np.testing.assert_array_equal(block_reduce(a, 2, how="mean"), [[3.0, np.nan], [2.0, 8.0]])
    v = np.array([[np.inf, 4.0, np.inf, np.inf], [2.0, np.nan, np.inf, np.inf]])
    np.testing.assert_array_equal(block_reduce(v, 2, how="min"), [[2.0, np.inf]])
    with pytest.raises(ValueError, match="how"):
        block_reduce(a, 2, how="max")


def test_heightfield_leaves_unobserved_ground_as_a_hole():
    z = np.zeros((3, 3))
    z[0, 0] = np.nan
    x, y = np.meshgrid(np.arange(3.0), np.arange(3.0))
    vertices, faces, used = heightfield(x, y, z)
    assert vertices.shape == (9, 3) and faces.shape == (6, 3)  # 3 of the 4 quads
    assert not used[0] and used[1:].all()
    normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    assert (normals[:, 2] > 0).all()  # counter-clockwise seen from above


def test_ray_meets_the_terrain_where_it_first_crosses_it():
    z = _elevation()
    hit = ray_heightfield((360.0, 1205.0, 150.0), (0, 0, -1), GRID, z, fallback_z=100.0)
    assert hit == pytest.approx([360.0, 1205.0, z[10, 20]], abs=1e-3)
    # A slanted ray towards the block hits its top near the edge it reaches first.
    hit = ray_heightfield((352.0, 1205.0, 103.0), (1.0, 0.0, -0.25), GRID, z, fallback_z=100.0)
    assert 359.0 <= hit[0] < 359.6 and hit[2] == pytest.approx(z[10, 18])
    assert ray_heightfield((360.0, 1205.0, 150.0), (0, 0, 1), GRID, z, fallback_z=100.0) is None
    assert ray_heightfield((300.0, 1205.0, 150.0), (0, 0, -1), GRID, z, fallback_z=100.0) is None


def test_air_segments_are_dashed_along_their_length():
    dashes = dashed_segments([[0, 0, 2], [1, 0, 2]], dash_m=0.35, gap_m=0.25)
    np.testing.assert_allclose(dashes[:, :, 0], [[0.0, 0.35], [0.6, 0.95]])
    assert yaw_wxyz(90.0) == pytest.approx((math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)))


# -- the scene through viser's handles ------------------------------------------------------------------------------


def test_map_is_drawn_recentred_in_float32_with_a_holed_terrain_surface(mapped):
    cloud = mapped.nodes["/map/cloud"]
    assert cloud.points.dtype == np.float32 and cloud.precision == "float32"
    assert np.abs(cloud.points).max() < 12.0  # re-centred: the map is 20 x 10 m around its centre
    expected = _cloud(_elevation())
    np.testing.assert_allclose(mapped.frame.to_map(cloud.points), expected, atol=1e-4)
    assert cloud.colors.shape == expected.shape
    high, low = np.argmax(expected[:, 2]), np.argmin(expected[:, 2])
    assert tuple(cloud.colors[high]) != tuple(cloud.colors[low])
    terrain = read_glb(mapped.nodes["/map/terrain"].glb_data)
    xyz = mapped.frame.to_map(terrain["positions"])
    corner = (xyz[:, 0] < 351.5) & (xyz[:, 1] < 1201.5)
    used = np.unique(terrain["faces"])
    assert not np.isin(np.nonzero(corner)[0], used).any()  # the unobserved corner is a hole
    block = (np.abs(xyz[:, 0] - 360.0) < 0.8) & (np.abs(xyz[:, 1] - 1205.0) < 0.8)
    assert terrain["colors"][block, 0].mean() > terrain["colors"][block, 2].mean() + 40  # obstacles tinted red-brown
    # ... filled, in its own colour, by the unobserved surface at the nearest seen height, and said so
    unseen = read_glb(mapped.nodes["/map/unobserved"].glb_data)
    uxyz = mapped.frame.to_map(unseen["positions"][np.unique(unseen["faces"])])
    assert (uxyz[:, 0] < 352.0).all() and (uxyz[:, 1] < 1202.0).all()  # only around the hole
    np.testing.assert_allclose(uxyz[:, 2], 100.0 + 0.02 * (uxyz[:, 0] - 350.0), atol=0.03)
    assert (unseen["colors"][:, :3] == colors.UNOBSERVED).all()
    assert "not observed" in mapped.status.content


def test_glb_vertex_colours_are_linear_as_gltf_requires(scene):
    """glTF's COLOR_0 is linear light: sRGB bytes written as they are render washed out in the browser."""
    import json
    import struct

    data = mesh_glb(np.zeros((2, 3)), np.zeros((0, 3), np.uint32), np.array([[188, 188, 188], [0, 255, 10]], np.uint8))
    json_len = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + json_len])
    colour = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"]]
    assert colour["componentType"] == 5126 and not colour.get("normalized")  # float
    view = doc["bufferViews"][colour["bufferView"]]
    start = 20 + json_len + 8 + view["byteOffset"]
    linear = np.frombuffer(data[start : start + view["byteLength"]], np.float32).reshape(2, 4)
    np.testing.assert_allclose(linear[0, :3], 0.5029, atol=1e-4)  # sRGB 188 is half the light
    np.testing.assert_allclose(linear[1], [0.0, 1.0, 0.003035, 1.0], atol=1e-5)


def test_cost_to_go_layers_show_v_with_the_air_layer_above_the_ground_layer(mapped):
    xs, _ = GRID.axes()
    ground = np.tile(np.abs(xs - 368.25), (GRID.rows, 1))  # 0 Wh at the goal cell (x 368.25)
    ground[:, :10] = np.inf  # cut off from the goal on the ground
    air = ground + 1.0
    air[:, :10] = 20.0
    mapped.show_cost_to_go(ground, air, air_z=103.0)
    g = read_glb(mapped.nodes["/cost_to_go/ground"].glb_data)
    a = read_glb(mapped.nodes["/cost_to_go/air"].glb_data)
    gx = mapped.frame.to_map(g["positions"])
    blocked = gx[:, 0] < 355.0
    assert (g["colors"][blocked, :3] == GRAY).all()
    at_goal = np.argmin(np.abs(gx[:, 0] - 368.25) + 10 * blocked)
    assert tuple(g["colors"][at_goal, :3]) == YELLOW
    az = mapped.frame.to_map(a["positions"])[:, 2]
    assert az == pytest.approx(103.0) and az.min() > gx[:, 2].max()
    assert tuple(a["colors"][np.argmax(mapped.frame.to_map(a["positions"])[:, 0] < 352.0), :3]) == PURPLE
    assert a["opacity"] < 1.0 <= g["opacity"]


def test_toggles_show_and_hide_each_layer(mapped):
    mapped.show_cost_to_go(np.ones(GRID.shape), np.ones(GRID.shape))
    mapped.set_visible("cost_to_go_air", False)
    assert mapped.nodes["/cost_to_go/air"].visible is False and mapped.toggles["cost_to_go_air"].value is False
    assert mapped.nodes["/cost_to_go/ground"].visible is True and mapped.nodes["/map/cloud"].visible is True
    mapped.set_visible("cloud", False)
    mapped.set_visible("cost_to_go_air", True)
    assert mapped.nodes["/map/cloud"].visible is False and mapped.nodes["/cost_to_go/air"].visible is True
    with pytest.raises(ValueError, match="unknown layer"):
        mapped.set_visible("nonsense", True)


def test_routes_goal_starts_and_transitions(mapped):
    mapped.show_plan(GOAL, [ROUTE_1, ROUTE_2, INFEASIBLE])
    nodes = mapped.nodes
    for k in (0, 1):
        assert {f"/plan/routes/{k}/ground", f"/plan/routes/{k}/air", f"/plan/routes/{k}/transitions"} <= set(nodes)
    red, cyan = (tuple(np.reshape(nodes[f"/plan/routes/{k}/ground"].colors, (-1, 3))[0]) for k in (0, 1))
    assert red == colors.route_color(0) and cyan == colors.route_color(1)
    assert tuple(nodes["/plan/starts/1"].color) == colors.route_color(1)
    # Ground solid: one line piece per polyline step; air dashed: more, shorter pieces.
    assert len(nodes["/plan/routes/0/ground"].points) == 2
    air = nodes["/plan/routes/0/air"].points
    assert len(air) > 10 and np.linalg.norm(air[:, 1] - air[:, 0], axis=1).max() <= 0.35 + 1e-5
    verticals = mapped.frame.to_map(nodes["/plan/routes/0/transitions"].points)
    np.testing.assert_allclose(verticals[:, 0, :2], verticals[:, 1, :2])  # vertical
    np.testing.assert_allclose(verticals[:, 0, :2], [[356.0, 1202.0], [366.0, 1206.0]])
    assert (verticals[:, 1, 2] == pytest.approx(103.0)) and (verticals[:, 0, 2] < 101.5).all()
    goal = read_glb(nodes["/plan/goal"].glb_data)
    assert (goal["colors"][:, :3] == 255).all()
    np.testing.assert_allclose(mapped.frame.to_map(goal["positions"]).mean(axis=0)[:2], GOAL, atol=1e-4)
    assert nodes["/plan/starts/2/label"].text == "start 3 ✗"  # short; the page gives the reason
    assert not any(n.startswith("/plan/routes/2") for n in nodes)
    mapped.set_visible("routes", False)
    assert not nodes["/plan/routes/1/air"].visible and not nodes["/plan/goal"].visible


def test_a_replan_in_flight_is_drawn_green_from_the_air_and_highlighted(mapped):
    mapped.show_plan(GOAL, [ROUTE_1])
    air_start = {**ROUTE_1, "start": [360.0, 1205.0], "segments": ROUTE_1["segments"][1:],
                 "transitions": ROUTE_1["transitions"][1:]}  # fmt: skip
    air_start["segments"][0] = {**air_start["segments"][0], "points": [[360.0, 1205.0, 103.0], [366.0, 1206.0, 103.0]]}
    mapped.show_replan(air_start, "re-plan 1")
    air = mapped.nodes["/plan/replan/air"]
    assert tuple(np.asarray(air.colors).reshape(-1, 3)[0]) == colors.REPLAN_GREEN
    (dock,) = mapped.frame.to_map(mapped.nodes["/plan/replan/transitions"].points)
    assert dock[1, 2] == pytest.approx(103.0)  # the dock's vertical reaches the flight it ends, from the air start
    mapped.highlight(REPLAN, "transition", 0)
    np.testing.assert_allclose(mapped.frame.to_map(mapped.nodes["/plan/highlight"].points)[0, :, :2], [[366, 1206]] * 2)
    assert mapped.nodes["/plan/replan/label"].text == "re-plan 1"
    mapped.clear_replan()
    assert not any(n.startswith("/plan/replan") for n in mapped.nodes) and "/plan/routes/0/air" in mapped.nodes


def test_highlight_follows_the_segment_or_transition_being_executed(mapped):
    mapped.show_plan(GOAL, [ROUTE_1])
    mapped.highlight(0, "segment", 1)
    pts = mapped.frame.to_map(mapped.nodes["/plan/highlight"].points)
    np.testing.assert_allclose(pts[0, 0], ROUTE_1["segments"][1]["points"][0], atol=1e-4)
    mapped.highlight(0, "transition", 1)
    pts = mapped.frame.to_map(mapped.nodes["/plan/highlight"].points)
    assert pts.shape == (1, 2, 3) and pts[0, 0, :2] == pytest.approx([366.0, 1206.0])
    mapped.highlight(None)
    assert "/plan/highlight" not in mapped.nodes


def _frame(t, x, *, link="ok", payload_locks=(True, True, False, True), mode="assembled", yaw=30.0):
    modules = []
    for k, name in enumerate(("scout", "rover1", "rover2", "rover3", "rover4", "payload")):
        locks = () if name == "scout" else (True,) if name.startswith("rover") else payload_locks
        modules.append(ModuleTelemetry(name, t, (x + 0.5 * k, 1205.0, 100.2), yaw, (0.0, 0.0, 0.0),
                                       "landed" if name == "scout" else mode, locks, 0.8, 1.0,
                                       link if name == "rover2" else "ok"))  # fmt: skip
    return TeamTelemetry(t, tuple(modules))


def test_live_modules_move_with_models_labels_trails_and_locks(mapped):
    mapped.update_modules(_frame(0.0, 352.0))
    mapped.update_modules(_frame(0.1, 353.0, link="lost"))
    mapped.update_modules(_frame(0.2, 354.0, link="lost", payload_locks=(True, True, True, True), mode="flying"))
    nodes = mapped.nodes
    for name in ("scout", "rover1", "rover2", "rover3", "rover4", "payload"):
        assert {f"/modules/{name}", f"/modules/{name}/model", f"/modules/{name}/label"} <= set(nodes)
        assert f"/trails/{name}/0" in nodes
    payload = nodes["/modules/payload"]
    np.testing.assert_allclose(mapped.frame.to_map(payload.position), [356.5, 1205.0, 100.2], atol=1e-4)
    np.testing.assert_allclose(payload.wxyz, yaw_wxyz(30.0), atol=1e-6)
    trail = mapped.frame.to_map(nodes["/trails/payload/0"].points)
    np.testing.assert_allclose(trail[:, 0, 0], [354.5, 355.5], atol=1e-4)  # 1 m steps, oldest first
    assert [tuple(nodes[f"/modules/payload/lock{k}"].color) for k in range(1, 5)] == [LOCK_ON] * 4
    assert nodes["/modules/rover2/label"].text == "R2 80% LINK! ✈" and nodes["/modules/rover2/label"].visible
    widths = {}
    for name in ("scout", "rover1", "payload"):  # each kind has its own model, sized as in the paper
        p = read_glb(nodes[f"/modules/{name}/model"].glb_data)["positions"]
        widths[name] = float(p[:, 0].max() - p[:, 0].min())
    assert 0.4 <= widths["scout"] < 0.7 and 0.5 <= widths["rover1"] < 0.7 and widths["payload"] >= 0.9
    mapped.update_modules(_frame(0.3, 355.0, payload_locks=(False, True, True, True)))
    assert tuple(nodes["/modules/payload/lock1"].color) == LOCK_OFF
    assert nodes["/modules/payload/label"].text.startswith("HARP ")  # the assembled vehicle
    # rovers 3 and 4 stand within 1.2 m of the payload: its label speaks for them (their lowest charge)
    assert not nodes["/modules/rover3/label"].visible and not nodes["/modules/rover4/label"].visible
    assert nodes["/modules/rover1/label"].visible and nodes["/modules/payload/label"].text == "HARP 80%·R80%"
    mapped.update_modules(_frame(0.4, 355.0, link="lost"))
    assert nodes["/modules/rover2/label"].visible  # a lost link shows whatever stands near
    # labels stay short, so modules standing together do not bury each other's
    assert all(len(nodes[f"/modules/{n}/label"].text) <= 14 for n in ("scout", "rover2", "payload"))
    assert mapped.live_updates == 5


def test_grid_steps_scale_bar_and_north_arrow_are_exact():
    assert [nice_step(s) for s in (18.0, 100.0, 0.7, 42.0, 0.0)] == [2.0, 10.0, 0.1, 5.0, 1.0]
    np.testing.assert_allclose(north_arrow(1.0, 2.0, 0.5, 2.0)[0], [[1.0, 2.0, 0.5], [1.0, 4.0, 0.5]])  # points +y
    np.testing.assert_allclose(north_arrow(1.0, 2.0, 0.5, 2.0)[1, 1], [0.7, 3.4, 0.5])  # a head stroke
    bar = scale_bar(0.0, -1.0, 0.0, 5.0)
    np.testing.assert_allclose(bar[0], [[0.0, -1.0, 0.0], [5.0, -1.0, 0.0]])  # 5 m east
    assert bar.shape == (3, 2, 3)


def test_the_map_has_a_grid_a_scale_and_north_and_they_toggle(scene):
    z = _elevation()
    scene.show_map(name="geo field", grid=GRID, elevation=z, cloud=_cloud(z), geo_referenced=True)
    nodes = scene.nodes
    assert {"/map/grid", "/map/scale", "/map/scale/label", "/map/north", "/map/north/label"} <= set(nodes)
    step = nice_step(max(GRID.extent[1] - GRID.extent[0], GRID.extent[3] - GRID.extent[2]))
    assert nodes["/map/grid"].cell_size == step and nodes["/map/north/label"].text == "N"
    assert nodes["/map/scale/label"].text.endswith(" m") and f"Grid {step:g} m cells" in scene.status.content
    assert "Cloud colour: elevation" in scene.status.content
    scene.set_visible("grid", False)
    assert not nodes["/map/grid"].visible and not nodes["/map/north/label"].visible
    scene.show_map(name="local field", grid=GRID, elevation=z)  # no geo-reference: +y, not north
    assert scene.nodes["/map/north/label"].text == "+y" and "no geo-reference" in scene.status.content


def test_clicking_the_terrain_picks_the_goal_then_a_start(mapped):
    picks = []
    mapped.pick_listeners.append(picks.append)
    assert mapped.pick_ray((360.0, 5.0, 50.0), (0, 0, -1)) is None  # picking is off
    mapped.set_pick_target("goal")
    assert mapped.pick_buttons.value == "goal"
    origin = mapped.frame.to_scene([366.25, 1206.75, 140.0])  # rays arrive in the scene frame
    pick = mapped.pick_ray(origin, (0.0, 0.0, -1.0))
    assert pick is not None and pick.target == "goal"
    assert (pick.x, pick.y) == pytest.approx((366.25, 1206.75), abs=0.01)
    assert pick.z == pytest.approx(_elevation()[13, 32])
    assert picks == [pick] and mapped.pick_target is None and mapped.pick_buttons.value == "off"
    mapped.set_pick_target("start")
    assert mapped.pick_ray(mapped.frame.to_scene([300.0, 1206.0, 140.0]), (0, 0, -1)) is None  # off the map
    assert mapped.pick_target == "start"
    with pytest.raises(ValueError, match="pick target"):
        mapped.set_pick_target("somewhere")


def test_map_names_reach_the_view_as_text_not_markdown():
    from backend.viewer.scene import markdown_text

    assert markdown_text("![x](http://evil/t.png)") == r"\!\[x\]\(http://evil/t\.png\)"
    assert markdown_text("<img src=x>\nfield_1") == r"\<img src=x\> field\_1"
    assert markdown_text("Field course 2") == "Field course 2"


def test_what_stands_there_and_the_fence_are_layers_of_their_own(scene):
    from planner.fence import Fence, Zone

    z = np.full(GRID.shape, 100.0)
    surface = z.copy()
    surface[8:12, 18:22] = 104.0  # a 4 m block; the rest is bare ground
    scene.show_map(name="walled field", grid=GRID, elevation=z, surface=surface)
    mesh = read_glb(scene.nodes["/map/surface"].glb_data)
    xyz = scene.frame.to_map(mesh["positions"][np.unique(mesh["faces"])])
    assert xyz[:, 2].max() == pytest.approx(104.0, abs=1e-3)
    assert (np.abs(xyz[:, 0] - 360.0) <= 2.5).all() and (np.abs(xyz[:, 1] - 1205.0) <= 2.5).all()  # only there
    assert "up to 4.0 m over the ground" in scene.status.content
    box = np.array([[352.0, 1202.0], [356.0, 1202.0], [356.0, 1206.0], [352.0, 1206.0]])
    site = np.array([[350.5, 1200.5], [369.5, 1200.5], [369.5, 1209.5], [350.5, 1209.5]])
    scene.show_fence(Fence(Zone("keep_in", site, 30.0), (Zone("keep_out", box, None, "crane"),)))
    keep_in, keep_out = scene.nodes["/map/fence/0"], scene.nodes["/map/fence/1"]
    top = scene.frame.to_map(keep_out.points.reshape(-1, 3))[:, 2].max()
    assert top == pytest.approx(115.0, abs=1e-3)  # no ceiling: drawn 15 m up
    assert scene.frame.to_map(keep_in.points.reshape(-1, 3))[:, 2].max() == pytest.approx(130.0, abs=1e-3)
    assert scene.nodes["/map/fence/1/label"].text == "keep-out 'crane': no ceiling"
    scene.set_visible("fence", False)
    assert keep_out.visible is False and scene.nodes["/map/surface"].visible is True
    scene.show_fence(None)
    assert "/map/fence/0" not in scene.nodes
