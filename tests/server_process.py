"""Real `harp serve` processes for end-to-end tests: start on a free port, wait until healthy, poll."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx

from tests.api_fixtures import ADMIN_TOKEN

AUTH = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(
    data_dir: Path, port: int, *, env: dict[str, str | None] | None = None, args: tuple[str, ...] = ()
) -> subprocess.Popen[bytes]:
    """``harp serve`` on ``port`` with the test admin token; its stderr goes to ``server-<port>.log``.
    ``env`` adds variables, and unsets those given as None."""
    merged = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "HARP_DEMO_MAP": "false",
        "HARP_BOOTSTRAP_TOKEN": ADMIN_TOKEN,
        **(env or {}),
    }
    environment = {k: v for k, v in merged.items() if v is not None}
    log_path = server_log(data_dir, port)
    with log_path.open("ab") as log_file:
        process = subprocess.Popen(
            [sys.executable, "-m", "backend.cli", "serve", "--port", str(port), "--data-dir", str(data_dir), *args],
            env=environment,
            stdout=subprocess.DEVNULL,
            stderr=log_file,
        )
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and process.poll() is None:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=1).status_code == 200:
                return process
        except httpx.HTTPError:
            time.sleep(0.1)
    process.kill()
    raise AssertionError(f"server did not come up:\n{log_path.read_text()[-3000:]}")


def server_log(data_dir: Path, port: int) -> Path:
    return data_dir.parent / f"server-{port}.log"


def poll(
    url: str, condition: Callable[[dict[str, Any]], bool], timeout_s: float = 60.0, headers: dict[str, str] = AUTH
) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    body: dict[str, Any] = {}
    while time.monotonic() < deadline:
        body = httpx.get(url, timeout=5, headers=headers).json()
        if condition(body):
            return body
        time.sleep(0.05)
    raise AssertionError(f"condition never met; last {body}")
