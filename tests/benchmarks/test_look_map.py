from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.look_map import OFF_MM, by_third, look_scores


def test_a_look_is_confidently_wrong_when_its_spread_passes_the_guard_but_it_is_off_by_over_two_spreads() -> (
    None
):
    dz = np.array([0.01, -0.3, 0.9, 0.08, 2.0])
    spread = np.array([0.05, 0.1, 0.08, 0.06, 0.9])
    s = look_scores(dz, spread, max_spread_mm=0.5, land_spread_mm=0.09)
    assert s["n"] == 5 and s["trusted"] == pytest.approx(0.8)  # the last is over the guard's bound
    assert s["confidently_wrong"] == pytest.approx(0.4)  # −0.3 at 0.1 and 0.9 at 0.08; 0.08 at 0.06 is not
    assert s["trusted_median_abs_mm"] == pytest.approx(np.median([0.01, 0.3, 0.9, 0.08]))
    # landable (spread ≤ 0.09) and more than 0.05 mm off: 0.9 and 0.08
    assert OFF_MM == 0.05 and s["landable_off"] == pytest.approx(0.4)


def test_looks_are_split_by_the_third_of_the_width_their_tip_is_in() -> None:
    u = np.array([10.0, 250.0, 400.0, 630.0])  # thirds of 640 px: 0–213, 213–427, 427–640
    dz, spread = np.array([1.0, 0.0, 0.0, 0.0]), np.full(4, 0.1)
    out = by_third(u, 640, dz, spread, (0.5, 0.09))
    assert out["left"]["n"] == 1 and out["left"]["confidently_wrong"] == 1.0
    assert out["middle"]["n"] == 2 and out["middle"]["confidently_wrong"] == 0.0
    assert out["right"]["n"] == 1 and out["all"]["n"] == 4
    assert out["all"]["confidently_wrong"] == pytest.approx(0.25)
    empty = look_scores(np.zeros(0), np.zeros(0), 0.5, 0.09)
    assert empty["n"] == 0 and math.isnan(empty["trusted"])
