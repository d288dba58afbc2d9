"""A real ``retinav serve`` on loopback and Debian's chromium on its page, driven as a surgeon would: for the
end-to-end tests (``tests/e2e``) and the page's benchmarks."""

from __future__ import annotations

import contextlib
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from server.launch import free_port, get_json, start_server

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
TOKEN = "e2e-token"
LIVE_FRAMES = 10  # a click on a frame this far behind the newest is on a live view (2 s idle; the limit: 5 s)


def wait_task(server: str, kind: str, timeout: float = 60.0, page: Any = None) -> dict[str, Any]:
    """The newest task of ``kind`` once it has finished. On a timeout the error says what the service
    had (its tasks, its state) and what the page last said, so that a failure in CI can be read."""
    t0 = time.time()
    everything: list[dict[str, Any]] = []
    while time.time() - t0 < timeout:
        everything = get_json(server + "/api/v1/tasks")
        tasks = [t for t in everything if t["kind"] == kind]
        if tasks and tasks[0]["status"] not in ("pending", "running"):
            return dict(tasks[0])
        time.sleep(0.2)
    seen = [(t["kind"], t["status"], t.get("reason")) for t in everything[:5]]
    state = get_json(server + "/api/v1/state")
    said = None if page is None else page.text_content("#message")
    raise TimeoutError(
        f"{kind} did not finish in {timeout} s; tasks (newest first): {seen}; active task "
        f"{state.get('active_task')}, stopped {state.get('stopped')}; the page said {said!r}"
    )


def shown_frame(page: Any) -> int:
    """The id of the frame on the page's screen; -1 before the first."""
    t = page.text_content("#frame-id")
    return int(t) if t and t.isdigit() else -1


def click_live(
    page: Any,
    server: str,
    selector: str = "#frame",
    at: tuple[float, float] | None = None,
    timeout: float = 30.0,
) -> None:
    """Click ``selector`` (at ``at`` in it) once the page shows a live frame: at most ``LIVE_FRAMES`` behind
    the service's newest. A goal names the frame on screen and is refused on one over 5 s old, so a page
    that lags (a slow machine; CI's did by 6.6 s, frozen by the 3-D view) must say so here, not as a 409
    later."""
    t0, behind = time.time(), None
    while time.time() - t0 < timeout:
        newest = int(get_json(server + "/api/v1/state")["frame_id"])
        shown = shown_frame(page)
        behind = None if shown < 0 else newest - shown
        if behind is not None and behind <= LIVE_FRAMES:
            page.click(selector, position=None if at is None else {"x": at[0], "y": at[1]})
            return
        time.sleep(0.1)
    raise TimeoutError(f"the page's view lagged the service by {behind} frames for {timeout} s")


@contextlib.contextmanager
def serving(db: Path, *args: str) -> Iterator[str]:
    """``retinav serve`` with the control token and its own database; yields the base URL."""
    proc, base = start_server(free_port(), ["--db", str(db), "--token", TOKEN, *args])
    try:
        yield base
    finally:
        proc.terminate()
        proc.wait(20)


@contextlib.contextmanager
def page_of(server: str) -> Iterator[Any]:
    """The page, opened with the token (headless chromium, with the flags a closed network needs)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"],
        )
        pg = browser.new_page(viewport={"width": 1400, "height": 900})
        pg.goto(f"{server}/?token={TOKEN}")
        yield pg
        browser.close()
