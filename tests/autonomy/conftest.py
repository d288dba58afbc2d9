from collections.abc import Iterator

import pytest

from autonomy.perception import OraclePerception
from autonomy.robot import EyeMotion, SimRobot
from autonomy.tasks import TaskRunner
from sim.simulator import EyeSim


@pytest.fixture(scope="module")
def sim() -> Iterator[EyeSim]:
    s = EyeSim(eye_seed=3000, episode_seed=5)
    yield s
    s.close()


def make_runner(sim: EyeSim, motion: EyeMotion | None = None, **kw: object) -> TaskRunner:
    robot = SimRobot(sim, motion)
    return TaskRunner(
        robot,
        OraclePerception(sim),
        truth=lambda: (sim.tip_clearance(), sim.sclera_error()),
        **kw,  # type: ignore[arg-type]
    )
