"""SO(3) and the planner's state manifold SE(3)×R⁶, as flat arrays.

A state is stored as x (18,) = [p (3), R row-major (9), v (3), ω (3)]: p the tip in world [mm], R the tool
orientation (columns = tool axes in world), v and ω the body-frame linear and angular velocity.

Tangent convention (used by every Jacobian in ``planning``): δx (12,) = (δp, δθ, δv, δω) with the retraction

    x ⊕ δx = (p + δp, R·Exp(δθ), v + δv, ω + δω),

i.e. δp in world axes and δθ a right (body-frame) rotation increment; ``difference(x, y)`` is its inverse,
the δ with y ⊕ δ = x. The kernels are numba-compiled (``cache=True``) because the DDP forward and backward
passes call them once per node in sequential loops, where numpy's per-call overhead dominated.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]

NX = 18  # stored state size
NDX = 12  # tangent size
NU = 6  # control size (body wrench)


@njit(cache=True)
def hat(w: Array) -> Array:
    """so(3) hat (3,) -> (3, 3): hat(w) @ x == cross(w, x)."""
    out = np.zeros((3, 3))
    out[0, 1] = -w[2]
    out[0, 2] = w[1]
    out[1, 0] = w[2]
    out[1, 2] = -w[0]
    out[2, 0] = -w[1]
    out[2, 1] = w[0]
    return out


@njit(cache=True)
def so3_coeffs(th2: float) -> tuple[float, float, float, float, float]:
    """(a, b, c, db, dc) with a = sinθ/θ, b = (1−cosθ)/θ², c = (θ−sinθ)/θ³, db = b'(θ)/θ, dc = c'(θ)/θ.

    Taylor series below θ = 0.1, where the closed forms lose digits to cancellation; both branches are
    accurate to ~1e-14 there.
    """
    if th2 < 1e-2:
        t4 = th2 * th2
        t6 = t4 * th2
        a = 1.0 - th2 / 6.0 + t4 / 120.0 - t6 / 5040.0
        b = 0.5 - th2 / 24.0 + t4 / 720.0 - t6 / 40320.0
        c = 1.0 / 6.0 - th2 / 120.0 + t4 / 5040.0 - t6 / 362880.0
        db = -1.0 / 12.0 + th2 / 180.0 - t4 / 6720.0 + t6 / 453600.0
        dc = -1.0 / 60.0 + th2 / 1260.0 - t4 / 60480.0 + t6 / 4989600.0
        return a, b, c, db, dc
    th = np.sqrt(th2)
    s = np.sin(th)
    a = s / th
    b = (1.0 - np.cos(th)) / th2
    c = (th - s) / (th2 * th)
    return a, b, c, (a - 2.0 * b) / th2, (b - 3.0 * c) / th2


@njit(cache=True)
def so3_exp(phi: Array) -> Array:
    """Exp: (3,) -> (3, 3), Rodrigues."""
    a, b, _, _, _ = so3_coeffs(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    K = hat(phi)
    return np.eye(3) + a * K + b * (K @ K)


@njit(cache=True)
def so3_log(R: Array) -> Array:
    """Log: (3, 3) -> (3,), the inverse of so3_exp for rotation angles in [0, π]."""
    c = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    th = np.arccos(c)
    v = np.empty(3)
    v[0] = R[2, 1] - R[1, 2]
    v[1] = R[0, 2] - R[2, 0]
    v[2] = R[1, 0] - R[0, 1]
    if th < 1e-4:
        return (0.5 * (1.0 + th * th / 6.0)) * v
    if np.pi - th < 1e-6:
        # sin θ ≈ 0: the axis is the dominant column of (R + I)/2 (sign is immaterial at θ = π)
        S = 0.5 * (R + np.eye(3))
        i = int(np.argmax(np.array([S[0, 0], S[1, 1], S[2, 2]])))
        axis = S[:, i] / np.sqrt(max(S[i, i], 1e-300))
        return th * axis / np.linalg.norm(axis)
    return (th / (2.0 * np.sin(th))) * v


@njit(cache=True)
def so3_left_jacobian(phi: Array) -> Array:
    """J_l(φ) (3, 3): Exp(φ + δ) ≈ Exp(J_l δ)·Exp(φ); also the V of the SE(3) exponential."""
    _, b, c, _, _ = so3_coeffs(float(phi @ phi))
    K = hat(phi)
    return np.eye(3) + b * K + c * (K @ K)


@njit(cache=True)
def so3_right_jacobian(phi: Array) -> Array:
    """J_r(φ) = J_l(φ)ᵀ (3, 3): Exp(φ + δ) ≈ Exp(φ)·Exp(J_r δ)."""
    _, b, c, _, _ = so3_coeffs(float(phi @ phi))
    K = hat(phi)
    return np.eye(3) - b * K + c * (K @ K)


@njit(cache=True)
def left_jacobian_times_diff(phi: Array, w: Array) -> Array:
    """∂(J_l(φ) w)/∂φ (3, 3), for w held fixed (the SE(3) exponential's translation part)."""
    th2 = float(phi @ phi)
    _, b, c, db, dc = so3_coeffs(th2)
    pxw = np.cross(phi, w)
    ppw = phi * (phi @ w) - w * th2  # φ × (φ × w)
    D = np.outer(pxw, phi) * db - b * hat(w) + np.outer(ppw, phi) * dc
    D += c * ((phi @ w) * np.eye(3) + np.outer(phi, w) - 2.0 * np.outer(w, phi))
    return D


@njit(cache=True)
def state_difference(x: Array, y: Array) -> Array:
    """x ⊖ y (12,): the tangent δ at y with y ⊕ δ = x. x, y: (18,)."""
    d = np.empty(12)
    d[0:3] = x[0:3] - y[0:3]
    Rx = x[3:12].reshape(3, 3)
    Ry = y[3:12].reshape(3, 3)
    d[3:6] = so3_log(Ry.T @ Rx)
    d[6:12] = x[12:18] - y[12:18]
    return d


@njit(cache=True)
def state_retract(x: Array, dx: Array) -> Array:
    """x ⊕ δx (18,). x: (18,), δx: (12,)."""
    out = np.empty(18)
    out[0:3] = x[0:3] + dx[0:3]
    out[3:12] = (x[3:12].reshape(3, 3) @ so3_exp(dx[3:6].copy())).ravel()
    out[12:18] = x[12:18] + dx[6:12]
    return out


def pack_state(p: Array, R: Array, v: Array | None = None, w: Array | None = None) -> Array:
    """(p (3,), R (3, 3), v (3,), ω (3,)) -> x (18,)."""
    x = np.zeros(NX)
    x[0:3] = p
    x[3:12] = np.asarray(R, dtype=float).reshape(9)
    if v is not None:
        x[12:15] = v
    if w is not None:
        x[15:18] = w
    return x


def unpack_state(x: Array) -> tuple[Array, Array, Array, Array]:
    """x (18,) -> (p (3,), R (3, 3), v (3,), ω (3,)), copies."""
    x = np.asarray(x, dtype=float)
    return x[0:3].copy(), x[3:12].reshape(3, 3).copy(), x[12:15].copy(), x[15:18].copy()


def rotations(X: Array) -> Array:
    """R of every state, X (K, 18) -> (K, 3, 3) (a view)."""
    return X[:, 3:12].reshape(-1, 3, 3)


def tool_axes(X: Array) -> Array:
    """r = R e_x of every state, X (K, 18) -> (K, 3): row-major R puts column 0 at offsets 3, 6, 9."""
    return X[:, 3:12:3]
