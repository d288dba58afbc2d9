"""Exact geometry of the eye: ray casts onto the retina, distances to it, the sclera error.

The retina is the part of the ellipsoid ((x/a)² + (y/b)² + (z/c)² = 1, eye frame) below ``rim_z``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def ray_retina(origin: Array, dirs: Array, center: Array, semi_axes: Array, rim_z: float) -> Array:
    """Far intersection of rays (N, 3) from ``origin`` with the retina; NaN rows where a ray misses."""
    ax = np.asarray(semi_axes, float)
    o = (np.asarray(origin, float) - center) / ax  # unit-sphere space
    d = np.asarray(dirs, float) / ax
    a = np.sum(d * d, 1)
    b = 2 * (d @ o)
    c = float(o @ o) - 1.0
    disc = b * b - 4 * a * c
    t = (-b + np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * a)  # the far root: the inside wall
    pts = center + (o + t[:, None] * d) * ax
    pts[(disc < 0) | (pts[:, 2] - center[2] > rim_z)] = np.nan
    return pts


def _ellipsoid_closest(q: Array, ax: Array, iters: int = 80) -> Array:
    """Closest point on the ellipsoid surface to q (eye frame, (3,)); Eberly's root bracketing.

    Works in the first octant (the problem is symmetric), solving Σ (a_i q_i / (t + a_i²))² = 1
    for the Lagrange multiplier t by bisection, which is robust for points inside and outside.
    """
    sgn = np.where(q < 0, -1.0, 1.0)
    y = np.abs(q)
    a2 = ax * ax
    if np.all(y < 1e-12):
        i = int(np.argmin(ax))
        out = np.zeros(3)
        out[i] = ax[i]
        return out * sgn
    lo = -float(np.min(a2)) + 1e-12 * float(np.min(a2))
    g = lambda t: float(np.sum((ax * y / (t + a2)) ** 2)) - 1.0  # noqa: E731  (decreasing in t)
    hi = float(np.linalg.norm(ax * y))  # g(hi) ≤ 0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if g(mid) > 0:
            lo = mid
        else:
            hi = mid
    t = 0.5 * (lo + hi)
    return sgn * a2 * y / (t + a2)


def retina_clearance(p: Array, center: Array, semi_axes: Array) -> float:
    """Signed distance from the tip to the retina [mm]: > 0 inside the eye, < 0 when it penetrates."""
    ax = np.asarray(semi_axes, float)
    q = np.asarray(p, float) - center
    if np.ptp(ax) < 1e-12:
        return float(ax[0] - np.linalg.norm(q))
    closest = _ellipsoid_closest(q, ax)
    dist = float(np.linalg.norm(q - closest))
    inside = float(np.sum((q / ax) ** 2)) < 1.0
    return dist if inside else -dist


def sclera_error(p: Array, axis: Array, port: Array) -> float:
    """Lateral distance of the sclera port from the tool axis: ‖(I − r rᵀ)(p_s − p)‖ [mm]."""
    r = np.asarray(axis, float) / np.linalg.norm(axis)
    d = np.asarray(port, float) - p
    return float(np.linalg.norm(d - r * (r @ d)))


def wall_point(semi_axes: Array, azimuth: float, elevation: float) -> Array:
    """A point on the ellipsoid wall at the given azimuth and elevation (eye frame)."""
    a, b, c = semi_axes
    return np.array(
        [
            a * np.cos(elevation) * np.cos(azimuth),
            b * np.cos(elevation) * np.sin(azimuth),
            c * np.sin(elevation),
        ]
    )


def look_rotation(axis: Array, up_hint: Array | None = None) -> Array:
    """A rotation whose first column is ``axis`` (the tool's +x), the rest completed right-handed."""
    x = np.asarray(axis, float) / np.linalg.norm(axis)
    hint = np.array([0.0, 0.0, 1.0]) if up_hint is None else np.asarray(up_hint, float)
    if abs(hint @ x) > 0.95:
        hint = np.array([0.0, 1.0, 0.0])
    z = hint - x * (x @ hint)
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], 1)
