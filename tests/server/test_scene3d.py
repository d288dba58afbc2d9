"""The viser 3-D view (``server/scene3d.py``): it follows the simulator, and a new eye starts clean."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from server.engine import Engine
from server.launch import free_port
from server.scene3d import Scene3D

TASK_NODES = {"/task/goal", "/task/plan", "/task/path"}


def _nodes(s: Scene3D) -> set[str]:
    return set(s.scene._handle_from_node_name)  # viser 1.1.1 (pinned): the scene's nodes by name


def _engine(tmp_path: Path) -> Engine:
    from tests.server.conftest import make_settings

    settings = make_settings(tmp_path / "tasks.db").model_copy(
        update={"moving_eye": True, "viser_port": free_port()}
    )
    return Engine(settings)


def _idle(e: Engine, seconds: float) -> None:
    """Let the idle ticks run ``seconds`` of simulator time (60 s of wall clock at most)."""
    t0, wall0 = e.sim.time, time.time()
    while e.sim.time - t0 < seconds and time.time() - wall0 < 60.0:
        time.sleep(0.05)
    assert e.sim.time - t0 >= seconds


def test_a_new_eye_clears_the_last_ones_fit_and_tasks() -> None:
    """ "New eye" clears the last eye's fitted sphere, its survey points and its last flight from the view.
    A task with no plan or path yet clears the last one's too."""
    s = Scene3D(free_port())
    try:
        s.eye(np.zeros(3), 12.0, np.array([0.0, -5.0, 10.0]))
        s.fit(
            np.array([0.1, 0.0, 0.0]), 12.05, np.ones((4, 3)), np.ones(4, bool), np.array([0.0, -5.0, 10.0])
        )
        line = [[0.0, 0.0, 0.0], [0.0, 0.0, -11.0]]
        port = np.array([0.0, -5.0, 10.0])
        s.task({"plans": [{"tip": line}], "path": [[0.0, *p] for p in line]}, np.array(line[1]), port)
        assert {"/eye/fit", "/eye/points"} | TASK_NODES <= _nodes(s)
        s.task({"plans": [], "path": []}, np.array(line[1]), port)  # the next task, before its first plan
        assert not {"/task/plan", "/task/path"} & _nodes(s)
        s.eye(np.array([1.0, 0.0, 0.0]), 12.5, np.array([1.0, -5.0, 10.0]))
        assert not ({"/eye/fit", "/eye/points"} | TASK_NODES) & _nodes(s)
        assert np.allclose(np.asarray(s.shown()["eye"]), [1.0, 0.0, 0.0])
    finally:
        s.close()


def test_the_fit_and_its_points_move_as_the_localization_rides_on_the_port() -> None:
    s = Scene3D(free_port())
    try:
        s.eye(np.zeros(3), 12.0, np.array([0.0, -5.0, 10.0]))
        c0 = np.array([0.1, 0.0, 0.0])
        port = np.array([0.0, -5.0, 10.0])
        s.fit(c0, 12.05, np.ones((4, 3)), np.ones(4, bool), port)
        shift = np.array([0.2, -0.1, 0.05])
        s.eye_at(shift, port + shift)
        nodes = s.scene._handle_from_node_name
        # positions as viser holds them (its setter skips changes within np.allclose's defaults)
        assert np.allclose(nodes["/eye/fit"].position, c0 + shift)
        assert np.allclose(nodes["/eye/points"].position, shift)  # the cloud's points are fixed in it
        assert np.allclose(np.asarray(s.shown()["eye"]), shift)
    finally:
        s.close()


def test_the_known_points_and_the_running_sphere_ride_on_the_port_until_the_next_eye() -> None:
    s = Scene3D(free_port())
    try:
        port = np.array([0.0, -5.0, 10.0])
        s.eye(np.zeros(3), 12.0, port)
        s.known(np.ones((5, 3)), (np.array([0.1, 0.0, 0.0]), 12.1), port)
        nodes = s.scene._handle_from_node_name
        assert {"/eye/known", "/eye/running"} <= _nodes(s)
        assert nodes["/eye/running"].radius == pytest.approx(12.1)
        shift = np.array([0.2, -0.1, 0.05])
        s.eye_at(shift, port + shift)
        assert np.allclose(nodes["/eye/known"].position, shift)
        assert np.allclose(nodes["/eye/running"].position, np.array([0.1, 0.0, 0.0]) + shift)
        s.known(np.ones((6, 3)), None, port + shift)  # localized since: the running sphere goes
        assert "/eye/known" in _nodes(s) and "/eye/running" not in _nodes(s)
        s.eye(np.zeros(3), 12.0, port)  # the next eye knows nothing yet
        assert not {"/eye/known", "/eye/running"} & _nodes(s)
    finally:
        s.close()


def test_on_a_moving_eye_the_last_tasks_goal_plan_and_path_move_with_the_port() -> None:
    """They are drawn in the world where the eye was; between tasks a moving eye takes the retina on, and
    they move with it (a landing's goal left behind would be up to 0.6 mm off the retina it was on)."""
    s = Scene3D(free_port())
    try:
        port = np.array([0.0, -5.0, 10.0])
        s.eye(np.zeros(3), 12.0, port)
        goal = np.array([0.0, 0.0, -11.0])
        s.task({"plans": [], "path": []}, goal, port)
        shift = np.array([0.2, -0.1, 0.05])
        s.eye_at(shift, port + shift)
        nodes = s.scene._handle_from_node_name
        assert np.allclose(nodes["/task"].position + nodes["/task/goal"].position, goal + shift)
        s.task({"plans": [], "path": []}, goal + shift, port + shift)  # drawn again, where it is now
        assert np.allclose(nodes["/task"].position, 0.0) and np.allclose(
            nodes["/task/goal"].position, goal + shift
        )
    finally:
        s.close()


