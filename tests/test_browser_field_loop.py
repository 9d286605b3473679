"""The paper's field loop from the operator's page, in a real browser (Debian's Chromium, headless): a map,
the scout's survey of it, the map its scan became offered and chosen, a plan on that map, and the team's
mission on it to completion. Screenshots go to ``$HARP_TEST_ARTIFACTS/browser-field-loop``."""

from __future__ import annotations

import shutil

import pytest

from tests.api_fixtures import ADMIN_TOKEN
from tests.test_browser import (
    ARTIFACTS,
    CHROMIUM,
    CHROMIUM_FLAGS,
    GOAL,
    START,
    TREE,
    LiveServer,
    _call,
    _on_screen,
    _scout_cloud,
    _text,
    _viewer,
    _watched,
    press,
    sync_api,
    until,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow, pytest.mark.xdist_group("browser")]  # see test_browser
SHOTS = ARTIFACTS.parent / "browser-field-loop"
SCRUB = "(t) => { const s = document.querySelector('#replay-scrub'); s.value = t; s.dispatchEvent(new Event('input')) }"
PAYLOAD_FLYING = "() => [...document.querySelectorAll('#fleet tr')].some((r) => /payload.*flying/s.test(r.textContent))"


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    server = LiveServer(tmp_path_factory.mktemp("field-loop")).start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def page():
    shutil.rmtree(SHOTS, ignore_errors=True)
    SHOTS.mkdir(parents=True)
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        context = browser.new_context(viewport={"width": 1600, "height": 1000})
        yield _watched(context.new_page())
        browser.close()


def _log_in(page, live) -> None:
    """Open the page; log in unless its session cookie (from an earlier test) still does."""
    page.goto(live.url + "/")
    asked = "() => document.querySelector('#login').open"
    until(page, f"() => ({asked})() || document.querySelector('#who').textContent.includes('admin')", timeout=30_000)
    if page.evaluate(asked):
        page.fill("#login-token", ADMIN_TOKEN)
        page.click("#login-submit")
    until(page, "() => document.querySelector('#server-status').textContent === 'server: connected'", timeout=30_000)
    until(page, "() => window.harp !== undefined", timeout=30_000)  # the page has started


