"""models/predict.py: the thread tuner keeps to the faster count and notices when the machine changes."""

from __future__ import annotations

import pytest

from models.predict import ThreadTuner


def _drive(tuner: ThreadTuner, cost: dict[int, float], calls: int) -> list[int]:
    used = []
    for _ in range(calls):
        n = tuner.choose()
        tuner.record(n, cost[n])
        used.append(n)
    return used


def test_the_tuner_settles_on_the_faster_count_and_still_explores() -> None:
    t = ThreadTuner((2, 1), explore_every=25, window=9)
    used = _drive(t, {2: 0.029, 1: 0.043}, 200)  # a free 2-core machine: two threads are faster
    assert t.best() == 2
    assert used[50:].count(1) == len(used[50:]) // 25  # only the exploring calls use one thread
    # another process takes a core: two threads now wait on it; the first such call switches to one
    used = _drive(t, {2: 0.205, 1: 0.044}, 3)
    assert t.best() == 1 and used[1:] == [1, 1]
    used = _drive(t, {2: 0.205, 1: 0.044}, 400)  # two is tried only every 100th call now
    assert used.count(2) == 4
    used = _drive(t, {2: 0.029, 1: 0.043}, 100)  # the core comes back: the next try of two wins at once
    k = used.index(2)
    assert t.best() == 2 and used[k:] == [2] * (len(used) - k)
    # a one-off slow call of the best count (noise) is not taken for a change of state
    _drive(t, {2: 0.080, 1: 0.043}, 1)
    assert t.best() == 2


def test_a_pinned_count_is_never_changed() -> None:
    t = ThreadTuner((1,))
    assert set(_drive(t, {1: 0.05}, 60)) == {1}


@pytest.mark.parametrize("args", [((),), ((0,),), ((2, 1), 1), ((2, 1), 25, 0)])
def test_bad_settings_are_refused(args: tuple) -> None:  # type: ignore[type-arg]
    with pytest.raises(ValueError):
        ThreadTuner(*args)
