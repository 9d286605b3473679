"""The operator's page in a real browser: Debian's Chromium, headless, driven by Playwright.

One walk through the product as an operator does it, against a server running in this process: upload a
scout cloud, plan and compare, check that the 3-D view received the layers, routes and goal, add a start by
clicking the terrain, run a mission on the simulated team, watch the modules move, take over and hand back,
see the autonomy ratio change, download a log, then a module's link loss and the server's loss.

Each step writes a screenshot to ``$HARP_TEST_ARTIFACTS/browser`` (default: the temp folder's
``harp-test-artifacts/browser``) for a person to look at. Skipped when Chromium or Playwright is missing
(``scripts/chromium.sh`` installs Chromium; Playwright is a dev dependency). No browser is ever downloaded.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from tests.api_fixtures import ADMIN_TOKEN
from tests.tile_server import TileServer

# One browser at a time, on one worker: each draws the 3-D view in software (a core), and two at once slowed
# both walks and every test beside them.
pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("browser")]

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
if not CHROMIUM.exists():
    pytest.skip(
        f"{CHROMIUM} not found: run scripts/chromium.sh (as root) to install Debian's chromium", allow_module_level=True
    )
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed (dev dependency)")

ARTIFACTS = Path(os.environ.get("HARP_TEST_ARTIFACTS", Path(tempfile.gettempdir()) / "harp-test-artifacts")) / "browser"
GOAL = (16.5, 6.0)
START = (1.0, 1.5)
SECOND_START = (1.0, 6.5)
PICKED_START = (13.5, 3.0)
"""Free ground past the obstacle band, clicked in the 3-D view."""
COUNT_VISER_FRAMES = """
(() => {
  const Native = window.Worker;
  window.__viserFrames = [];
  window.Worker = class extends Native {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", () => window.__viserFrames.push(performance.now()));
    }
  };
})();
"""
"""Counts what viser's WebSocket worker hands the 3-D view (time stamps), installed before the page's scripts."""
BANNERS = "() => [...document.querySelectorAll('[id^=banner-]')].map((b) => b.id + ': ' + b.textContent.trim())"
STATE_COLOUR = "() => getComputedStyle(document.querySelector('#top-state')).backgroundColor"
SHOW_PLATFORM = """(name) => window.harp.showPlan(
    window.harp.state.compare.platforms.find((p) => p.platform === name), {draw: false})"""
"""Show the comparison's plan of one platform on the page (the 3-D view keeps the one it draws)."""
TREE = "() => window.__viserSceneTree ? Object.keys(window.__viserSceneTree.getState()) : []"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LiveServer:
    """The whole app under uvicorn on a free loopback port, in a thread of this process."""

    def __init__(
        self, data_dir: Path, port: int | None = None, basemap_url: str | None = None, database_url: str | None = None
    ) -> None:
        import uvicorn

        from backend.app import create_app
        from backend.settings import Settings

        self.data_dir = data_dir
        self.port = port or _free_port()
        self.basemap_url = basemap_url
        settings = Settings(
            data_dir=data_dir, demo_map=False, bootstrap_token=ADMIN_TOKEN, basemap_url=basemap_url,
            database_url=database_url,
        )  # fmt: skip
        self.app = create_app(settings)
        config = uvicorn.Config(
            self.app,
            host="127.0.0.1",
            port=self.port,
            log_level="warning",
            ws="websockets-sansio",
            timeout_graceful_shutdown=2,
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="live-server", daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> LiveServer:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the live server did not start")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)

    def get(self, path: str):
        request = urllib.request.Request(self.url + path, headers={"Authorization": f"Bearer {ADMIN_TOKEN}"})
        with urllib.request.urlopen(request, timeout=30) as response:
            return json.loads(response.read())


def _scout_cloud(path: Path) -> Path:
    """The synthetic field course as the scout would send it: a LAS file."""
    import laspy

    from planner.synthetic import field_course

    xyz = field_course().points
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.zeros(3)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.write(path)
    return path


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    tiles = TileServer()  # basemap imagery from loopback: no tile comes from the internet
    server = LiveServer(tmp_path_factory.mktemp("live"), basemap_url=tiles.url).start()
    yield server
    server.stop()
    tiles.close()


@pytest.fixture(scope="module")
def page():
    shutil.rmtree(ARTIFACTS, ignore_errors=True)
    ARTIFACTS.mkdir(parents=True)
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        context = browser.new_context(viewport={"width": 1600, "height": 1000}, accept_downloads=True)
        context.add_init_script(COUNT_VISER_FRAMES)
        tab = _watched(context.new_page())
        tab.browser_ = browser
        yield tab
        browser.close()


EXPECTED_CONSOLE = ("Failed to load resource", "net::ERR_", "WebSocket connection to", "WebSocket is closed")
"""Console errors a lost server or a refused request causes (the page says those in its own words)."""


def _watched(tab):
    """A page whose script errors and unexpected console errors are collected; dialogs are accepted."""
    tab.errors = []
    tab.on("pageerror", lambda e: tab.errors.append(str(e)))
    tab.on(
        "console",
        lambda m: m.type == "error" and not any(x in m.text for x in EXPECTED_CONSOLE) and tab.errors.append(m.text),
    )
    tab.on("dialog", lambda d: d.accept())
    return tab


def _call(live, method: str, path: str, body=None, token: str = ADMIN_TOKEN):
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(
        live.url + path, data=data, method=method,
        headers={"Authorization": f"Bearer {token}", "Content-Type": "application/json"},
    )  # fmt: skip
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return json.loads(response.read())
    except urllib.error.HTTPError as exc:
        raise AssertionError(f"{method} {path}: {exc.code} {exc.read().decode(errors='replace')}") from None


def _second_page(page, live, token: str, width: int, height: int):
    """Another operator's (or viewer's) browser at ``width`` x ``height``, logged in with ``token``."""
    context = page.browser_.new_context(viewport={"width": width, "height": height})
    # this browser's layout is what is checked: an empty 3-D view spares two cores a second software renderer
    context.route("**/viser", lambda route: route.fulfill(body="<!doctype html><title>3-D view</title>"))
    other = _watched(context.new_page())
    other.goto(live.url + "/")
    until(other, "() => document.querySelector('#login').open")
    other.fill("#login-token", token)
    other.click("#login-submit")
    until(other, "() => document.querySelector('#server-status').textContent === 'server: connected'", timeout=30_000)
    return other


def _box(page, selector: str) -> dict:
    return page.locator(selector).bounding_box()


def _boxes(page, selectors: list[str]) -> list[dict]:
    """The boxes of several elements measured in one go: the bar's texts change several times a second, and
    boxes read one by one can come from two different layouts."""
    return page.evaluate(
        """(selectors) => selectors.map((s) => {
            const r = document.querySelector(s).getBoundingClientRect();
            return {x: r.x, y: r.y, width: r.width, height: r.height};
        })""",
        selectors,
    )


def _inside(box: dict, width: int, height: int) -> bool:
    return (
        box is not None
        and box["x"] >= 0
        and box["y"] >= 0
        and box["x"] + box["width"] <= width + 1
        and (box["y"] + box["height"] <= height + 1)
    )


def _apart(a: dict, b: dict) -> bool:
    return (
        a["x"] + a["width"] <= b["x"]
        or b["x"] + b["width"] <= a["x"]
        or a["y"] + a["height"] <= b["y"]
        or (b["y"] + b["height"] <= a["y"])
    )


class Steps:
    """Numbered screenshots of the walk."""

    def __init__(self, page) -> None:
        self.page = page
        self.n = 0
        self.paths: list[Path] = []

    def shot(self, name: str, *, scroll_to: str | None = None) -> None:
        if scroll_to:
            self.page.locator(scroll_to).scroll_into_view_if_needed()
        self.n += 1
        path = ARTIFACTS / f"{self.n:02d}-{name}.png"
        self.page.screenshot(path=str(path))
        self.paths.append(path)


def _on_screen(live, xy) -> tuple[float, float]:
    """Pixel of map point ``(x, y)`` (on the ground) in the view, from the browser's camera as viser knows it."""
    viewer = live.app.state.ctx.extras["viewer"]
    camera = next(iter(viewer.server.get_clients().values())).camera
    last = None
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:  # the browser eases its camera into place: wait until it has settled
        pose = np.concatenate([camera.position, camera.wxyz, [camera.image_width, camera.image_height]])
        if last is not None and np.allclose(pose, last, atol=1e-4):
            break
        last = pose
        time.sleep(0.4)
    terrain = viewer.scene.terrain
    p = viewer.scene.frame.to_scene([xy[0], xy[1], terrain.ground_z(*xy)]).astype(np.float64)
    w, x, y, z = camera.wxyz  # camera-to-world rotation, OpenCV axes: x right, y down, z forward
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    cam = rotation.T @ (p - camera.position)
    focal = camera.image_height / 2 / np.tan(camera.fov / 2)
    return camera.image_width / 2 + focal * cam[0] / cam[2], camera.image_height / 2 + focal * cam[1] / cam[2]


def _pick_a_start(page, view, live) -> str | None:
    """Pick a start at PICKED_START in the 3-D view; None once its marker is in the view, else what went wrong."""
    shown = f"() => ({TREE})().filter((n) => /^\\/plan\\/starts\\/\\d+$/.test(n)).length"
    before = view.evaluate(shown)
    picks = live.get("/api/v1/viewer")["last_pick"]
    press(page, "#pick-start")
    page.wait_for_selector("#banner-flash:has-text('Click the terrain')")
    until(page, "() => document.querySelector('#pick-start').getAttribute('aria-pressed') === 'true'")  # armed, shown
    box = page.locator("#viewer").bounding_box()
    u, v = _on_screen(live, PICKED_START)
    for _ in range(20):  # the first click may reach the view before viser has enabled its click reports
        page.mouse.click(box["x"] + u, box["y"] + v)
        if live.get("/api/v1/viewer")["last_pick"] != picks:
            break
        time.sleep(0.25)
    banners: list[str] = []  # every banner the page showed meanwhile (a flash lasts 6 s)
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline:
        if view.evaluate(shown) > before:
            return None
        banners += [b for b in page.evaluate(BANNERS) if b not in banners]
        time.sleep(0.1)
    scene = live.app.state.ctx.extras["viewer"].scene  # where the new start got lost: page, server or view
    return (
        f"the new start never reached the 3-D view; banners: {banners!r}, "
        f"start rows: {page.locator('.start-row').count()}, server view: {live.get('/api/v1/viewer')}, "
        f"server scene: {sorted(n for n in scene.nodes if n.startswith('/plan/starts'))}, "
        f"browser scene: {[n for n in view.evaluate(TREE) if 'starts' in n]}"
    )


def until(target, script: str, timeout: float = 30_000) -> None:
    """Wait for a page or frame condition, polling on a timer (Playwright's default polls per animation frame,
    which crawls while the software renderer draws the 3-D view). The default is generous: a shared CI machine
    runs the page, its software-rendered 3-D view and the server beside the rest of the suite."""
    # a page between loads (a login reloads it) has no elements for a moment: false, not an error
    guarded = f"() => {{ try {{ return ({script})(); }} catch (e) {{ return false; }} }}"
    target.wait_for_function(guarded, timeout=timeout, polling=50)


def _acknowledge_all(page) -> None:
    """Press A (acknowledge every alert) until none is unread: the team may raise another one meanwhile."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    for _ in range(20):
        page.keyboard.press("a")
        try:
            until(page, "() => document.querySelector('#alert-count').textContent === '0'", timeout=1_000)
            return
        except PlaywrightTimeout:
            continue
    raise AssertionError(f"alerts stay unread: {_text(page, '#alert-count')}")


def _until_state(page, live, wanted: str, timeout: float = 30_000) -> None:
    """Wait for the page's mission state; on a timeout, say what the server holds (state, phase, last events),
    so that a failure tells a page that missed an update from a mission that never got there."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        until(page, f"() => document.querySelector('#top-state').textContent === {json.dumps(wanted)}", timeout=timeout)
    except PlaywrightTimeout:
        mission_id = int(_text(page, "#top-mission").lstrip("#"))
        record = live.get(f"/api/v1/missions/{mission_id}")
        events = live.get(f"/api/v1/missions/{mission_id}/events?limit=8")["events"]
        raise AssertionError(
            f"the page shows {_text(page, '#top-state')!r}, not {wanted!r}; the server has mission {mission_id} "
            f"{record['state']} (phase {record['phase']}, awaiting {record['awaiting_operator']}); last events: "
            + "; ".join(f"{e['t_s']:.1f} {e['kind']} {e.get('data')}" for e in events)
        ) from None


PRESSABLE = """(selector) => {
  const button = document.querySelector(selector);
  if (!button || button.disabled) return "disabled";
  button.scrollIntoView({ block: "nearest" });
  const r = button.getBoundingClientRect();
  const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
  if (hit === button || button.contains(hit)) return "";
  return hit ? `covered by ${hit.tagName.toLowerCase()}#${hit.id}.${hit.className}` : "off screen";
}"""
"""Why an operator could not press the button now ("" when they could): disabled, or what lies over it."""


def press(page, selector: str, timeout: float = 30_000) -> None:
    """Click a button once it is enabled and nothing covers it, without Playwright's per-frame actionability
    checks (a forced click lands on whatever lies over the button: a banner that had just appeared took the
    Abort press of a walk, and the mission flew on to its end)."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        until(page, f"() => ({PRESSABLE})({json.dumps(selector)}) === ''", timeout=timeout)
    except PlaywrightTimeout:
        why = page.evaluate(f"({PRESSABLE})({json.dumps(selector)})")
        raise AssertionError(f"{selector} could not be pressed: {why}") from None
    page.click(selector, force=True)


def hold(page, selector: str, ms: int = 1_200) -> None:
    """Press and hold a control with the mouse (TAKE OVER takes over only when held), once it can be pressed."""
    until(page, f"() => ({PRESSABLE})({json.dumps(selector)}) === ''")
    box = page.locator(selector).bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.wait_for_timeout(ms)
    page.mouse.up()


def _viewer(page, timeout_s: float = 30.0):
    """The 3-D view's iframe, once it has loaded (after a reconnection it is loading again for a moment)."""
    deadline = time.monotonic() + timeout_s
    while True:
        frame = next((f for f in page.frames if f.url.endswith("/viser")), None)
        if frame is not None or time.monotonic() > deadline:
            assert frame is not None, f"no 3-D view among the page's frames: {[f.url for f in page.frames]}"
            return page.frame_locator("#viewer"), frame
        page.wait_for_timeout(100)


def _text(page, selector: str) -> str:
    return page.locator(selector).inner_text().strip()


def test_an_operator_plans_runs_takes_over_and_downloads_the_log(live, page, tmp_path):
    steps = Steps(page)
    page.goto(live.url + "/")
    # -- log in with the admin token (the page keeps it as an HttpOnly cookie) ------------------------------
    until(page, "() => document.querySelector('#login').open")
    page.fill("#login-token", "not-a-token")
    page.click("#login-submit")
    until(page, "() => document.querySelector('#login-error').textContent.includes('not valid')")
    page.fill("#login-token", ADMIN_TOKEN)
    page.click("#login-submit")
    until(page, "() => document.querySelector('#who').textContent.includes('admin')", timeout=30_000)
    until(page, "() => document.querySelector('#server-status').textContent === 'server: connected'")
    _, view = _viewer(page)
    until(view, "() => window.__viserSceneTree !== undefined", timeout=30_000)
    close = view.locator(".mantine-Notification-closeButton")  # "software WebGL" notice of the headless GPU
    if close.count():
        close.first.click()

    # -- a scout cloud: upload with progress, summary ------------------------------------------------------
    assert page.locator("#upload-progress").is_hidden()  # no "0 %" before any upload
    page.set_input_files("#upload-file", str(_scout_cloud(tmp_path / "field_course.las")))
    page.fill("#upload-name", "field course (browser test)")
    page.click("#upload-form button[type=submit]")
    until(page, "() => /map #\\d+ ready/.test(document.querySelector('#upload-text').textContent)", timeout=60_000)
    summary = _text(page, "#map-summary")
    record = live.get("/api/v1/maps")["maps"][0]
    rows, cols = record["shape"]
    assert f"({rows} × {cols} cells of 0.1 m)" in summary and "217,597 used" in summary
    assert f"Observed\n{100 * record['observed_fraction']:.1f} %" in summary
    assert f"Obstacles\n{100 * record['obstacle_fraction']:.1f} %" in summary
    quality = record["quality"]  # how the ground was found, and how far the map can be trusted
    assert "Ground\nSMRF ground filter" in summary
    assert f"Coverage\n{100 * quality['coverage']:.1f} % of the scanned area" in summary
    assert page.locator("#map-summary .map-warnings li").count() == len(quality["warnings"])
    until(view, f"() => ({TREE})().includes('/map/terrain')", timeout=20_000)
    context = ["/map/grid", "/map/scale", "/map/scale/label", "/map/north", "/map/north/label"]
    # ground context: grid, scale bar, north (+y: no geo origin); the view applies its messages as it draws
    until(view, f"() => {json.dumps(context)}.every((name) => ({TREE})().includes(name))", timeout=20_000)
    assert "/map/basemap" not in view.evaluate(TREE)  # and no imagery without one
    steps.shot("map-uploaded")

    # -- plan and compare ---------------------------------------------------------------------------------------
    page.click("#tabs button[data-tab=plan]")
    page.fill("#goal-x", str(GOAL[0]))
    page.fill("#goal-y", str(GOAL[1]))
    page.locator(".start-row .sx").first.fill(str(START[0]))
    page.locator(".start-row .sy").first.fill(str(START[1]))
    page.click("#add-start")
    page.locator(".start-row .sx").nth(1).fill(str(SECOND_START[0]))
    page.locator(".start-row .sy").nth(1).fill(str(SECOND_START[1]))
    press(page, "#plan-button")
    page.wait_for_selector("#energy-chart svg", timeout=60_000)
    bars = page.eval_on_selector_all("#energy-chart rect[data-platform]", "rs => rs.map(r => r.dataset.platform)")
    assert {"harp", "monolithic", "aerial"} <= set(bars)
    assert page.locator('#energy-chart rect[data-infeasible="ground"]').count() == 1  # ground-only cannot reach
    assert "infeasible" in _text(page, "#energy-chart")
    table = _text(page, "#route-table")
    assert "undock" in table and "dock" in table and "formation flight" in table
    # every row of the table carries its energy, transitions too, and the rows add up to the route's total
    sums = page.evaluate(
        """() => {
            const cells = (sel) => [...document.querySelectorAll(sel)].map((td) => parseFloat(td.textContent));
            return {rows: cells('#route-table tbody td:nth-child(4)'),
                    total: cells('#route-table tfoot td:nth-child(4)')[0],
                    undock: cells('#route-table tbody tr[data-kind=undock] td:nth-child(4)')};
        }"""
    )
    assert sums["undock"] and sums["undock"][0] > 0 and all(np.isfinite(sums["rows"]))
    assert sum(sums["rows"]) == pytest.approx(sums["total"], abs=0.005 * len(sums["rows"]))
    assert "2 of 2 starts reach the goal" in _text(page, "#plan-status")
    # each flight leg's height profile: its altitude over what stands under the formation, by the clearance
    assert page.locator("#route-table figure.profile svg polyline.profile-flight").count() >= 1
    least = page.get_attribute("#route-table [data-least-clearance]", "data-least-clearance")
    assert least and float(least) >= 1.5 - 1e-3  # flight_clearance_m over the course's 0.55 m boxes
    # a plan whose starts cannot reach the goal (ground-only here) marks each start row with its reason
    page.evaluate(SHOW_PLATFORM, "ground")
    until(page, "() => document.querySelectorAll('.start-row.infeasible').length === 2")
    assert page.locator(".start-row.infeasible").first.get_attribute("title")
    assert (
        page.locator("#route-tabs button.infeasible").count() == 2 and page.locator(".infeasible-reason").count() == 1
    )
    page.evaluate(SHOW_PLATFORM, "harp")
    until(page, "() => document.querySelectorAll('.start-row.infeasible').length === 0")
    until(view, f"() => ({TREE})().includes('/plan/routes/1/air')", timeout=20_000)
    nodes = set(view.evaluate(TREE))
    assert {"/cost_to_go/ground", "/cost_to_go/air", "/plan/goal", "/plan/starts/0", "/plan/starts/1"} <= nodes
    assert {"/plan/routes/0/ground", "/plan/routes/0/air", "/plan/routes/0/transitions"} <= nodes
    steps.shot("planned")
    steps.shot("energy-chart", scroll_to="#energy-chart")
    steps.shot("segments-table", scroll_to="#route-table")

    # -- a new start picked on the terrain: its route at once from the existing cost-to-go -------------------
    started = time.monotonic()
    for attempt in range(2):
        problem = _pick_a_start(page, view, live)
        if problem is None:
            break
        # Seen about once in five loaded runs: say where the start got lost, then pick once more.
        (ARTIFACTS / f"pick-attempt-{attempt + 1}.txt").write_text(problem + "\n")
        print(problem)
    else:
        raise AssertionError(problem)
    picked_in_s = time.monotonic() - started  # a figure for the artifacts, not a pass mark
    pick = live.get("/api/v1/viewer")["last_pick"]
    assert (pick["x"], pick["y"]) == pytest.approx(PICKED_START, abs=0.15)  # where the click meant
    rows = page.locator(".start-row").count()
    assert rows >= 3 and page.locator("#route-tabs button").count() == rows  # one route per start
    assert f"of {rows} starts reach the goal" in _text(page, "#plan-status")  # the status follows the starts
    assert page.locator("#pick-start").get_attribute("aria-pressed") == "false"  # the pick is done
    steps.shot("start-picked")

    # -- each map keeps its own goal, starts and plan ------------------------------------------------------
    first_map = record["id"]
    goal_of = lambda: (float(page.input_value("#goal-x")), float(page.input_value("#goal-y")))  # noqa: E731
    goal_before = goal_of()
    page.click("#tabs button[data-tab=map]")
    page.fill("#upload-name", "second field")
    page.fill("#upload-geo", "0.00005, 0.00005")  # a local scan tied to WGS84: imagery goes under it
    page.click("#upload-form button[type=submit]")
    until(page, "() => /map #\\d+ ready/.test(document.querySelector('#upload-text').textContent)", timeout=60_000)
    second_map = int(page.input_value("#map-select"))
    assert second_map != first_map
    until(view, f"() => ({TREE})().includes('/map/basemap')", timeout=30_000)  # the tiles, laid under it
    page.click("#tabs button[data-tab=plan]")
    assert page.locator(".start-row").count() == 1 and _text(page, "#plan-status") == ""  # its own, fresh
    assert goal_of() != goal_before
    page.click("#tabs button[data-tab=map]")
    page.select_option("#map-select", str(first_map))
    page.click("#tabs button[data-tab=plan]")
    until(page, f"() => document.querySelectorAll('.start-row').length === {rows}")
    assert goal_of() == goal_before
    assert f"of {rows} starts reach the goal" in _text(page, "#plan-status")
    until(view, f"() => ({TREE})().includes('/plan/starts/{rows - 1}')", timeout=20_000)  # its plan, drawn again

    # -- a mission on the simulated team; its first six landings miss: the executor re-plans through a second
    # docking site after the first site's three, then asks for an operator ------------------------------------
    press(page, "#tabs button[data-tab=mission]")
    page.select_option("#mission-route", "0")
    page.fill("#mission-speed", "15")
    page.locator("#mission-form details summary").click()
    page.fill("#mission-faults", json.dumps([{"kind": "docking_miss", "attempts": 6, "miss_m": 0.3}]))
    press(page, "#mission-create")
    until(page, "() => document.querySelectorAll('#fleet tbody tr[data-module]').length === 6", timeout=20_000)
    until(view, f"() => ({TREE})().includes('/modules/payload/model')", timeout=20_000)
    position = "() => window.__viserSceneTree.getState()['/modules/payload'].position"
    first = json.dumps(view.evaluate(position))
    until(view, f"() => JSON.stringify(({position})()) !== {json.dumps(first)}", timeout=10_000)
    # What the browser receives while the team works: viser frames per second (each carries the newest poses),
    # and how often the headless software renderer draws.
    rates = view.evaluate(
        """() => new Promise(done => {
            const t0 = performance.now(); const n0 = window.__viserFrames.length; let draws = 0;
            const draw = () => { draws++; if (performance.now() - t0 < 1500) requestAnimationFrame(draw); };
            requestAnimationFrame(draw);
            setTimeout(() => done({frames: (window.__viserFrames.length - n0) / 1.5, draws: draws / 1.5}), 1500);
        })"""
    )
    figures = {**rates, "server_hz": live.get("/api/v1/viewer")["live_rate_hz"], "pick_to_route_s": picked_in_s}
    (ARTIFACTS / "figures.json").write_text(json.dumps(figures))
    assert rates["frames"] >= 10, f"the view received {rates['frames']} frames per second"
    bar = _boxes(page, ["#top-ar", "#top-telemetry", "#alert-bell", "#intervention"])
    if not all(_apart(a, b) for k, a in enumerate(bar) for b in bar[k + 1 :]):  # nothing in the top bar covers another
        steps.shot("top-bar-overlap")
        raise AssertionError(f"the top bar's parts overlap: {bar}; texts {_text(page, '#topbar')!r}")
    until(page, "() => /Wh/.test(document.querySelector('#fleet tr[data-module=payload]').textContent)")
    # the energy-against-plan check, with numbers made for it: 4 Wh used where 1 + 2 Wh were planned so far
    against = page.evaluate(
        """async () => (await import('/js/fleet.js')).energyAgainstPlan(
            [{planned_team_wh: 1}, {planned_team_wh: 2}, {planned_team_wh: 3}], 1, 4.0)"""
    )
    assert against == {"used": 4.0, "planned": 3.0, "ratio": pytest.approx(4 / 3), "ahead": True}
    # another operator changes the shared view: this page says who did
    other = _call(live, "POST", "/api/v1/tokens", {"name": "second operator", "role": "operator"})["token"]
    _call(live, "PUT", "/api/v1/viewer", {"map_id": record["id"]}, token=other)
    until(page, "() => document.querySelector('#view-notice').textContent.includes('second operator changed')")
    _call(live, "PUT", "/api/v1/viewer", {"mission_id": int(_text(page, "#top-mission").lstrip("#"))})
    steps.shot("mission-running")

    # -- the team holds at the dock: take over, then hand back; the autonomy ratio drops ---------------------
    page.wait_for_selector("#banner-awaiting", timeout=90_000)
    assert "asks for an operator" in _text(page, "#banner-awaiting")
    assert "re-planned (docking failed)" in _text(page, "#events")  # the first site was left out
    until(view, f"() => ({TREE})().includes('/plan/replan/label')", timeout=20_000)  # and its route drawn
    assert _text(page, "#top-state") == "paused: needs operator" and _text(page, "#top-phase") == "dock"
    awaiting_colour = page.evaluate(STATE_COLOUR)
    assert _text(page, "#top-control") == "needs operator"
    # the request is a critical alert that lasts until acknowledged, with an unread count
    until(page, "() => document.querySelector('#alert-bell').classList.contains('critical')")
    assert int(_text(page, "#alert-count")) >= 1
    page.click("#alert-bell")
    assert "asks for an operator" in _text(page, "#alert-list")
    steps.shot("alerts")
    page.click("#alert-close")
    # a supervisor's phone: state, autonomy ratio, alerts and TAKE OVER on screen, and the 3-D view
    phone = _second_page(page, live, ADMIN_TOKEN, 390, 844)
    until(phone, "() => document.querySelector('#top-state').textContent === 'paused: needs operator'", timeout=20_000)
    for selector in ("#top-state", "#top-ar", "#alert-bell", "#intervention-button"):
        assert _inside(_box(phone, selector), 390, 844), selector
    assert _box(phone, "#viewer")["height"] > 250
    phone.screenshot(path=str(ARTIFACTS / "phone-390x844.png"))
    assert phone.errors == []
    phone.context.close()
    # a viewer's laptop at 1280 x 720: operator controls disabled and saying why; nothing covers the AR
    watcher = _call(live, "POST", "/api/v1/tokens", {"name": "watcher", "role": "viewer"})["token"]
    laptop = _second_page(page, live, watcher, 1280, 720)
    until(laptop, "() => document.querySelector('#top-state').textContent === 'paused: needs operator'", timeout=20_000)
    for selector in ("#intervention-button", "#plan-button", "#btn-abort", "#mission-create"):
        assert laptop.locator(selector).is_disabled(), selector
        assert "Needs the operator role" in laptop.locator(selector).get_attribute("title"), selector
    bar = _boxes(laptop, ["#top-ar", "#top-telemetry", "#alert-bell", "#intervention"])
    assert all(_apart(a, b) for k, a in enumerate(bar) for b in bar[k + 1 :])
    assert _inside(_box(laptop, "#top-ar"), 1280, 720) and _inside(_box(laptop, "#intervention-button"), 1280, 720)
    laptop.screenshot(path=str(ARTIFACTS / "viewer-1280x720.png"))
    assert laptop.errors == []
    laptop.context.close()
    page.select_option("#intervention-module", "payload")
    page.fill("#intervention-reason", "final formation adjustment before docking")
    hold(page, "#intervention-button")
    until(page, "() => document.querySelector('#intervention-button').textContent === 'HAND BACK'")
    until(page, "() => parseFloat(document.querySelector('#top-ar').textContent) < 100", timeout=10_000)
    until(page, "() => document.querySelector('#top-control').textContent.startsWith('bootstrap admin · payload')")
    steps.shot("taken-over")
    page.locator("#intervention-reason").blur()  # out of the reason field: keys are shortcuts again
    page.keyboard.press("t")  # hand back by keyboard
    until(page, "() => document.querySelector('#intervention-button').textContent === 'TAKE OVER'")
    _acknowledge_all(page)
    critical = page.evaluate(
        "() => [...document.querySelectorAll('#alert-list li.critical:not(.acked)')].map((li) => li.textContent)"
    )
    assert not page.locator("#alert-bell").evaluate("b => b.classList.contains('critical')"), critical
    until(page, "() => document.querySelector('#top-state').textContent === 'completed'", timeout=60_000)
    mission_id = int(_text(page, "#top-mission").lstrip("#"))
    ar = live.get(f"/api/v1/missions/{mission_id}")["autonomy_ratio"]
    until(page, f"() => document.querySelector('#top-ar').textContent === '{100 * ar:.2f} %'")
    assert 0.0 < ar < 1.0
    metrics = live.get(f"/api/v1/missions/{mission_id}/metrics")["metrics"]
    assert metrics["autonomy_ratio_by_module"]["payload"] == pytest.approx(ar)
    docking = metrics["docking"]
    assert docking["attempts"] >= 7 and docking["successes"] == 1
    until(page, f"() => document.querySelectorAll('#docking tbody td.num').length === {docking['attempts']}")
    errors = [float(t.split()[0]) for t in page.locator("#docking tbody td.num").all_inner_texts()]
    assert max(errors) == pytest.approx(docking["touchdown_error_m"]["max"], abs=1e-3)  # shown to the mm
    steps.shot("mission-completed")
    steps.shot("timeline", scroll_to="#docking")

    # -- analysts: the list, metrics, a download ------------------------------------------------------------
    page.click("#tabs button[data-tab=analysis]")
    assert page.locator("#fleet tr[data-module=payload]").is_visible()  # the fleet panel is on every tab
    page.select_option("#f-state", "completed")
    page.click("#filter-form button[type=submit]")
    row = page.locator(f"#missions tbody tr[data-mission='{mission_id}']")
    row.click()
    page.wait_for_selector("#metrics dl")
    assert f"{100 * ar:.2f} %" in _text(page, "#metrics")
    # where the mission spent more than its plan: planned and executed bars per phase, as the metrics say
    by_phase = metrics["energy_by_phase"]["by_phase"]
    for phase in ("ground", "undock", "flight", "dock"):
        bar = page.locator(f"#phase-chart rect[data-phase={phase}][data-series=executed]")
        assert float(bar.get_attribute("data-value")) == pytest.approx(by_phase[phase]["executed_team_wh"])
    mark = page.locator("#phase-chart line.at-attempts[data-phase=dock]")  # the dock's price at its attempts
    assert float(mark.get_attribute("data-value")) == pytest.approx(by_phase["dock"]["planned_at_attempts_team_wh"])
    with page.expect_download() as download:
        page.click("#downloads a[data-format=jsonl]")
    lines = Path(download.value.path()).read_text().splitlines()
    tables = {json.loads(line)["table"] for line in lines}
    assert {"missions", "events", "telemetry", "interventions"} <= tables
    assert download.value.suggested_filename.endswith(".jsonl")
    steps.shot("analysis")

    # -- a module's link is lost: the page says so -----------------------------------------------------------
    page.click("#tabs button[data-tab=mission]")
    page.fill("#mission-speed", "25")
    fault = [{"kind": "link_loss", "module": "rover2", "during": "drive_assembled", "after_s": 0.5}]
    page.fill("#mission-faults", json.dumps(fault))
    press(page, "#mission-create")
    page.wait_for_selector("#banner-link", timeout=30_000)
    assert "rover2" in _text(page, "#banner-link")
    page.wait_for_selector("#fleet .link-lost")
    until(
        page,
        "() => [...document.querySelectorAll('#alert-list li.critical')].some((l) => /rover2/.test(l.textContent))",
    )
    steps.shot("link-lost")
    press(page, "#btn-abort")
    until(page, "() => document.querySelector('#top-state').textContent === 'aborted'", timeout=30_000)
    # a mission in progress when the server goes away
    page.fill("#mission-faults", "")
    page.fill("#mission-speed", "2")
    press(page, "#mission-create")
    until(page, "() => document.querySelector('#top-state').dataset.state === 'running'", timeout=30_000)
    # the status bar at a glance: the state in its colour, who is in control, the telemetry's age
    assert page.evaluate(STATE_COLOUR) not in (awaiting_colour, "rgba(0, 0, 0, 0)")
    until(page, "() => document.querySelector('#top-control').textContent === 'autonomy'")
    until(page, "() => /^[0-9.]+ s ago$/.test(document.querySelector('#top-telemetry').textContent)")
    assert not page.evaluate("() => document.body.classList.contains('stale')")

    # -- the server goes away: the page says so ---------------------------------------------------------------
    live.stop()
    page.wait_for_selector("#banner-server", timeout=15_000)
    assert "Lost contact" in _text(page, "#banner-server")
    until(page, "() => document.body.classList.contains('stale')")  # its values grey out, commands are off
    assert page.locator("#top-telemetry").evaluate("t => t.classList.contains('stale')")
    for selector in ("#btn-pause", "#intervention-button"):
        assert page.locator(selector).is_disabled() and "server is lost" in page.locator(selector).get_attribute(
            "title"
        )
    steps.shot("server-lost")

    # -- it comes back, restarted: the page and its 3-D view reconnect by themselves, and the mission the
    # server was running when it stopped is resumed from the page --------------------------------------------
    again = LiveServer(live.data_dir, port=live.port, basemap_url=live.basemap_url).start()
    try:
        page.wait_for_selector("#banner-server", state="detached", timeout=20_000)
        until(page, "() => document.querySelector('#top-state').textContent === 'interrupted'", timeout=20_000)
        assert not page.evaluate("() => document.body.classList.contains('stale')")
        _, view = _viewer(page)
        until(view, f"() => ({TREE})().includes('/plan/routes/0/ground')", timeout=30_000)  # a new session, drawn
        press(page, "#btn-resume")
        until(page, "() => document.querySelector('#top-state').dataset.state === 'running'", timeout=20_000)
        until(view, f"() => ({TREE})().includes('/modules/payload/model')", timeout=30_000)  # the team, live again
        press(page, "#btn-abort")
        _until_state(page, again, "aborted")

        # -- a past mission, watched: its own modules and events, not the last one's --------------------------
        page.click("#tabs button[data-tab=analysis]")
        page.select_option("#f-state", "completed")
        page.click("#filter-form button[type=submit]")
        page.locator(f"#missions tbody tr[data-mission='{mission_id}']").click()
        page.click("#downloads button")  # Watch
        until(page, f"() => document.querySelector('#top-mission').textContent === '#{mission_id}'")
        final = again.get(f"/api/v1/missions/{mission_id}")["modules"]
        payload = next(m for m in final if m["module"] == "payload")
        soc = f"{round(100 * payload['battery_soc'])} %"
        until(page, f"() => document.querySelector('#fleet tr[data-module=payload]').textContent.includes('{soc}')")
        until(page, "() => /re-planned \\(docking failed\\)/.test(document.querySelector('#events').textContent)")
        assert "mission completed" in _text(page, "#events")
        steps.shot("watch-past-mission")
    finally:
        again.stop()
    assert page.errors == []
    assert all(p.stat().st_size > 10_000 for p in steps.paths)
