"""Hostile bodies against a real `harp serve` over real sockets: refused before they are read.

An anonymous client announces a 60 MiB upload and sends a kilobyte: the 401 comes back at once. An oversized
body (declared, or streamed without a length) gets a 413; a cloud whose header lies gets a 422; the server
stays up throughout.
"""

from __future__ import annotations

import os
import socket
import time

import httpx
import pytest

from tests.server_process import AUTH, free_port, start_server


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    data = tmp_path_factory.mktemp("hostile") / "data"
    port = free_port()
    process = start_server(
        data,
        port,
        env={
            "HARP_MAX_UPLOAD_MB": "8", "HARP_MAX_JSON_KB": "64", "HARP_MAX_POINTS": "1000",
            "HARP_HEADER_TIMEOUT_S": "2", "HARP_BODY_TIMEOUT_S": "2",
        },
    )  # fmt: skip
    yield f"http://127.0.0.1:{port}", port, process
    process.terminate()
    process.wait(timeout=30)


def raw_request(port: int, head: str, body: bytes, *, timeout_s: float = 20.0) -> str:
    """Send ``head`` and the first part of a body, then read the whole reply without sending the rest."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as s:
        s.sendall(head.encode() + body)
        reply = b""
        while True:
            chunk = s.recv(65536)
            if not chunk:
                break
            reply += chunk
            headers, _, content = reply.partition(b"\r\n\r\n")
            length = next(
                (
                    int(line.split(b":")[1])
                    for line in headers.split(b"\r\n")
                    if line.lower().startswith(b"content-length")
                ),
                None,
            )
            if length is not None and len(content) >= length:
                break
        return reply.decode(errors="replace")


def test_an_anonymous_upload_is_refused_before_its_body(server):
    _, port, _ = server
    head = (
        "POST /api/v1/maps HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary=b\r\n"
        f"Content-Length: {60 * 2**20}\r\n\r\n"
    )
    reply = raw_request(port, head, b"--b\r\n" + b"x" * 1024)  # 1 kB of the 60 MiB it announced
    assert reply.startswith("HTTP/1.1 401") and "authentication required" in reply


def test_a_viewer_s_upload_is_refused_before_its_body(server):
    url, port, _ = server
    viewer = httpx.post(f"{url}/api/v1/tokens", json={"name": "wall screen", "role": "viewer"}, headers=AUTH)
    head = (
        "POST /api/v1/maps HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary=b\r\n"
        f"Authorization: Bearer {viewer.json()['token']}\r\nContent-Length: {7 * 2**20}\r\n\r\n"
    )
    reply = raw_request(port, head, b"--b\r\n" + b"x" * 1024)  # 1 kB of the 7 MiB it announced
    assert reply.startswith("HTTP/1.1 403") and "needs the operator role" in reply, reply[:300]


def test_a_body_over_the_limit_is_413_declared_or_streamed(server):
    url, port, _ = server
    head = (
        "POST /api/v1/maps HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary=b\r\n"
        f"Authorization: {AUTH['Authorization']}\r\nContent-Length: {9 * 2**20}\r\n\r\n"
    )
    assert raw_request(port, head, b"--b\r\n").startswith("HTTP/1.1 413")

    def chunks():
        for _ in range(200):  # 200 x 64 KiB = 12.5 MiB of JSON, no Content-Length
            yield b" " * 65536

    response = httpx.post(f"{url}/api/v1/plans", content=chunks(), headers={**AUTH, "Content-Type": "application/json"})
    assert response.status_code == 413 and "limit of 0.0625 MiB" in response.json()["error"]
    assert httpx.get(f"{url}/api/v1/health").status_code == 200


def test_a_lying_cloud_header_is_a_clear_422_and_the_server_stays_up(server):
    url, _, _ = server
    liar = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 1000000000\nDATA ascii\n0 0 0\n"
    response = httpx.post(f"{url}/api/v1/maps", files={"file": ("liar.pcd", liar)}, headers=AUTH, timeout=30)
    assert response.status_code == 422 and "claims 1,000,000,000 points" in response.json()["error"]
    honest = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 2000\nDATA binary\n"
    response = httpx.post(f"{url}/api/v1/maps", files={"file": ("big.pcd", honest + b"\0" * 24000)}, headers=AUTH)
    assert response.status_code == 413 and "2,000 points; the limit is 1,000" in response.json()["error"]
    assert httpx.get(f"{url}/api/v1/health").status_code == 200


def test_responses_carry_security_headers_and_the_database_is_private(server, tmp_path_factory):
    url, _, _ = server
    for path in ("/", "/api/v1/health", "/api/v1/maps"):
        headers = httpx.get(f"{url}{path}").headers
        assert headers["x-content-type-options"] == "nosniff", path
        assert headers["content-security-policy"] == "frame-ancestors 'self'" and headers["referrer-policy"]
    database = next(tmp_path_factory.getbasetemp().glob("hostile*/data/harp.db"))
    assert database.stat().st_mode & 0o077 == 0  # neither group nor others may read it


@pytest.mark.parametrize(
    ("path", "body", "message"),
    [
        ("/api/v1/exports/survey", {"polygon_lonlat": [[0, 0], [0.001, 0], [0.001, 0.001]], "line_spacing_m": 5e-324},
         "countless lines"),
        ("/api/v1/exports/survey", {"polygon_lonlat": [[0, 0], [0.001, 0], [0.001, 0.001]], "altitude_m": 5e-324},
         "lines"),
        ("/api/v1/missions", {"kind": "survey", "map_id": 1, "polygon": [[1, 1], [17, 1], [17, 7]],
                              "altitude_m": 5e-324}, "lines"),
        ("/api/v1/missions", {"kind": "survey", "map_id": 1, "polygon": [[1, 1], [17, 1], [17, 7]],
                              "altitude_m": 3, "resolution": 5e-324}, "greater than or equal to 0.01"),
    ],
)  # fmt: skip
def test_subnormal_survey_figures_get_422_not_500(api_factory, path, body, message):
    client, _ = api_factory(demo_map=True)
    response = client.post(path, json=body)
    assert response.status_code == 422 and message in response.text, response.text
    assert client.get("/api/v1/missions").json()["missions"] == []


def test_ids_beyond_a_database_integer_in_the_viewer_get_422(api_factory):
    client, _ = api_factory(demo_map=True)
    for field in ("map_id", "plan_id", "mission_id"):
        response = client.put("/api/v1/viewer", json={field: 2**63})
        assert response.status_code == 422, (field, response.text)


def test_a_number_is_not_a_time(api_factory):
    """``until=0.5`` would be read as half a second after 1970: a time is ISO 8601 or refused."""
    client, _ = api_factory()
    for path in ("/api/v1/missions", "/api/v1/exports/missions"):
        for value in ("0.5", "1e9", "1735000000"):
            response = client.get(path, params={"until": value})
            assert response.status_code == 422 and "ISO 8601" in response.text, (path, value, response.text)
    assert client.get("/api/v1/missions", params={"since": "2026-12-24T15:00:00Z"}).status_code == 200


def _logins(url: str, forwarded_for: list[str], **headers: str) -> list[httpx.Response]:
    return [
        httpx.post(f"{url}/api/v1/auth/login", json={"token": f"guess-{k}"}, headers={"X-Forwarded-For": ip, **headers})
        for k, ip in enumerate(forwarded_for)
    ]


@pytest.mark.parametrize("proxy", [None, "127.0.0.1"], ids=["no-proxy", "trusted-proxy"])
def test_forwarded_headers_count_only_from_a_configured_proxy(tmp_path, proxy):
    """Without HARP_FORWARDED_ALLOW_IPS a client rotating X-Forwarded-For is still one address, and guessing
    tokens on any endpoint counts as on the login; behind a configured proxy the forwarded address is the
    client (another one is not held back) and X-Forwarded-Proto: https makes the cookie Secure."""
    port = free_port()
    process = start_server(tmp_path / "data", port, env={"HARP_FORWARDED_ALLOW_IPS": proxy})
    url = f"http://127.0.0.1:{port}"
    try:
        rotating = [f"203.0.113.{k}" for k in range(6)]
        _logins(url, rotating)
        guesses = [
            httpx.get(f"{url}/api/v1/maps", headers={"Authorization": f"Bearer guess-{k}", "X-Forwarded-For": ip})
            for k, ip in enumerate(rotating)
        ]
        if proxy is None:  # six logins and four tokens reach the limit of ten; every later guess is held back
            assert [r.status_code for r in guesses] == [401] * 4 + [429] * 2
            assert int(guesses[-1].headers["Retry-After"]) > 0
            assert "too many invalid tokens from 127.0.0.1" in guesses[-1].json()["error"]
            return
        assert [r.status_code for r in guesses] == [401] * 6  # six addresses, two guesses each
        signed_in = httpx.post(
            f"{url}/api/v1/auth/login",
            json={"token": AUTH["Authorization"].split()[1]},
            headers={"X-Forwarded-For": "198.51.100.7", "X-Forwarded-Proto": "https"},
        )
        assert signed_in.status_code == 200
        cookie = signed_in.headers["set-cookie"].lower()
        assert "secure" in cookie and "httponly" in cookie
        plain = httpx.post(f"{url}/api/v1/auth/login", json={"token": AUTH["Authorization"].split()[1]})
        assert "secure" not in plain.headers["set-cookie"].lower()  # plain http: a Secure cookie would be lost
    finally:
        process.terminate()
        process.wait(timeout=30)


def _open_fds(process) -> int:
    return len(os.listdir(f"/proc/{process.pid}/fd"))


def test_half_open_requests_are_closed_and_their_descriptors_freed(server):
    """200 anonymous connections that send part of a request head, and 50 that send nothing: each is closed
    (408 for a started head) once the head timeout passes, and the server's descriptors come back down."""
    url, port, process = server
    before = _open_fds(process)
    started = [socket.create_connection(("127.0.0.1", port)) for _ in range(200)]
    silent = [socket.create_connection(("127.0.0.1", port)) for _ in range(50)]
    for s in started:
        s.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n")  # and never the blank line
    try:
        for s in started + silent:
            s.settimeout(60)
            reply = s.recv(4096)  # the server ends it: 408 or a bare close, never a wait for ever
            assert reply in (b"",) or reply.startswith(b"HTTP/1.1 408"), reply[:100]
        assert started[0].recv(1) == b""  # closed after its answer
    finally:
        for s in started + silent:
            s.close()
    deadline = time.monotonic() + 30
    while _open_fds(process) > before + 10 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _open_fds(process) <= before + 10, (before, _open_fds(process))
    assert httpx.get(f"{url}/api/v1/health").status_code == 200


def test_a_body_that_stops_coming_is_408(server):
    _, port, _ = server
    head = (
        "POST /api/v1/plans HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
        f"Authorization: {AUTH['Authorization']}\r\nContent-Length: 1000\r\n\r\n"
    )
    reply = raw_request(port, head, b'{"map_id": ', timeout_s=60)  # 11 of its 1000 bytes, then nothing
    assert reply.startswith("HTTP/1.1 408") and "paused for more than 2 s" in reply, reply[:300]
