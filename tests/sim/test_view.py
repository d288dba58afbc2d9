"""A View drawn by another thread's renderer is the frame EyeSim.render gives of the state it was copied
from, across episodes, a new eye's texture and a new eye's model."""

import queue
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.simulator import EyeSim
from sim.view import View, ViewRenderer


class _Worker:
    """One thread that runs what it is given, in order (a renderer stays on the thread that made it)."""

    def __init__(self) -> None:
        self.jobs: queue.Queue[tuple[Callable[[], Any], queue.Queue[Any]] | None] = queue.Queue()
        self.thread = threading.Thread(target=self._run)
        self.thread.start()

    def _run(self) -> None:
        while (job := self.jobs.get()) is not None:
            fn, out = job
            out.put(fn())

    def __call__(self, fn: Callable[[], Any]) -> Any:
        out: queue.Queue[Any] = queue.Queue()
        self.jobs.put((fn, out))
        return out.get(timeout=60)

    def close(self) -> None:
        self.jobs.put(None)
        self.thread.join(60)


def test_a_view_drawn_on_another_thread_is_the_simulators_frame(random_sim: EyeSim) -> None:
    """Each view is drawn as the painter draws it: before the simulator changes its model (a reset)."""
    sim = random_sim
    renderer = ViewRenderer(sim.cfg.camera.height, sim.cfg.camera.width)
    worker = _Worker()
    views: list[tuple[View, NDArray[np.uint8], NDArray[np.float64], NDArray[np.uint8]]] = []

    def take() -> None:
        view = sim.view()
        image = worker(lambda: renderer.render(view))
        views.append((view, sim.render(), np.array(sim.tip_and_port_pixels()), image))

    try:
        take()
        p, R = sim.state.p.copy(), sim.state.R.copy()
        sim.set_tool_pose(p + [0.4, -0.3, -0.2], R)
        take()
        sim.reset(episode_seed=11)  # another episode: the light, the lens, the port
        take()
        sim.reset(eye_seed=3004)  # another eye: its texture, and its shape (a new model)
        take()
        sim.reset(eye_seed=3003, episode_seed=7)  # back: the first eye's shape and texture again
        take()
    finally:
        worker(renderer.close)
        worker.close()
        sim.reset(eye_seed=3003, episode_seed=7)
    for view, frame, pixels, image in views:
        assert np.array_equal(image, frame)
        assert np.allclose(view.pixels(), pixels)
    assert not np.array_equal(views[0][3], views[1][3])  # the views are of different states
    assert views[2][0].model is views[0][0].model is not views[3][0].model  # a new eye's model, redrawn
