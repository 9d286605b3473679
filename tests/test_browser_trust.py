"""What an operator can trust on the page, in a real browser (Debian's Chromium, headless): the command strip
is on screen in every state and size, a command is sent once however slow the answer, a hung server shows as
lost and disables commands, a take-over is one held press whose reason may follow, and a replay says so.

The server's faults are made in the browser's network (Playwright holds the page's requests), so the page
meets a server that is slow or silent rather than one that refuses. Screenshots go to
``$HARP_TEST_ARTIFACTS/browser-trust``."""

from __future__ import annotations

import contextlib
import json
import shutil

import pytest
from sqlalchemy import select

from storage.models import EventRecord, Intervention
from tests.api_fixtures import ADMIN_TOKEN
from tests.mission_fixtures import seed_plan
from tests.test_browser import (
    ARTIFACTS,
    CHROMIUM,
    CHROMIUM_FLAGS,
    PRESSABLE,
    LiveServer,
    _call,
    _second_page,
    _text,
    _until_state,
    _watched,
    hold,
    press,
    sync_api,
    until,
)

pytestmark = [pytest.mark.browser, pytest.mark.xdist_group("browser")]  # see test_browser
SHOTS = ARTIFACTS.parent / "browser-trust"
STRIP = ("#intervention-button", "#btn-pause", "#btn-resume", "#btn-abort")
ON_SCREEN = """(selector) => {
  const r = document.querySelector(selector).getBoundingClientRect();
  const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
  const inside = r.top >= 0 && r.left >= 0 && r.bottom <= innerHeight && r.right <= innerWidth;
  return inside && (hit === document.querySelector(selector) || document.querySelector(selector).contains(hit));
}"""
"""Whether the control lies wholly inside the window with nothing over its middle (enabled or not)."""


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    server = LiveServer(tmp_path_factory.mktemp("trust")).start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def page():
    shutil.rmtree(SHOTS, ignore_errors=True)
    SHOTS.mkdir(parents=True)
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        context = browser.new_context(viewport={"width": 1280, "height": 720})
        # the page's own controls are under test: an empty 3-D view spares the machine a software renderer
        context.route("**/viser", lambda route: route.fulfill(body="<!doctype html><title>3-D view</title>"))
        tab = _watched(context.new_page())
        tab.browser_ = browser  # for _second_page
        yield tab
        browser.close()


def _start(live, plan_id: int, speed: float, faults=()) -> int:
    body = {"plan_id": plan_id, "fleet_options": {"speed": speed, "seed": 3, "faults": list(faults)}, "start": True}
    return int(_call(live, "POST", "/api/v1/missions", body)["id"])


def _events(live, mission_id: int, kind: str) -> list[EventRecord]:
    with live.app.state.ctx.sessions() as session:
        query = select(EventRecord).where(EventRecord.mission_id == mission_id, EventRecord.kind == kind)
        return list(session.scalars(query))


def _strip_on_screen(page) -> dict[str, bool]:
    return {selector: page.evaluate(f"({ON_SCREEN})({json.dumps(selector)})") for selector in STRIP}


