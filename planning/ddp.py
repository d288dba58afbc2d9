"""Differential dynamic programming (Gauss–Newton / iLQR) over a dynamics object and a cost ``Problem``.

Each iteration: quadratize the cost and linearize the dynamics along the current rollout (tangent space,
ndx = 12 for the rigid body), a backward Riccati pass with Levenberg–Marquardt regularization μ on Q_uu,
then a backtracking line search over closed-loop rollouts u = ū + α k + K (x ⊖ x̄) (Tassa, Erez & Todorov
2012). It stops when the predicted decrease of the full step falls below tol_abs + tol_rel·J.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numba import njit

from planning.costs import Problem
from planning.lie import Array


class DDPStatus(enum.Enum):
    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    DIVERGED = "diverged"  # no step decreased the cost even at the largest regularization
    NON_FINITE = "non_finite"  # the rollout, cost or derivatives produced NaN/inf


@dataclass(frozen=True)
class DDPConfig:
    max_iterations: int = 100
    tol_rel: float = 1e-6  # stop when the predicted decrease < tol_abs + tol_rel·J
    tol_abs: float = 1e-9
    reg_init: float = 1e-9
    reg_min: float = 1e-9
    reg_max: float = 1e9
    reg_factor: float = 4.0  # growth base of μ's multiplicative schedule
    armijo: float = 1e-4  # accept α when ΔJ ≥ armijo · predicted(α)
    line_search_steps: int = 12  # α = 1, ½, … , 2^-(steps-1)

    def __post_init__(self) -> None:
        if self.max_iterations < 1 or self.line_search_steps < 1:
            raise ValueError("max_iterations and line_search_steps must be ≥ 1")
        if not (
            self.tol_rel >= 0 and self.tol_abs > 0 and 0 <= self.reg_min <= self.reg_init <= self.reg_max
        ):
            raise ValueError(f"tolerances must be ≥ 0 (tol_abs > 0) and reg_min ≤ reg_init ≤ reg_max: {self}")
        if not (self.reg_factor > 1 and 0 < self.armijo < 1):
            raise ValueError("need reg_factor > 1 and 0 < armijo < 1")


@dataclass(frozen=True)
class WarmStart:
    """An initial guess: controls U (N, nu) with the trajectory X (N+1, nx) and gains K (N, nu, ndx) they came
    with. The first rollout applies u = U + K (x ⊖ X) from the new start, so a disturbed x0 is corrected by
    the previous solution's feedback instead of drifting open loop."""

    X: Array
    U: Array
    K: Array


@dataclass(frozen=True)
class DDPResult:
    """X (N+1, nx), U (N, nu), gains k (N, nu) and K (N, nu, ndx) of the last backward pass (u = U + K(x ⊖ X)
    tracks the plan), J the cost, ``iterations`` the backward passes taken, ``reg`` the final μ, and
    ``trace`` one (J, α taken or 0 if rejected, μ) per iteration, for diagnosis."""

    status: DDPStatus
    X: Array
    U: Array
    k: Array
    K: Array
    cost: float
    iterations: int
    expected_decrease: float
    reg: float
    trace: tuple[tuple[float, float, float], ...] = ()

    @property
    def converged(self) -> bool:
        return self.status is DDPStatus.CONVERGED


@njit(cache=True)
def _cholesky_solve(M: Array, b: Array, y: Array) -> bool:
    """Cholesky of M (m, m) and y = M⁻¹ b for b (m, c), row-wise so the inner loops run over contiguous rows.
    False when M is not positive definite (or not finite)."""
    m = M.shape[0]
    c = b.shape[1]
    L = np.empty((m, m))
    dinv = np.empty(m)
    for i in range(m):
        for j in range(i + 1):
            s = M[i, j]
            for q in range(j):
                s -= L[i, q] * L[j, q]
            if i == j:
                if not s > 0.0:  # also catches NaN
                    return False
                L[i, i] = np.sqrt(s)
                dinv[i] = 1.0 / L[i, i]
            else:
                L[i, j] = s * dinv[j]
    for i in range(m):
        for j in range(c):
            y[i, j] = b[i, j]
        for q in range(i):
            lq = L[i, q]
            for j in range(c):
                y[i, j] -= lq * y[q, j]
        for j in range(c):
            y[i, j] *= dinv[i]
    for i in range(m - 1, -1, -1):
        for q in range(i + 1, m):
            lq = L[q, i]
            for j in range(c):
                y[i, j] -= lq * y[q, j]
        for j in range(c):
            y[i, j] *= dinv[i]
    return True


