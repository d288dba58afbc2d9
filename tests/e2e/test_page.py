"""The page in a real browser (Debian's chromium, headless) against a real ``retinav serve`` on loopback:
frames arrive, a click lands the needle on the retina, a three-waypoint vessel flies, STOP stops."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest

from benchmarks.browser import click_live, page_of, serving, shown_frame, wait_task
from server.launch import free_port, get_json
from tests.e2e.conftest import E2E_MARKS, SHOTS

pytestmark = E2E_MARKS


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    db = tmp_path_factory.mktemp("e2e") / "tasks.db"
    with serving(
        db, "--perception", "oracle", "--viser-port", str(free_port()), "--eye-seed", "3005"
    ) as base:
        yield base


@pytest.fixture(scope="module")
def page(server: str) -> Iterator[Any]:
    with page_of(server) as pg:
        yield pg


FREEZE_WATCH_S = 12.0


def test_the_page_stays_responsive_while_the_3d_view_loads(server: str) -> None:
    """The 3-D view (viser, WebGL in software here) must not freeze the page it sits in: frames, STOP and
    the heartbeat live on the page's main thread. Served from the page's own site it shared its process and
    froze it for about 9 s on its first load; a frozen page's goal lands on an old frame and is refused."""
    with page_of(server) as pg:
        pg.evaluate(
            "() => { window.__gap = 0; let last = performance.now(); setInterval(() => {"
            " const now = performance.now(); window.__gap = Math.max(window.__gap, now - last); last = now;"
            " }, 100); }"
        )
        pg.wait_for_function("() => document.querySelector('#viser').src !== ''", timeout=10000)
        time.sleep(FREEZE_WATCH_S)  # its first load froze the page 3-12 s after it opened
        gap = pg.evaluate("() => window.__gap") / 1e3
        scene = pg.evaluate("() => document.querySelector('#viser').src")
    assert gap < 2.0, f"the page froze for {gap:.1f} s while the 3-D view ({scene}) loaded"


def test_frames_arrive_and_a_click_lands_on_the_retina(server: str, page: Any) -> None:
    page.wait_for_function("() => Number(document.querySelector('#frame-id').textContent) > 0", timeout=30000)
    a = shown_frame(page)
    page.wait_for_function(
        f"() => Number(document.querySelector('#frame-id').textContent) > {a + 2}", timeout=30000
    )
    page.wait_for_function("() => / s$/.test(document.querySelector('#frame-age').textContent)", timeout=9000)
    assert 0.0 <= float(page.text_content("#frame-age").split()[0]) < 5.0  # the view's age, shown: live
    page.screenshot(path=str(SHOTS / "1-live.png"))
    click_live(page, server, at=(380, 280))
    task = wait_task(server, "navigate", page=page)
    assert task["status"] == "done", task["reason"]
    state = get_json(server + "/api/v1/state")
    assert abs(state["tip_to_retina_mm"]) < 0.02  # the tip is at the retina
    page.wait_for_function(
        "() => document.querySelector('#task-status').textContent.includes('done')", timeout=10000
    )
    assert page.text_content("#message") == f"navigate {task['id']}: done"  # not still "started"
    # the landed tip is known: the eye's line counts it (the eye is not localized)
    page.wait_for_function(
        "() => /not localized · [1-9][0-9]* retina points? known/"
        ".test(document.querySelector('#eye').textContent)",
        timeout=10000,
    )
    page.screenshot(path=str(SHOTS / "2-navigated.png"))
    page.click("#retract")  # back off the retina along the shaft
    task = wait_task(server, "retract", page=page)
    assert task["status"] == "done", task["reason"]
    assert get_json(server + "/api/v1/state")["tip_to_retina_mm"] > 0.2


SMOOTH_GAP_S = 0.5  # the page's main thread is never held longer than this while the needle flies
SMOOTH_FPS = 3.0  # frames the page shows a second, at least, while it flies (the rate is bench-stream's)
WATCH = """() => {
  window.__gap = 0; window.__shown = []; let last = performance.now();
  setInterval(() => {
    const now = performance.now(); window.__gap = Math.max(window.__gap, now - last); last = now;
  }, 50);
  new MutationObserver(() => window.__shown.push(performance.now()))
    .observe(document.querySelector('#frame-id'), { childList: true, characterData: true, subtree: true });
}"""  # the longest gap of a 50 ms timer on the page's main thread, and when each new frame was shown


