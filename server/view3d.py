"""Keeping the viser 3-D view in step with the simulator and the tasks (called on the simulator thread).

The view only shows: a fault in it turns it off and says so (``fault``, the state's ``scene_fault``), and
never stops a task or brakes the tool, which on a moving eye would move the needle against the eye.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from autonomy.tasks import TaskRecord, TaskRunner
from sim.simulator import EyeSim

if TYPE_CHECKING:
    from server.scene3d import Scene3D

_log = logging.getLogger(__name__)
TASK_PERIOD_S = 0.1  # a running task's goal, plan and path are redrawn at most this often (wall clock)


class View3D:
    """The 3-D view of one simulator and its task runner, or none (``scene`` None: off, or failed)."""

    def __init__(self, viser_port: int, host: str) -> None:
        self.scene: Scene3D | None = None
        self.fault: str | None = None  # why the 3-D view is off, where it failed
        self._fit_drawn: object | None = None  # the localization the view shows
        self._known_drawn: tuple[int, object | None] = (-1, None)  # the known points' count and sphere shown
        self._last_task = 0.0
        if viser_port:
            from server.scene3d import Scene3D

            self.scene = Scene3D(viser_port, host)

    @property
    def port(self) -> int | None:
        return None if self.scene is None else self.scene.port

    def draw(self, fn: Callable[[Scene3D], None]) -> None:
        """Update the view with ``fn``; a fault in it turns the view off."""
        scene = self.scene
        if scene is None:
            return
        try:
            fn(scene)
        except Exception as e:  # noqa: BLE001 — any fault of the view's
            _log.exception("the 3-D view failed; it is off")
            self.fault = f"{type(e).__name__}: {e}"
            self.scene = None
            with contextlib.suppress(Exception):
                scene.close()

    def new_episode(self, sim: EyeSim) -> None:
        def draw(scene: Scene3D) -> None:
            scene.eye(sim.eye_center, sim.radius, sim.port, sim.forceps)
            scene.tool(sim.state.p, sim.state.axis)

        self._known_drawn = (-1, None)
        self.draw(draw)

    def pose(self, sim: EyeSim) -> None:
        """The eye, and all that rides on it, and the tool where the simulator has them now."""

        def draw(scene: Scene3D) -> None:
            scene.eye_at(sim.eye_center, sim.port)
            scene.tool(sim.state.p, sim.state.axis)

        self.draw(draw)

    def task_due(self) -> bool:
        """Whether a running task's view is due (at most every ``TASK_PERIOD_S``)."""
        if self.scene is None or time.time() - self._last_task <= TASK_PERIOD_S:
            return False
        self._last_task = time.time()
        return True

    def task(self, sim: EyeSim, run: TaskRunner, rec: TaskRecord, ended: bool = False) -> None:
        """The task so far: its goal, last plan and path; at its end a localization it made (Localize's,
        with its points, or a vessel task's own) and the retina points known since."""
        self.draw(lambda scene: self._task(scene, sim, run, rec, ended))

    def _task(self, scene: Scene3D, sim: EyeSim, run: TaskRunner, rec: TaskRecord, ended: bool) -> None:
        goal = rec.result.get("goal") if rec.result else None
        if goal is None and rec.predictions and rec.kind == "navigate":
            goal = rec.predictions[-1]["world"][0]
        scene.task(rec.to_dict(), None if goal is None else np.array(goal), sim.port)
        eye = run.current_eye()
        fit = run.eye if eye is not None else None  # this episode's
        if ended and fit is not None and fit is not self._fit_drawn:
            self._fit_drawn = fit
            r = rec.result if rec.kind == "localize" and rec.status == "done" else {}
            points, inliers = np.array(r.get("points", [])), np.array(r.get("inlier_mask", []))
            scene.fit(fit.centre, fit.radius, points, inliers, run.eye_port)  # as it was fitted
        known = run.known_retina()
        if ended and (len(known), known.fit) != self._known_drawn:
            self._known_drawn = (len(known), known.fit)
            port = run.robot.sclera_point()  # the robot's port: the points are kept off it
            fit = known.sphere(port) if eye is None else None  # once localized, the fit is the eye shown
            running = None if fit is None else (fit.centre, fit.radius)
            scene.known(known.now(port), running, sim.port)
        scene.eye_at(sim.eye_center, sim.port)
        scene.tool(sim.state.p, sim.state.axis)

    def close(self) -> None:
        if self.scene is not None:
            self.scene.close()
