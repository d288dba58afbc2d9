"""The camera's calibration, refined from the robot's own sharp estimates.

The robot projects with its camera's nominal calibration (``Robot.project``); the episode's lens is shifted,
turned, scaled and distorted from it by up to ~12 px. Every certain estimate is a retina point in the robot's
frame seen at a known pixel, so a localization's points are correspondences that fit a correction in the
image: where the nominal calibration puts a point → where the frames show it. A similarity with a radial
term covers what a lens's placement changes (shift, turn, magnification, distortion). Pure numerics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from planning.lie import Array
from sim.camera import distort


@dataclass(frozen=True)
class CalibrationConfig:
    """When a localization's points refine the calibration."""

    min_points: int = 12  # fewer certain points: the nominal calibration is kept
    min_extent_px: float = 120.0  # … or points spanning less than this across the image, either way
    max_rms_px: float = 1.5  # a fit whose points stay further off than this is not used


@dataclass(frozen=True)
class ImageCorrection:
    """uv_seen = c + h·s·R(θ)·D(q) + t, q = (uv − c) / h, with uv the nominal calibration's pixel, c the
    image's centre, h half its width and D the radial (k1, k2) and tangential (p1, p2) terms of a lens."""

    centre: tuple[float, float]
    half_width: float
    params: tuple[float, ...]  # t_u, t_v [px], θ [rad], s, k1, k2, p1, p2
    rms_px: float  # the fitted points' residual
    points: int  # the points fitted (a few far off are set aside)

    @property
    def rotation(self) -> float:
        return self.params[2]

    @property
    def scale(self) -> float:
        return self.params[3]

    def apply(self, uv: Array) -> Array:
        return _apply(np.asarray(self.params), uv, self.centre, self.half_width)


def _apply(theta: Array, uv: Array, centre: tuple[float, float], half: float) -> Array:
    c = np.asarray(centre, float)
    q = (np.atleast_2d(np.asarray(uv, float)) - c) / half
    d = distort(q[:, 0], q[:, 1], *theta[4:8])
    co, si = np.cos(theta[2]), np.sin(theta[2])
    R = np.array([[co, -si], [si, co]])
    return np.asarray(c + half * theta[3] * d @ R.T + theta[0:2], float)


def _spread(Q: Array, cfg: CalibrationConfig) -> bool:
    """Enough points, spread across the image both ways: a line of points leaves a turn and a scale free."""
    return len(Q) >= cfg.min_points and float(np.min(np.ptp(Q, axis=0))) >= cfg.min_extent_px


def fit_correction(
    nominal_uv: Array, seen_uv: Array, centre: tuple[float, float], half_width: float, cfg: CalibrationConfig
) -> ImageCorrection | None:
    """The correction from pixels the nominal calibration gives (K, 2) to the pixels the points were seen at
    (K, 2), robust to a few bad points; None where too few or too clustered points, or a poor fit."""
    P, Q = np.asarray(nominal_uv, float), np.asarray(seen_uv, float)
    ok = np.all(np.isfinite(P), axis=1) & np.all(np.isfinite(Q), axis=1)
    P, Q = P[ok], Q[ok]
    if not _spread(Q, cfg):
        return None

    def residual(theta: Array) -> Array:  # of P, Q as they are when called (the refit narrows them)
        return np.asarray((_apply(theta, P, centre, half_width) - Q).ravel(), float)

    start = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])  # the identity: the nominal calibration
    res = least_squares(residual, start, loss="soft_l1", f_scale=1.0)
    # then refitted to the points within 3 px of the robust fit: a few bad estimates set aside entirely
    inl = np.linalg.norm(res.fun.reshape(-1, 2), axis=1) < 3.0
    if inl.mean() < 0.8:
        return None
    P, Q = P[inl], Q[inl]
    if not _spread(Q, cfg):
        return None
    res = least_squares(residual, res.x)
    r = np.linalg.norm(res.fun.reshape(-1, 2), axis=1)
    rms = float(np.sqrt(np.mean(r**2)))
    if not res.success or rms > cfg.max_rms_px:
        return None
    centre_f = (float(centre[0]), float(centre[1]))
    return ImageCorrection(centre_f, float(half_width), tuple(float(t) for t in res.x), rms, int(inl.sum()))
