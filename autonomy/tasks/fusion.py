"""Estimates of one goal made one, and the geometry the tasks reason with: pure functions, no robot."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from autonomy.perception import Estimate
from autonomy.tasks.config import FusionConfig
from planning.fitting import SphereFit
from planning.lie import Array


def spread(est: Estimate) -> float:
    """The spread of an estimate's first (clicked) point, its least certain axis (mm)."""
    return float(np.max(est.spread[0]))


def certain(est: Estimate, max_spread_mm: float) -> NDArray[np.bool_]:
    """Per pixel: it sees the retina and its prediction is within the uncertainty bound."""
    finite = np.all(np.isfinite(est.world), axis=1)
    return finite & (np.max(est.spread, axis=1) <= max_spread_mm)


def fuse(
    ests: list[Estimate], cfg: FusionConfig, prior: tuple[Array, float] | None = None
) -> tuple[Array, float]:
    """The newest ``fuse_window`` estimates of the goal, and a prior (point, spread) if given, fused by
    inverse variance; with the fused spread. Each estimate's spread is floored at ``spread_floor_mm`` and
    widened by ``fuse_distance_spread`` of its own distance |d|: the network errs more, the further the tip
    is, than its spread says, so an early estimate does not hold the goal once nearer ones correct it."""
    recent = ests[-cfg.fuse_window :]
    G = np.array([e.world[0] for e in recent]).reshape(-1, 3)
    S = np.array([max(spread(e), cfg.spread_floor_mm) for e in recent])
    D = np.array([float(np.linalg.norm(e.d[0])) for e in recent])
    w = 1.0 / (S**2 + (cfg.fuse_distance_spread * D) ** 2)
    if prior is not None:
        G, w = np.vstack([G, prior[0]]), np.r_[w, 1.0 / prior[1] ** 2]
    return (w[:, None] * G).sum(0) / w.sum(), float(1.0 / math.sqrt(w.sum()))


def short_of(goal: Array, towards: Array, mm: float) -> Array:
    """The point ``mm`` short of ``goal`` on the line from it towards ``towards`` (the goal itself at 0)."""
    back = towards - goal
    return np.asarray(goal + back * (mm / max(float(np.linalg.norm(back)), 1e-9)), float)


def off_sphere(points: Array, eye: SphereFit) -> Array:
    """Each point's (K, 3) distance from the sphere's surface [mm]."""
    return np.abs(np.linalg.norm(points - eye.centre, axis=1) - eye.radius)


def hover_points(world: Array, centre: Array, rho: float, hover_mm: float) -> Array:
    """Retina points (K, 3) lifted radially to ``hover_mm`` inside the sphere (centre, rho)."""
    radial = np.linalg.norm(world - centre, axis=1)
    return centre + (rho - hover_mm) * (world - centre) / radial[:, None]
