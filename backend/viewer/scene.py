"""The 3-D scene of a map, a plan and a live mission, drawn with viser (paper, Fig. 4).

Scene nodes (names are stable: tests and the browser's ``window.__viserSceneTree`` use them):

- ``/map/cloud``: the scout's display cloud coloured by elevation (float32, re-centred);
  ``/map/terrain``: the terrain surface (holes where unobserved, obstacles tinted red-brown).
- ``/cost_to_go/ground`` and ``/cost_to_go/air``: ``V`` of the ground and air layers, yellow (low) to
  blue-purple (high), infeasible gray; the air layer is drawn above the ground layer at flight height.
- ``/plan/goal``: white diamond. ``/plan/starts/<k>`` (+ ``/label``): start ``k`` in its route colour.
  ``/plan/routes/<k>/ground`` (solid), ``/plan/routes/<k>/air`` (dashed), ``/plan/routes/<k>/transitions``
  (vertical segments between the layers); red, cyan, orange for the first three starts.
- ``/plan/highlight``: the mission's current segment (or transition), white and thicker.
- ``/modules/<name>`` (frame, moved by telemetry) with ``/model``, ``/label`` and ``/lock<k>`` children;
  ``/trails/<name>/<chunk>``: the path each module has flown or driven.
- ``/picks/pending``: the last point picked on the terrain.

All coordinates given to this class are map-frame metres; it converts them to its :class:`SceneFrame`.
Methods may be called from any thread (viser queues messages under its own lock); a re-entrant lock keeps
one drawing operation whole.
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import viser
from numpy.typing import NDArray

from backend.viewer import colors
from backend.viewer.geometry import (
    SceneFrame,
    block_centers,
    block_reduce,
    dashed_segments,
    fill_nan,
    heightfield,
    mesh_stride,
    nice_step,
    north_arrow,
    observed_quads,
    octahedron,
    polyline_segments,
    ray_heightfield,
    scale_bar,
    yaw_wxyz,
)
from backend.viewer.glb import mesh_glb
from backend.viewer.models import PAYLOAD_LOCKS_M, model_for
from fleet.telemetry import TeamTelemetry
from planner.fence import Fence
from planner.grid import Grid

FloatArray = NDArray[np.float64]
PickTarget = Literal["goal", "start", "fence"]
PICK_TARGETS: tuple[str, ...] = ("goal", "start", "fence")
LAYERS: tuple[str, ...] = (
    "cloud", "terrain", "surface", "fence", "basemap", "grid", "cost_to_go_ground", "cost_to_go_air", "routes",
    "trails", "labels",
)  # fmt: skip
LAYER_TITLES = {
    "cloud": "Point cloud",
    "terrain": "Terrain surface",
    "surface": "What stands there (surface model)",
    "fence": "Geofence",
    "basemap": "Basemap imagery",
    "grid": "Grid, scale bar, north",
    "cost_to_go_ground": "Cost-to-go: ground layer",
    "cost_to_go_air": "Cost-to-go: air layer",
    "routes": "Routes, goal, starts",
    "trails": "Module trails",
    "labels": "Module labels",
}
GROUND_LAYER_LIFT_M = 0.03
ROUTE_LIFT_M = 0.08
AIR_LAYER_CLEARANCE_M = 2.0
TRAIL_STEP_M = 0.05
TRAIL_CHUNK = 64
MAX_TRAIL_CHUNKS = 400
STANDING_M = 0.3
"""The surface layer draws what stands at least this high over the ground (m): walls, crowns, roofs."""
SURFACE_RGB: tuple[int, int, int] = (120, 150, 90)
KEEP_IN_RGB: tuple[int, int, int] = (60, 200, 90)
KEEP_OUT_RGB: tuple[int, int, int] = (230, 60, 50)
UNBOUNDED_FENCE_M = 15.0
"""How high a keep-out without a ceiling is drawn (m above its ground): it has no top."""
LOCK_ON: tuple[int, int, int] = (40, 220, 70)
LOCK_OFF: tuple[int, int, int] = (220, 50, 40)


@dataclass(frozen=True)
class Pick:
    """A point picked on the terrain (map-frame metres) and what it is for."""

    target: PickTarget
    x: float
    y: float
    z: float
    client_id: int | None = None
    """The viser client that clicked (None: not a click in a browser)."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "type": "pick",
            "target": self.target,
            "x": round(self.x, 3),
            "y": round(self.y, 3),
            "z": round(self.z, 3),
        }


@dataclass
class _Terrain:
    grid: Grid
    elevation: FloatArray
    fallback_z: float

    def ground_z(self, x: float, y: float) -> float:
        return self.grid.value_at(self.elevation, x, y, self.fallback_z)


@dataclass
class _Module:
    frame: Any
    label: Any
    locks: list[Any]
    lock_state: tuple[bool, ...] = ()
    label_text: str = ""
    trail: list[NDArray[np.float32]] = field(default_factory=list)
    last_trail_point: FloatArray | None = None
    chunks: int = 0
    hidden_label: bool = False


