from collections.abc import Iterator

import pytest

from autonomy.perception import OraclePerception
from autonomy.robot import SimRobot
from autonomy.tasks import TaskRunner
from sim.simulator import EyeSim


@pytest.fixture(scope="module")
def sim() -> Iterator[EyeSim]:
    s = EyeSim(eye_seed=3000, episode_seed=5)
    yield s
    s.close()


def make_runner(sim: EyeSim, **kw: object) -> TaskRunner:
    robot = SimRobot(sim)
    return TaskRunner(
        robot,
        OraclePerception(sim),
        truth=lambda: (sim.tip_clearance(), sim.sclera_error()),
        **kw,  # type: ignore[arg-type]
    )
