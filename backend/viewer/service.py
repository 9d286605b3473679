"""The 3-D view as a server component: a viser server on loopback, fed from the database and live missions.

:class:`ViewerService` is opened and closed in the app's lifespan. It

- runs viser on ``127.0.0.1`` on a free port; browsers reach it only through the API's own port
  (:mod:`backend.routers.viewer` bridges the WebSocket), so the API decides who may see it; viser admits the
  bridge alone (:mod:`backend.viewer.gate`);
- shows what the page asks for (a map, a plan's cost-to-go layers and routes, a mission): data is read and
  meshes are built in a worker thread, never on the event loop; what it shows is shared with the other
  worker processes of the server through the database (:mod:`backend.viewer.selection`);
- moves the modules of the followed mission from the mission manager's telemetry listeners, at most
  :data:`LIVE_RATE_HZ` times a second, and highlights the segment being executed;
- publishes picks on the terrain (goal or new start) through :attr:`events`, each with the API token of the
  operator who clicked: it goes to that operator's page alone.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
from fastapi.concurrency import run_in_threadpool

from backend.context import AppContext
from backend.errors import DomainError, InvalidInput, NotFound
from backend.heavy import blocking
from backend.mission_feed import frames_of
from backend.replay import Replay, load_replay
from backend.services.maps import get_map_record, load_terrain, map_fence
from backend.viewer.basemap import BasemapError, TileSource, basemap_image
from backend.viewer.gate import BridgeGate, new_secret
from backend.viewer.scene import LAYERS, REPLAN, MissionScene, Pick, PickTarget
from backend.viewer.selection import SYNC_S, SelectionStore
from fleet.adapter import Broadcast
from fleet.commands import Command, Dock, Undock, commands_with_replans
from fleet.telemetry import TeamTelemetry
from planner.fence import Fence
from planner.geo import GeoOrigin
from planner.grid import Grid
from planner.route import Route
from storage.db import unavailable
from storage.models import MissionRecord, PlanRecord

log = logging.getLogger("harp.viewer")
LIVE_RATE_HZ = 25.0
"""Most module-pose updates sent to the view per second (the executor delivers up to 50)."""
BACKLOG_FRAMES = 2000
"""Frames kept per mission while the view is still loading it (replayed into the trails)."""
VIEWER_HOST = "127.0.0.1"
"""viser binds to loopback only, whatever address the API listens on."""


@dataclass
class ViewState:
    """What the view shows now."""

    map_id: int | None = None
    plan_id: int | None = None
    mission_id: int | None = None
    follow_missions: bool = True
    """Switch to any mission that starts sending telemetry (the newest wins) unless one was chosen."""
    routes: int = 0
    """Routes of the plan drawn so far."""
    plan_key: tuple[Any, ...] = field(default_factory=tuple)
    """(plan id, cost-to-go hash, goal) of the layers drawn."""
    mission_route: int = 0
    """The route of the plan that the shown mission executes."""


REPLAYS_KEPT = 2
"""Replays kept in memory for scrubbing (a 10-minute mission at 20 Hz is a few MB)."""


class ViewerService:
    """The viser view of one app; see the module docstring."""

    def __init__(self, ctx: AppContext, *, port: int = 0) -> None:
        self.ctx = ctx
        self.requested_port = port
        self.server: viser.ViserServer | None = None
        self.gate: BridgeGate | None = None
        self.bridge_secret = new_secret()
        """What the bridge presents to viser (:mod:`backend.viewer.gate`); made fresh for each process."""
        self.scene: MissionScene | None = None
        self.view = ViewState()
        self.events: Broadcast[dict[str, Any]] = Broadcast()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._draw_lock = asyncio.Lock()
        self._last_live = 0.0
        self._following: asyncio.Task[None] | None = None
        self._requested_mission: int | None = None
        self._replan_drawn: tuple[int | None, int] | None = None
        """(mission, first command) of the re-plan drawn, so each is drawn once."""
        self._backlog: dict[int, list[TeamTelemetry]] = {}
        self._replays: dict[int, tuple[Replay, Route | None]] = {}
        """The replays read last (at most :data:`REPLAYS_KEPT`): a scrub reads nothing from the database."""
        self._replays_lock = threading.Lock()
        self.selection = SelectionStore(ctx.sessions, ctx.missions.owner)
        """The selection shared with the other worker processes (:mod:`backend.viewer.selection`)."""
        self._sync: asyncio.Task[None] | None = None

    # -- lifecycle ---------------------------------------------------------------------------------------------

    async def start(self) -> ViewerService:
        self._loop = asyncio.get_running_loop()
        self.server = await run_in_threadpool(
            viser.ViserServer, host=VIEWER_HOST, port=self.requested_port, verbose=False
        )
        self.gate = BridgeGate(self.server, self.bridge_secret)
        self.scene = MissionScene(self.server)
        self.scene.pick_listeners.append(self._pick_from_any_thread)
        self.ctx.missions.telemetry_listeners.append(self.on_telemetry)
        self._sync = asyncio.create_task(self._follow_other_workers(), name="viewer-sync")
        log.info("3-D view (viser) on %s:%s, bridged at /viser", VIEWER_HOST, self.port)
        return self

    async def close(self) -> None:
        if self.on_telemetry in self.ctx.missions.telemetry_listeners:
            self.ctx.missions.telemetry_listeners.remove(self.on_telemetry)
        tasks = [task for task in (self._following, self._sync) if task is not None]
        for task in tasks:
            task.cancel()
        for task in tasks:  # a drawing in a worker thread ends before the database closes under it
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self.events.close()
        if self.server is not None:
            server, self.server = self.server, None
            await run_in_threadpool(server.stop)

    @property
    def port(self) -> int:
        if self.server is None:
            raise RuntimeError("the viewer is not running")
        return int(self.server.get_port())

    def _scene(self) -> MissionScene:
        if self.scene is None:
            raise RuntimeError("the viewer is not running")
        return self.scene

    # -- what is shown ---------------------------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        scene = self._scene()
        pick = scene.last_pick
        return {
            "map_id": self.view.map_id,
            "plan_id": self.view.plan_id,
            "mission_id": self.view.mission_id,
            "follow_missions": self.view.follow_missions,
            "routes": self.view.routes,
            "layers": dict(scene.visible),
            "pick_target": scene.pick_target,
            "last_pick": pick.to_dict() if pick else None,
            "live_updates": scene.live_updates,
            "live_rate_hz": round(scene.live_rate_hz(), 2),
            "clients": len(self.server.get_clients()) if self.server is not None else 0,
        }

    async def show(
        self,
        *,
        map_id: int | None = None,
        plan_id: int | None = None,
        mission_id: int | None = None,
        follow_missions: bool | None = None,
        shared: bool = True,
        by: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Show a mission (its plan and map), else a plan (and its map), else a map; reloads a changed plan.
        ``shared``: the other worker processes show it too (False when following them). ``by``: who asked
        (``name``, ``token_id``), told with the change so other operators' pages can say who changed the view."""
        async with self._draw_lock:
            self._requested_mission = mission_id
            shown = await blocking(self._show_blocking, map_id, plan_id, mission_id)
            if shown is not None and shown[0] != self.view.mission_id:
                # On the event loop, in one go: no live frame can slip in before the frames that came first.
                self._scene().clear_modules()
                self._scene().clear_replan()
                self._replan_drawn = None
                self.view.mission_id, self.view.mission_route = shown
                self._replay_backlog()
            if follow_missions is not None:
                self.view.follow_missions = follow_missions
            elif mission_id is not None:
                self.view.follow_missions = False
        if shared:
            await blocking(self.publish_selection)
        state = self.state()
        self.events.publish({"type": "view", **state, **({"by": by} if by else {})})
        return state

    def _show_blocking(self, map_id: int | None, plan_id: int | None, mission_id: int | None) -> tuple[int, int] | None:
        """Read and draw (in a worker thread); returns the mission and its route index when one is shown."""
        with self.ctx.sessions() as session:
            mission = None
            if mission_id is not None:
                mission = session.get(MissionRecord, mission_id)
                if mission is None:
                    raise NotFound(f"mission {mission_id} not found")
                plan_id = mission.plan_id
                if plan_id is None:  # a survey: the map it flies over, no plan
                    map_id = mission.map_id
            plan = None
            if plan_id is not None:
                plan = session.get(PlanRecord, plan_id)
                if plan is None:
                    raise NotFound(f"plan {plan_id} not found")
                if map_id is not None and map_id != plan.map_id:
                    raise InvalidInput(f"plan {plan_id} was made on map {plan.map_id}, not map {map_id}")
                map_id = plan.map_id
            if map_id is None:
                raise InvalidInput("name a map_id, plan_id or mission_id to show")
            record = get_map_record(session, map_id)
            scene = self._scene()
            if map_id != self.view.map_id:
                terrain = load_terrain(self.ctx.store, record)
                cloud = self.ctx.store.get_array("clouds", record.cloud_hash) if record.cloud_hash else None
                scene.show_map(
                    name=record.name,
                    grid=terrain.grid,
                    elevation=terrain.elevation,
                    obstacle=terrain.obstacle,
                    cloud=cloud,
                    geo_referenced=record.geo_origin is not None,
                    surface=terrain.surface if terrain.surface.shape == terrain.shape else None,
                )
                scene.show_fence(map_fence(record))
                self._start_basemap(scene, terrain.grid, record.geo_origin)
                self.view = ViewState(map_id=map_id, follow_missions=self.view.follow_missions)
            if plan is not None:
                self._show_plan(scene, plan)
            elif mission is not None and mission.kind == "survey" and mission.survey:
                survey = mission.survey
                scene.show_survey(survey["waypoints"], survey["home"], survey["altitude_m"])
                self.view.plan_id, self.view.routes, self.view.plan_key = None, 0, ()  # the mission stays shown
            elif self.view.plan_id is not None:
                scene.clear_plan()
                self.view = ViewState(map_id=map_id, follow_missions=self.view.follow_missions)
            return (mission.id, mission.route_index) if mission is not None else None

    def fence_changed(self, map_id: int, fence: Fence | None) -> None:
        """The site's fence of ``map_id`` was set or removed: redraw it if that map is shown."""
        if self.view.map_id == map_id and self.scene is not None:
            self.scene.show_fence(fence)

    def _start_basemap(self, scene: MissionScene, grid: Grid, geo_origin: dict[str, Any] | None) -> None:
        """Fetch basemap tiles for the map just drawn, in a thread of their own (a slow tile server must not hold
        up the map), when a tile server is configured and the map is geo-referenced."""
        url = self.ctx.settings.basemap_url
        if url is None or geo_origin is None:
            return
        source = TileSource(url, self.ctx.settings.data_dir / "tiles")
        origin, serial = GeoOrigin.from_dict(geo_origin), scene.map_serial
        credit = self.ctx.settings.basemap_attribution

        def fetch() -> None:
            try:
                image, zoom = basemap_image(grid, origin, source)
            except BasemapError as exc:
                log.warning("basemap: %s", exc)
                scene.show_basemap(serial, None, f"Basemap unavailable: {exc}")
                return
            except Exception:  # a thread of its own: nothing else would report it
                log.exception("basemap failed")
                scene.show_basemap(serial, None, "Basemap unavailable: see the server log")
                return
            scene.show_basemap(serial, image, f"Basemap: {credit or url.split('/')[2]} (zoom {zoom})")

        threading.Thread(target=fetch, name="harp-basemap", daemon=True).start()

    def _show_plan(self, scene: MissionScene, plan: PlanRecord) -> None:
        """Draw a plan; a plan already shown that only gained starts gets just its new routes drawn."""
        layers_key = (plan.id, plan.cost_to_go_hash, tuple(plan.goal))
        if layers_key == self.view.plan_key and len(plan.routes) >= self.view.routes:
            for k in range(self.view.routes, len(plan.routes)):  # new starts on the same cost-to-go
                scene.show_route(k, plan.routes[k])
            self.view.routes = len(plan.routes)
            return
        scene.clear_plan()
        if plan.cost_to_go_hash:
            layers = self.ctx.store.get_arrays("cost_to_go", plan.cost_to_go_hash)
            if "cost_to_go_ground" in layers:
                scene.show_cost_to_go(
                    layers["cost_to_go_ground"], layers.get("cost_to_go_air"), air_z=_flight_height(plan.routes)
                )
                scene.set_visible("cloud", False)  # Fig. 4's lower row: the layers, not the cloud over them
        scene.show_plan(plan.goal, plan.routes)
        self.view.plan_id = plan.id
        self.view.plan_key = layers_key
        self.view.routes = len(plan.routes)

    # -- picking ---------------------------------------------------------------------------------------------

    def set_pick_target(self, target: PickTarget | None, *, shared: bool = True) -> dict[str, Any]:
        self._scene().set_pick_target(target)
        if shared:
            self.publish_selection()
        state = self.state()
        self.events.publish({"type": "view", **state})
        return state

    def _pick_from_any_thread(self, pick: Pick) -> None:
        """Called by the scene (in viser's threads) with a picked point: shared with the other workers from this
        thread (off the event loop), then handed to the event loop."""
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        by = self.gate.caller_of(pick.client_id) if self.gate is not None else None
        shared = {**pick.to_dict(), "by_token_id": by}
        self.publish_selection(pick=shared)  # the page's event stream may be served by another worker
        loop.call_soon_threadsafe(self.events.publish, shared)

    # -- the other worker processes --------------------------------------------------------------------------

    def publish_selection(self, pick: dict[str, Any] | None = None) -> None:
        """Share what this view shows (and ``pick``, a point picked here) with the other workers' views."""
        scene = self.scene
        values = {
            "map_id": self.view.map_id,
            "plan_id": self.view.plan_id,
            "mission_id": self.view.mission_id,
            "follow_missions": self.view.follow_missions,
            "layers": dict(scene.visible) if scene is not None else {},
            "pick_target": scene.pick_target if scene is not None else None,
        }
        self.selection.publish(values, pick)

    async def _follow_other_workers(self) -> None:
        in_contact = True
        while True:
            await asyncio.sleep(SYNC_S)
            try:
                await self.sync_step()
                in_contact = True
            except Exception as exc:  # keep the view alive through a database hiccup or a deleted record
                if unavailable(exc) is None:
                    log.exception("the view could not follow the shared selection; retrying")
                elif in_contact:  # one line per outage
                    log.warning("the view waits for the database to follow the shared selection: %s", exc)
                    in_contact = False

    async def sync_step(self) -> None:
        """Show what another worker chose, follow a mission started anywhere, draw one run elsewhere."""
        selection = await blocking(self.selection.changed_elsewhere)
        if selection is not None:
            await self._apply_selection(selection)
        if self.view.follow_missions:
            newest = await blocking(self.selection.newest_active_mission)
            if newest is not None and newest != self.view.mission_id and self.ctx.missions.get(newest) is None:
                await self.show(mission_id=newest, follow_missions=True)  # one of this worker's comes by telemetry
        mission_id = self.view.mission_id
        if mission_id is not None and self.ctx.missions.get(mission_id) is None and self.scene is not None:
            rows, current, commands, pieces = await blocking(self.selection.new_samples, mission_id)
            if rows and self.scene is not None:
                for frame in frames_of(rows):
                    self.scene.update_modules(frame)
                self._follow_pieces(current, commands, pieces)

    async def _apply_selection(self, selection: dict[str, Any]) -> None:
        targets = {k: selection[k] for k in ("map_id", "plan_id", "mission_id")}
        if any(v is not None for v in targets.values()):
            try:
                await self.show(**targets, follow_missions=selection["follow_missions"], shared=False)
            except DomainError as exc:  # e.g. the map was deleted since another worker chose it
                log.warning("the shared view names something this worker cannot show: %s", exc.message)
        scene = self.scene
        if scene is not None:
            for layer, visible in selection["layers"].items():
                if scene.visible.get(layer) != visible:
                    scene.set_visible(layer, visible)
            if scene.pick_target != selection["pick_target"]:
                self.set_pick_target(selection["pick_target"], shared=False)
        if selection["new_pick"] and selection["last_pick"] is not None:
            self.events.publish(selection["last_pick"])  # a click in another worker's view

    # -- live modules ----------------------------------------------------------------------------------------

    def on_telemetry(self, mission_id: int, frame: TeamTelemetry) -> None:
        """A mission's latest telemetry frame (on the event loop): move the modules, highlight the segment."""
        if self.scene is None:
            return
        if mission_id != self.view.mission_id:
            if not self.view.follow_missions and mission_id != self._requested_mission:
                return
            backlog = self._backlog.setdefault(mission_id, [])
            if len(backlog) < BACKLOG_FRAMES:
                backlog.append(frame)  # replayed into the trails once the mission is drawn
            if self.view.follow_missions and (self._following is None or self._following.done()):
                self._following = asyncio.get_running_loop().create_task(self._follow(mission_id))
            return
        now = time.monotonic()
        if now - self._last_live < 1.0 / LIVE_RATE_HZ:
            return
        self._last_live = now
        self.scene.update_modules(frame)
        self._highlight_current(mission_id)

    async def _follow(self, mission_id: int) -> None:
        try:
            await self.show(mission_id=mission_id, follow_missions=True)
        except Exception:
            log.exception("the view could not follow mission %s", mission_id)

    def _replay_backlog(self) -> None:
        """Frames of the shown mission that arrived while it was being drawn: its first metres of trail."""
        frames = self._backlog.pop(self.view.mission_id, []) if self.view.mission_id is not None else []
        self._backlog.clear()
        self._last_live = 0.0
        for frame in frames:
            self._scene().update_modules(frame, live=False)

    def _highlight_current(self, mission_id: int) -> None:
        run = self.ctx.missions.get(mission_id)
        if run is None:
            self.highlight_command(None)
        else:
            self._follow_pieces(run.next_index, run.commands, run.pieces)

    def _follow_pieces(self, current: int | None, commands: list[Command], pieces: list[tuple[int, Route]]) -> None:
        """Draw the shown mission's latest re-plan, if any, and highlight its command ``current``."""
        start, route = pieces[-1] if pieces else (0, None)
        scene = self._scene()
        drawn = self._replan_drawn == (self.view.mission_id, start) and REPLAN in scene.routes
        if start > 0 and route is not None and not drawn:
            scene.show_replan(route.to_dict(), f"re-plan {len(pieces) - 1}")
            self._replan_drawn = (self.view.mission_id, start)
        if current is None or current >= len(commands):
            self.highlight_command(None)
        else:
            self.highlight_command(commands[current], REPLAN if start > 0 and current >= start else None)

    async def replay_at(self, mission_id: int, t_s: float) -> dict[str, Any]:
        """Show finished mission ``mission_id`` at mission time ``t_s``: the modules where they were, their trails
        up to then, the command running then and the re-plan in effect (live missions no longer take the view)."""
        replay, route = await blocking(self._replay_of, mission_id)
        if self.view.mission_id != mission_id:
            await self.show(mission_id=mission_id, follow_missions=False, shared=False)
        self.view.follow_missions = False
        async with self._draw_lock:
            scene = self._scene()
            scene.show_moment(replay.frame_at(t_s), replay.paths_until(t_s))
            if route is not None:
                replans = [r for r in replay.replans if r["t_s"] <= t_s]
                if not replans and self._replan_drawn is not None:
                    scene.clear_replan()
                    self._replan_drawn = None
                commands, pieces = commands_with_replans(route, replans)
                self._follow_pieces(replay.command_at(t_s), commands, pieces)
        return {**self.state(), "replay_t_s": float(replay.t_s[replay.index_at(t_s)])}

    def _replay_of(self, mission_id: int) -> tuple[Replay, Route | None]:
        with self._replays_lock:
            kept = self._replays.get(mission_id)
        if kept is not None:
            return kept
        with self.ctx.sessions() as session:
            replay = load_replay(session, mission_id)
            mission = session.get(MissionRecord, mission_id)
            plan = session.get(PlanRecord, mission.plan_id) if mission and mission.plan_id is not None else None
            routes = plan.routes if plan is not None else []
            route = (
                Route.from_dict(routes[mission.route_index]) if mission and mission.route_index < len(routes) else None
            )
        with self._replays_lock:
            while len(self._replays) >= REPLAYS_KEPT:
                self._replays.pop(next(iter(self._replays)))
            self._replays[mission_id] = (replay, route)
        return replay, route

    def highlight_command(self, command: Command | None, route_index: int | None = None) -> None:
        """Highlight the route part of the shown mission's command being executed (None: clear), on the
        mission's route (or ``route_index``: :data:`~backend.viewer.scene.REPLAN`, its re-plan)."""
        scene = self._scene()
        route_index = self.view.mission_route if route_index is None else route_index
        if command is None:
            scene.highlight(None)
        elif isinstance(command, Undock | Dock):
            scene.highlight(route_index, "transition", command.transition_index)
        else:
            scene.highlight(route_index, "segment", command.segment_index)


def _flight_height(routes: list[dict[str, Any]]) -> float | None:
    """Median height of the routes' air segments (m), where the air layer is drawn; None without flight."""
    z = [
        p[2]
        for r in routes
        if r.get("feasible")
        for s in r.get("segments", [])
        if s["mode"] == "air"
        for p in s["points"]
    ]
    return float(np.median(z)) if z else None


__all__ = ["LAYERS", "ViewerService"]