@njit(cache=True)
def _backward(
    A: Array,
    B: Array,
    lx: Array,
    lu: Array,
    lxx: Array,
    luu: Array,
    lux: Array,
    mu: float,
    k: Array,
    K: Array,
) -> tuple[bool, float, float]:
    """Riccati recursion; fills k (N, m), K (N, m, n). Returns (Q_uu + μI positive definite at every node,
    Σ kᵀQ_u, ½ Σ kᵀQ_uu k) so that the predicted change of a step α is α·d1 + α²·d2.

    With (Q_uu + μI)k = −Q_u and (Q_uu + μI)K = −Q_ux, Tassa et al.'s value update (their eq. 11, exact for
    any μ) reduces to V_x = Q_x + Q_uxᵀk − μKᵀk and V_xx = Q_xx + Q_uxᵀK − μKᵀK, which is what runs here.
    12×12 products go to BLAS; matrix-vector products and the 6×6 solve are loops (BLAS call overhead
    dominated them)."""
    N, n, m = B.shape
    Vx = lx[N].copy()
    Vxx = lxx[N].copy()
    d1 = 0.0
    d2 = 0.0
    rhs = np.empty((m, n + 1))
    sol = np.empty((m, n + 1))
    Qx = np.empty(n)
    Qu = np.empty(m)
    for t in range(N - 1, -1, -1):
        At = A[t]
        Bt = B[t]
        VA = Vxx @ At
        VB = Vxx @ Bt
        Qxx = lxx[t] + At.T @ VA
        Quu = luu[t] + Bt.T @ VB
        Qux = lux[t] + Bt.T @ VA
        for j in range(n):
            Qx[j] = lx[t, j]
        for j in range(m):
            Qu[j] = lu[t, j]
        for i in range(n):
            vi = Vx[i]
            for j in range(n):
                Qx[j] += At[i, j] * vi
            for j in range(m):
                Qu[j] += Bt[i, j] * vi
        for i in range(m):
            Quu[i, i] += mu
            rhs[i, 0] = Qu[i]
            for j in range(n):
                rhs[i, j + 1] = Qux[i, j]
        if not _cholesky_solve(Quu, rhs, sol):
            return False, d1, d2
        for i in range(m):
            Quu[i, i] -= mu
        for i in range(m):
            k[t, i] = -sol[i, 0]
            for j in range(n):
                K[t, i, j] = -sol[i, j + 1]
        kt = k[t]
        Kt = K[t]
        for i in range(m):
            d1 += kt[i] * Qu[i]
            s = 0.0
            for j in range(m):
                s += Quu[i, j] * kt[j]
            d2 += 0.5 * kt[i] * s
        for j in range(n):
            Vx[j] = Qx[j]
        for i in range(n):
            for j in range(n):
                Vxx[i, j] = Qxx[i, j]
        for q in range(m):
            kq = kt[q]
            for i in range(n):
                Vx[i] += (Qux[q, i] - mu * Kt[q, i]) * kq
                c = Qux[q, i]
                e = mu * Kt[q, i]
                for j in range(n):
                    Vxx[i, j] += c * Kt[q, j] - e * Kt[q, j]
        for i in range(n):
            for j in range(i + 1, n):
                s = 0.5 * (Vxx[i, j] + Vxx[j, i])
                Vxx[i, j] = s
                Vxx[j, i] = s
    return True, d1, d2


def shift_warm_start(result: DDPResult, steps: int = 1, horizon: int | None = None) -> WarmStart:
    """The previous plan advanced by ``steps`` nodes, its tail held (last control and gain repeated, last
    state duplicated), for the next receding-horizon solve; ``horizon`` (default: the plan's) cuts or
    extends it to that many nodes."""
    N = result.U.shape[0]
    n = N if horizon is None else horizon
    if not 0 <= steps < N or n < 1:
        raise ValueError("steps must be between 0 and N − 1 and the horizon positive")
    pad = max(0, steps + n - N)

    def held(A: Array, m: int) -> Array:  # from node ``steps`` on, the last row repeated, m rows
        return np.concatenate([A[steps:], np.repeat(A[-1:], pad, axis=0)])[:m]

    return WarmStart(held(result.X, n + 1), held(result.U, n), held(result.K, n))


