from collections.abc import Iterator

import pytest

from sim.simulator import EyeSim


@pytest.fixture(scope="module")
def nominal_sim() -> Iterator[EyeSim]:
    """The nominal scene (no randomization): the light and lens fixed."""
    sim = EyeSim(eye_seed=3000, episode_seed=0, randomize=False)
    yield sim
    sim.close()


@pytest.fixture(scope="module")
def random_sim() -> Iterator[EyeSim]:
    """A randomized episode on a test eye, lens distortion on."""
    sim = EyeSim(eye_seed=3003, episode_seed=7)
    yield sim
    sim.close()
