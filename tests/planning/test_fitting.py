"""Retina fitting recovers known shapes from noisy points with 30 % outliers.

Noise is 0.05 mm per coordinate; outliers are points at 60–120 % of the surface's radius (perception errors
off the wall). Statistical context for the bounds: from n ≈ 140 inliers the Cramér–Rao standard deviation of
a sphere's centre is σ·√(3/n) ≈ 0.007 mm per axis over the whole surface, and of an ellipsoid's radii
≈ 0.009–0.013 mm, so 0.02 mm is ~2σ for a single ellipsoid radius: the ellipsoid test checks the fit
against what the outlier-free maximum-likelihood fit achieves and against 3.5 × the bound, and the 0.02 mm
bar with more points.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from planning.fitting import (
    RansacConfig,
    SurfaceAnchor,
    _ellipsoid_radial,
    _rotvec_matrix,
    fit_ellipsoid,
    fit_ellipsoid_algebraic,
    fit_sphere_algebraic,
    fit_sphere_ransac,
)

CENTRE = np.array([0.3, -0.2, 0.5])
SIGMA = 0.05


def _rot(w: np.ndarray) -> np.ndarray:
    return _rotvec_matrix(np.asarray(w, dtype=float))


def _points(
    rng: np.random.Generator, radii: np.ndarray, R: np.ndarray, n: int = 200, max_polar_deg: float = 180.0
) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 3) shuffled, inlier mask (n,)); surface points are uniform on the unit sphere's cap around
    −z mapped onto the ellipsoid diag(radii) rotated by R."""
    n_in = int(round(0.7 * n))

    def dirs(m: int) -> np.ndarray:
        z = rng.uniform(np.cos(np.radians(max_polar_deg)), 1.0, m)
        a = rng.uniform(0, 2 * np.pi, m)
        s = np.sqrt(1 - z * z)
        return np.column_stack([s * np.cos(a), s * np.sin(a), -z])

    inl = (dirs(n_in) * radii) @ R.T + CENTRE + SIGMA * rng.normal(size=(n_in, 3))
    out = (dirs(n - n_in) * radii * rng.uniform(0.6, 1.2, (n - n_in, 1))) @ R.T + CENTRE
    P = np.vstack([inl, out])
    mask = np.r_[np.ones(n_in, bool), np.zeros(n - n_in, bool)]
    order = rng.permutation(n)
    return P[order], mask[order]


def test_sphere_fit_recovers_a_known_sphere_despite_outliers() -> None:
    """200 points, 30 % outliers, σ = 0.05 mm over the whole sphere, 20 draws. The 0.02 mm bar on the centre
    (norm) and radius is ~2.7σ of the best any estimator can do, so ~9 % of draws miss it even for least
    squares on the true inliers (measured over 200 draws: 90.5 % for this fit, 91 % for that oracle);
    every draw must match the oracle and stay within 0.03 mm, and 17 of 20 must meet 0.02 mm."""
    met = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        P, truth = _points(rng, np.full(3, 12.7), np.eye(3))
        fit = fit_sphere_ransac(P, RansacConfig(seed=seed))
        Q = P[truth]
        oracle = least_squares(lambda z, Q=Q: np.linalg.norm(Q - z[:3], axis=1) - z[3], np.r_[CENTRE, 12.7]).x
        assert np.linalg.norm(fit.centre - oracle[:3]) < 0.01 and abs(fit.radius - oracle[3]) < 0.01
        e_c, e_r = np.linalg.norm(fit.centre - CENTRE), abs(fit.radius - 12.7)
        assert e_c <= 0.03 and e_r <= 0.03
        met += int(e_c <= 0.02 and e_r <= 0.02)
        assert np.mean(fit.inliers[truth]) > 0.97 and np.mean(fit.inliers[~truth]) < 0.1
        assert 0.8 * SIGMA < fit.rms_mm < 1.2 * SIGMA * np.sqrt(3)
    assert met >= 17
    # the paper's linear fit alone is ruined by the outliers: RANSAC is what makes it work
    c_alg, r_alg = fit_sphere_algebraic(P)
    assert np.linalg.norm(c_alg - CENTRE) + abs(r_alg - 12.7) > 0.2


def test_sphere_fit_on_the_visible_cap_matches_the_outlier_free_fit() -> None:
    """Only the fundus (a 60° cap) is seen: the centre is less determined, but RANSAC loses nothing to the
    outliers compared with least squares on the true inliers alone."""
    rng = np.random.default_rng(1)
    P, truth = _points(rng, np.full(3, 12.7), np.eye(3), max_polar_deg=60.0)
    fit = fit_sphere_ransac(P)
    Q = P[truth]
    oracle = least_squares(lambda z: np.linalg.norm(Q - z[:3], axis=1) - z[3], np.r_[CENTRE, 12.7]).x
    assert np.linalg.norm(fit.centre - oracle[:3]) < 0.01 and abs(fit.radius - oracle[3]) < 0.01
    assert np.linalg.norm(fit.centre - CENTRE) < 0.1 and abs(fit.radius - 12.7) < 0.1


