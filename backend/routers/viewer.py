"""The 3-D view through the API's own port: the ``/viser`` page, its WebSocket bridge to the loopback-only
viser server, and ``/api/v1/viewer`` to choose what it shows and to pick goal and starts on the terrain.

Access to all of it goes through :func:`backend.auth.access` (one place for the authentication guard). Browsers
cannot put headers on an iframe or a WebSocket, so that guard reads a token from the ``Authorization`` header
*or* a cookie.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any

import msgspec
import viser
import websockets
from fastapi import APIRouter, Depends, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool
from fastapi.requests import HTTPConnection
from fastapi.responses import HTMLResponse
from viser._messages import Message as ViserMessage  # viser's wire format (viser is pinned)
from websockets.asyncio.client import ClientConnection, connect

from backend.auth import CallerDep, access
from backend.errors import Conflict
from backend.schemas import ErrorBody
from backend.viewer.colors import palette
from backend.viewer.gate import BRIDGE_HEADER, CALLER_HEADER
from backend.viewer.schemas import ViewerPalette, ViewerPick, ViewerRead, ViewerReplay, ViewerShow
from backend.viewer.service import ViewerService

log = logging.getLogger(__name__)

VISER_CLIENT = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
RELAY_ENDS = (asyncio.CancelledError, WebSocketDisconnect, websockets.exceptions.ConnectionClosed, RuntimeError)
"""How a relay direction ends: cancelled, or either side closed."""
ERRORS = {404: {"model": ErrorBody}, 409: {"model": ErrorBody}, 422: {"model": ErrorBody}}


def get_viewer(connection: HTTPConnection) -> ViewerService:
    viewer = connection.app.state.ctx.extras.get("viewer")
    if viewer is None or viewer.server is None:
        raise Conflict("the 3-D view is not running on this server")
    return viewer  # type: ignore[no-any-return]


ViewerDep = Annotated[ViewerService, Depends(get_viewer)]
# Seeing the view takes a viewer token; changing what it shows or arming a pick, an operator's.
page_router = APIRouter(dependencies=[access("viewer", "viewer")], include_in_schema=False)
router = APIRouter(prefix="/viewer", tags=["viewer"], dependencies=[access("viewer", "operator")])


@lru_cache(maxsize=1)
def _client_page() -> bytes:
    return VISER_CLIENT.read_bytes()


@page_router.get("/viser", response_class=HTMLResponse, summary="The 3-D view (viser's client page)")
async def viser_page() -> HTMLResponse:
    return HTMLResponse(await run_in_threadpool(_client_page))


@page_router.websocket("/viser")
async def viser_bridge(websocket: WebSocket, viewer: ViewerDep, caller: CallerDep) -> None:
    """Relay one browser's viser WebSocket to the loopback viser server, frame by frame, both ways.

    viser's client asks for the subprotocol ``viser-v<version>``; it is forwarded and the one viser chose is
    accepted, so the client and server check their versions as if connected directly. A caller below the
    operator role watches: of what its browser sends, only the camera and replies to the server's own
    requests reach viser (no GUI changes, no clicks or picks on the terrain).
    """
    offered = list(websocket.scope.get("subprotocols") or [])
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{viewer.port}/",
            subprotocols=[p for p in offered if p.startswith("viser-v")] or None,  # type: ignore[misc]
            max_size=None,
            compression=None,
            open_timeout=10,
            additional_headers={BRIDGE_HEADER: viewer.bridge_secret, CALLER_HEADER: str(caller.token_id)},
        )
    except (OSError, TimeoutError, websockets.exceptions.WebSocketException):
        await websocket.close(code=1011, reason="the 3-D view is unavailable")
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    try:
        await _relay(websocket, upstream, read_only=not caller.allows("operator"))
    finally:
        await upstream.close()
        await _close_quietly(websocket)


WATCHER_MESSAGES = frozenset({"ViewerCameraMessage", "GetRenderResponseMessage", "LocalStorageGetItemResponseMessage"})
"""What a watching (viewer-role) browser may send viser: where its camera is, and answers viser asked for."""


def watcher_may_send(frame: bytes | None) -> bool:
    """Whether a frame from a viewer-role browser may reach viser (a msgpack map with the message's ``type``)."""
    if frame is None:
        return False
    try:
        kind = msgspec.msgpack.decode(frame).get("type")
    except (msgspec.DecodeError, AttributeError):
        return False
    return kind in WATCHER_MESSAGES


def viser_message(frame: bytes | None) -> bool:
    """Whether a browser's frame is a message viser can read. viser's reader raises on anything else, and
    the traceback it writes, once per connection, lets one client flood the server's log."""
    if frame is None:  # viser speaks binary frames only
        return False
    try:
        ViserMessage.deserialize(frame)
    except Exception:  # whatever a hostile frame makes viser's decoder raise
        return False
    return True


def _peer(websocket: WebSocket) -> str:
    client = websocket.client
    return f"{client.host}:{client.port}" if client is not None else "an unknown peer"


async def _relay(websocket: WebSocket, upstream: ClientConnection, *, read_only: bool) -> None:
    async def browser_to_viser() -> None:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            if not viser_message(data):
                log.warning("3-D view: a malformed frame from %s; its connection is closed", _peer(websocket))
                await websocket.close(code=1007, reason="not a 3-D view message")
                return
            if read_only and not watcher_may_send(data):
                continue  # a viewer's GUI change or click: dropped
            await upstream.send(data)

    async def viser_to_browser() -> None:
        async for data in upstream:
            if isinstance(data, bytes):
                await websocket.send_bytes(data)
            else:
                await websocket.send_text(data)

    tasks = [asyncio.create_task(browser_to_viser()), asyncio.create_task(viser_to_browser())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(*RELAY_ENDS):
                await task


# -- /api/v1/viewer ----------------------------------------------------------------------------------------------


@router.get("", response_model=ViewerRead, responses=ERRORS, summary="What the 3-D view shows now")
def viewer_state(viewer: ViewerDep) -> ViewerRead:
    return ViewerRead.model_validate(viewer.state())


@router.get("/palette", response_model=ViewerPalette, summary="The 3-D view's colours: routes, layers, elevation")
def viewer_palette() -> ViewerPalette:
    return ViewerPalette.model_validate(palette())


@router.put(
    "",
    response_model=ViewerRead,
    responses=ERRORS,
    summary="Show a map, a plan (cost-to-go layers and routes) or a mission; toggle layers",
)
async def show(body: ViewerShow, viewer: ViewerDep, caller: CallerDep) -> ViewerRead:
    if body.map_id is not None or body.plan_id is not None or body.mission_id is not None:
        await viewer.show(
            map_id=body.map_id,
            plan_id=body.plan_id,
            mission_id=body.mission_id,
            follow_missions=body.follow_missions,
            shared=False,
            by={"name": caller.person, "token_id": caller.token_id},
        )
    elif body.follow_missions is not None:
        viewer.view.follow_missions = body.follow_missions
    for layer, visible in body.layers.items():
        viewer.scene.set_visible(layer, visible)  # type: ignore[union-attr]
    viewer.publish_selection()  # the other worker processes' views show the same
    return ViewerRead.model_validate(viewer.state())


@router.put(
    "/replay",
    response_model=ViewerRead,
    responses=ERRORS,
    summary="Show a finished mission at a moment: the team then, its trails up to then, the command running",
)
async def replay(body: ViewerReplay, viewer: ViewerDep) -> ViewerRead:
    return ViewerRead.model_validate(await viewer.replay_at(body.mission_id, body.t_s))


@router.post(
    "/pick",
    response_model=ViewerRead,
    responses=ERRORS,
    summary="Make the next click on the terrain set the goal or add a start (picks arrive on /viewer/events)",
)
def pick(body: ViewerPick, viewer: ViewerDep) -> ViewerRead:
    return ViewerRead.model_validate(viewer.set_pick_target(body.target))


@router.websocket("/events")
async def events(websocket: WebSocket, viewer: ViewerDep, caller: CallerDep) -> None:
    """First the view's state, then every view change (``{"type": "view", ..., "by": {"name", "token_id"}}``
    when a caller changed it through the API), and the caller's own picks (``{"type": "pick", "target", "x", "y",
    "z", "by_token_id"}``): a click in another operator's view is not added to this one's plan."""
    await websocket.accept()
    subscription = viewer.events.subscribe(maxsize=256)
    receiver = asyncio.create_task(_until_disconnect(websocket))
    try:
        await websocket.send_json({"type": "view", **viewer.state()})
        while not receiver.done():
            getter = asyncio.ensure_future(subscription.get())
            done, _ = await asyncio.wait({getter, receiver}, return_when=asyncio.FIRST_COMPLETED)
            if getter not in done:
                getter.cancel()
                break
            try:
                message: dict[str, Any] = getter.result()
            except StopAsyncIteration:
                break
            if message.get("type") == "pick" and message.get("by_token_id") != caller.token_id:
                continue
            await websocket.send_json(message)
    except WebSocketDisconnect:
        pass
    finally:
        subscription.close()
        receiver.cancel()
        with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
            await receiver
        await _close_quietly(websocket)


async def _close_quietly(websocket: WebSocket) -> None:
    """Close our side unless the browser already went away."""
    with contextlib.suppress(RuntimeError, WebSocketDisconnect):
        await websocket.close()


async def _until_disconnect(websocket: WebSocket) -> None:
    while (await websocket.receive())["type"] != "websocket.disconnect":
        pass