def test_the_view_never_opens_a_share_relay(monkeypatch: pytest.MonkeyPatch) -> None:
    """Hiding viser's share button is not enough: any client of its port may still ask for a share URL,
    and viser would open a relay to a public server for it."""
    import viser._viser

    opened: list[Any] = []

    def tunnel(*a: Any, **_: Any) -> None:
        opened.append(a)

    monkeypatch.setattr(viser._viser, "ViserTunnel", tunnel)
    s = Scene3D(free_port())
    try:
        assert s.server.request_share_url() is None
        assert opened == []
    finally:
        s.close()


def test_on_a_moving_eye_the_view_moves_the_eye_and_the_tool_between_tasks(tmp_path: Path) -> None:
    """The service's idle ticks carry the view along with a moving eye: its sphere and port where the
    simulator has them, and the tool that rides with them, not where the episode began and the last task
    left it."""
    e = _engine(tmp_path)
    try:
        e.reset(3003, 11, False)
        scene = e.view.scene
        assert scene is not None
        c0 = e.call(lambda: scene.shown()["eye"])
        _idle(e, 1.5)
        # read on the simulator thread, between ticks
        shown, eye, tip = e.call(lambda: (scene.shown(), e.sim.eye_center, e.sim.state.p.copy()))
        assert c0 is not None and shown["eye"] is not None and shown["tip"] is not None
        assert np.linalg.norm(eye - c0) > 0.05  # the eye has moved (0.3 mm at 0.2 Hz) …
        assert np.allclose(shown["eye"], eye, atol=1e-9)  # … and the view shows it where it is
        assert np.linalg.norm(shown["tip"] - tip) < 2e-4  # the tool with it (redrawn past 0.1 µm)
    finally:
        e.close()


def test_a_fault_in_the_view_turns_it_off_and_neither_stops_nor_brakes_the_tool(tmp_path: Path) -> None:
    """The view only shows. A fault in it, raised in an idle tick, had latched there as the tick's own fault,
    and on a moving eye a fault while idle brakes the tool in the world: the sclera error grows (0.48 mm in
    5 s) and a landed tip slides."""
    e = _engine(tmp_path)
    try:
        e.reset(3003, 11, False)
        scene = e.view.scene
        assert scene is not None

        def broken(*_: Any) -> None:
            raise RuntimeError("injected view fault")

        e.call(lambda: setattr(scene, "tool", broken))
        _idle(e, 1.0)
        s = e.state()
        assert "injected view fault" in s["scene_fault"] and s["viser_port"] is None
        assert not s["stopped"] and "fault" not in s
        # it rides on, to the trocar's sensing and the rest's dead band (braked, the error grows at the eye's
        # speed)
        assert s["sclera_error_mm"] < 0.06
    finally:
        e.close()


def test_a_vessel_tasks_own_localization_is_drawn(tmp_path: Path) -> None:
    """A vessel run on an eye not yet localized surveys and fits it first; the view draws that fit, the
    sphere the flight hovers over, as it draws Localize's."""
    from autonomy.tasks import TaskRecord
    from planning.fitting import SphereFit

    e = _engine(tmp_path)
    try:
        e.reset(3003, 11, False)
        scene = e.view.scene
        assert scene is not None

        def vessel_localized() -> None:  # what a vessel task's survey leaves behind, then its end drawn
            r = e.runner
            r.eye = SphereFit(e.sim.eye_center + 0.01, e.sim.radius, np.ones(60, bool), 0.01, 3)
            r.eye_episode, r.eye_port = e.robot.episode, e.robot.sclera_point().copy()
            e.view.task(e.sim, e.runner, TaskRecord("vessel", {}, status="done"), ended=True)

        e.call(vessel_localized)
        assert "/eye/fit" in _nodes(scene) and "/eye/points" not in _nodes(scene)
        fit, now = e.call(
            lambda: (
                np.array(scene.scene._handle_from_node_name["/eye/fit"].position),
                e.runner.current_eye(),
            )
        )
        # where the localization is now, to the sensed port's lag and noise on the moving eye
        assert now is not None and np.linalg.norm(fit - now.centre) < 0.1
    finally:
        e.close()


def test_the_forceps_in_view_is_drawn_and_rides_on_the_eye(tmp_path: Path) -> None:
    """With the forceps in view (the distractor) the view draws it where the simulator has it, moving with a
    moving eye as it does there; an episode without it removes it."""
    e = _engine(tmp_path)
    try:
        e.reset(3003, 11, True)
        scene = e.view.scene
        assert scene is not None and "/eye/forceps" in e.call(lambda: _nodes(scene))
        _idle(e, 1.5)

        def where() -> tuple[Any, Any, Any]:  # on the simulator thread, between ticks
            line = scene.scene._handle_from_node_name["/eye/forceps"]
            f = e.sim.forceps
            assert f is not None
            return np.array(line.points, float), np.array(line.position, float), f

        points, offset, (tip, axis) = e.call(where)
        # drawn at its tip as it is now, its shaft behind, moved as the eye translates: the eye's ±0.5° turn
        # is not drawn (0.1 mm at the tip, 0.3 at the shaft's far end)
        assert np.allclose(points[0, 1] + offset, tip, atol=0.15)
        assert np.allclose(points[0, 0] + offset, tip - 33.0 * axis, atol=0.35)
        assert np.linalg.norm(offset) > 0.05  # and the eye, with it, has moved since it was drawn
        e.reset(3003, 11, False)
        assert "/eye/forceps" not in e.call(lambda: _nodes(scene))
    finally:
        e.close()