def _port(rng: np.random.Generator, polar_deg: float = 70.0, radius: float = 12.7) -> np.ndarray:
    """(1, 3): a point on the sphere's wall ``polar_deg`` round from the cap's axis (−z), as the sclera port
    lies from the fundus the camera sees (58–79° in the simulator: 11–35° below the equator), at a random
    azimuth."""
    t, a = np.radians(polar_deg), rng.uniform(0, 2 * np.pi)
    return CENTRE + radius * np.array([[np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), -np.cos(t)]])


def test_a_port_round_the_wall_pins_the_radius_a_cap_leaves_loose() -> None:
    """Seen over a 25° cap only (the survey's ±5 mm of a 12.7 mm eye), the fit trades radius against centre
    depth: σ = 0.05 mm per coordinate leaves them ~0.1 mm off on average. One exact point 70° round the
    wall, of spread 0.01 mm, pins both to ~0.025 mm; x and y are the cap's and stay as they were. The
    anchored fit is the weighted least squares on the true inliers with the anchor beside them."""
    free, anchored = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        P, truth = _points(rng, np.full(3, 12.7), np.eye(3), max_polar_deg=25.0)
        A = _port(rng)
        f0 = fit_sphere_ransac(P, RansacConfig(seed=seed))
        fit = fit_sphere_ransac(P, RansacConfig(seed=seed), SurfaceAnchor(A, spread_mm=0.01))
        assert fit.anchored and fit.anchor_bend_mm is not None and fit.anchor_bend_mm < 0.05
        w = max(f0.rms_mm, RansacConfig().inlier_threshold_mm / 3) / 0.01  # σ / spread, σ floored at ~0.05

        def res(z: np.ndarray, Q: np.ndarray = P[truth], A: np.ndarray = A, w: float = w) -> np.ndarray:
            return np.r_[
                np.linalg.norm(Q - z[:3], axis=1) - z[3], w * (np.linalg.norm(A - z[:3], axis=1) - z[3])
            ]

        oracle = least_squares(res, np.r_[CENTRE, 12.7]).x
        assert np.all(np.abs(fit.centre - oracle[:3]) < 0.02) and abs(fit.radius - oracle[3]) < 0.02
        assert fit.anchor_residual_mm is not None
        assert abs(fit.anchor_residual_mm[0] - (np.linalg.norm(A - fit.centre) - fit.radius)) < 1e-12
        assert np.mean(fit.inliers[truth]) > 0.97 and np.mean(fit.inliers[~truth]) < 0.1
        free.append(np.r_[f0.centre - CENTRE, f0.radius - 12.7])
        anchored.append(np.r_[fit.centre - CENTRE, fit.radius - 12.7])
    e0, e1 = np.abs(free).mean(axis=0), np.abs(anchored).mean(axis=0)
    assert e0[2] > 0.08 and e0[3] > 0.08  # the cap alone: depth and radius loose
    assert e1[2] < 0.035 and e1[3] < 0.035 and np.all(e1[:2] < e0[:2] + 0.005)


def test_an_anchor_that_disagrees_grossly_with_the_points_is_not_used() -> None:
    """The fit follows the anchor's offset: a port δ further out than told moves the radius ~1.5 δ but the
    surface over the cap only ~0.09 δ, so the offset must be known, and only a gross error is caught. Told
    it lies on the wall, a port 2 mm outside would bend the fitted retina 0.19 mm where the points lie: the
    free fit is returned, with the anchor's residual and that bend. 1 mm off is not caught; told the true
    offset, the port is used."""
    rng = np.random.default_rng(3)
    P, _ = _points(rng, np.full(3, 12.7), np.eye(3), max_polar_deg=25.0)
    A = _port(rng, radius=14.7)
    f0 = fit_sphere_ransac(P)
    fit = fit_sphere_ransac(P, anchor=SurfaceAnchor(A))
    assert not fit.anchored and fit.anchor_bend_mm is not None and fit.anchor_bend_mm > 0.1
    assert np.array_equal(fit.centre, f0.centre) and fit.radius == f0.radius
    assert fit.anchor_residual_mm is not None and fit.anchor_residual_mm[0] > 1.5
    wrong = fit_sphere_ransac(P, anchor=SurfaceAnchor(A, offset_mm=1.0))  # 1 mm off what is told
    assert wrong.anchored and 1.0 < wrong.radius - 12.7 < 2.0
    told = fit_sphere_ransac(P, anchor=SurfaceAnchor(A, offset_mm=2.0))
    assert told.anchored and abs(told.radius - 12.7) < 0.05