def test_an_operator_surveys_plans_on_the_survey_map_and_flies_the_team(live, page, tmp_path):
    _log_in(page, live)
    _, view = _viewer(page)
    until(view, "() => window.__viserSceneTree !== undefined", timeout=30_000)

    # -- the world: a scan of the field course, uploaded -----------------------------------------------------
    page.set_input_files("#upload-file", str(_scout_cloud(tmp_path / "field_course.las")))
    page.click("#upload-form button[type=submit]")
    until(page, "() => /map #1 ready/.test(document.querySelector('#upload-text').textContent)", timeout=60_000)
    world = live.get("/api/v1/maps/1")
    (rows, cols), (x0, y0), r = world["shape"], world["origin"], world["resolution"]
    x1, y1 = round(x0 + cols * r, 2), round(y0 + rows * r, 2)
    area = [[float(v) for v in p.split(",")] for p in page.input_value("#survey-area").split(";")]
    assert area == [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]  # the chosen map's extent

    # -- the scout's survey of it, from the Map tab ---------------------------------------------------------------
    page.fill("#survey-altitude", "3")
    page.fill("#survey-sim-speed", "30")
    press(page, "#survey-button")
    until(page, "() => !document.querySelector('#tab-mission').hidden", timeout=60_000)
    until(page, "() => document.querySelector('#timeline').textContent.includes('survey: 1 line(s) at 3.0 m')")
    until(view, f"() => ({TREE})().includes('/modules/scout')", timeout=30_000)
    until(page, "() => document.querySelector('#survey-plan') !== null", timeout=120_000)
    result = page.locator("#survey-result").text_content()  # its heading is upper case on screen
    assert "Survey #1: 1 line(s) at 3.0 m" in result and "Map #2 made from the scout's scan: coverage" in result
    assert _text(page, "#top-state") == "completed"
    until(page, "() => document.querySelector('#timeline li').dataset.status === 'done'")
    until(page, "() => document.querySelector('#fleet').textContent.includes('scout')")  # its last report
    until(page, "() => document.querySelector('#events').textContent.includes(\"map #2 made from the scout's scan\")")
    page.screenshot(path=str(SHOTS / "1-survey-done.png"))

    # -- the page offers the survey's map: plan on it --------------------------------------------------------------
    page.click("#survey-plan")
    until(page, "() => !document.querySelector('#tab-plan').hidden && document.querySelector('#map-select').value == 2")
    assert live.get("/api/v1/maps/2")["survey_mission_id"] == 1
    page.fill("#goal-x", str(GOAL[0]))
    page.fill("#goal-y", str(GOAL[1]))
    page.locator(".start-row .sx").first.fill(str(START[0]))
    page.locator(".start-row .sy").first.fill(str(START[1]))
    press(page, "#plan-button")
    page.wait_for_selector("#energy-chart svg", timeout=60_000)
    table = _text(page, "#route-table")
    assert "undock" in table and "dock" in table
    plan_id = int(page.input_value("#mission-plan"))
    assert live.get(f"/api/v1/plans/{plan_id}")["map_id"] == 2
    page.screenshot(path=str(SHOTS / "2-planned-on-survey-map.png"))

    # -- and the team flies it ----------------------------------------------------------------------------------
    page.click("#tabs button[data-tab=mission]")
    page.fill("#mission-speed", "30")
    press(page, "#mission-create")
    until(page, "() => document.querySelector('#top-mission').textContent.includes('2')", timeout=30_000)
    until(page, "() => document.querySelector('#top-state').textContent === 'completed'", timeout=180_000)
    assert page.locator("#survey-result").is_hidden()  # a team mission: no survey card
    mission = live.get("/api/v1/missions/2")
    assert mission["kind"] == "team" and mission["plan_id"] == plan_id and mission["map_id"] == 2
    assert mission["state"] == "completed"
    page.screenshot(path=str(SHOTS / "3-team-mission-done.png"))

    # -- its replay: scrub to mid-flight, then play to the end ---------------------------------------------------
    until(page, "() => !document.querySelector('#replay').hidden", timeout=30_000)
    replay = live.get("/api/v1/missions/2/replay")
    flight = next(s for s in replay["segments"] if s["kind"] == "fly_formation")
    moment = round(0.5 * (flight["started_t_s"] + flight["ended_t_s"]), 1)
    page.evaluate(SCRUB, moment)
    until(page, PAYLOAD_FLYING)
    assert page.locator("#timeline li[data-status=running]").count() == 1  # the formation flight, then
    assert page.locator("#events li.future").count() > 0  # what came later is greyed
    until(page, f"() => document.querySelector('#replay-time').textContent.startsWith('{moment:.1f} of')")
    # the 3-D view follows the scrub (one request at a time, the latest wins)
    until(page, "() => !window.harpReplay.viewerBusy && window.harpReplay.viewerWanted === null")
    view_state = live.get("/api/v1/viewer")
    assert view_state["mission_id"] == 2 and view_state["follow_missions"] is False
    page.screenshot(path=str(SHOTS / "4-replay-mid-flight.png"))
    page.select_option("#replay-speed", "64")
    page.click("#replay-play")
    # played to its end: stopped again, nothing left in the future (at 64x the playing itself lasts under a
    # second, which a page busy beside a CPU burner may never be polled in)
    ended = "document.querySelector('#replay-play').textContent === 'Play'"
    until(page, f"() => {ended} && document.querySelectorAll('#events li.future').length === 0", timeout=30_000)
    assert page.locator("#timeline li[data-status=done]").count() == page.locator("#timeline li").count()
    assert page.errors == []


def test_a_replay_lists_the_commands_of_the_replan_in_effect_at_its_moment(live, page):
    """A mission whose first docking site fails, re-planned through another, watched from its replay before
    and after the re-plan."""
    from backend.services.maps import load_demo_map

    _log_in(page, live)
    ctx = live.app.state.ctx
    map_id = load_demo_map(ctx.sessions, ctx.store, force=True).id
    plan = _call(live, "POST", "/api/v1/plans", {"map_id": map_id, "goal": list(GOAL), "starts": [list(START)]})
    fault = {"kind": "docking_miss", "module": "rover4", "attempts": 3}
    body = {"plan_id": plan["id"], "fleet_options": {"speed": 1000, "seed": 3, "faults": [fault]}, "start": True}
    mission = _call(live, "POST", "/api/v1/missions", body)
    for _ in range(600):
        done = live.get(f"/api/v1/missions/{mission['id']}")
        if done["state"] in ("completed", "failed", "paused"):
            break
        page.wait_for_timeout(100)
    assert done["state"] == "completed" and len(done["replans"]) == 1, done["state"]
    replan = live.get(f"/api/v1/missions/{mission['id']}/replay")["replans"][0]
    page.evaluate("(id) => window.harp.api(`/missions/${id}`).then((m) => window.harp.followMission(m))", mission["id"])
    until(
        page, f"() => window.harpReplay.data && window.harpReplay.data.mission_id === {mission['id']}", timeout=30_000
    )
    labels = "() => [...document.querySelectorAll('#timeline li span:last-child')].map((s) => s.textContent)"
    after = page.evaluate(labels)
    page.evaluate(SCRUB, max(0.0, replan["t_s"] - 1.0))
    before = page.evaluate(labels)
    first = replan["from_command"]
    assert before[:first] == after[:first]  # the commands flown before the re-plan are the same
    assert before[first:] != after[first:]  # from there on, the route it replaced, then the new one
    page.evaluate(SCRUB, replan["t_s"] + 1.0)
    assert page.evaluate(labels) == after
    # its alerts as they stood at the moment: none before the first miss, then one, what followed listed on it
    alerts = live.get(f"/api/v1/missions/{mission['id']}/replay")["alerts"]
    assert [a["key"] for a in alerts] == ["docking"], alerts
    page.evaluate(SCRUB, alerts[0]["raised_t_s"] - 0.5)
    assert _text(page, "#replay-alerts") == "None."
    page.evaluate(SCRUB, replan["t_s"] + 1.0)
    shown = _text(page, "#replay-alerts")
    assert "Docking is failing: attempt 1" in shown and "re-planned (docking_failed)" in shown, shown
    assert page.errors == []


