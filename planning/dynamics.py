"""Discrete dynamics for DDP: the simulator's rigid-body tool, and a linear model for reference checks.

A dynamics object gives the solver (shapes with N nodes, state stored as nx, tangent ndx, control nu):
``step(x, u)``, ``rollout(x0, U, X_ref, K)`` (closed loop u_k = U_k + K_k (x_k ⊖ X_ref_k) when a reference
is given), ``linearize(X, U) -> A (N, ndx, ndx), B (N, ndx, nu)`` in the tangent, and ``difference``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numba import njit

from planning.lie import (
    NDX,
    NU,
    NX,
    Array,
    so3_coeffs,
    so3_log,
)


class Dynamics(Protocol):
    """What DDP needs from a model: sizes (stored state nx, tangent ndx, control nu), closed-loop rollouts,
    tangent linearization and the tangent difference x ⊖ y."""

    nx: int
    ndx: int
    nu: int

    def rollout(
        self, x0: Array, U: Array, X_ref: Array | None = None, K: Array | None = None
    ) -> tuple[Array, Array, bool]: ...

    def linearize(self, X: Array, U: Array) -> tuple[Array, Array]: ...

    def difference(self, X: Array, Y: Array) -> Array: ...


@njit(cache=True)
def _mm3(A: Array, B: Array, out: Array) -> None:
    """out = A @ B for 3×3 (loops: BLAS call overhead dwarfs 27 multiplies)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def _exp_jl_into(phi: Array, E: Array, Jl: Array) -> tuple[float, float, float, float, float, float]:
    """E = Exp(φ), J_l = J_l(φ) (3×3 each) into the given buffers; returns (θ², a, b, c, db, dc)."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    a, b, c, db, dc = so3_coeffs(th2)
    for i in range(3):
        for j in range(3):
            kk = phi[i] * phi[j] - (th2 if i == j else 0.0)  # (hat φ)² = φφᵀ − θ²I
            E[i, j] = (1.0 if i == j else 0.0) + b * kk
            Jl[i, j] = (1.0 if i == j else 0.0) + c * kk
    # + a·hat(φ) for Exp, + b·hat(φ) for J_l
    E[0, 1] -= a * phi[2]
    E[0, 2] += a * phi[1]
    E[1, 0] += a * phi[2]
    E[1, 2] -= a * phi[0]
    E[2, 0] -= a * phi[1]
    E[2, 1] += a * phi[0]
    Jl[0, 1] -= b * phi[2]
    Jl[0, 2] += b * phi[1]
    Jl[1, 0] += b * phi[2]
    Jl[1, 2] -= b * phi[0]
    Jl[2, 0] -= b * phi[1]
    Jl[2, 1] += b * phi[0]
    return th2, a, b, c, db, dc


@njit(cache=True)
def _accel(x: Array, u: Array, mass: float, inertia: Array, dt: float, vp: Array, wp: Array) -> None:
    """v⁺, ω⁺ (3,) of semi-implicit Euler on a_v = f/m − ω×v, a_ω = I⁻¹(τ − ω×Iω)."""
    v0, v1, v2 = x[12], x[13], x[14]
    w0, w1, w2 = x[15], x[16], x[17]
    i0, i1, i2 = inertia[0] * w0, inertia[1] * w1, inertia[2] * w2
    vp[0] = v0 + dt * (u[0] / mass - (w1 * v2 - w2 * v1))
    vp[1] = v1 + dt * (u[1] / mass - (w2 * v0 - w0 * v2))
    vp[2] = v2 + dt * (u[2] / mass - (w0 * v1 - w1 * v0))
    wp[0] = w0 + dt * (u[3] - (w1 * i2 - w2 * i1)) / inertia[0]
    wp[1] = w1 + dt * (u[4] - (w2 * i0 - w0 * i2)) / inertia[1]
    wp[2] = w2 + dt * (u[5] - (w0 * i1 - w1 * i0)) / inertia[2]


@njit(cache=True)
def _rb_step_buf(x: Array, u: Array, mass: float, inertia: Array, dt: float, out: Array, s: Array) -> None:
    """sim.tool.step on the flat state; s is a (5, 3, 3) scratch buffer."""
    vp = s[0, 0]
    wp = s[0, 1]
    phi = s[0, 2]
    _accel(x, u, mass, inertia, dt, vp, wp)
    for i in range(3):
        phi[i] = wp[i] * dt
    E = s[1]
    Jl = s[2]
    _exp_jl_into(phi, E, Jl)
    R = x[3:12].reshape(3, 3)
    for i in range(3):
        q = (Jl[i, 0] * vp[0] + Jl[i, 1] * vp[1] + Jl[i, 2] * vp[2]) * dt
        s[3, 0, i] = q
    for i in range(3):
        out[i] = x[i] + R[i, 0] * s[3, 0, 0] + R[i, 1] * s[3, 0, 1] + R[i, 2] * s[3, 0, 2]
        for j in range(3):
            out[3 + 3 * i + j] = R[i, 0] * E[0, j] + R[i, 1] * E[1, j] + R[i, 2] * E[2, j]
        out[12 + i] = vp[i]
        out[15 + i] = wp[i]


@njit(cache=True)
def _rb_step(x: Array, u: Array, mass: float, inertia: Array, dt: float, out: Array) -> None:
    _rb_step_buf(x, u, mass, inertia, dt, out, np.empty((5, 3, 3)))


@njit(cache=True)
def _difference_into(x: Array, y: Array, out: Array, M: Array) -> None:
    """out (12,) = x ⊖ y; M a 3×3 scratch buffer for R_yᵀR_x."""
    for i in range(3):
        out[i] = x[i] - y[i]
        out[6 + i] = x[12 + i] - y[12 + i]
        out[9 + i] = x[15 + i] - y[15 + i]
        for j in range(3):
            M[i, j] = y[3 + i] * x[3 + j] + y[6 + i] * x[6 + j] + y[9 + i] * x[9 + j]
    out[3:6] = so3_log(M)


@njit(cache=True)
def _rb_rollout(
    x0: Array,
    U: Array,
    Xref: Array,
    K: Array,
    closed: bool,
    mass: float,
    inertia: Array,
    dt: float,
    X: Array,
    Uout: Array,
) -> bool:
    """X (N+1, 18), Uout (N, 6) filled in place; False as soon as a state is not finite."""
    X[0] = x0
    s = np.empty((5, 3, 3))
    dx = np.empty(12)
    for k in range(U.shape[0]):
        if closed:
            _difference_into(X[k], Xref[k], dx, s[4])
            for i in range(6):
                acc = U[k, i]
                for j in range(12):
                    acc += K[k, i, j] * dx[j]
                Uout[k, i] = acc
        else:
            Uout[k] = U[k]
        _rb_step_buf(X[k], Uout[k], mass, inertia, dt, X[k + 1], s)
        for i in range(18):
            if not np.isfinite(X[k + 1, i]):
                return False
    return True


@njit(cache=True)
def _rb_linearize(X: Array, U: Array, mass: float, inertia: Array, dt: float, A: Array, B: Array) -> None:
    """A (N, 12, 12) = ∂x⁺/∂x, B (N, 12, 6) = ∂x⁺/∂u in the tangent (δp world, δθ right).

    Derivation (see RigidBodyDynamics for the map): δθ⁺ = Exp(φ)ᵀδθ + J_r(φ)dt δω⁺ and
    δp⁺ = δp − R hat(J_l v⁺dt) δθ + R J_l dt δv⁺ + R D dt δω⁺ with D = ∂(J_l(φ) v⁺dt)/∂φ."""
    s = np.empty((12, 3, 3))
    vp, wp, phi = s[0, 0], s[0, 1], s[0, 2]
    E, Jl, D, RJl, RD, dvv, dvw, dww, T1, T2 = s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10]
    y = s[11, 0]
    q = s[11, 1]
    inv_i = 1.0 / inertia
    for k in range(U.shape[0]):
        x = X[k]
        R = x[3:12].reshape(3, 3)
        v = x[12:15]
        w = x[15:18]
        _accel(x, U[k], mass, inertia, dt, vp, wp)
        for i in range(3):
            phi[i] = wp[i] * dt
            y[i] = vp[i] * dt
        th2, a, b, c, db, dc = _exp_jl_into(phi, E, Jl)
        # D = ∂(J_l(φ) y)/∂φ: J_l y = y + b φ×y + c φ×(φ×y)
        pxy0 = phi[1] * y[2] - phi[2] * y[1]
        pxy1 = phi[2] * y[0] - phi[0] * y[2]
        pxy2 = phi[0] * y[1] - phi[1] * y[0]
        py = phi[0] * y[0] + phi[1] * y[1] + phi[2] * y[2]
        pxy = (pxy0, pxy1, pxy2)
        for i in range(3):
            ppy = phi[i] * py - y[i] * th2
            for j in range(3):
                D[i, j] = pxy[i] * phi[j] * db + ppy * phi[j] * dc
                D[i, j] += c * ((py if i == j else 0.0) + phi[i] * y[j] - 2.0 * y[i] * phi[j])
        # − b·hat(y)
        D[0, 1] += b * y[2]
        D[0, 2] -= b * y[1]
        D[1, 0] -= b * y[2]
        D[1, 2] += b * y[0]
        D[2, 0] += b * y[1]
        D[2, 1] -= b * y[0]
        _mm3(R, Jl, RJl)
        _mm3(R, D, RD)
        iw = (inertia[0] * w[0], inertia[1] * w[1], inertia[2] * w[2])
        for i in range(3):
            for j in range(3):
                dvv[i, j] = 1.0 if i == j else 0.0
                dvw[i, j] = 0.0
                dww[i, j] = 1.0 if i == j else 0.0
        # dvv = I − dt hat(ω), dvw = dt hat(v)
        dvv[0, 1] += dt * w[2]
        dvv[0, 2] -= dt * w[1]
        dvv[1, 0] -= dt * w[2]
        dvv[1, 2] += dt * w[0]
        dvv[2, 0] += dt * w[1]
        dvv[2, 1] -= dt * w[0]
        dvw[0, 1] = -dt * v[2]
        dvw[0, 2] = dt * v[1]
        dvw[1, 0] = dt * v[2]
        dvw[1, 2] = -dt * v[0]
        dvw[2, 0] = -dt * v[1]
        dvw[2, 1] = dt * v[0]
        # ∂(ω×Iω)/∂ω = G = hat(ω)·diag(I) − hat(Iω) (zero diagonal); dww = I − dt·diag(1/I)·G
        G01 = -w[2] * inertia[1] + iw[2]
        G02 = w[1] * inertia[2] - iw[1]
        G10 = w[2] * inertia[0] - iw[2]
        G12 = -w[0] * inertia[2] + iw[0]
        G20 = -w[1] * inertia[0] + iw[1]
        G21 = w[0] * inertia[1] - iw[0]
        dww[0, 1] = -dt * inv_i[0] * G01
        dww[0, 2] = -dt * inv_i[0] * G02
        dww[1, 0] = -dt * inv_i[1] * G10
        dww[1, 2] = -dt * inv_i[1] * G12
        dww[2, 0] = -dt * inv_i[2] * G20
        dww[2, 1] = -dt * inv_i[2] * G21
        Ak = A[k]
        Bk = B[k]
        Ak[:] = 0.0
        Bk[:] = 0.0
        for i in range(3):
            q[i] = Jl[i, 0] * y[0] + Jl[i, 1] * y[1] + Jl[i, 2] * y[2]
        _mm3(RJl, dvv, T1)
        for i in range(3):
            Ak[i, i] = 1.0
            # −R hat(q)
            Ak[i, 3] = -(R[i, 1] * q[2] - R[i, 2] * q[1])
            Ak[i, 4] = -(R[i, 2] * q[0] - R[i, 0] * q[2])
            Ak[i, 5] = -(R[i, 0] * q[1] - R[i, 1] * q[0])
            for j in range(3):
                Ak[i, 6 + j] = dt * T1[i, j]
        _mm3(RJl, dvw, T1)
        _mm3(RD, dww, T2)
        for i in range(3):
            for j in range(3):
                Ak[i, 9 + j] = dt * (T1[i, j] + T2[i, j])
                Ak[3 + i, 3 + j] = E[j, i]
        # J_r = J_lᵀ; θ row: dt·J_r·dww
        for i in range(3):
            for j in range(3):
                Ak[3 + i, 9 + j] = dt * (Jl[0, i] * dww[0, j] + Jl[1, i] * dww[1, j] + Jl[2, i] * dww[2, j])
                Ak[6 + i, 6 + j] = dvv[i, j]
                Ak[6 + i, 9 + j] = dvw[i, j]
                Ak[9 + i, 9 + j] = dww[i, j]
                Bk[i, j] = (dt * dt / mass) * RJl[i, j]
                Bk[i, 3 + j] = (dt * dt * inv_i[j]) * RD[i, j]
                Bk[3 + i, 3 + j] = (dt * dt * inv_i[j]) * Jl[j, i]
            Bk[6 + i, i] = dt / mass
            Bk[9 + i, 3 + i] = dt * inv_i[i]


@njit(cache=True)
def _rb_difference(X: Array, Y: Array, out: Array) -> None:
    M = np.empty((3, 3))
    for k in range(X.shape[0]):
        _difference_into(X[k], Y[k], out[k], M)


@dataclass(frozen=True)
class RigidBodyDynamics:
    """The simulator's tool model (sim/tool.py), the map x⁺ = f(x, u) the planner optimizes through.

    a_v = f/m − ω×v, a_ω = I⁻¹(τ − ω×Iω); v⁺ = v + a_v dt, ω⁺ = ω + a_ω dt; φ = ω⁺dt;
    R⁺ = R Exp(φ), p⁺ = p + R J_l(φ) v⁺dt (pinocchio's ``integrate`` on a free flyer).
    Jacobians are in the tangent of ``planning.lie`` (p⁺ = p + δp, R⁺ = R·Exp(δθ)).
    """

    mass: float = 1.0
    inertia: tuple[float, float, float] = (0.2, 1.0, 1.0)  # principal, about the tip, tool axes
    dt: float = 0.01
    _inertia: Array = field(init=False, repr=False, compare=False)

    nx = NX
    ndx = NDX
    nu = NU

    def __post_init__(self) -> None:
        if not (
            self.mass > 0 and len(self.inertia) == 3 and all(i > 0 for i in self.inertia) and self.dt > 0
        ):
            raise ValueError(f"mass, inertia and dt must be positive: {self}")
        object.__setattr__(self, "_inertia", np.asarray(self.inertia, dtype=float))

    def step(self, x: Array, u: Array) -> Array:
        """x (18,), u (6,) -> x⁺ (18,)."""
        out = np.empty(NX)
        _rb_step(
            np.ascontiguousarray(x, dtype=float),
            np.ascontiguousarray(u, dtype=float),
            self.mass,
            self._inertia,
            self.dt,
            out,
        )
        return out

    def rollout(
        self, x0: Array, U: Array, X_ref: Array | None = None, K: Array | None = None
    ) -> tuple[Array, Array, bool]:
        """Roll U (N, 6) out from x0 (18,); with X_ref (N+1, 18) and K (N, 6, 12) apply the feedback
        u_k = U_k + K_k (x_k ⊖ X_ref_k). Returns X (N+1, 18), the applied U (N, 6), and whether all
        of it is finite."""
        N = U.shape[0]
        X = np.empty((N + 1, NX))
        Uo = np.empty((N, NU))
        closed = X_ref is not None and K is not None
        Xr = np.ascontiguousarray(X_ref) if X_ref is not None and K is not None else X
        Kr = np.ascontiguousarray(K) if X_ref is not None and K is not None else np.zeros((N, NU, NDX))
        ok = _rb_rollout(
            np.ascontiguousarray(x0, dtype=float), U, Xr, Kr, closed, self.mass, self._inertia, self.dt, X, Uo
        )
        return X, Uo, bool(ok)

    def linearize(self, X: Array, U: Array) -> tuple[Array, Array]:
        """X (N+1, 18), U (N, 6) -> A (N, 12, 12), B (N, 12, 6)."""
        N = U.shape[0]
        A = np.empty((N, NDX, NDX))
        B = np.empty((N, NDX, NU))
        _rb_linearize(X, U, self.mass, self._inertia, self.dt, A, B)
        return A, B

    def difference(self, X: Array, Y: Array) -> Array:
        """X ⊖ Y for stacked states (K, 18) -> (K, 12)."""
        X2 = np.ascontiguousarray(np.atleast_2d(X), dtype=float)
        Y2 = np.ascontiguousarray(np.atleast_2d(Y), dtype=float)
        out = np.empty((X2.shape[0], NDX))
        _rb_difference(X2, Y2, out)
        return out


@dataclass(frozen=True)
class LinearDynamics:
    """x⁺ = A x + B u on a Euclidean state (tangent = state), for checking the solver against LQR."""

    A: Array
    B: Array

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=float)
        B = np.asarray(self.B, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or B.ndim != 2 or B.shape[0] != A.shape[0]:
            raise ValueError(f"need A (n, n) and B (n, m), got {A.shape} and {B.shape}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)

    @property
    def nx(self) -> int:
        return int(self.A.shape[0])

    @property
    def ndx(self) -> int:
        return int(self.A.shape[0])

    @property
    def nu(self) -> int:
        return int(self.B.shape[1])

    def step(self, x: Array, u: Array) -> Array:
        return np.asarray(self.A @ x + self.B @ u)

    def rollout(
        self, x0: Array, U: Array, X_ref: Array | None = None, K: Array | None = None
    ) -> tuple[Array, Array, bool]:
        N = U.shape[0]
        X = np.empty((N + 1, self.nx))
        Uo = np.empty_like(U, dtype=float)
        X[0] = x0
        for k in range(N):
            Uo[k] = U[k] if X_ref is None or K is None else U[k] + K[k] @ (X[k] - X_ref[k])
            X[k + 1] = self.step(X[k], Uo[k])
        return X, Uo, bool(np.all(np.isfinite(X)))

    def linearize(self, X: Array, U: Array) -> tuple[Array, Array]:
        N = U.shape[0]
        A = np.broadcast_to(self.A, (N, *self.A.shape)).copy()
        return A, np.broadcast_to(self.B, (N, *self.B.shape)).copy()

    def difference(self, X: Array, Y: Array) -> Array:
        return np.atleast_2d(np.asarray(X, dtype=float) - np.asarray(Y, dtype=float))