def _ellipsoid_oracle(
    Q: np.ndarray, R: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ML fit on the true inliers, started at the truth; also the Cramér–Rao sd of (centre, radii)."""

    def res(z: np.ndarray) -> np.ndarray:
        return _ellipsoid_radial(Q, z[:3], R @ _rotvec_matrix(z[3:6]), np.exp(z[6:9]))

    z0 = np.r_[CENTRE, np.zeros(3), np.log(radii)]
    sol = least_squares(res, z0, method="lm")
    J = sol.jac
    sd = SIGMA * np.sqrt(np.diag(np.linalg.inv(J.T @ J)))
    return sol.x[:3], np.sort(np.exp(sol.x[6:9])), np.r_[sd[:3], sd[6:9] * radii]


@pytest.mark.parametrize("seed", range(5))
def test_ellipsoid_fit_recovers_a_known_ellipsoid_despite_outliers(seed: int) -> None:
    radii = np.array([12.0, 12.7, 13.3])
    R = _rot([0.2, -0.1, 0.3])
    rng = np.random.default_rng(seed)
    P, truth = _points(rng, radii, R)
    fit = fit_ellipsoid(P, RansacConfig(seed=seed))
    oc, orad, sd = _ellipsoid_oracle(P[truth], R, radii)
    assert np.linalg.norm(fit.centre - oc) <= 0.01 and np.max(np.abs(fit.radii - orad)) <= 0.02
    assert np.all(np.abs(fit.centre - CENTRE) <= 3.5 * sd[:3])
    assert np.all(np.abs(fit.radii - radii) <= 3.5 * sd[3:])
    assert np.mean(fit.inliers[truth]) > 0.97 and np.mean(fit.inliers[~truth]) < 0.1
    # principal axes recovered (up to sign)
    assert np.all(np.abs(np.sum(fit.axes * R, axis=0)) > 0.99)


def test_ellipsoid_fit_meets_two_hundredths_of_a_mm_with_more_points() -> None:
    radii = np.array([12.0, 12.7, 13.3])
    R = _rot([0.2, -0.1, 0.3])
    rng = np.random.default_rng(0)
    P, _ = _points(rng, radii, R, n=800)
    fit = fit_ellipsoid(P)
    assert np.linalg.norm(fit.centre - CENTRE) <= 0.02
    assert np.max(np.abs(fit.radii - radii)) <= 0.02


def test_algebraic_fits_are_exact_on_exact_points() -> None:
    rng = np.random.default_rng(4)
    u = rng.normal(size=(30, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    c, r = fit_sphere_algebraic(CENTRE + 11.0 * u)
    assert np.allclose(c, CENTRE, atol=1e-10) and abs(r - 11.0) < 1e-10
    R = _rot([0.5, 0.1, -0.2])
    ce, V, rad = fit_ellipsoid_algebraic((u * [10.0, 11.0, 12.5]) @ R.T + CENTRE)
    assert np.allclose(ce, CENTRE, atol=1e-9) and np.allclose(rad, [10.0, 11.0, 12.5], atol=1e-9)


def test_bad_inputs_are_refused() -> None:
    with pytest.raises(ValueError):
        fit_sphere_ransac(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        fit_sphere_ransac(np.full((50, 3), np.nan))
    with pytest.raises(ValueError):
        fit_sphere_ransac(np.random.default_rng(0).normal(size=(40, 2)))
    with pytest.raises(ValueError):  # points filling a cube lie on no sphere
        fit_sphere_ransac(np.random.default_rng(0).uniform(-10, 10, (100, 3)))
    with pytest.raises(ValueError):
        RansacConfig(inlier_threshold_mm=0.0)
    for bad in (np.zeros((0, 3)), np.full((1, 3), np.inf), np.zeros(3)):
        with pytest.raises(ValueError):
            SurfaceAnchor(bad)
    with pytest.raises(ValueError):
        SurfaceAnchor(np.zeros((1, 3)), spread_mm=0.0)
    # NaN rows are dropped; the inlier mask still lines up with the input rows
    rng = np.random.default_rng(2)
    P, _ = _points(rng, np.full(3, 12.7), np.eye(3))
    P[[0, 5]] = np.nan
    fit = fit_sphere_ransac(P)
    assert fit.inliers.shape == (200,) and not fit.inliers[0] and not fit.inliers[5]