class MissionScene:
    """What one viser server shows: map layers, a plan's routes, live modules; toggles and terrain picking."""

    def __init__(self, server: viser.ViserServer, *, title: str = "HARP mission control: 3-D view") -> None:
        self.server = server
        self.frame = SceneFrame()
        self.nodes: dict[str, Any] = {}
        self.visible: dict[str, bool] = dict.fromkeys(LAYERS, True)
        self.terrain: _Terrain | None = None
        self.air_z: float | None = None
        self.routes: dict[int, dict[str, Any]] = {}
        self.modules: dict[str, _Module] = {}
        self.pick_target: PickTarget | None = None
        self.pick_listeners: list[Callable[[Pick], None]] = []
        self.last_pick: Pick | None = None
        self.live_updates = 0
        self._update_times: list[float] = []
        self._lock = threading.RLock()
        self._highlighted: tuple[int, str, int] | None = None
        self._layer_groups: dict[str, list[str]] = {name: [] for name in LAYERS}
        self.map_serial = 0
        """Counts the maps drawn: work that finishes late (basemap tiles) checks its map is still the one shown."""
        self._map_status = ""
        self._floor_z = 0.0
        server.scene.set_up_direction("+z")
        server.scene.configure_default_lights(enabled=True, cast_shadow=False)  # shadows halve a laptop's frame rate
        server.gui.configure_theme(
            dark_mode=True, show_logo=False, show_share_button=False, control_layout="floating", control_width="small"
        )
        self._build_gui(title)

    # -- GUI: toggles, picking, legend -----------------------------------------------------------------------

    def _build_gui(self, title: str) -> None:
        gui = self.server.gui
        self.status = gui.add_markdown(f"**{title}**  \nNo map shown yet.")
        with gui.add_folder("Layers"):
            self.toggles = {}
            for name in LAYERS:
                box = gui.add_checkbox(LAYER_TITLES[name], initial_value=True)
                box.on_update(lambda event, layer=name: self._apply_visibility(layer, bool(event.target.value)))
                self.toggles[name] = box
            self.toggles["basemap"].visible = False  # offered once a map has imagery under it
        with gui.add_folder("Pick on the terrain"):
            self.pick_buttons = gui.add_button_group("Click sets", ("off", *PICK_TARGETS))
            self.pick_buttons.on_click(lambda event: self._on_pick_button(event.target.value))
            self.pick_info = gui.add_markdown("Choose *goal* or *start*, then click the terrain.")
        with gui.add_folder("Legend", expand_by_default=False):
            gui.add_markdown(
                "Cost-to-go V: **yellow** low, **blue-purple** high, **gray** infeasible.  \n"
                "Routes: start 1 **red**, 2 **cyan**, 3 **orange**; solid = ground, dashed = air, "
                "vertical = undock/dock.  \nGoal: **white diamond**. Current segment: **white**."
            )

    def set_visible(self, layer: str, visible: bool) -> None:
        """Show or hide one layer group (also ticks its checkbox in the view's panel)."""
        if layer not in self.visible:
            raise ValueError(f"unknown layer {layer!r}; layers are {', '.join(LAYERS)}")
        self._apply_visibility(layer, visible)
        self.toggles[layer].value = visible

    def _apply_visibility(self, layer: str, visible: bool) -> None:
        with self._lock:
            self.visible[layer] = visible
            for name in self._layer_groups[layer]:
                node = self.nodes.get(name)
                if node is not None:
                    node.visible = visible
            if layer == "labels":
                for module in self.modules.values():
                    module.label.visible = visible and not module.hidden_label

    def _put(self, name: str, handle: Any, layer: str | None = None) -> Any:
        # A node added under an existing name replaces it in viser; the old handle is just forgotten.
        self.nodes[name] = handle
        if layer is not None:
            if name not in self._layer_groups[layer]:
                self._layer_groups[layer].append(name)
            handle.visible = self.visible[layer]
        return handle

    def _remove_prefix(self, prefix: str) -> None:
        doomed = [n for n in self.nodes if n == prefix or n.startswith(prefix + "/")]
        for name in sorted(doomed, key=len, reverse=True):  # children before their parents
            self.nodes.pop(name).remove()
        for group in self._layer_groups.values():
            group[:] = [n for n in group if not (n == prefix or n.startswith(prefix + "/"))]

    # -- map -------------------------------------------------------------------------------------------------

    def show_map(
        self,
        *,
        name: str,
        grid: Grid,
        elevation: FloatArray,
        obstacle: NDArray[np.bool_] | None = None,
        cloud: NDArray[np.floating] | None = None,
        geo_referenced: bool = False,
        surface: FloatArray | None = None,
    ) -> None:
        """Draw a terrain map (replacing whatever was shown): its cloud, its ground, what stands on it (the
        ``surface`` model, where it rises :data:`STANDING_M` over the ground), and the ground context (grid,
        scale bar, north arrow: ``geo_referenced`` maps have ENU axes, so ``+y`` is north)."""
        elevation = np.asarray(elevation, dtype=np.float64)
        if elevation.shape != grid.shape:
            raise ValueError(f"elevation must be {grid.shape}, got {elevation.shape}")
        finite = elevation[np.isfinite(elevation)]
        fallback = float(np.median(finite)) if finite.size else 0.0
        with self._lock:
            for prefix in ("/map", "/cost_to_go", "/plan", "/picks", "/modules", "/trails"):
                self._remove_prefix(prefix)
            self.routes.clear()
            self.modules.clear()
            self.air_z = None
            self._highlighted = None
            self.frame = SceneFrame.around(grid, fallback)
            self.terrain = _Terrain(grid, elevation, fallback)
            self.map_serial += 1
            self.toggles["basemap"].visible = False
            legend = ""
            if cloud is not None and len(cloud):
                pts = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
                low, high = (float(q) for q in np.percentile(pts[:, 2], [2.0, 98.0]))
                legend = f"  \nCloud colour: elevation, **blue** {low:.2f} m to **red** {high:.2f} m"
                self._put(
                    "/map/cloud",
                    self.server.scene.add_point_cloud(
                        "/map/cloud",
                        self.frame.to_scene(pts),
                        colors.elevation_colors(pts[:, 2]),
                        point_size=max(0.02, 0.6 * grid.resolution),
                        point_shape="circle",
                        precision="float32",
                    ),
                    "cloud",
                )
            stride = mesh_stride(grid)
            x, y = block_centers(grid, stride)
            z = block_reduce(elevation, stride, how="mean")
            vertices, faces, _ = heightfield(x, y, z)
            obstacle_blocks = None
            if obstacle is not None:
                obstacle_blocks = block_reduce(np.asarray(obstacle, dtype=np.float64), stride, how="mean") > 0.5
            rgb = colors.terrain_colors(z, obstacle_blocks).reshape(-1, 3)
            glb = mesh_glb(self.frame.to_scene(vertices), faces, rgb)
            terrain_node = self.server.scene.add_glb("/map/terrain", glb, cast_shadow=False)
            self._put("/map/terrain", terrain_node, "terrain")
            legend += self._show_unobserved(x, y, z)
            if surface is not None and surface.shape == grid.shape:
                legend += self._show_surface(x, y, z, block_reduce(-np.asarray(surface), stride, how="min"))
            context = self._show_ground_context(grid, elevation, geo_referenced)
            self._map_status = (
                f"**Map:** {markdown_text(name)}  \n{grid.rows} x {grid.cols} cells of {grid.resolution:g} m"
                f"{legend}  \n{context}"
            )
            self.status.content = self._map_status
            self._aim_camera(grid, fallback)

    def _show_unobserved(self, x: FloatArray, y: FloatArray, z: FloatArray) -> str:
        """Ground the scan did not see, drawn dark at the nearest seen height: a sparse scan (a few ground
        returns under canopy) still shows where its map lies, and never passes for measured ground."""
        seen = observed_quads(z)
        if seen.all() or not np.isfinite(z).any():
            return ""
        vertices, faces, _ = heightfield(x, y, fill_nan(z), quads=~seen)
        rgb = np.tile(np.asarray(colors.UNOBSERVED, np.uint8), (len(vertices), 1))
        glb = mesh_glb(self.frame.to_scene(vertices), faces, rgb)
        self._put("/map/unobserved", self.server.scene.add_glb("/map/unobserved", glb, cast_shadow=False), "terrain")
        return f"  \n**Dark slate:** not observed ({100 * (1 - seen.mean()):.0f} %), drawn at the nearest seen height"

    def _show_surface(self, x: FloatArray, y: FloatArray, ground: FloatArray, negated_top: FloatArray) -> str:
        """The surface model where it stands over the ground (block maxima: a thin wall is not averaged away)."""
        top = np.where(np.isfinite(negated_top), -negated_top, np.nan)
        with np.errstate(invalid="ignore"):
            standing = top - ground >= STANDING_M
        quads = standing[:-1, :-1] | standing[:-1, 1:] | standing[1:, :-1] | standing[1:, 1:]
        quads &= observed_quads(np.where(np.isfinite(top), top, ground))
        if not quads.any():
            return ""
        vertices, faces, _ = heightfield(x, y, np.where(np.isfinite(top), top, ground), quads=quads)
        rgb = np.tile(np.asarray(SURFACE_RGB, np.uint8), (len(vertices), 1))
        glb = mesh_glb(self.frame.to_scene(vertices), faces, rgb, opacity=0.7)
        self._put("/map/surface", self.server.scene.add_glb("/map/surface", glb, cast_shadow=False), "surface")
        tallest = float(np.nanmax(np.where(standing, top - ground, np.nan)))
        return f"  \n**Olive:** what stands there, up to {tallest:.1f} m over the ground"

    def show_fence(self, fence: Fence | None) -> None:
        """Draw the site's geofence (replacing the one shown): the keep-in green, keep-outs red, each polygon
        at the ground and at its ceiling with posts at its corners (a keep-out without a ceiling is drawn
        :data:`UNBOUNDED_FENCE_M` high and says so)."""
        with self._lock:
            self._remove_prefix("/map/fence")
            if self.terrain is None or not fence:
                return
            for k, zone in enumerate(fence.zones):
                ground = np.array([self.terrain.ground_z(float(x), float(y)) for x, y in zone.vertices])
                height = zone.ceiling_m if zone.ceiling_m is not None else UNBOUNDED_FENCE_M
                ring = np.column_stack([zone.vertices, ground])
                top = ring + np.array([0.0, 0.0, height])
                segments = [np.stack([ring, np.roll(ring, -1, axis=0)], axis=1)]
                segments += [np.stack([top, np.roll(top, -1, axis=0)], axis=1), np.stack([ring, top], axis=1)]
                rgb = KEEP_IN_RGB if zone.kind == "keep_in" else KEEP_OUT_RGB
                name = f"/map/fence/{k}"
                lines = self.server.scene.add_line_segments(
                    name, self.frame.to_scene(np.concatenate(segments)), rgb, thickness=0.08
                )
                self._put(name, lines, "fence")
                ceiling = f"{zone.ceiling_m:g} m" if zone.ceiling_m is not None else "no ceiling"
                where = tuple(float(v) for v in self.frame.to_scene(list(top[0])))
                label = self.server.scene.add_label(f"{name}/label", f"{zone.label}: {ceiling}", position=where)
                self._put(f"{name}/label", label, "fence")

    def _show_ground_context(self, grid: Grid, elevation: FloatArray, geo_referenced: bool) -> str:
        """A grid of 1-2-5 metre cells under the map, a scale bar along its south edge and a north arrow at its
        north-west corner (``+y``: north in a geo-referenced map's ENU frame); returns the legend's words."""
        x0, x1, y0, y1 = grid.extent
        finite = elevation[np.isfinite(elevation)]
        self._floor_z = float(finite.min()) if finite.size else self.frame.offset[2]
        z = self._floor_z - 0.02
        step = nice_step(max(x1 - x0, y1 - y0))
        width, height = math.ceil((x1 - x0) / step) * step, math.ceil((y1 - y0) / step) * step
        centre = self.frame.to_scene([(x0 + x1) / 2, (y0 + y1) / 2, z])
        node = self.server.scene.add_grid(
            "/map/grid", width, height, cell_size=step, section_size=5 * step, position=centre,
            cell_color=(90, 96, 108), section_color=(150, 156, 168),
        )  # fmt: skip
        self._put("/map/grid", node, "grid")
        bar_m = step * max(1, round(0.25 * (x1 - x0) / step))
        self._lines("/map/scale", scale_bar(x0, y0 - 0.6 * step, z, bar_m), "grid")
        self._ground_label("/map/scale/label", f"{bar_m:g} m", (x0 + bar_m / 2, y0 - 0.8 * step, z), "top-center")
        self._lines("/map/north", north_arrow(x0 - 0.8 * step, y1 - 1.5 * step, z, 1.5 * step), "grid")
        north = "N" if geo_referenced else "+y"
        self._ground_label("/map/north/label", north, (x0 - 0.8 * step, y1 + 0.1 * step, z), "bottom-center")
        heading = "north up (+y)" if geo_referenced else "+y up (no geo-reference: no north)"
        return f"Grid {step:g} m cells, {5 * step:g} m sections; scale bar {bar_m:g} m; {heading}"

    def show_basemap(self, map_serial: int, image: NDArray[np.uint8] | None, note: str) -> None:
        """Lay imagery from :mod:`backend.viewer.basemap` (row 0 along the south edge) just under the lowest
        ground of the map drawn as ``map_serial``, or with ``image`` None only say why there is none; ``note`` (source,
        attribution, or the failure) joins the view's status. Nothing is drawn if another map is shown by now."""
        with self._lock:
            if self.terrain is None or map_serial != self.map_serial:
                return
            if image is not None:
                x0, x1, y0, y1 = self.terrain.grid.extent
                centre = self.frame.to_scene([(x0 + x1) / 2, (y0 + y1) / 2, self._floor_z - 0.04])
                node = self.server.scene.add_image(
                    "/map/basemap", image, x1 - x0, y1 - y0, position=centre, cast_shadow=False, receive_shadow=False
                )
                self._put("/map/basemap", node, "basemap")
                self.toggles["basemap"].visible = True
            self.status.content = f"{self._map_status}  \n{markdown_text(note)}"

    def _lines(self, name: str, segments_m: FloatArray, layer: str) -> None:
        white = (255, 255, 255)
        handle = self.server.scene.add_line_segments(name, self.frame.to_scene(segments_m), white, thickness=0.06)
        self._put(name, handle, layer)

    def _ground_label(self, name: str, text: str, xyz_m: tuple[float, float, float], anchor: Any) -> None:
        position = tuple(float(v) for v in self.frame.to_scene(list(xyz_m)))
        self._put(name, self.server.scene.add_label(name, text, position=position, anchor=anchor), "grid")

    def _aim_camera(self, grid: Grid, ground_z: float) -> None:
        x0, x1, y0, y1 = grid.extent
        span = max(x1 - x0, y1 - y0, 1.0)
        # Aim a little right of the centre: viser's panel floats over the right side of the view.
        centre = self.frame.to_scene([(x0 + x1) / 2 + 0.2 * span, (y0 + y1) / 2, ground_z])
        eye = centre + np.array([-0.05 * span, -0.8 * span, 0.58 * span], dtype=np.float32)
        self.server.initial_camera.look_at = tuple(float(v) for v in centre)
        self.server.initial_camera.position = tuple(float(v) for v in eye)
        for client in self.server.get_clients().values():
            client.camera.position = eye  # moving the camera drags look_at along: set look_at after it
            client.camera.look_at = centre

    def _require_map(self) -> _Terrain:
        if self.terrain is None:
            raise ValueError("show a map first")
        return self.terrain

    # -- cost-to-go layers -------------------------------------------------------------------------------------

    def show_cost_to_go(self, ground: FloatArray, air: FloatArray | None, *, air_z: float | None = None) -> None:
        """Draw ``V`` of the ground layer on the terrain and of the air layer above it (Wh, inf/NaN infeasible).

        ``air_z`` is the air layer's height (map frame); default: 2 m above the highest ground.
        """
        terrain = self._require_map()
        grid = terrain.grid
        layers = {"ground": np.asarray(ground, dtype=np.float64)}
        if air is not None:
            layers["air"] = np.asarray(air, dtype=np.float64)
        for key, values in layers.items():
            if values.shape != grid.shape:
                raise ValueError(f"the {key} layer must be {grid.shape}, got {values.shape}")
        finite = [v[np.isfinite(v)] for v in layers.values()]
        high = max((float(f.max()) for f in finite if f.size), default=1.0)
        stride = mesh_stride(grid)
        x, y = block_centers(grid, stride)
        ground_z = block_reduce(fill_nan(terrain.elevation), stride, how="mean") + GROUND_LAYER_LIFT_M
        top = float(np.nanmax(terrain.elevation)) if np.isfinite(terrain.elevation).any() else terrain.fallback_z
        with self._lock:
            self._remove_prefix("/cost_to_go")
            self.air_z = float(air_z) if air_z is not None else top + AIR_LAYER_CLEARANCE_M
            for key, values in layers.items():
                v = block_reduce(values, stride, how="min")
                z = ground_z if key == "ground" else np.full_like(ground_z, self.air_z)
                vertices, faces, _ = heightfield(x, y, z)
                rgb = colors.cost_to_go_colors(v, high).reshape(-1, 3)
                opacity = 1.0 if key == "ground" else 0.55
                glb = mesh_glb(self.frame.to_scene(vertices), faces, rgb, opacity=opacity, unlit=True)
                name = f"/cost_to_go/{key}"
                self._put(
                    name,
                    self.server.scene.add_glb(name, glb, cast_shadow=False, receive_shadow=False),
                    f"cost_to_go_{key}",
                )

    def clear_plan(self) -> None:
        """Remove the cost-to-go layers, the goal, starts and routes (the map stays)."""
        with self._lock:
            self._remove_prefix("/cost_to_go")
            self._remove_prefix("/plan")
            self.routes.clear()
            self.air_z = None
            self._highlighted = None

    # -- plan: goal, starts, routes ------------------------------------------------------------------------------

    def show_plan(self, goal: Sequence[float], routes: Sequence[dict[str, Any]]) -> None:
        """Draw the goal and every route (``planner.route.Route.to_dict()`` dicts, one per start)."""
        terrain = self._require_map()
        with self._lock:
            self._remove_prefix("/plan")
            self.routes.clear()
            self._highlighted = None
            gx, gy = float(goal[0]), float(goal[1])
            v, f = octahedron(0.35, 0.5)
            centre = np.array([gx, gy, terrain.ground_z(gx, gy) + 0.6])
            glb = mesh_glb(self.frame.to_scene(v + centre), f, np.tile(colors.GOAL_WHITE, (len(v), 1)))
            self._put("/plan/goal", self.server.scene.add_glb("/plan/goal", glb), "routes")
            for k, route in enumerate(routes):
                self.show_route(k, route)

    def show_route(self, index: int, route: dict[str, Any]) -> None:
        """Draw (or redraw) the route of start ``index``: ground solid, air dashed, transitions vertical."""
        terrain = self._require_map()
        color = colors.route_color(index)
        sx, sy = (float(v) for v in route["start"])
        base = f"/plan/routes/{index}"
        with self._lock:
            self._remove_prefix(base)
            self._remove_prefix(f"/plan/starts/{index}")
            self.routes[index] = route
            start = self.frame.to_scene([sx, sy, terrain.ground_z(sx, sy) + 0.25])
            sphere = self.server.scene.add_icosphere(f"/plan/starts/{index}", radius=0.22, color=color, position=start)
            self._put(f"/plan/starts/{index}", sphere, "routes")
            text = f"start {index + 1}" + ("" if route.get("feasible") else " ✗")  # why: on the page
            label = self.server.scene.add_label(f"/plan/starts/{index}/label", text, position=(0.0, 0.0, 0.35))
            self._put(f"/plan/starts/{index}/label", label)
            if route.get("feasible"):
                self._draw_route_lines(base, route, color)

    def show_replan(self, route: dict[str, Any], label: str) -> None:
        """Draw the shown mission's route as re-planned in flight (green, from where the team was; replaces an
        earlier re-plan); the current-segment highlight follows it (:data:`REPLAN`)."""
        self._require_map()
        with self._lock:
            self._remove_prefix("/plan/replan")
            self.routes[REPLAN] = route
            self._draw_route_lines("/plan/replan", route, colors.REPLAN_GREEN)
            sx, sy = (float(v) for v in route["start"])
            z = float(np.asarray(route["segments"][0]["points"], dtype=np.float64)[0, 2]) if route["segments"] else 0.0
            mark = self.server.scene.add_label(
                "/plan/replan/label", label, position=tuple(float(v) for v in self.frame.to_scene([sx, sy, z + 0.6]))
            )
            self._put("/plan/replan/label", mark, "routes")

    def show_survey(self, waypoints_m: Sequence[Sequence[float]], home_m: Sequence[float], altitude_m: float) -> None:
        """Draw a survey's lines (``(M, 2)`` m) at its altitude above the scout's home, from home and back,
        with the home marked: what the scout flies, beside its trail."""
        terrain = self._require_map()
        hx, hy = (float(v) for v in home_m)
        z = terrain.ground_z(hx, hy) + float(altitude_m)
        xy = np.vstack([[hx, hy], np.asarray(waypoints_m, dtype=np.float64).reshape(-1, 2), [hx, hy]])
        path = np.column_stack([xy, np.full(len(xy), z)])
        with self._lock:
            self._remove_prefix("/plan")
            self.routes.clear()
            segs = self.frame.to_scene(np.stack([path[:-1], path[1:]], axis=1))
            lines = self.server.scene.add_line_segments("/plan/survey", segs, colors.SURVEY_CYAN, thickness=0.04)
            self._put("/plan/survey", lines, "routes")
            home = self.frame.to_scene([hx, hy, terrain.ground_z(hx, hy) + 0.2])
            mark = self.server.scene.add_icosphere("/plan/survey/home", radius=0.18, color=colors.SURVEY_CYAN,
                                                   position=home)  # fmt: skip
            self._put("/plan/survey/home", mark, "routes")
            label = self.server.scene.add_label("/plan/survey/home/label", "survey home", position=(0.0, 0.0, 0.35))
            self._put("/plan/survey/home/label", label, "routes")

    def clear_replan(self) -> None:
        with self._lock:
            self._remove_prefix("/plan/replan")
            self.routes.pop(REPLAN, None)

    def _draw_route_lines(self, base: str, route: dict[str, Any], color: tuple[int, int, int]) -> None:
        """A route's lines under ``base``: ground solid, air dashed, transitions vertical."""
        with self._lock:
            ground, air = [], []
            for seg in route["segments"]:
                pts = np.asarray(seg["points"], dtype=np.float64).reshape(-1, 3)
                if seg["mode"] == "ground":
                    ground.append(polyline_segments(pts + np.array([0.0, 0.0, ROUTE_LIFT_M])))
                else:
                    air.append(dashed_segments(pts))
            for mode, parts, thickness in (("ground", ground, 0.1), ("air", air, 0.08)):
                if parts:
                    segs = np.concatenate(parts)
                    name = f"{base}/{mode}"
                    handle = self.server.scene.add_line_segments(
                        name, self.frame.to_scene(segs), color, thickness=thickness
                    )
                    self._put(name, handle, "routes")
            verticals = self._transition_segments(route)
            if len(verticals):
                name = f"{base}/transitions"
                handle = self.server.scene.add_line_segments(
                    name, self.frame.to_scene(verticals), color, thickness=0.06
                )
                self._put(name, handle, "routes")

    def _transition_segments(self, route: dict[str, Any]) -> FloatArray:
        """One vertical ``(2, 3)`` segment per transition, from the ground up to the adjacent flight's height."""
        terrain = self._require_map()
        segments = route.get("segments", [])
        transitions = route.get("transitions", [])
        # a route re-planned in flight starts in the air: its first transition is a dock
        start_mode = (
            "air"
            if segments and segments[0]["mode"] == "air" and transitions[:1] and transitions[0]["kind"] == "dock"
            else "ground"
        )
        out = []
        for k, t in enumerate(transitions):
            x, y = float(t["x"]), float(t["y"])
            z_air = self._transition_air_z(segments, k, t["kind"], start_mode)
            out.append([[x, y, terrain.ground_z(x, y) + ROUTE_LIFT_M], [x, y, z_air]])
        return np.asarray(out, dtype=np.float64).reshape(-1, 2, 3)

    def _transition_air_z(self, segments: list[dict[str, Any]], k: int, kind: str, start_mode: str = "ground") -> float:
        """Height of the flight next to transition ``k``: the ``k``-th mode change of the segments."""
        changes = 0
        mode = start_mode
        for n, seg in enumerate(segments):
            if seg["mode"] != mode:
                if changes == k:
                    flight = seg if seg["mode"] == "air" else segments[n - 1] if n else seg
                    pts = np.asarray(flight["points"], dtype=np.float64).reshape(-1, 3)
                    return float(pts[0, 2] if kind == "undock" else pts[-1, 2])
                changes += 1
                mode = seg["mode"]
        if mode == "air" and changes == k and segments:
            return float(np.asarray(segments[-1]["points"])[-1][2])
        return self.air_z if self.air_z is not None else self._require_map().fallback_z + AIR_LAYER_CLEARANCE_M

    def highlight(
        self, route_index: int | None, kind: Literal["segment", "transition"] | None = None, index: int | None = None
    ) -> None:
        """Highlight segment ``index`` (or transition ``index``) of route ``route_index``; ``None`` clears."""
        with self._lock:
            key = None if route_index is None or kind is None or index is None else (route_index, kind, index)
            if key == self._highlighted:
                return
            self._remove_prefix("/plan/highlight")
            # a route not drawn yet is highlighted by a later call, once it is
            self._highlighted = key if key is None or route_index in self.routes else None
            if key is None or route_index not in self.routes:
                return
            route = self.routes[route_index]
            if kind == "segment":
                if index >= len(route.get("segments", [])):
                    return
                seg = route["segments"][index]
                pts = np.asarray(seg["points"], dtype=np.float64).reshape(-1, 3)
                segs = polyline_segments(pts + np.array([0.0, 0.0, ROUTE_LIFT_M if seg["mode"] == "ground" else 0.0]))
            else:
                verticals = self._transition_segments(route)
                if index >= len(verticals):
                    return
                segs = verticals[index : index + 1]
            handle = self.server.scene.add_line_segments(
                "/plan/highlight", self.frame.to_scene(segs), colors.HIGHLIGHT, thickness=0.14
            )
            self._put("/plan/highlight", handle, "routes")

    # -- live modules ----------------------------------------------------------------------------------------

    def clear_modules(self) -> None:
        with self._lock:
            self._remove_prefix("/modules")
            self._remove_prefix("/trails")
            self.modules.clear()

    def _module(self, name: str) -> _Module:
        module = self.modules.get(name)
        if module is not None:
            return module
        base = f"/modules/{name}"
        frame = self._put(base, self.server.scene.add_frame(base, show_axes=False))
        self._put(f"{base}/model", self.server.scene.add_glb(f"{base}/model", model_for(name)))
        # Staggered heights keep the labels of modules standing together (rovers 0.9 m apart) from covering each other.
        height = 0.55 + 0.25 * (int(name[-1]) if name.startswith("rover") else 0)
        label = self.server.scene.add_label(
            f"{base}/label", SHORT_NAMES.get(name, name), position=(0.0, 0.0, height), anchor="bottom-center",
            font_screen_scale=0.8,
        )  # fmt: skip
        self._put(f"{base}/label", label)  # its visibility follows the labels toggle and the module's mode
        label.visible = self.visible["labels"]
        locks = []
        spots = [(0.0, 0.0, 0.36)] if name.startswith("rover") else []
        if name == "payload":
            spots = [(x, y, -0.06) for x, y in PAYLOAD_LOCKS_M]
        for k, spot in enumerate(spots):
            handle = self.server.scene.add_icosphere(f"{base}/lock{k + 1}", radius=0.05, color=LOCK_OFF, position=spot)
            locks.append(self._put(f"{base}/lock{k + 1}", handle))
        module = _Module(frame, label, locks)
        self.modules[name] = module
        return module

    def update_modules(self, frame: TeamTelemetry, *, live: bool = True) -> None:
        """Move every module to its telemetry pose; extend trails; refresh labels and locks.

        ``live`` False replays an earlier frame (it is not counted in :meth:`live_rate_hz`)."""
        with self._lock:
            if live:
                now = time.monotonic()
                self._update_times = [t for t in self._update_times if now - t < 2.0] + [now]
                self.live_updates += 1
            gathered = _gathered_rovers(frame)
            for m in frame.modules:
                module = self._module(m.module)
                p = np.asarray(m.position_m, dtype=np.float64)
                module.frame.position = self.frame.to_scene(p)
                module.frame.wxyz = yaw_wxyz(m.yaw_deg)
                self._extend_trail(m.module, module, p)
                locks = tuple(bool(v) for v in m.locks)
                if locks != module.lock_state:
                    for handle, engaged in zip(module.locks, locks, strict=False):
                        handle.color = LOCK_ON if engaged else LOCK_OFF
                    module.lock_state = locks
                text = _module_label(m.module, m.battery_soc, m.link, locks, m.mode)
                if m.module == "payload" and gathered:
                    text = _team_label(text, [frame.module(r) for r in gathered])
                if text != module.label_text:
                    module.label.text = text
                    module.label_text = text
                # Rovers gathered round the payload (assembled, docking, close formation) stand too close for
                # labels of their own: the payload's speaks for them, unless one has lost its link.
                module.hidden_label = m.module in gathered and m.link == "ok"
                shown = self.visible["labels"] and not module.hidden_label
                if module.label.visible != shown:
                    module.label.visible = shown

    def show_moment(self, frame: TeamTelemetry, paths: dict[str, FloatArray]) -> None:
        """A replay's moment: every module where ``frame`` has it, its trail redrawn as ``paths`` (``(K, 3)``
        map m each, the way it came up to then), whichever way the replay jumped."""
        with self._lock:
            self._remove_prefix("/trails")
            for name, path in paths.items():
                module = self._module(name)
                points = self.frame.to_scene(path)
                module.trail, module.chunks = list(points[-1:]), 0
                module.last_trail_point = np.asarray(path[-1], dtype=np.float64) if len(path) else None
                if len(points) >= 2:
                    segs = np.stack([points[:-1], points[1:]], axis=1)
                    chunk = f"/trails/{name}/0"
                    handle = self.server.scene.add_line_segments(chunk, segs, _trail_color(name), thickness=0.025)
                    self._put(chunk, handle, "trails")
                    module.chunks = 1
        self.update_modules(frame, live=False)

    def _extend_trail(self, name: str, module: _Module, p: FloatArray) -> None:
        last = module.last_trail_point
        if last is not None and float(np.linalg.norm(p - last)) < TRAIL_STEP_M:
            return
        module.last_trail_point = p
        module.trail.append(self.frame.to_scene(p))
        if len(module.trail) < 2:
            return
        if module.chunks >= MAX_TRAIL_CHUNKS:
            module.trail = module.trail[-1:]
            return
        segs = np.stack([np.asarray(module.trail[:-1]), np.asarray(module.trail[1:])], axis=1)
        chunk_name = f"/trails/{name}/{module.chunks}"
        handle = self.server.scene.add_line_segments(chunk_name, segs, _trail_color(name), thickness=0.025)
        self._put(chunk_name, handle, "trails")
        if len(module.trail) > TRAIL_CHUNK:
            module.chunks += 1
            module.trail = module.trail[-1:]

    def live_rate_hz(self) -> float:
        """Module updates per second over the last two seconds."""
        times = self._update_times
        if len(times) < 2 or times[-1] - times[0] <= 0:
            return 0.0
        return (len(times) - 1) / (times[-1] - times[0])

    # -- picking -----------------------------------------------------------------------------------------------

    def set_pick_target(self, target: PickTarget | None) -> None:
        """Make the next click on the terrain set the goal, add a start or a fence vertex (``None``: clicks do
        nothing)."""
        if target is not None and target not in PICK_TARGETS:
            raise ValueError(f"pick target must be 'goal', 'start', 'fence' or None, got {target!r}")
        with self._lock:
            self.pick_target = target
            self.server.scene.remove_click_callback("all")
            if target is not None:
                self.server.scene.on_click()(self._on_click)
                what = "a **fence** vertex" if target == "fence" else f"the **{target}**"
                self.pick_info.content = f"Click the terrain to set {what}."
            self.pick_buttons.value = target or "off"  # runs _on_pick_button, which sees nothing changed

    def _on_pick_button(self, value: str) -> None:
        choice = _pick_choice(value)
        if choice != self.pick_target:
            self.set_pick_target(choice)

    def _on_click(self, event: Any) -> None:
        self.pick_ray(event.ray_origin, event.ray_direction, client_id=event.client.client_id)

    def pick_ray(
        self, origin: Sequence[float], direction: Sequence[float], *, client_id: int | None = None
    ) -> Pick | None:
        """Pick where a ray in the scene frame (as the browser sends it) meets the terrain, for the current
        target; notifies the pick listeners. Returns ``None`` when nothing is to be picked or the ray misses."""
        with self._lock:
            target = self.pick_target
            terrain = self.terrain
            if target is None or terrain is None:
                return None
            hit = ray_heightfield(
                self.frame.to_map(origin), direction, terrain.grid, terrain.elevation, fallback_z=terrain.fallback_z
            )
            if hit is None:
                self.pick_info.content = "That click missed the map: click the terrain."
                return None
            pick = Pick(target, float(hit[0]), float(hit[1]), float(hit[2]), client_id)
            self.last_pick = pick
            above = self.frame.to_scene(hit + np.array([0.0, 0.0, 0.2]))
            marker = self.server.scene.add_icosphere(
                "/picks/pending", radius=0.18, color=(255, 255, 255), position=above
            )
            self._put("/picks/pending", marker)
            self.pick_info.content = f"Picked {target} at x {pick.x:.2f} m, y {pick.y:.2f} m."
            self.set_pick_target(None)
        for listener in list(self.pick_listeners):
            listener(pick)
        return pick


