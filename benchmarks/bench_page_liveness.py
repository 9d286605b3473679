"""How soon the operator's page says the server is lost, and how many requests it leaves waiting, in Chromium.

A real ``harp serve`` (SQLite) flies the demo team at 1x; the page (Debian's Chromium, headless, with the
3-D view's iframe served an empty page to spare the machine a software renderer) follows it. Two faults, each
``--trials`` times:

- **hung**: every ``/api/v1`` answer is withheld in the browser for ``--hang`` seconds (a server that accepts
  and never answers: the worst case, since nothing fails);
- **refused** (the baseline): the same requests are refused at once (a server that is gone).

Printed: seconds from the fault to "server: LOST" on the page, and the requests sent during the hang.

    .venv/bin/python benchmarks/bench_page_liveness.py [--trials 3] [--hang 24]
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import tempfile
from pathlib import Path

import httpx
from bench_server import AUTH, TOKEN, free_port, serve  # the script's own folder is on sys.path
from playwright.sync_api import sync_playwright

from planner.synthetic import field_course

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"]
LOST = "() => document.querySelector('#server-status').textContent.startsWith('server: LOST')"
CONNECTED = "() => document.querySelector('#server-status').textContent === 'server: connected'"


def start_mission(base: str) -> None:
    scene = field_course()
    with httpx.Client(base_url=base, timeout=60, headers=AUTH) as client:
        map_id = client.get("/maps").json()["maps"][0]["id"]
        request = {"map_id": map_id, "goal": list(scene.goal), "starts": [list(scene.starts[0])]}
        plan = client.post("/plans", json=request).json()
        body = {"plan_id": plan["id"], "fleet_options": {"speed": 1, "seed": 1}, "start": True}
        client.post("/missions", json=body).raise_for_status()


def fault(page, kind: str, hang_s: float) -> tuple[float, int]:
    """Seconds until the page says LOST, and the requests sent while the fault lasted."""
    seen: list = []
    handler = (
        (lambda route: seen.append(route)) if kind == "hung" else (lambda route: (seen.append(route), route.abort()))
    )
    page.route("**/api/v1/**", handler)
    t0 = page.evaluate("() => performance.now()")
    page.wait_for_function(LOST, polling=50, timeout=60_000)
    lost_s = (page.evaluate("() => performance.now()") - t0) / 1000
    page.wait_for_timeout(max(0.0, 1000 * hang_s - 1000 * lost_s))
    page.unroute("**/api/v1/**")
    if kind == "hung":
        for route in seen:
            with contextlib.suppress(Exception):  # the page gave up on it: nothing to answer
                route.continue_()
    page.wait_for_function(CONNECTED, polling=50, timeout=60_000)
    return lost_s, len(seen)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--hang", type=float, default=24.0, help="seconds each fault lasts")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        port = free_port()
        server = serve(Path(scratch), port)
        try:
            start_mission(f"http://127.0.0.1:{port}/api/v1")
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
                context = browser.new_context(viewport={"width": 1280, "height": 720})
                context.route("**/viser", lambda route: route.fulfill(body="<!doctype html><title>3-D view</title>"))
                page = context.new_page()
                page.goto(f"http://127.0.0.1:{port}/")
                page.wait_for_function("() => document.querySelector('#login').open", polling=50)
                page.fill("#login-token", TOKEN)
                page.click("#login-submit")
                page.wait_for_function(CONNECTED, polling=50, timeout=60_000)
                page.wait_for_function("() => document.querySelector('#top-state').textContent === 'running'",
                                       polling=100, timeout=60_000)  # fmt: skip
                results = {
                    kind: [fault(page, kind, args.hang) for _ in range(args.trials)] for kind in ("refused", "hung")
                }
                browser.close()
        finally:
            server.terminate()
            server.wait(timeout=30)
    base = statistics.median(s for s, _ in results["refused"])
    print(f"the page against a faulty server, {args.trials} trial(s) of {args.hang:g} s each:")
    for kind, runs in results.items():
        lost = [s for s, _ in runs]
        asked = [n for _, n in runs]
        ratio = statistics.median(lost) / max(base, 1e-3)
        print(
            f"  {kind:<8} LOST after {min(lost):5.2f}-{max(lost):5.2f} s (median {statistics.median(lost):5.2f}, "
            f"x{ratio:5.1f} of refused); requests during the fault {min(asked)}-{max(asked)}"
        )


if __name__ == "__main__":
    main()