def _finite(*arrays: Array) -> bool:
    return all(bool(np.all(np.isfinite(a))) for a in arrays)


def solve(
    problem: Problem, x0: Array, init: Array | WarmStart | None = None, config: DDPConfig | None = None
) -> DDPResult:
    """Minimize ``problem`` from x0 (nx,). ``init``: controls U0 (N, nu) (open-loop first rollout), a
    ``WarmStart`` (closed-loop first rollout), or None for U0 = 0."""
    cfg = config or DDPConfig()
    dyn = problem.dynamics
    N, nu, ndx = problem.N, dyn.nu, dyn.ndx
    x0 = np.asarray(x0, dtype=float)
    if isinstance(init, WarmStart):
        if init.U.shape != (N, nu) or init.K.shape != (N, nu, ndx) or init.X.shape[0] != N + 1:
            raise ValueError("warm start does not match the problem's horizon and sizes")
        X, U, ok = dyn.rollout(
            x0, np.ascontiguousarray(init.U), np.ascontiguousarray(init.X), np.ascontiguousarray(init.K)
        )
    else:
        U0 = np.zeros((N, nu)) if init is None else np.array(init, dtype=float)
        if U0.shape != (N, nu):
            raise ValueError(f"U0 must be ({N}, {nu}), got {U0.shape}")
        X, U, ok = dyn.rollout(x0, U0)
    k = np.zeros((N, nu))
    K = np.zeros((N, nu, ndx))
    J = problem.cost(X, U) if ok else float("nan")
    trace: list[tuple[float, float, float]] = []

    def result(status: DDPStatus, it: int, dec: float, mu: float) -> DDPResult:
        return DDPResult(status, X, U, k, K, J, it, dec, mu, tuple(trace))

    if not (ok and np.isfinite(J)):
        return result(DDPStatus.NON_FINITE, 0, float("nan"), cfg.reg_init)

    mu, delta = cfg.reg_init, 1.0
    alphas = 0.5 ** np.arange(cfg.line_search_steps)
    dec = float("inf")
    for it in range(1, cfg.max_iterations + 1):
        _, lx, lu, lxx, luu, lux = problem.quadratize(X, U, ndx)
        A, B = dyn.linearize(X, U)
        if not _finite(lx, lu, lxx, luu, lux, A, B):
            return result(DDPStatus.NON_FINITE, it, dec, mu)
        while True:  # backward pass, raising μ until Q_uu + μI is positive definite
            kn = np.empty((N, nu))
            Kn = np.empty((N, nu, ndx))
            pd, d1, d2 = _backward(A, B, lx, lu, lxx, luu, lux, mu, kn, Kn)
            if pd:
                break
            delta = max(cfg.reg_factor, delta * cfg.reg_factor)
            mu = max(cfg.reg_min, mu * delta, 1e-12)
            if mu > cfg.reg_max:
                return result(DDPStatus.DIVERGED, it, dec, mu)
        k, K = kn, Kn
        dec = -(d1 + d2)  # predicted decrease of the full step
        done = dec < cfg.tol_abs + cfg.tol_rel * abs(J)
        accepted, taken = False, 0.0
        for a in alphas[:1] if done else alphas:
            Xt, Ut, okt = dyn.rollout(x0, np.ascontiguousarray(U + a * k), X, K)
            if not okt:
                continue
            Jt = problem.cost(Xt, Ut)
            pred = -(a * d1 + a * a * d2)
            if np.isfinite(Jt) and (J - Jt >= cfg.armijo * pred or (done and Jt <= J)):
                X, U, J, accepted, taken = Xt, Ut, Jt, True, float(a)
                break
        trace.append((J, taken, mu))
        if done:
            return result(DDPStatus.CONVERGED, it, dec, mu)
        if accepted:
            delta = min(1.0 / cfg.reg_factor, delta / cfg.reg_factor)
            mu = mu * delta if mu * delta > cfg.reg_min else cfg.reg_min
        else:
            delta = max(cfg.reg_factor, delta * cfg.reg_factor)
            mu = max(cfg.reg_min, mu * delta, 1e-12)
            if mu > cfg.reg_max:
                return result(DDPStatus.DIVERGED, it, dec, mu)
    return result(DDPStatus.MAX_ITERATIONS, cfg.max_iterations, dec, mu)
