"""The accuracy summary: binning by distance, the within-1-mm block and the past-contact block."""

from __future__ import annotations

import numpy as np

from models.evaluate import summarize


def test_summary_bins_errors_by_the_tips_distance() -> None:
    true = np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 0.8], [0.0, 0.0, 3.0], [0.0, 0.0, 5.0]])
    pred = true + np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, -0.4], [0.0, 0.0, 1.0]])
    s = summarize(pred, true)
    assert s["n"] == 4 and s["within_1mm"]["n"] == 2
    assert np.isclose(s["within_1mm"]["x"]["mean"], 0.05) and np.isclose(s["within_1mm"]["y"]["mean"], 0.1)
    assert np.isclose(s["overall"]["z"]["mean"], 0.35)
    assert [(b["from_mm"], b["n"]) for b in s["by_distance"]] == [(0.0, 1), (0.5, 1), (2.0, 1), (4.0, 1)]
    assert np.isclose(s["by_distance"][3]["z"]["mean"], 1.0)
    assert "past_contact" not in s  # no clearances given, or none negative
    assert "past_contact" not in summarize(pred, true, np.array([1.0, 0.5, -1e-13, 0.0]))  # contact: not past


def test_past_contact_frames_count_whether_the_prediction_points_back() -> None:
    # three frames with the tip inside the retina, the goal behind it (labels point back up)
    true = np.array([[0.0, 0.0, -0.2], [0.0, 0.0, -0.4], [0.0, 0.0, -0.5], [0.0, 0.0, 1.0]])
    pred = np.array([[0.0, 0.0, -0.1], [0.0, 0.0, 0.3], [0.0, 0.05, -0.6], [0.0, 0.0, 1.0]])
    s = summarize(pred, true, np.array([-0.2, -0.4, -0.5, 1.0]))
    pc = s["past_contact"]
    assert pc["n"] == 3
    assert np.isclose(pc["points_back"], 2 / 3)  # the second goes on into the retina
    assert np.isclose(pc["z"]["mean"], (0.1 + 0.7 + 0.1) / 3)
    assert np.isclose(pc["y"]["mean"], 0.05 / 3)


def test_the_summary_says_how_often_the_error_lay_within_two_spreads() -> None:
    true = np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 0.4], [0.0, 0.0, 3.0], [0.0, 0.0, 3.5]])
    pred = true + np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.3], [0.0, 0.0, -0.4], [0.0, 0.0, 0.1]])
    spread = np.full((4, 3), 0.1)
    s = summarize(pred, true, spread=spread)
    near, far = s["by_distance"]
    assert near["covered"] == {"x": 1.0, "y": 1.0, "z": 0.5, "all": 0.5}  # 0.1 ≤ 0.2; 0.3 > 0.2
    assert far["covered"]["z"] == 0.5 and far["covered"]["x"] == 1.0  # 0.4 > 0.2; 0.1 ≤ 0.2
    assert s["covered"]["all"] == 0.5
    assert "covered" not in summarize(pred, true)
