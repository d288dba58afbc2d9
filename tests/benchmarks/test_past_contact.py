from __future__ import annotations

import numpy as np

from benchmarks.past_contact import progress, progress_table
from planning.lie import so3_exp


def test_the_table_counts_each_band_and_how_often_the_network_says_past() -> None:
    """A network that is 0.02 mm too shallow everywhere: in the band 0.04–0.1 mm in, it says "past" by 0.01
    where the tip is deeper than 0.03 mm, i.e. everywhere; above contact it never does."""
    true = np.concatenate([np.linspace(-0.099, -0.041, 30), np.linspace(0.002, 0.049, 20)])
    table = progress_table(true, true + 0.02, bands=((-0.1, -0.04), (0.001, 0.05)), margins=(0.0, 0.01, 0.05))
    inside, above = table
    assert inside["n"] == 30 and above["n"] == 20
    assert np.isclose(inside["error_mm"]["median"], 0.02) and np.isclose(above["error_mm"]["p90"], 0.02)
    assert inside["past_by"] == {"0": 1.0, "0.01": 1.0, "0.05": np.mean(true[:30] + 0.02 < -0.05)}
    assert 0 < inside["past_by"]["0.05"] < 1
    assert above["past_by"] == {"0": 0.0, "0.01": 0.0, "0.05": 0.0}
    assert np.isclose(inside["pred_median_mm"], np.median(true[:30]) + 0.02)


def test_progress_turns_the_tool_frame_label_into_the_world_before_projecting() -> None:
    """d = R_tipᵀ (p_goal − p_tip): with a tilted tool, R d (not Rᵀ d) is the world vector to the goal."""
    R = so3_exp(np.array([0.3, -0.5, 0.2]))
    world = np.array([0.1, -0.2, -0.4])
    line = np.array([0.0, 0.6, -0.8])
    d = R.T @ world
    assert np.isclose(progress(d, R, line), world @ line)
    assert not np.isclose(progress(d, R.T, line), world @ line)
