"""Tokens and roles on every endpoint: 401 without a token, 403 below the role, the first admin token."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from starlette.websockets import WebSocketDisconnect

from backend.app import create_app
from backend.settings import Settings
from storage.models import ApiToken
from tests.api_fixtures import ADMIN_TOKEN


def token_for(client, role):
    response = client.post("/api/v1/tokens", json={"name": f"{role} laptop", "role": role})
    assert response.status_code == 201, response.text
    return response.json()["token"]


def as_(client, token):
    return {"Authorization": f"Bearer {token}"}


def test_every_endpoint_but_health_needs_a_token(api):
    client, _ = api
    anonymous = TestClient(client.app)
    assert anonymous.get("/api/v1/health").status_code == 200
    for path, methods in client.get("/openapi.json").json()["paths"].items():
        if path in ("/api/v1/health", "/api/v1/auth/login", "/api/v1/auth/logout"):
            continue
        concrete = path.replace("{map_id}", "1").replace("{plan_id}", "1").replace("{mission_id}", "1")
        concrete = concrete.replace("{token_id}", "1").replace("{name}", "elevation").replace("{table}", "maps")
        concrete = concrete.replace("{format}", "qgc")
        for method in methods:
            response = anonymous.request(method, concrete)
            assert response.status_code == 401, (method, path, response.status_code)
            assert "authentication required" in response.json()["error"]
    assert anonymous.get("/viser").status_code == 401  # the 3-D view too (its page and its bridge)
    assert anonymous.get("/").status_code == 200  # the page itself loads, to show its login form
    for socket in ("/api/v1/missions/1/stream", "/viser", "/api/v1/viewer/events"):
        with pytest.raises(WebSocketDisconnect) as closed, anonymous.websocket_connect(socket):
            pass
        assert closed.value.code == 1008, socket


def test_roles_are_enforced(api):
    client, _ = api
    viewer, analyst, operator = (token_for(client, r) for r in ("viewer", "analyst", "operator"))
    assert client.get("/api/v1/maps", headers=as_(client, viewer)).status_code == 200
    refused = client.post(
        "/api/v1/plans", json={"map_id": 1, "goal": [1, 1], "starts": [[0, 0]]}, headers=as_(client, viewer)
    )
    assert refused.status_code == 403 and "operator role" in refused.json()["error"]
    assert client.get("/api/v1/exports/maps", headers=as_(client, viewer)).status_code == 403
    assert client.get("/api/v1/exports/maps", headers=as_(client, analyst)).status_code == 200
    assert client.post("/api/v1/missions", json={"plan_id": 9}, headers=as_(client, operator)).status_code == 404
    assert client.get("/api/v1/tokens", headers=as_(client, operator)).status_code == 403
    me = client.get("/api/v1/auth/me", headers=as_(client, analyst)).json()
    assert me["role"] == "analyst" and me["roles"] == ["viewer", "analyst"]


def test_tokens_are_stored_hashed_and_revocable(api):
    client, ctx = api
    created = client.post("/api/v1/tokens", json={"name": "field", "role": "operator"}).json()
    token = created["token"]
    with ctx.sessions() as session:
        hashes = session.scalars(select(ApiToken.token_hash)).all()
    assert token not in hashes and all(len(h) == 64 for h in hashes)
    listed = client.get("/api/v1/tokens").json()
    assert all("token" not in row for row in listed) and created["prefix"] == token[:10]
    assert client.get("/api/v1/maps", headers=as_(client, token)).status_code == 200
    assert client.delete(f"/api/v1/tokens/{created['id']}").status_code == 204
    assert client.get("/api/v1/maps", headers=as_(client, token)).status_code == 401
    assert client.post("/api/v1/tokens", json={"name": "x", "role": "god"}).status_code == 422


def test_the_last_admin_token_cannot_be_revoked(api):
    client, _ = api
    admins = [t for t in client.get("/api/v1/tokens").json() if t["role"] == "admin" and t["revoked_at"] is None]
    ours = next(t for t in admins if t["prefix"] == ADMIN_TOKEN[:10])
    for other in admins:  # a database shared with other tests may hold more
        if other is not ours:
            assert client.delete(f"/api/v1/tokens/{other['id']}").status_code == 204
    refused = client.delete(f"/api/v1/tokens/{ours['id']}")
    assert refused.status_code == 409 and "last admin token" in refused.json()["error"]
    second = client.post("/api/v1/tokens", json={"name": "second admin", "role": "admin"}).json()
    assert client.delete(f"/api/v1/tokens/{second['id']}").status_code == 204  # another one is left


def test_failed_logins_are_throttled_per_client(api):
    client, _ = api
    page = TestClient(client.app)
    assert client.get("/api/v1/maps").status_code == 200  # a script at work from this address
    fresh = client.post("/api/v1/tokens", json={"name": "not used yet", "role": "viewer"}).json()["token"]
    codes = [page.post("/api/v1/auth/login", json={"token": f"guess-{k}"}).status_code for k in range(12)]
    assert codes[:10] == [401] * 10 and codes[10:] == [429, 429]
    throttled = page.post("/api/v1/auth/login", json={"token": ADMIN_TOKEN})  # even the right one, for now
    assert throttled.status_code == 429 and 0 < int(throttled.headers["retry-after"]) <= 60
    assert "too many failed logins" in throttled.json()["error"]
    assert client.get("/api/v1/maps").status_code == 200  # a token this address used validly goes on working
    held = client.get("/api/v1/maps", headers={"Authorization": f"Bearer {fresh}"})  # a new one waits: a guess?
    assert held.status_code == 429 and "too many invalid tokens" in held.json()["error"]
    elsewhere = TestClient(client.app, client=("192.0.2.9", 50000), headers={"Authorization": f"Bearer {fresh}"})
    assert elsewhere.get("/api/v1/maps").status_code == 200  # another address is not held back


def test_a_short_bootstrap_token_is_refused_at_start(tmp_path):
    import subprocess
    import sys

    env = {**os.environ, "HARP_BOOTSTRAP_TOKEN": "abc", "HARP_DATA_DIR": str(tmp_path)}
    result = subprocess.run(
        [sys.executable, "-m", "backend.cli", "serve", "--port", "1"], capture_output=True, text=True, env=env
    )
    assert result.returncode == 2 and "32 characters or more, not 3" in result.stderr
    assert "Traceback" not in result.stderr
    env["HARP_BOOTSTRAP_TOKEN"] = "a" * 40  # long enough, and guessable
    result = subprocess.run(
        [sys.executable, "-m", "backend.cli", "serve", "--port", "1"], capture_output=True, text=True, env=env
    )
    assert result.returncode == 2 and "only 1 different characters" in result.stderr
    assert "Traceback" not in result.stderr


def test_the_page_logs_in_with_a_cookie(api):
    client, _ = api
    page = TestClient(client.app)
    assert page.post("/api/v1/auth/login", json={"token": "wrong"}).status_code == 401
    response = page.post("/api/v1/auth/login", json={"token": ADMIN_TOKEN})
    assert response.status_code == 200 and "httponly" in response.headers["set-cookie"].lower()
    assert page.get("/api/v1/maps").status_code == 200  # the cookie now carries the token
    page.post("/api/v1/auth/logout")
    assert page.get("/api/v1/maps").status_code == 401


def test_a_cookie_signed_change_needs_this_servers_origin(api):
    client, _ = api
    page = TestClient(client.app)
    assert page.post("/api/v1/auth/login", json={"token": ADMIN_TOKEN}).status_code == 200
    body = {"name": "x", "role": "viewer"}
    forged = page.post("/api/v1/tokens", json=body, headers={"Origin": "http://evil.example"})
    assert forged.status_code == 403 and "cross-site request refused" in forged.json()["error"]
    bare = page.post("/api/v1/tokens", json=body)  # a cookie and no Origin: what a forged form may look like
    assert bare.status_code == 403 and "Origin" in bare.json()["error"]
    assert page.post("/api/v1/tokens", json=body, headers={"Origin": "http://testserver"}).status_code == 201
    assert client.post("/api/v1/tokens", json=body).status_code == 201  # a bearer client needs no Origin
    forged_login = page.post("/api/v1/auth/login", json={"token": ADMIN_TOKEN}, headers={"Origin": "null"})
    assert forged_login.status_code == 403


def test_first_start_makes_an_admin_token_printed_once(tmp_path, capfd):
    settings = Settings(data_dir=tmp_path / "data", demo_map=False)
    with TestClient(create_app(settings)):
        pass
    first = capfd.readouterr().err
    saved = (tmp_path / "data" / "admin-token").read_text().strip()
    # stderr here is a pipe, as a container's log is: the file is named, the token itself is not written there
    assert saved.startswith("harp_") and saved not in first and str(tmp_path / "data" / "admin-token") in first
    assert stat.S_IMODE((tmp_path / "data" / "admin-token").stat().st_mode) == 0o600
    with TestClient(create_app(settings)) as client:
        assert client.get("/api/v1/auth/me", headers={"Authorization": f"Bearer {saved}"}).json()["role"] == "admin"
    assert "admin token" not in capfd.readouterr().err  # not announced again


def test_the_first_admin_token_is_shown_on_a_terminal_only():
    from backend.app import first_admin_notice

    token, saved = "harp_" + "k" * 43, Path("/srv/harp/admin-token")
    assert token in first_admin_notice(token, saved, terminal=True)
    logged = first_admin_notice(token, saved, terminal=False)
    assert token not in logged and str(saved) in logged


def test_a_method_a_path_does_not_take_names_every_method_it_does(api):
    """OPTIONS lists a path's methods (all of them, not one route's); another method gets 405 with them;
    a path no route has is 404, not the page's files' 405."""
    client, _ = api
    options = client.options("/api/v1/maps")
    assert options.status_code == 204 and options.headers["allow"] == "GET, OPTIONS, POST"
    assert client.options("/api/v1/maps/1").headers["allow"] == "DELETE, GET, OPTIONS"
    refused = client.delete("/api/v1/maps")
    assert refused.status_code == 405 and refused.headers["allow"] == "GET, OPTIONS, POST"
    assert "DELETE is not allowed here" in refused.json()["error"]
    assert client.post("/api/v1/no-such-thing", json={}).status_code == 404


def test_health_tells_anonymous_callers_up_or_down_only(api):
    client, _ = api
    anonymous = TestClient(client.app).get("/api/v1/health").json()
    assert anonymous == {"status": "ok", "database": None, "version": None, "worker_pid": None, "started_at": None}
    detailed = client.get("/api/v1/health").json()
    assert detailed["status"] == "ok" and detailed["worker_pid"] == os.getpid() and detailed["database"]
    # the same process answers with the same start time: a page tells a restart from a slow answer by it
    assert detailed["started_at"] and client.get("/api/v1/health").json()["started_at"] == detailed["started_at"]


def test_the_page_login_is_a_session_that_logout_and_revocation_end(api):
    client, _ = api
    operator = client.post("/api/v1/tokens", json={"name": "field laptop", "role": "operator"}).json()
    page = TestClient(client.app)
    assert page.post("/api/v1/auth/login", json={"token": operator["token"]}).status_code == 200
    session_token = page.cookies["harp_token"]
    assert session_token != operator["token"]  # the API token never sits in the cookie
    sessions = [t for t in client.get("/api/v1/tokens").json() if t["name"] == "page session of field laptop"]
    assert len(sessions) == 1 and sessions[0]["role"] == "operator" and sessions[0]["expires_at"]
    assert page.post("/api/v1/auth/logout", headers={"Origin": "http://testserver"}).status_code == 204
    assert client.get("/api/v1/maps", headers=as_(client, session_token)).status_code == 401  # ended
    assert client.get("/api/v1/maps", headers=as_(client, operator["token"])).status_code == 200  # the token lives

    assert page.post("/api/v1/auth/login", json={"token": operator["token"]}).status_code == 200
    assert page.get("/api/v1/maps").status_code == 200
    assert client.delete(f"/api/v1/tokens/{operator['id']}").status_code == 204
    assert page.get("/api/v1/maps").status_code == 401  # revoking the token ended its page session


def test_an_open_websocket_closes_when_its_token_is_revoked(api):
    import threading

    from starlette.websockets import WebSocketDisconnect

    client, _ = api
    operator = client.post("/api/v1/tokens", json={"name": "watcher", "role": "operator"}).json()
    closed: list[int] = []
    opened = threading.Event()

    def listen() -> None:
        with client.websocket_connect("/api/v1/viewer/events", headers=as_(client, operator["token"])) as ws:
            assert ws.receive_json()["type"] == "view"
            opened.set()
            try:
                while True:
                    ws.receive_json()
            except WebSocketDisconnect as exc:
                closed.append(exc.code)

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    assert opened.wait(timeout=30)
    assert client.delete(f"/api/v1/tokens/{operator['id']}").status_code == 204
    listener.join(timeout=30)
    assert closed == [1008]


def test_a_write_is_committed_before_its_response_starts(api):
    """A client told 201 may use what it made at once: the request's transaction commits before the response
    leaves (with FastAPI's default dependency scope it committed after, and a new token could be refused)."""
    import asyncio
    import json

    client, ctx = api
    seen: dict[str, bool] = {}

    async def call() -> None:
        body = json.dumps({"name": "made now", "role": "operator"}).encode()
        scope = {
            "type": "http", "http_version": "1.1", "method": "POST", "scheme": "http", "path": "/api/v1/tokens",
            "raw_path": b"/api/v1/tokens", "root_path": "", "query_string": b"", "client": ("127.0.0.1", 5000),
            "server": ("testserver", 80), "headers": [(b"authorization", f"Bearer {ADMIN_TOKEN}".encode()),
                                                      (b"content-type", b"application/json")],
        }  # fmt: skip
        messages = [{"type": "http.request", "body": body, "more_body": False}]

        async def receive() -> dict:
            return messages.pop(0) if messages else {"type": "http.disconnect"}

        async def send(message: dict) -> None:
            if message["type"] == "http.response.start":
                seen["status"] = message["status"]
                with ctx.sessions() as session:  # another connection: what the database holds now
                    seen["stored"] = session.scalar(select(ApiToken).where(ApiToken.name == "made now")) is not None

        await client.app(scope, receive, send)

    asyncio.run(call())
    assert seen == {"status": 201, "stored": True}


def test_a_websocket_from_another_origin_is_refused_even_with_the_login_cookie(api):
    """Cross-site WebSocket hijacking: the page of another origin (another port on this host, a sibling
    subdomain: SameSite does not stop those) opens the mission stream, the view's events or viser with the
    operator's cookie; every upgrade is closed before it is accepted. The page's own origin is let in."""
    client, _ = api
    login = client.post("/api/v1/auth/login", json={"token": ADMIN_TOKEN}, headers={"Origin": "http://testserver"})
    assert login.status_code == 200, login.text
    for socket in ("/api/v1/viewer/events", "/api/v1/missions/1/stream", "/viser"):
        with (
            pytest.raises(WebSocketDisconnect) as closed,
            client.websocket_connect(socket, headers={"Origin": "http://evil.example"}),
        ):
            pass
        assert closed.value.code == 1008 and "cross-site" in closed.value.reason, socket
    with client.websocket_connect("/api/v1/viewer/events", headers={"Origin": "http://testserver"}) as ws:
        assert ws.receive_json()["type"] == "view"  # the page's own origin, with the same cookie


def test_a_new_token_is_not_kept_by_any_cache(api):
    client, _ = api
    made = client.post("/api/v1/tokens", json={"name": "ground station", "role": "operator"})
    assert made.status_code == 201 and made.headers["cache-control"] == "no-store"
