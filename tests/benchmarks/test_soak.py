"""benchmarks/soak.py: drift over a run is read as the first third's median against the last third's."""

from __future__ import annotations

from benchmarks.soak import thirds


def test_thirds_compare_the_first_and_last_third_of_the_run() -> None:
    samples = [(0.0, 1.0), (2.0, 3.0), (3.5, 9.0), (7.0, 5.0), (8.0, 7.0), (9.0, 100.0)]
    assert thirds(samples, 9.0) == {"first_third": 2.0, "last_third": 7.0}  # 9.0 s: the end counts as last
    assert thirds([], 9.0) == {"first_third": None, "last_third": None}
