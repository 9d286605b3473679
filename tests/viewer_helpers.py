"""Helpers of the 3-D view tests: the demo course's goal and starts, and clicks as viser's browser client sends
them."""

from __future__ import annotations

import time

import msgspec
import viser

CAMERA = msgspec.msgpack.encode(
    {
        "type": "ViewerCameraMessage",
        "wxyz": [1.0, 0.0, 0.0, 0.0],
        "position": [0.0, -10.0, 5.0],
        "fov": 1.3,
        "near": 0.01,
        "far": 1000.0,
        "image_height": 600,
        "image_width": 800,
        "look_at": [0.0, 0.0, 0.0],
        "up_direction": [0.0, 0.0, 1.0],
    }
)
"""What viser's client sends first (a camera report), msgpack-encoded as on the wire."""
GOAL = [16.5, 6.0]
STARTS = [[1.0, 1.5], [1.0, 6.5]]


def wait_until(predicate, timeout_s=20.0, what="condition"):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def click_terrain(client, scene, xy, headers=None):
    """Click the terrain above map point ``xy`` as a browser does: through the /viser bridge, as the client's
    token (or ``headers``). Waits until viser has handled the click."""
    protocol = f"viser-v{viser.__version__}"
    origin = [float(v) for v in scene.frame.to_scene([xy[0], xy[1], 30.0])]
    click = msgspec.msgpack.encode(
        {
            "type": "ScenePointerMessage",
            "event_type": "click",
            "ray_origin": origin,
            "ray_direction": [0.0, 0.0, -1.0],
            "screen_pos": [[0.5, 0.5]],
            "modifier": None,
        }
    )
    before = scene.last_pick
    with client.websocket_connect("/viser", subprotocols=[protocol], headers=headers or {}) as ws:
        ws.receive_bytes()
        ws.send_bytes(CAMERA)
        ws.send_bytes(click)
        wait_until(lambda: scene.last_pick is not before, what="viser to handle the click")
