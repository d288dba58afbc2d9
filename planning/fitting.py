"""Retina fitting: a sphere (the paper's algebraic least squares inside RANSAC, then a geometric refinement)
and an ellipsoid beside it (the paper's next step for elliptical eyes). Points are (n, 3) in mm."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from planning.lie import Array


@dataclass(frozen=True)
class RansacConfig:
    inlier_threshold_mm: float = 0.15  # |distance to surface| below this is an inlier (≈3σ of the noise)
    max_iterations: int = 1000
    confidence: float = 0.999  # stop sampling once an all-inlier sample was drawn with this probability
    min_inliers: int = 10
    min_inlier_fraction: float = 0.3  # below this share of the points the "surface" is more likely noise
    refine: bool = True  # geometric (orthogonal-distance) refinement on the inliers
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.inlier_threshold_mm > 0 and self.max_iterations >= 1 and 0 < self.confidence < 1):
            raise ValueError(f"bad RANSAC config: {self}")
        if not 0 <= self.min_inlier_fraction <= 1:
            raise ValueError("min_inlier_fraction must be in [0, 1]")
        if self.min_inliers < 9:
            raise ValueError("min_inliers must be ≥ 9 (an ellipsoid has 9 parameters)")


@dataclass(frozen=True)
class SurfaceAnchor:
    """Points (m, 3) known, independently of the fitted points, to lie ``offset_mm`` outside the surface
    (along its outward normal) to within ``spread_mm``: the sclera port, which the robot records and which
    sits on the eye's wall. A cap of the surface, which is all the camera sees, pins its depth but hardly
    its curvature (radius and centre depth trade against each other); one point far round the wall pins
    both, so the fit follows the offset: for a 25° cap and a port 70° round, a port δ further out than told
    moves the radius ~1.5 δ, and the surface over the cap only ~0.09 δ. An anchored fit whose surface lies
    more than ``max_bend_mm`` from the free fit's at any of its inliers is not used: only a gross error
    (a port misrecorded by a millimetre or more) is caught so. Nor is a mildly non-spherical eye: over a
    cap its shape and the points' smooth errors look alike (the network's bent the anchored surface by up
    to 0.055 mm on validation eyes)."""

    points: Array
    offset_mm: float = 0.0
    spread_mm: float = 0.01
    max_bend_mm: float = 0.1

    def __post_init__(self) -> None:
        P = np.asarray(self.points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or not np.all(np.isfinite(P)) or P.shape[0] < 1:
            raise ValueError(f"anchor points must be finite (m ≥ 1, 3), got {P.shape}")
        if not (self.spread_mm > 0 and self.max_bend_mm >= 0 and np.isfinite(self.offset_mm)):
            raise ValueError(f"bad surface anchor: {self}")


@dataclass(frozen=True)
class SphereFit:
    """centre (3,), radius, inliers (n,) bool, rms_mm of the inliers' distance to the surface; with an
    anchor: whether it was used, its points' signed distance off the returned surface less their offset
    (m,), and how far it moved the surface at the free fit's inliers (the most; None: it lost them)."""

    centre: Array
    radius: float
    inliers: NDArray[np.bool_]
    rms_mm: float
    iterations: int
    anchored: bool = False
    anchor_residual_mm: Array | None = None
    anchor_bend_mm: float | None = None


@dataclass(frozen=True)
class EllipsoidFit:
    """centre (3,), axes (3, 3) with the principal directions as columns, radii (3,) along them (ascending),
    inliers (n,) bool, rms_mm of the inliers' radial distance to the surface."""

    centre: Array
    axes: Array
    radii: Array
    inliers: NDArray[np.bool_]
    rms_mm: float
    iterations: int


_ROUNDS = 8  # inlier re-selection rounds after RANSAC (the set settles in 2–3)
_LSQ: dict[str, Any] = {"method": "lm", "xtol": 1e-12, "ftol": 1e-12, "gtol": 1e-12}


def _check_points(points: Array, minimum: int) -> Array:
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must be (n, 3), got {P.shape}")
    P = P[np.all(np.isfinite(P), axis=1)]
    if P.shape[0] < minimum:
        raise ValueError(f"need at least {minimum} finite points, got {P.shape[0]}")
    return P


def fit_sphere_algebraic(points: Array) -> tuple[Array, float]:
    """The paper's linear least squares: ‖p‖² = 2cᵀp + (ρ² − ‖c‖²), i.e. f = A x with rows A = [2p, 1],
    f = ‖p‖², x = (c, ρ² − ‖c‖²). Points are centred first for conditioning. Returns (centre (3,), radius)."""
    P = _check_points(points, 4)
    m = P.mean(axis=0)
    Q = P - m
    A = np.hstack([2.0 * Q, np.ones((Q.shape[0], 1))])
    f = np.einsum("ij,ij->i", Q, Q)
    x, *_ = np.linalg.lstsq(A, f, rcond=None)
    r2 = x[3] + x[:3] @ x[:3]
    if not (np.all(np.isfinite(x)) and r2 > 0):
        raise ValueError("degenerate point set for a sphere")
    return x[:3] + m, float(np.sqrt(r2))


