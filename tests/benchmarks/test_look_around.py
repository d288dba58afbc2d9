from __future__ import annotations

import numpy as np

from benchmarks.look_around import look_stats


def test_fusing_looks_takes_off_what_varies_between_them_not_what_each_pixel_keeps() -> None:
    """Each pixel's error is its own bias plus ±0.1 mm that depends on the look: the mean of its 5 looks
    keeps the bias alone; one look is too deep wherever bias − 0.1 < −0.05."""
    bias = np.linspace(-0.04, 0.04, 9)
    looks = np.array([0.0, 0.1, -0.1, 0.1, -0.1])
    E = bias[:, None] + looks[None, :]
    s = look_stats(E)
    assert s["pixels"] == 9
    assert np.isclose(s["mean"]["mean_abs_mm"], np.abs(bias).mean()) and s["mean"]["too_deep"] == 0.0
    assert np.isclose(s["above"]["deepest_mm"], -0.04) and np.isclose(s["each"]["deepest_mm"], -0.14)
    assert np.isclose(s["each"]["too_deep"], np.mean(E < -0.05)) and s["each"]["too_deep"] > 0.3
    assert np.isclose(s["std_between_pixels_mm"], bias.std())
    assert np.isclose(s["std_between_looks_mm"], looks.std())
