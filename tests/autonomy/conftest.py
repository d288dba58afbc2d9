import dataclasses
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from autonomy.perception import Estimate, OraclePerception
from autonomy.robot import EyeMotion, RobotGiven, SimRobot
from autonomy.tasks import LocalizeConfig, TaskConfig, TaskRecord, TaskRunner
from autonomy.tasks.localize import calibrate
from planning.lie import Array
from sim.config import SimConfig
from sim.simulator import EyeSim


@pytest.fixture(scope="module")
def sim() -> Iterator[EyeSim]:
    """The nominal eye (a 25.4 mm sphere, its wall 0.75 mm) in a randomized episode: the tasks' mathematics
    on a shape they model exactly; the eyes of every size and shape are the benchmark's."""
    s = EyeSim(SimConfig(anatomy=None), eye_seed=3000, episode_seed=5)
    yield s
    s.close()


# The tasks' mathematics under inputs they can be checked against exactly: a port registered without error
# and sensed without delay or noise, an eye that translates (the port's shift is every retina point's). The
# honest inputs' own errors are tests/autonomy/test_honest_robot.py's and the benchmark's.
EXACT_PORT = RobotGiven(port_rms_mm=0.0, port_delay_s=0.0, port_noise_mm=0.0)
TRANSLATING = EyeMotion(rotation_deg=0.0)


def make_runner(
    sim: EyeSim, motion: EyeMotion | None = None, given: RobotGiven = EXACT_PORT, **kw: object
) -> TaskRunner:
    robot = SimRobot(sim, motion, given=given)
    return TaskRunner(
        robot,
        OraclePerception(sim),
        truth=lambda: (sim.tip_clearance(), sim.sclera_error()),
        **kw,  # type: ignore[arg-type]
    )


def calibrate_exactly(run: TaskRunner, sim: EyeSim) -> None:
    """The runner's calibration corrected as a localization would, from exact points across the image."""
    uv = np.stack(np.meshgrid(np.linspace(80, 560, 7), np.linspace(60, 420, 6)), -1).reshape(-1, 2)
    assert calibrate(run, np.hstack([uv, sim.pixel_to_retina(uv)]))["used"]


def path_speeds(rec: TaskRecord) -> Array:
    """The tip's speed (mm/s) over each step of a task record's executed path."""
    P = np.array(rec.path)
    return np.linalg.norm(np.diff(P[:, 1:4], axis=0), axis=1) / np.diff(P[:, 0])


class Tampered:
    """Perception ``inner`` with its output changed by ``edit`` (fault injection)."""

    name = "tampered"

    def __init__(self, inner: Any, edit: Any) -> None:
        self.inner, self.edit = inner, edit

    def __getattr__(self, name: str) -> Any:  # the rest (e.g. look_bias_mm) is the inner perception's
        return getattr(self.inner, name)

    def predict(self, frame: Any, goals_uv: Any, x: Any) -> Estimate:
        return self.edit(self.inner.predict(frame, goals_uv, x))  # type: ignore[no-any-return]


def vaguer_far(e: Estimate) -> Estimate:
    """The network's habit, exaggerated: its spread grows with the tip's distance (0.15 × |d|), so from a
    tip 4 mm up no pixel of the localization grid is certain (spread ≥ 0.6 mm)."""
    return dataclasses.replace(e, spread=0.15 * np.linalg.norm(e.d, axis=1, keepdims=True) * np.ones(3))


def blunt_at(sim: EyeSim, spot: Array) -> Callable[[Estimate], Estimate]:
    """``vaguer_far``, and from the tip within 0.3 mm of ``spot`` every spread 1 mm: a place from where the
    network sees nothing sharply (as near the retina after work)."""

    def edit(e: Estimate) -> Estimate:
        e = vaguer_far(e)
        if np.linalg.norm(sim.state.p - spot) < 0.3:
            return dataclasses.replace(e, spread=np.ones_like(e.spread))
        return e

    return edit


SURVEY = TaskConfig(
    localize=LocalizeConfig(survey_grid=(4, 3), survey_margin=0.35)
)  # 12 stations, ~2.6 mm apart: a short survey


def localized(sim: EyeSim, episode: int, motion: EyeMotion | None = None) -> TaskRunner:
    """A runner on eye 3000 localized from one frame (exact perception), the tip then 2.5 mm up."""
    run = make_runner(sim, motion)
    run.robot.reset(3000, episode, False)  # type: ignore[attr-defined]
    assert run.localize().status == "done"
    sim.place_tip_above(np.array([370.0, 220.0]), 2.5)
    return run