def _sphere_dist(P: Array, c: Array, r: float) -> Array:
    return np.asarray(np.linalg.norm(P - c, axis=1) - r)


def _n_samples(n_in: int, n: int, k: int, confidence: float) -> float:
    w = (n_in / n) ** k
    if w >= 1.0:
        return 0.0
    if w <= 0.0:
        return np.inf
    return float(np.log(1.0 - confidence) / np.log(1.0 - w))


def _ransac(
    P: Array,
    k: int,
    fit: Callable[[Array], tuple[Any, ...]],
    dist: Callable[[tuple[Any, ...]], Array],
    cfg: RansacConfig,
    what: str,
) -> tuple[NDArray[np.bool_], int]:
    """The hypothesis loop shared by the fits: fit ``k`` random points, count the points within the
    inlier threshold (ties: lower truncated error), stop adaptively at ``cfg.confidence``.
    Returns the best inlier mask and the iterations used; ValueError when it has too few inliers."""
    n = P.shape[0]
    rng = np.random.default_rng(cfg.seed)
    best: tuple[int, float, NDArray[np.bool_]] | None = None
    it, needed = 0, float(cfg.max_iterations)
    while it < min(cfg.max_iterations, needed):
        it += 1
        try:
            model = fit(P[rng.choice(n, k, replace=False)])
        except (ValueError, np.linalg.LinAlgError):
            continue
        d = np.abs(dist(model))
        mask = d < cfg.inlier_threshold_mm
        cnt = int(mask.sum())
        score = float(np.sum(np.minimum(d, cfg.inlier_threshold_mm)))
        if best is None or cnt > best[0] or (cnt == best[0] and score < best[1]):
            best = (cnt, score, mask)
            needed = _n_samples(cnt, n, k, cfg.confidence)
    if best is None or best[0] < max(cfg.min_inliers, cfg.min_inlier_fraction * n):
        raise ValueError(f"RANSAC found no {what} with enough inliers")
    return best[2], it


def _refine_sphere(
    P: Array,
    mask: NDArray[np.bool_],
    c: Array,
    r: float,
    cfg: RansacConfig,
    extra: Callable[[Array, float], Array] | None = None,
) -> tuple[Array, float, NDArray[np.bool_]]:
    """Fit on the inliers (with ``extra`` residuals of (centre, radius) beside theirs), re-select them, until
    the set stops changing. Returns (centre, radius, inliers)."""
    n = P.shape[0]
    for _ in range(_ROUNDS):
        if cfg.refine or extra is not None:

            def res(z: Array, Q: Array = P[mask]) -> Array:
                d = _sphere_dist(Q, z[:3], z[3])
                return d if extra is None else np.r_[d, extra(z[:3], z[3])]

            sol = least_squares(res, np.r_[c, r], **_LSQ)
            c, r = sol.x[:3], float(sol.x[3])
        else:
            c, r = fit_sphere_algebraic(P[mask])
        new = np.abs(_sphere_dist(P, c, r)) < cfg.inlier_threshold_mm
        if new.sum() < max(cfg.min_inliers, cfg.min_inlier_fraction * n):
            raise ValueError("sphere refinement lost its inliers")
        if np.array_equal(new, mask):
            break
        mask = new
    return np.asarray(c), float(r), mask


def fit_sphere_ransac(
    points: Array, config: RansacConfig | None = None, anchor: SurfaceAnchor | None = None
) -> SphereFit:
    """RANSAC over 4-point algebraic fits, scored by the number of inliers (ties: lower inlier error), then
    the algebraic fit on all inliers, then orthogonal-distance refinement (scipy least_squares),
    re-selecting the inliers until they settle. With an ``anchor``, that fit is refined once more (always
    geometrically) with the anchor's points beside the inliers, each weighted as σ / spread against the
    inliers' σ, and is returned unless it moves the surface where they lie further than the anchor allows.
    Raises ValueError when no hypothesis gathers ``min_inliers`` and ``min_inlier_fraction`` of the points."""
    cfg = config or RansacConfig()
    P = _check_points(points, max(4, cfg.min_inliers))
    mask, it = _ransac(P, 4, lambda Q: fit_sphere_algebraic(Q), lambda m: _sphere_dist(P, *m), cfg, "sphere")
    c, r = fit_sphere_algebraic(P[mask])
    c, r, mask = _refine_sphere(P, mask, c, r, cfg)

    def rms(c: Array, r: float, mask: NDArray[np.bool_]) -> float:
        return float(np.sqrt(np.mean(_sphere_dist(P[mask], c, r) ** 2)))

    free = SphereFit(c, r, _full_mask(points, mask), rms(c, r, mask), it)
    if anchor is None:
        return free
    A = np.asarray(anchor.points, dtype=float)

    def off(c: Array, r: float) -> Array:
        return _sphere_dist(A, c, r) - anchor.offset_mm

    # the points' σ: their rms about the free fit, but never under the noise the inlier threshold was set for
    # (≈ 3σ): points exact but for a bias (rms ≈ 0) must not switch the anchor off
    w = max(free.rms_mm, cfg.inlier_threshold_mm / 3) / anchor.spread_mm
    try:
        ca, ra, ma = _refine_sphere(P, mask, c, r, cfg, lambda c, r: w * off(c, r))
    except ValueError:  # the anchored surface lost the points
        return dataclasses.replace(free, anchor_residual_mm=off(c, r))
    bend = float(np.max(np.abs(_sphere_dist(P[mask], ca, ra) - _sphere_dist(P[mask], c, r))))
    if bend > anchor.max_bend_mm:
        return dataclasses.replace(free, anchor_residual_mm=off(c, r), anchor_bend_mm=bend)
    return SphereFit(ca, ra, _full_mask(points, ma), rms(ca, ra, ma), it, True, off(ca, ra), bend)