def test_an_operator_can_trust_the_strip_the_commands_and_the_connection(live, page):
    plan_id = seed_plan(live.app.state.ctx)
    page.goto(live.url + "/")
    until(page, "() => document.querySelector('#login').open")
    page.fill("#login-token", ADMIN_TOKEN)
    page.click("#login-submit")
    until(page, "() => document.querySelector('#server-status').textContent === 'server: connected'")
    until(page, "() => window.harp !== undefined")

    # -- a link lost for good: the team holds and asks for an operator; the strip stays on screen -------------
    faulty = _start(live, plan_id, 2, [{"kind": "link_loss", "module": "rover2", "after_s": 0.5}])
    until(page, f"() => document.querySelector('#top-mission').textContent === '#{faulty}'", timeout=60_000)
    _until_state(page, live, "paused: needs operator", timeout=60_000)
    page.wait_for_selector("#banner-awaiting")
    assert all(_strip_on_screen(page).values()), _strip_on_screen(page)
    page.screenshot(path=str(SHOTS / "1-needs-operator-1280x720.png"))
    page.set_viewport_size({"width": 390, "height": 844})
    page.wait_for_timeout(300)
    assert all(_strip_on_screen(page).values()), _strip_on_screen(page)
    page.screenshot(path=str(SHOTS / "2-needs-operator-390x844.png"))
    page.set_viewport_size({"width": 1280, "height": 720})

    # -- one link loss is one critical alert, its consequences listed; acknowledged on another console ----------
    until(page, "() => document.querySelector('#alert-list li.critical .then') !== null")
    critical = page.locator("#alert-list li.critical")
    assert critical.count() == 1 and "Link lost to rover2" in critical.inner_text(), _text(page, "#alert-list")
    assert "asks for an operator" in critical.inner_text()
    ana = _call(live, "POST", "/api/v1/tokens", {"name": "ana", "role": "operator"})["token"]
    other = _second_page(page, live, ana, 1280, 720)
    until(other, "() => document.querySelector('#alert-list li.critical button') !== null")
    assert other.locator("#alert-list li.critical").count() == 1
    other.click("#alert-bell")
    other.locator("#alert-list li.critical button").click()
    until(page, "() => /acknowledged by ana/.test(document.querySelector('#alert-list li.critical').textContent)")
    until(page, "() => !document.querySelector('#alert-bell').classList.contains('critical')")
    assert other.errors == []
    other.context.close()

    # -- take over: a click is not enough, a held press is; the reason follows --------------------------------
    press(page, "#intervention-button")  # a plain click
    page.wait_for_selector("#banner-flash:has-text('Hold TAKE OVER')")
    assert _text(page, "#intervention-button") == "TAKE OVER"
    hold(page, "#intervention-button")
    until(page, "() => document.querySelector('#intervention-button').textContent === 'HAND BACK'")
    until(page, "() => document.querySelector('#top-control').textContent.startsWith('bootstrap admin · team')")
    page.fill("#intervention-reason", "rover2 lost its radio")
    page.press("#intervention-reason", "Enter")
    page.wait_for_selector("#banner-flash:has-text('Reason logged')")
    with live.app.state.ctx.sessions() as session:
        taken = session.scalars(select(Intervention).where(Intervention.mission_id == faulty)).all()
    assert [(t.reason, t.ended_t_s) for t in taken] == [("rover2 lost its radio", None)]
    assert _events(live, faulty, "intervention_reason")[0].data["by"] == "bootstrap admin"
    page.locator("#intervention-reason").blur()
    press(page, "#btn-abort")  # the dialog is accepted
    until(page, "() => document.querySelector('#top-state').textContent === 'aborted'", timeout=30_000)
    assert _text(page, "#top-control") == "–"

    # -- a replay takes over the top bar, and says so --------------------------------------------------------
    until(page, "() => !document.querySelector('#mode-badge').hidden", timeout=30_000)
    assert _text(page, "#mode-badge").startswith(f"REPLAY #{faulty}")
    assert page.evaluate("() => document.body.classList.contains('replay')")
    assert _text(page, "#top-telemetry") == "replay"
    page.screenshot(path=str(SHOTS / "3-replay.png"))

    # -- a slow server (5 s): a double click and the key P send one Pause, shown pending meanwhile ---------------
    mission = _start(live, plan_id, 1)
    until(page, f"() => document.querySelector('#top-mission').textContent === '#{mission}'", timeout=60_000)
    until(page, "() => document.querySelector('#top-state').textContent === 'running'", timeout=30_000)
    assert page.locator("#mode-badge").is_hidden() and not page.evaluate("document.body.classList.contains('replay')")
    # each module's instruments: height above the map's ground, ground speed, heading
    instruments = "() => document.querySelector('#fleet tr[data-module=payload] .instruments').textContent"
    until(page, f"() => /^-?[0-9.]+ m AGL · [0-9.]+ m\\/s · [0-9]{{3}}°$/.test(({instruments})())")
    # the site from above, in this browser: the map's terrain, the route, its markers and the six modules
    page.click("#view-switch button[data-view='2d']")
    until(page, "() => !document.querySelector('#map2d').hidden && document.querySelector('#viewer').hidden")
    drawn = "() => JSON.parse(document.querySelector('#map2d').dataset.drawn || '{}')"
    until(page, f"() => ({drawn})().modules === 6 && ({drawn})().route === 3")
    page.screenshot(path=str(SHOTS / "4-map-2d.png"))
    page.click("#view-switch button[data-view='3d']")
    until(page, "() => document.querySelector('#map2d').hidden && !document.querySelector('#viewer').hidden")
    held = []
    page.route("**/api/v1/missions/*/pause", lambda route: held.append(route))
    until(page, f"() => ({PRESSABLE})('#btn-pause') === ''")
    box = page.locator("#btn-pause").bounding_box()
    page.mouse.dblclick(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    until(page, "() => document.querySelector('#btn-pause').textContent === 'Pausing…'")
    assert page.locator("#btn-pause").is_disabled()
    page.keyboard.press("p")
    page.wait_for_timeout(5_000)
    assert len(held) == 1, f"{len(held)} pause requests"
    key = held[0].request.headers["idempotency-key"]
    held[0].continue_()
    until(page, "() => document.querySelector('#top-state').textContent === 'paused'", timeout=30_000)
    until(page, "() => document.querySelector('#top-control').textContent === 'paused by bootstrap admin'")
    assert len(_events(live, mission, "paused_by_operator")) == 1 and len(key) == 32
    assert _text(page, "#btn-pause") == "Pause"
    page.unroute("**/api/v1/missions/*/pause")
    press(page, "#btn-resume")
    until(page, "() => document.querySelector('#top-state').textContent === 'running'", timeout=30_000)

    # -- a hung server: every answer withheld; the page says lost, greys out, disables commands ------------------
    hung = []
    page.route("**/api/v1/**", lambda route: hung.append(route))
    until(page, "() => document.querySelector('#server-status').textContent.startsWith('server: LOST')", timeout=30_000)
    assert page.evaluate("() => window.harp.Connection.level") == "lost"
    until(page, "() => document.body.classList.contains('stale')")
    for selector in STRIP:
        assert page.locator(selector).is_disabled(), selector
    assert "server is lost" in page.locator("#btn-abort").get_attribute("title")
    page.wait_for_timeout(3_000)
    asked = sorted({route.request.url.split("/api/v1")[1].split("?")[0] for route in hung})
    assert len(hung) <= 2 * len(asked) + 4, f"{len(hung)} requests piled up: {asked}"  # each asked once at a time
    page.screenshot(path=str(SHOTS / "5-server-lost.png"))
    page.unroute("**/api/v1/**")
    for route in hung:
        with contextlib.suppress(Exception):  # the page gave up on it (timed out): nothing to answer
            route.continue_()
    until(page, "() => document.querySelector('#server-status').textContent === 'server: connected'", timeout=30_000)
    until(page, f"() => ({PRESSABLE})('#btn-abort') === ''")
    press(page, "#btn-abort")
    until(page, "() => document.querySelector('#top-state').textContent === 'aborted'", timeout=30_000)

    # -- accounts: an admin makes a token on the page (shown once), revokes it, and logs out --------------------
    page.click("#who")
    until(page, "() => document.querySelector('#account').open && !document.querySelector('#tokens').hidden")
    page.fill("#token-name", "bob")
    page.select_option("#token-role", "viewer")
    page.click("#token-form button[type=submit]")
    until(page, "() => !document.querySelector('#token-made').hidden")
    token = page.locator("#token-made code").inner_text()
    assert _call(live, "GET", "/api/v1/auth/me", token=token)["role"] == "viewer"
    row = page.locator("#token-list tr", has_text="bob")
    row.locator("button").click()  # the dialog is accepted
    until(page, "() => ![...document.querySelectorAll('#token-list td')].some((td) => td.textContent === 'bob')")
    bob = next(t for t in _call(live, "GET", "/api/v1/tokens") if t["name"] == "bob")
    assert bob["revoked_at"] is not None
    page.click("#logout")
    until(page, "() => document.querySelector('#login').open")
    assert page.errors == []


def test_a_server_without_its_database_says_so_while_the_team_flies_on(tmp_path, page, private_postgres):
    """PostgreSQL stops under a live mission: the page says the server has no database (not that the server is
    lost, nor that all is well), disables commands, and keeps showing the team; it is back when the database is."""
    server = LiveServer(tmp_path / "data", database_url=private_postgres.url).start()
    try:
        plan_id = seed_plan(server.app.state.ctx)
        tab = _second_page(page, server, ADMIN_TOKEN, 1280, 720)
        until(tab, "() => window.harp !== undefined")
        mission_id = _start(server, plan_id, 2)
        until(tab, f"() => document.querySelector('#top-mission').textContent === '#{mission_id}'", timeout=60_000)
        until(tab, "() => (window.harp.state.mission || {}).mission_time_s > 1", timeout=60_000)

        private_postgres.stop()
        until(tab, "() => document.querySelector('#server-status').textContent === 'server: NO DATABASE'", 15_000)
        assert "database" in _text(tab, "#banner-server")
        assert tab.locator("#btn-pause").is_disabled()  # commands are off, and the page says why
        assert "database" in tab.locator("#btn-pause").get_attribute("title")
        live_not_stale = (
            "() => !document.body.classList.contains('server-lost') && !document.body.classList.contains('stale')"
        )
        until(tab, live_not_stale, 15_000)  # the stream still runs: what it shows is live, not greyed
        shown = tab.evaluate("() => window.harp.state.mission.mission_time_s")
        until(tab, f"() => window.harp.state.mission.mission_time_s > {shown} + 1", 15_000)  # the team, live
        tab.screenshot(path=str(SHOTS / "9-no-database-1280x720.png"))

        private_postgres.start()
        until(tab, "() => document.querySelector('#server-status').textContent === 'server: connected'", 30_000)
        assert not tab.evaluate("() => document.body.classList.contains('server-lost')")
        assert tab.errors == []
        tab.context.close()
    finally:
        server.stop()
