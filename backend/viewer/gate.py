"""Only the API's own bridge may talk to the loopback viser server.

viser listens on ``127.0.0.1``, which every local process can reach; it has no authentication of its own. The
bridge (:mod:`backend.routers.viewer`) presents a secret made fresh for each server process in a request header;
a connection without it is closed (1008) before viser sends it anything, and whatever it managed to send is
dropped, so a local process cannot see the view or change it behind the API's roles. The bridge also names
the API token it relays for, so a click on the terrain is known to be that operator's (picks go to their page
alone).

viser keeps its WebSocket server private (``ViserServer._websock_server``): this module reaches in at the two
places viser itself uses, its connect callbacks and its message dispatch. viser is pinned in ``pyproject.toml``
and ``tests/test_viewer_api.py`` fails if either place moves.
"""

from __future__ import annotations

import asyncio
import hmac
import secrets
from typing import Any

import viser

BRIDGE_HEADER = "X-Harp-Viewer-Secret"
"""The request header that carries the per-process secret from the bridge to viser."""
CALLER_HEADER = "X-Harp-Caller-Token"
"""The request header that names the API token (its id) of the browser the bridge relays for."""
REFUSED_CLOSE_CODE = 1008
FORGET_AFTER_S = 5.0
"""How long a closed connection is remembered: its messages still queued in viser are judged meanwhile."""


def new_secret() -> str:
    return secrets.token_urlsafe(32)


class BridgeGate:
    """Admits to one viser server the connections that present ``secret``; remembers whose browser each is."""

    def __init__(self, server: viser.ViserServer, secret: str) -> None:
        self._secret = secret.encode()
        self._refused: set[int] = set()
        self._callers: dict[int, int] = {}
        infra: Any = server._websock_server  # private: see the module docstring
        self._infra = infra
        self._dispatch = infra._handle_incoming_message
        infra._client_connect_cb.insert(0, self._check)  # before viser's own: nothing is sent first
        infra.on_client_disconnect(self._forget)
        infra._handle_incoming_message = self._dispatch_admitted

    def caller_of(self, client_id: int | None) -> int | None:
        """The API token id of the browser behind viser client ``client_id`` (None: unknown)."""
        return None if client_id is None else self._callers.get(client_id)

    async def _check(self, client: Any) -> None:
        connection = self._infra._live_connections.get(client.client_id)
        request = getattr(connection, "request", None)
        headers = request.headers if request is not None else {}
        if connection is not None and hmac.compare_digest(headers.get(BRIDGE_HEADER, "").encode(), self._secret):
            caller = headers.get(CALLER_HEADER, "")
            if caller.isdigit():
                self._callers[client.client_id] = int(caller)
            return
        self._refused.add(client.client_id)
        if connection is not None:
            await connection.close(REFUSED_CLOSE_CODE, "connect through the HARP server's /viser")

    def _forget(self, client: Any) -> None:
        loop = asyncio.get_running_loop()
        loop.call_later(FORGET_AFTER_S, self._refused.discard, client.client_id)
        loop.call_later(FORGET_AFTER_S, self._callers.pop, client.client_id, None)

    async def _dispatch_admitted(self, client_id: int, message: Any) -> None:
        if client_id not in self._refused:
            await self._dispatch(client_id, message)