def _full_mask(points: Array, mask_finite: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Map an inlier mask over the finite points back onto all input points."""
    fin = np.all(np.isfinite(np.asarray(points, dtype=float)), axis=1)
    out = np.zeros(fin.shape[0], dtype=bool)
    out[np.flatnonzero(fin)[mask_finite]] = True
    return out


def fit_ellipsoid_algebraic(points: Array) -> tuple[Array, Array, Array]:
    """Least squares on the quadric aq² + bq² + … + 2g·q = 1 in centred coordinates q = p − mean (the mean
    of a patch of the surface lies inside, so the constant term is nonzero). Returns (centre (3,),
    axes (3, 3), radii (3,) ascending); ValueError if the quadric is not an ellipsoid."""
    P = _check_points(points, 9)
    m = P.mean(axis=0)
    x, y, z = (P - m).T
    D = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    v, *_ = np.linalg.lstsq(D, np.ones(P.shape[0]), rcond=None)
    M = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    g = v[6:9]
    try:
        c = -np.linalg.solve(M, g)
    except np.linalg.LinAlgError as e:
        raise ValueError("degenerate quadric") from e
    kappa = 1.0 + g @ np.linalg.solve(M, g)  # (q − c)ᵀ M (q − c) = κ
    lam, V = np.linalg.eigh(M / kappa)
    if not (np.all(np.isfinite(lam)) and np.all(lam > 0)):
        raise ValueError("the fitted quadric is not an ellipsoid")
    radii = 1.0 / np.sqrt(lam)
    order = np.argsort(radii)
    return c + m, V[:, order], radii[order]


def _ellipsoid_radial(P: Array, c: Array, V: Array, r: Array) -> Array:
    """Signed distance along the ray from the centre: ‖p − c‖(1 − 1/s), s the normalized radius. It equals
    the orthogonal distance on a sphere and differs from it by the cosine between ray and normal otherwise."""
    d = P - c
    s = np.linalg.norm((d @ V) / r, axis=1)
    return np.asarray(np.linalg.norm(d, axis=1) * (1.0 - 1.0 / np.maximum(s, 1e-12)))


def _rotvec_matrix(w: Array) -> Array:
    th = np.linalg.norm(w)
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K


def fit_ellipsoid(points: Array, config: RansacConfig | None = None) -> EllipsoidFit:
    """RANSAC over 9-point algebraic ellipsoid fits scored by the radial distance, then the algebraic fit
    on the inliers, then least-squares refinement of (centre, rotation, radii) on the radial distance,
    re-selecting the inliers until they settle."""
    cfg = config or RansacConfig()
    P = _check_points(points, max(9, cfg.min_inliers))
    n = P.shape[0]
    mask, it = _ransac(
        P, 9, lambda Q: fit_ellipsoid_algebraic(Q), lambda m: _ellipsoid_radial(P, *m), cfg, "ellipsoid"
    )
    c, V, r = fit_ellipsoid_algebraic(P[mask])
    for _ in range(_ROUNDS):  # fit on the inliers, re-select them, until the set stops changing
        if cfg.refine:
            V0 = V

            def res(z: Array, Q: Array = P[mask], V0: Array = V0) -> Array:
                return _ellipsoid_radial(Q, z[:3], V0 @ _rotvec_matrix(z[3:6]), np.exp(z[6:9]))

            sol = least_squares(res, np.r_[c, np.zeros(3), np.log(r)], **_LSQ)
            c, V, r = sol.x[:3], V0 @ _rotvec_matrix(sol.x[3:6]), np.exp(sol.x[6:9])
            order = np.argsort(r)
            V, r = V[:, order], r[order]
        else:
            c, V, r = fit_ellipsoid_algebraic(P[mask])
        new = np.abs(_ellipsoid_radial(P, c, V, r)) < cfg.inlier_threshold_mm
        if new.sum() < max(cfg.min_inliers, cfg.min_inlier_fraction * n):
            raise ValueError("ellipsoid refinement lost its inliers")
        if np.array_equal(new, mask):
            break
        mask = new
    rms = float(np.sqrt(np.mean(_ellipsoid_radial(P[mask], c, V, r) ** 2)))
    return EllipsoidFit(np.asarray(c), V, r, _full_mask(points, mask), rms, it)
