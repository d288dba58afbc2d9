from collections.abc import Iterator
from pathlib import Path

import pytest

from sim.collect import CollectConfig, collect


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Two real demonstration episodes of four frames each, written by the collector."""
    root = tmp_path_factory.mktemp("data")
    collect("train", 2, root / "train", workers=1, cfg=CollectConfig(frames_per_episode=4), progress=False)
    collect("val", 1, root / "val", workers=1, cfg=CollectConfig(frames_per_episode=4), progress=False)
    yield root
