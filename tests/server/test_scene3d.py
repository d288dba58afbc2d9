"""The viser 3-D view (``server/scene3d.py``): it follows the simulator, and a new eye starts clean."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from server.engine import Engine
from server.launch import free_port
from server.scene3d import Scene3D


def test_a_new_eye_clears_the_last_ones_fit_and_tasks() -> None:
    """After "New eye" the view showed the last eye's fitted sphere, its survey points and its last flight
    beside the new eye (before 2026-12-19)."""
    s = Scene3D(free_port())
    try:
        s.eye(np.zeros(3), 12.0, np.array([0.0, -5.0, 10.0]))
        s.fit(np.array([0.1, 0.0, 0.0]), 12.05, np.ones((4, 3)), np.ones(4, bool))
        s.goal(np.array([0.0, 0.0, -11.0]))
        s.polyline("/task/path", np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -11.0]]), (0, 255, 120))
        nodes = s.scene._handle_from_node_name  # viser 1.1.1 (pinned): the scene's nodes by name
        assert {"/eye/fit", "/eye/points", "/task/goal", "/task/path"} <= set(nodes)
        s.eye(np.array([1.0, 0.0, 0.0]), 12.5, np.array([1.0, -5.0, 10.0]))
        assert not {"/eye/fit", "/eye/points", "/task/goal", "/task/path"} & set(nodes)
        assert np.allclose(s.shown()["eye"], [1.0, 0.0, 0.0])
    finally:
        s.close()


def test_on_a_moving_eye_the_view_moves_the_eye_and_the_tool_between_tasks(tmp_path: Path) -> None:
    """The service's idle ticks carry the view along with a moving eye: its sphere and port where the
    simulator has them, and the tool that rides with them. Before 2026-12-19 the view drew the eye where the
    episode began and the tool where the last task left it."""
    from tests.server.conftest import make_settings

    settings = make_settings(tmp_path / "tasks.db").model_copy(
        update={"moving_eye": True, "viser_port": free_port()}
    )
    e = Engine(settings)
    try:
        e.reset(3003, 11, False)
        assert e.scene is not None
        scene = e.scene
        c0 = scene.shown()["eye"]
        t0, wall0 = e.sim.time, time.time()
        while e.sim.time - t0 < 1.5 and time.time() - wall0 < 60.0:
            time.sleep(0.05)
        # read on the simulator thread, between ticks
        shown, eye, tip = e._call(lambda: (scene.shown(), e.sim.eye_center, e.sim.state.p.copy()))
        assert c0 is not None and shown["eye"] is not None and shown["tip"] is not None
        assert np.linalg.norm(eye - c0) > 0.05  # the eye has moved (0.3 mm at 0.2 Hz) …
        assert np.allclose(shown["eye"], eye, atol=1e-9)  # … and the view shows it where it is
        assert np.linalg.norm(shown["tip"] - tip) < 2e-4  # the tool with it (redrawn past 0.1 µm)
    finally:
        e.close()
