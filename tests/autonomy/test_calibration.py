"""The calibration's correction: fitted from pixel correspondences it recovers a lens's placement, ignores
a few bad points and refuses points too few, too clustered or too scattered."""

from __future__ import annotations

import numpy as np

from autonomy.calibration import CalibrationConfig, ImageCorrection, fit_correction

CENTRE, HALF = (319.5, 239.5), 320.0
TRUE = ImageCorrection(CENTRE, HALF, (6.0, -4.0, 0.03, 1.01, -0.015, 0.004, 0.001, -0.002), 0.0, 0)


def grid(n: int = 8, spread: float = 1.0) -> np.ndarray:
    u = CENTRE[0] + spread * np.linspace(-260, 260, n)
    v = CENTRE[1] + spread * np.linspace(-200, 200, n)
    return np.stack(np.meshgrid(u, v), -1).reshape(-1, 2)


def test_it_recovers_a_lens_placement_and_carries_to_the_corners() -> None:
    nominal = grid()
    seen = TRUE.apply(nominal) + np.random.default_rng(0).normal(0, 0.3, nominal.shape)  # network-like noise
    fit = fit_correction(nominal, seen, CENTRE, HALF, CalibrationConfig())
    assert fit is not None and fit.points == len(nominal) and fit.rms_px < 0.45
    corners = np.array([[10.0, 10.0], [630.0, 10.0], [10.0, 470.0], [630.0, 470.0], [319.5, 239.5]])
    assert np.max(np.linalg.norm(fit.apply(corners) - TRUE.apply(corners), axis=1)) < 0.6
    identity = ImageCorrection(CENTRE, HALF, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0), 0.0, 0)
    assert np.allclose(identity.apply(corners), corners)


def test_a_few_bad_points_are_set_aside() -> None:
    nominal = grid()
    seen = TRUE.apply(nominal)
    seen[::9] += 25.0  # 8 of 64 points 35 px off (a pixel the network misjudged badly)
    fit = fit_correction(nominal, seen, CENTRE, HALF, CalibrationConfig())
    assert fit is not None and fit.points == len(nominal) - 8
    good = np.ones(len(nominal), bool)
    good[::9] = False
    assert np.max(np.linalg.norm(fit.apply(nominal[good]) - seen[good], axis=1)) < 0.05


def test_too_few_clustered_or_scattered_points_keep_the_nominal_calibration() -> None:
    cfg = CalibrationConfig()
    nominal = grid()
    assert fit_correction(nominal[:8], TRUE.apply(nominal[:8]), CENTRE, HALF, cfg) is None  # too few
    near = grid(spread=0.15)  # 78 px across: too little of the image
    assert fit_correction(near, TRUE.apply(near), CENTRE, HALF, cfg) is None
    noisy = TRUE.apply(nominal) + np.random.default_rng(1).normal(0, 4.0, nominal.shape)
    assert fit_correction(nominal, noisy, CENTRE, HALF, cfg) is None  # points that do not agree