def _pick_choice(value: str) -> PickTarget | None:
    return value if value in PICK_TARGETS else None  # type: ignore[return-value]


REPLAN = -1
"""Key of the shown mission's re-planned route among :attr:`MissionScene.routes` (plan routes count from 0)."""

SHORT_NAMES = {"scout": "S", "payload": "P", **{f"rover{k}": f"R{k}" for k in range(1, 5)}}
"""Module labels stay short, so the team's labels do not pile up when the modules stand close together; the
locks show as the spheres on the models, the whole state on the page's fleet panel."""


def _module_label(name: str, battery: float, link: str, locks: tuple[bool, ...], mode: str) -> str:
    short = "HARP" if name == "payload" and mode == "assembled" else SHORT_NAMES.get(name, name)
    text = f"{short} {round(100 * battery)}%"
    if link != "ok":
        text += " LINK!"
    if mode == "flying":
        text += " ✈"
    return text


GATHERED_M = 1.2
"""A rover this close to the payload (m, horizontally) is labelled by the payload's label."""


def _gathered_rovers(frame: TeamTelemetry) -> list[str]:
    """The rovers standing within :data:`GATHERED_M` of the payload."""
    payload = next((m for m in frame.modules if m.module == "payload"), None)
    if payload is None:
        return []
    px, py = payload.position_m[0], payload.position_m[1]
    return [
        m.module for m in frame.modules
        if m.module.startswith("rover") and math.hypot(m.position_m[0] - px, m.position_m[1] - py) < GATHERED_M
    ]  # fmt: skip


def _team_label(payload_text: str, rovers: list[Any]) -> str:
    """The payload's label speaking for the rovers round it: their lowest charge."""
    low = min(round(100 * r.battery_soc) for r in rovers)
    head, _, tail = payload_text.partition("%")
    return f"{head}%·R{low}%{tail}"


def _trail_color(name: str) -> tuple[int, int, int]:
    return {"scout": (245, 130, 20), "payload": (60, 220, 120)}.get(name, (90, 150, 240))


MARKDOWN_SPECIALS = re.compile(r"([\\`*_{}\[\]()#+\-.!|<>~&])")


def markdown_text(text: str) -> str:
    """``text`` shown as written in the view's Markdown: an operator's map name cannot add links, images
    (a request to another host) or markup."""
    return MARKDOWN_SPECIALS.sub(r"\\\1", text.replace("\n", " "))
