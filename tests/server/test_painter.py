"""The live view's painter: the frames between the network's, drawn on a thread of its own at the lowest
priority, in order on the stream; where it fails, the simulator thread draws the view."""

import os
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from server.engine import Engine
from server.live import Published
from server.painter import NICE
from tests.server.conftest import make_settings


@pytest.fixture
def paced(tmp_path: Path) -> Iterator[Engine]:
    """An engine of its own whose tasks keep real time (there is time between the network's frames)."""
    e = Engine(make_settings(tmp_path / "tasks.db").model_copy(update={"realtime": 1.0, "idle_fps": 5.0}))
    yield e
    e.close()


def _fly(e: Engine) -> list[Published]:
    """A retraction (no perception: every frame of it is the view's), the frames published meanwhile."""
    seen: list[Published] = []
    e.stream.add_listener(seen.append)
    try:
        e.submit("retract", {"mm": 5.0})
        time.sleep(0.2)
        assert e.wait_idle(30)
    finally:
        e.stream.remove_listener(seen.append)
    return seen


def test_the_painter_draws_the_view_in_order_at_the_lowest_priority(paced: Engine) -> None:
    _fly(paced)  # the painter's first view makes its renderer (its GL context, the scene uploaded)
    paced.reset(None, None, None)
    before = paced.budget.totals()
    seen = _fly(paced)
    after = paced.budget.totals()
    assert paced.painter.fault is None and paced.painter.native_id is not None
    assert os.getpriority(os.PRIO_PROCESS, paced.painter.native_id) == NICE
    painted = after["painted"] - before["painted"]
    assert painted >= 2, (painted, after)  # it draws (4 on a loaded 2-core run); the rate is the bench's
    ids = [p.frame_id for p in seen]
    assert ids == sorted(set(ids))  # in order, none twice
    assert [p.time for p in seen] == sorted(p.time for p in seen)


def test_a_painter_that_fails_leaves_the_view_to_the_simulator_thread(
    paced: Engine, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*_: object) -> None:
        raise RuntimeError("injected painter fault")

    monkeypatch.setattr("sim.view.ViewRenderer.render", broken)
    _fly(paced)  # the first view handed over fails the painter
    assert paced.painter.fault == "RuntimeError: injected painter fault"
    paced.reset(None, None, None)
    painted = paced.budget.totals()["painted"]
    frames = len(_fly(paced))
    assert frames >= 5 and paced.budget.totals()["painted"] == painted  # drawn by the simulator thread
