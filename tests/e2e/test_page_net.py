"""The page with the shipped network (the service's default perception), in a real browser: a click near
the tip lands on the retina; Retract lifts the needle off it; the next click near the tip lands too."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest

from benchmarks.browser import click_live, page_of, serving, wait_task
from models.checkpoint import SHIPPED
from server.launch import get_json
from tests.e2e.conftest import E2E_MARKS, SHOTS

pytestmark = [*E2E_MARKS, pytest.mark.skipif(not SHIPPED.exists(), reason="no checkpoint ships")]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    db = tmp_path_factory.mktemp("e2e-net") / "tasks.db"
    with serving(db, "--viser-port", "0", "--eye-seed", "3006") as base:  # the default perception: net
        yield base


@pytest.fixture(scope="module")
def page(server: str) -> Iterator[Any]:
    with page_of(server) as pg:
        pg.wait_for_function("() => Number(document.querySelector('#frame-id').textContent) > 0")
        yield pg


def _click_beside_the_tip(server: str, page: Any, turn: float) -> None:
    """Click 40 px from the tip's pixel, away from the port's image (the shaft hides what lies toward
    it) and turned by ``turn`` rad, in the page's own pixels."""
    tool = get_json(server + "/api/v1/state")["tool"]
    (tu, tv), (pu, pv) = tool["tip_uv"], tool["port_uv"]
    a = math.atan2(tv - pv, tu - pu) + turn
    u, v = tu + 40.0 * math.cos(a), tv + 40.0 * math.sin(a)
    box = page.locator("#frame").bounding_box()
    scale = box["width"] / 640.0
    click_live(page, server, at=(u * scale, v * scale))


def _shown_done(page: Any) -> None:
    page.wait_for_function(
        "() => /navigate .*: done/.test(document.querySelector('#task-status').textContent)", timeout=10000
    )


def test_the_network_flies_a_click_near_the_tip_then_retract_and_again(server: str, page: Any) -> None:
    state = get_json(server + "/api/v1/state")
    assert state["perception"] == "net" and abs(state["tip_to_retina_mm"] - 2.0) < 1e-6
    _click_beside_the_tip(server, page, 0.0)
    task = wait_task(server, "navigate", 90.0, page=page)
    assert task["status"] == "done", task["reason"]
    # the network's landing: within the depth error it shows near contact (mean 0.05 mm, worst 0.18)
    assert abs(get_json(server + "/api/v1/state")["tip_to_retina_mm"]) < 0.3
    _shown_done(page)
    page.screenshot(path=str(SHOTS / "6-net-landed.png"))
    page.click("#retract")
    assert wait_task(server, "retract", page=page)["status"] == "done"
    assert get_json(server + "/api/v1/state")["tip_to_retina_mm"] > 1.0
    n_done = len([t for t in get_json(server + "/api/v1/tasks") if t["kind"] == "navigate"])
    _click_beside_the_tip(server, page, 0.6)
    tasks = "(await (await fetch('/api/v1/tasks')).json())"
    page.wait_for_function(
        f"async () => {tasks}.filter(t => t.kind == 'navigate').length > {n_done}", timeout=10000
    )
    task = wait_task(server, "navigate", 90.0, page=page)
    assert task["status"] == "done", task["reason"]
    assert abs(get_json(server + "/api/v1/state")["tip_to_retina_mm"]) < 0.3
    _shown_done(page)
    page.screenshot(path=str(SHOTS / "7-net-again.png"))