def test_the_view_the_plot_and_the_3d_view_stay_smooth_while_the_needle_flies(server: str, page: Any) -> None:
    """A flight with the 3-D view open beside the live view: the page shows the frames as they come and its
    main thread, which draws the view and the plot, is never held (a 50 ms timer's longest gap), and the
    plot is redrawn as the distance to the retina changes."""
    page.wait_for_function("() => document.querySelector('#viser').src !== ''", timeout=10000)
    page.evaluate(WATCH)
    plot_before = page.evaluate("() => document.querySelector('#plot').toDataURL()")
    page.check("input[value=navigate]")
    click_live(page, server, at=(150, 130))  # far from the tip: a flight of a few seconds
    t0 = time.time()
    while time.time() - t0 < 20 and get_json(server + "/api/v1/state")["active_task"] is None:
        time.sleep(0.02)
    start = page.evaluate("() => performance.now()")
    task = wait_task(server, "navigate", page=page)
    end = page.evaluate("() => performance.now()")
    assert task["status"] == "done", task["reason"]
    shown = [t for t in page.evaluate("() => window.__shown") if start <= t <= end]
    fps = len(shown) / ((end - start) / 1e3)
    gap = page.evaluate("() => window.__gap") / 1e3
    plot_after = page.evaluate("() => document.querySelector('#plot').toDataURL()")
    assert gap < SMOOTH_GAP_S, f"the page's main thread was held {gap:.2f} s while the needle flew"
    assert fps >= SMOOTH_FPS, f"the page showed {fps:.1f} frames a second while the needle flew"
    assert plot_after != plot_before  # the distance plot was redrawn as the needle flew
    print(f"smooth: {fps:.1f} fps shown over {(end - start) / 1e3:.1f} s, longest gap {gap:.3f} s")


def test_a_three_waypoint_vessel_flies(server: str, page: Any) -> None:
    page.check("input[value=vessel]")
    for x, y in [(260, 200), (320, 230), (380, 240)]:
        page.click("#frame", position={"x": x, "y": y})
    page.screenshot(path=str(SHOTS / "3-waypoints.png"))
    click_live(page, server, "#run-vessel")
    task = wait_task(server, "vessel", 90.0, page=page)
    assert task["status"] == "done", task["reason"]
    page.wait_for_function(
        f"() => document.querySelector('#task-status').textContent === 'vessel {task['id']}: done'",
        timeout=10000,  # the page shows the flight's end, not the last state it saw it running in
    )
    page.screenshot(path=str(SHOTS / "4-vessel.png"))


def test_stop_mid_flight_stops_motion(server: str, page: Any) -> None:
    page.click("#clear-waypoints")
    page.check("input[value=navigate]")
    click_live(page, server, at=(150, 120))  # far from the tip: a flight of a few seconds
    t0 = time.time()
    while time.time() - t0 < 20 and get_json(server + "/api/v1/state")["active_task"] is None:
        time.sleep(0.05)
    time.sleep(0.3)
    page.keyboard.press("Escape")
    task = wait_task(server, "navigate", page=page)
    assert task["status"] == "stopped"
    s1 = get_json(server + "/api/v1/state")
    time.sleep(1.0)
    s2 = get_json(server + "/api/v1/state")
    assert s1["tool"]["tip"] == s2["tool"]["tip"] and s2["tool"]["speed_mm_s"] == 0.0
    assert s2["stopped"] is True
    page.screenshot(path=str(SHOTS / "5-stopped.png"))


def test_the_forceps_box_shows_the_same_episode_with_the_forceps_and_without(server: str, page: Any) -> None:
    """The controller's box resets the same eye and episode with the forceps in view or out; a viewer's box
    follows the state, and a viewer's own click on it is refused and undone."""

    def reset_to(distractor: bool, after: dict[str, Any]) -> dict[str, Any]:
        t0 = time.time()
        while time.time() - t0 < 20:
            s = get_json(server + "/api/v1/state")
            if s["distractor"] is distractor and s["episode"] > after["episode"]:
                assert (s["eye_seed"], s["episode_seed"]) == (after["eye_seed"], after["episode_seed"])
                return s  # the same eye and episode: what changed is the forceps alone
            time.sleep(0.1)
        raise AssertionError(f"no reset to distractor={distractor}: {page.text_content('#message')}")

    checked = "() => document.querySelector('#forceps').checked"
    viewer = page.context.browser.new_page(viewport={"width": 1400, "height": 900})
    try:
        viewer.goto(server + "/")  # no token: read-only
        viewer.wait_for_function("() => document.querySelector('#role').textContent.startsWith('viewer')")
        s = get_json(server + "/api/v1/state")
        page.check("#forceps")
        s = reset_to(True, s)
        assert s["tip_to_retina_mm"] > 1.5, s["tip_to_retina_mm"]  # the needle starts over, 2 mm up
        page.wait_for_function("() => document.querySelector('#message').textContent.startsWith('ready')")
        page.wait_for_function("() => parseFloat(document.querySelector('#distance').textContent) > 1.5")
        assert page.is_checked("#forceps")
        viewer.wait_for_function(checked, timeout=30000)  # the viewer's box follows the state
        page.screenshot(path=str(SHOTS / "6-forceps.png"))
        page.uncheck("#forceps")
        s = reset_to(False, s)
        viewer.wait_for_function(f"() => !({checked})()", timeout=30000)
        viewer.check("#forceps")  # a viewer may not reset: refused, and its box goes back to the state
        viewer.wait_for_function("() => document.querySelector('#message').textContent.startsWith('401')")
        viewer.wait_for_function(f"() => !({checked})()", timeout=30000)
        assert get_json(server + "/api/v1/state")["episode"] == s["episode"]  # nothing was reset
    finally:
        viewer.close()