def test_an_operator_types_a_keep_in_draws_a_keep_out_on_the_terrain_and_the_view_shows_the_fence(live, page, tmp_path):
    import time

    _log_in(page, live)
    _, view = _viewer(page)
    until(view, "() => window.__viserSceneTree !== undefined", timeout=30_000)
    if not live.get("/api/v1/maps")["maps"]:  # run on its own: the world the first test uploads
        page.set_input_files("#upload-file", str(_scout_cloud(tmp_path / "field_course.las")))
        page.click("#upload-form button[type=submit]")
        until(page, "() => /map #1 ready/.test(document.querySelector('#upload-text').textContent)", timeout=60_000)
    page.click("#tabs button[data-tab=map]")
    page.select_option("#map-select", "1")
    until(view, f"() => ({TREE})().includes('/map/terrain')", timeout=30_000)
    # the editor is filled from the map's stored fence as the map is chosen: type only once it has been
    until(page, "() => document.querySelector('#fence-form').dataset.map === '1'", timeout=30_000)
    page.fill("#fence-keep-in", "0.3,0.3; 17.7,0.3; 17.7,7.7; 0.3,7.7")
    page.fill("#fence-ceiling", "25")
    page.fill("#fence-keep-out", "")
    press(page, "#fence-pick-out")  # then each click on the terrain adds a vertex to the keep-out
    until(page, "() => document.querySelector('#fence-pick-out').getAttribute('aria-pressed') === 'true'")
    box = page.locator("#viewer").bounding_box()
    for corner in [(1.0, 5.0), (3.0, 5.0), (3.0, 7.0), (1.0, 7.0)]:
        vertices = page.input_value("#fence-keep-out").count(",")
        u, v = _on_screen(live, corner)
        deadline = time.monotonic() + 30  # a software-rendered view on a loaded machine answers picks slowly
        while page.input_value("#fence-keep-out").count(",") == vertices and time.monotonic() < deadline:
            if live.get("/api/v1/viewer")["pick_target"] == "fence":  # armed again after the last vertex
                page.mouse.click(box["x"] + u, box["y"] + v)
            time.sleep(0.3)
        added = page.input_value("#fence-keep-out").count(",") - vertices
        assert added == 1, f"the click at {corner} added {added} vertices: {page.input_value('#fence-keep-out')!r}"
    press(page, "#fence-pick-out")  # done drawing: clicks on the terrain pick nothing any more
    until(page, "() => document.querySelector('#fence-pick-out').getAttribute('aria-pressed') === 'false'")
    deadline = time.monotonic() + 5
    while live.get("/api/v1/viewer")["pick_target"] is not None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert live.get("/api/v1/viewer")["pick_target"] is None
    drawn = [[float(c) for c in p.split(",")] for p in page.input_value("#fence-keep-out").split(";")]
    assert len(drawn) == 4, drawn
    for (x, y), (ex, ey) in zip(drawn, [(1.0, 5.0), (3.0, 5.0), (3.0, 7.0), (1.0, 7.0)], strict=True):
        assert abs(x - ex) < 0.3 and abs(y - ey) < 0.3, drawn  # where the operator clicked, to the pixel
    press(page, "#fence-save")
    until(page, "() => document.querySelector('#fence-summary').textContent.includes('1 keep-out(s)')")
    stored = live.get("/api/v1/maps/1/fence?frame=map")
    assert [f["properties"]["zone"] for f in stored["features"]] == ["keep_in", "keep_out"]
    assert stored["features"][0]["properties"]["ceiling_m"] == 25.0
    until(view, f"() => ({TREE})().includes('/map/fence/1')", timeout=20_000)  # the 3-D view draws it
    page.screenshot(path=str(SHOTS / "3-fence.png"))
    # a fence that crosses itself is refused with the reason, and the stored one stays
    page.fill("#fence-keep-out", "1,1; 3,3; 3,1; 1,3")
    press(page, "#fence-save")
    page.wait_for_selector("#banner-flash:has-text('crosses itself')")
    assert live.get("/api/v1/maps/1/fence?frame=map") == stored
