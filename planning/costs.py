"""Residual costs for DDP and the optimal-control problem that sums them.

Every cost is ½·w_k‖r(x_k, u_k)‖² at the nodes it is attached to, with r a residual class that returns r and
its Jacobians in the tangent of ``planning.lie`` (δp world, δθ right); the solver uses the Gauss–Newton
Hessians JᵀJ. Residual methods work on stacked nodes: X (K, 18), U (K, 6) (zeros at the terminal node).
Running terms carry the weight·dt of a Riemann sum (crocoddyl's convention), terminal terms the bare weight.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numba import njit
from numpy.typing import NDArray

from planning.dynamics import Dynamics
from planning.lie import NDX, Array, tool_axes

_EYE3 = np.eye(3)


@njit(cache=True)
def _gn_add(nodes: NDArray[np.intp], w: Array, r: Array, J: Array, g: Array, H: Array) -> None:
    """g[n_k] += w_k J_kᵀ r_k and H[n_k] += w_k J_kᵀ J_k (Gauss–Newton), skipping J's zero entries: most
    residuals here touch 3 of the 12 tangent directions."""
    K, m, n = J.shape
    for k in range(K):
        nk = nodes[k]
        for q in range(m):
            wr = w[k] * r[k, q]
            for i in range(n):
                a = J[k, q, i]
                if a == 0.0:
                    continue
                g[nk, i] += a * wr
                wa = w[k] * a
                for j in range(n):
                    H[nk, i, j] += wa * J[k, q, j]


@njit(cache=True)
def _gn_cross(nodes: NDArray[np.intp], w: Array, Ju: Array, Jx: Array, Hux: Array) -> None:
    """Hux[n_k] += w_k J_u,kᵀ J_x,k."""
    K, m, nu = Ju.shape
    nx = Jx.shape[2]
    for k in range(K):
        nk = nodes[k]
        for q in range(m):
            for i in range(nu):
                a = w[k] * Ju[k, q, i]
                if a == 0.0:
                    continue
                for j in range(nx):
                    Hux[nk, i, j] += a * Jx[k, q, j]


class Residual(Protocol):
    """r(x, u) on stacked nodes. ``jacobians`` returns (r (K, m), J_x (K, m, ndx) | None,
    J_u (K, m, nu) | None); None means the residual does not depend on that argument."""

    @property
    def dim(self) -> int: ...

    def residual(self, X: Array, U: Array) -> Array: ...

    def jacobians(self, X: Array, U: Array) -> tuple[Array, Array | None, Array | None]: ...


@dataclass(frozen=True)
class ControlEffort:
    """r = u (6,): the paper's control-effort term."""

    nu: int = 6

    @property
    def dim(self) -> int:
        return self.nu

    def residual(self, X: Array, U: Array) -> Array:
        return U

    def jacobians(self, X: Array, U: Array) -> tuple[Array, Array | None, Array | None]:
        return U, None, np.broadcast_to(np.eye(self.nu), (U.shape[0], self.nu, self.nu))


@dataclass(frozen=True)
class GoalPosition:
    """r = p − g (3,): the terminal goal for the tip."""

    goal: Array
    dim: int = 3

    def residual(self, X: Array, U: Array) -> Array:
        return X[:, 0:3] - self.goal

    def jacobians(self, X: Array, U: Array) -> tuple[Array, Array | None, Array | None]:
        J = np.zeros((X.shape[0], 3, NDX))
        J[:, 0:3, 0:3] = _EYE3
        return self.residual(X, U), J, None


@dataclass(frozen=True)
class ZeroVelocity:
    """r = (v, ω) (6,): the paper's terminal set X_f, the tip at rest."""

    dim: int = 6

    def residual(self, X: Array, U: Array) -> Array:
        return X[:, 12:18]

    def jacobians(self, X: Array, U: Array) -> tuple[Array, Array | None, Array | None]:
        J = np.zeros((X.shape[0], 6, NDX))
        J[:, :, 6:12] = np.eye(6)
        return X[:, 12:18], J, None


@dataclass(frozen=True)
class RollRate:
    """r = ω_x (1,): the tool's spin about its own shaft (body x). The spin moves neither the tip nor the
    shaft's line, so only effort bounds it, and a slender tool (I_x ≪ I_y) spun is turned gyroscopically for
    less torque: long vessel flights spun it at up to ±2 rad/s. In a real port the spin twists the sclera."""

    dim: int = 1

    def residual(self, X: Array, U: Array) -> Array:
        return X[:, 15:16]

    def jacobians(self, X: Array, U: Array) -> tuple[Array, Array | None, Array | None]:
        J = np.zeros((X.shape[0], 1, NDX))
        J[:, 0, 9] = 1.0
        return X[:, 15:16], J, None


@dataclass(frozen=True)
class ScleraRCM:
    """r = (I − r rᵀ)(p_s − p) (3,), r = R e_x: the sclera point's lateral offset from the tool axis (the
    remote centre of motion). The paper prints I + r rᵀ, which is not a projection."""

    sclera_point: Array
    dim: int = 3

    def residual(self, X: Array, U: Array) -> Array:
        a = tool_axes(X)
        d = self.sclera_point - X[:, 0:3]
        return d - a * np.sum(a * d, axis=1, keepdims=True)

    def jacobians(self, X: Array, U: Array) -> tuple[Array, Array | None, Array | None]:
        a = tool_axes(X)
        d = self.sclera_point - X[:, 0:3]
        ad = np.einsum("ki,ki->k", a, d)[:, None]
        r = d - a * ad
        J = np.zeros((X.shape[0], 3, NDX))
        J[:, :, 0:3] = a[:, :, None] * a[:, None, :] - _EYE3  # −(I − a aᵀ)
        # ∂a/∂δθ = −R hat(e_x) = −[0, R e_z, −R e_y] and ∂r/∂a = −((aᵀd) I + a dᵀ), so column j of the
        # rotation block is M c_j with M = (aᵀd) I + a dᵀ, c = (0, R e_z, −R e_y): M c = (aᵀd) c + a (dᵀc)
        Rz = X[:, 5:12:3]  # third column of row-major R
        Ry = X[:, 4:12:3]
        J[:, :, 4] = ad * Rz + a * np.einsum("ki,ki->k", d, Rz)[:, None]
        J[:, :, 5] = -(ad * Ry + a * np.einsum("ki,ki->k", d, Ry)[:, None])
        return r, J, None


def smooth_gate(s: Array) -> tuple[Array, Array]:
    """C¹ smoothstep on [0, 1] and its derivative: 0 below 0, 3s²−2s³ between, 1 above."""
    t = np.clip(s, 0.0, 1.0)
    inside = (s > 0.0) & (s < 1.0)
    return t * t * (3.0 - 2.0 * t), np.where(inside, 6.0 * t * (1.0 - t), 0.0)


@dataclass(frozen=True)
class RetinaHover:
    """The paper's retina term: keep the tip on the sphere of radius ρ − h once it comes within ε of it.

    With d = p − c and e = ‖d‖ − (ρ − h), ‖d − (ρ − h) d/‖d‖‖ = |e|, so the residual is the scalar
    ψ(e) = e·s(e), with s a C¹ gate that is 0 for e ≤ −ε, rises smoothly until e = −ε/2 and is 1 above: the
    paper's indicator (on when ‖d‖ > ρ − h − ε) without the jump of ½wε² that would break Newton steps. The
    tip lives inside the retina (‖d‖ < ρ), so the term pulls it back to hover height and never lets the
    cost see the centre, where d/‖d‖ is undefined (ε < ρ − h is enforced).
    """

    centre: Array
    radius: float
    hover: float = 0.2
    band: float = 1.0
    dim: int = 1

    def __post_init__(self) -> None:
        if not (
            self.radius > 0 and 0 <= self.hover < self.radius and 0 < self.band < self.radius - self.hover
        ):
            raise ValueError(f"need 0 ≤ hover < radius and 0 < band < radius − hover: {self}")

    def _parts(self, X: Array) -> tuple[Array, Array, Array, Array]:
        d = X[:, 0:3] - self.centre
        n = np.linalg.norm(d, axis=1)
        e = n - (self.radius - self.hover)
        s, ds = smooth_gate((e + self.band) / (0.5 * self.band))
        return d, n, e, np.stack([s, ds / (0.5 * self.band)])

    def residual(self, X: Array, U: Array) -> Array:
        _, _, e, g = self._parts(X)
        return (e * g[0])[:, None]

    def jacobians(self, X: Array, U: Array) -> tuple[Array, Array | None, Array | None]:
        d, n, e, g = self._parts(X)
        dpsi = g[0] + e * g[1]
        J = np.zeros((X.shape[0], 1, NDX))
        J[:, 0, 0:3] = (dpsi / np.maximum(n, 1e-12))[:, None] * d
        return (e * g[0])[:, None], J, None


@dataclass(frozen=True)
class Waypoints:
    """r_i = p − w_i (3,) at its node: the time-indexed waypoints of vessel following. Rows of X follow the
    order of the term's nodes, so ``targets`` (K, 3) lines up with them."""

    targets: Array
    dim: int = 3

    def residual(self, X: Array, U: Array) -> Array:
        return X[:, 0:3] - self.targets

    def jacobians(self, X: Array, U: Array) -> tuple[Array, Array | None, Array | None]:
        J = np.zeros((X.shape[0], 3, NDX))
        J[:, 0:3, 0:3] = _EYE3
        return self.residual(X, U), J, None


@dataclass(frozen=True)
class LinearResidual:
    """r = C_x x + C_u u − c on a Euclidean state (for linear reference problems)."""

    Cx: Array
    Cu: Array
    c: Array

    @property
    def dim(self) -> int:
        return int(self.Cx.shape[0])

    def residual(self, X: Array, U: Array) -> Array:
        return np.asarray(X @ self.Cx.T + U @ self.Cu.T - self.c)

    def jacobians(self, X: Array, U: Array) -> tuple[Array, Array | None, Array | None]:
        K = X.shape[0]
        return (
            self.residual(X, U),
            np.broadcast_to(self.Cx, (K, *self.Cx.shape)),
            np.broadcast_to(self.Cu, (K, *self.Cu.shape)),
        )


@dataclass(frozen=True)
class CostTerm:
    """A residual attached to nodes (K,) with per-node weights (K,); node N is the terminal state."""

    residual: Residual
    nodes: NDArray[np.intp]
    weights: Array
    name: str = ""

    def __post_init__(self) -> None:
        nodes = np.asarray(self.nodes, dtype=np.intp).reshape(-1)
        w = np.broadcast_to(np.asarray(self.weights, dtype=float), nodes.shape).copy()
        if len(np.unique(nodes)) != len(nodes) or np.any(w < 0) or not np.all(np.isfinite(w)):
            raise ValueError(f"cost term {self.name!r}: nodes must be distinct and weights finite and ≥ 0")
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "weights", w)


def running(residual: Residual, weight: float, N: int, dt: float, name: str = "") -> CostTerm:
    """w·dt·½‖r(x_k, u_k)‖² for k = 0..N−1."""
    return CostTerm(residual, np.arange(N), np.full(N, weight * dt), name)


def terminal(residual: Residual, weight: float, N: int, name: str = "") -> CostTerm:
    """w·½‖r(x_N)‖²."""
    return CostTerm(residual, np.array([N], dtype=np.intp), np.array([weight], dtype=float), name)


def at_nodes(
    residual: Residual, nodes: Sequence[int] | NDArray[np.integer], weight: float, name: str = ""
) -> CostTerm:
    """w·½‖r(x_k)‖² at the given nodes (waypoints)."""
    nd = np.asarray(nodes, dtype=np.intp).reshape(-1)
    return CostTerm(residual, nd, np.full(nd.shape, weight, dtype=float), name)


@dataclass(frozen=True)
class Problem:
    """min_U Σ_terms Σ_k ½ w_k ‖r(x_k, u_k)‖² subject to x_{k+1} = f(x_k, u_k), k = 0..N−1."""

    dynamics: Dynamics
    N: int
    terms: tuple[CostTerm, ...]
    _sel: tuple[slice | NDArray[np.intp], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.N < 1:
            raise ValueError("horizon N must be ≥ 1")
        object.__setattr__(self, "terms", tuple(self.terms))
        sel: list[slice | NDArray[np.intp]] = []
        for t in self.terms:
            if t.nodes.min() < 0 or t.nodes.max() > self.N:
                raise ValueError(f"cost term {t.name!r} has nodes outside 0..{self.N}")
            contiguous = np.all(np.diff(t.nodes) == 1)
            sel.append(slice(int(t.nodes[0]), int(t.nodes[-1]) + 1) if contiguous else t.nodes)
        object.__setattr__(self, "_sel", tuple(sel))

    def _u_ext(self, U: Array) -> Array:
        return np.vstack([U, np.zeros((1, U.shape[1]))])  # (N+1, nu): no control at the terminal node

    def cost(self, X: Array, U: Array) -> float:
        """J for X (N+1, nx), U (N, nu)."""
        Ue = self._u_ext(U)
        J = 0.0
        for t, s in zip(self.terms, self._sel, strict=True):
            r = t.residual.residual(X[s], Ue[s])
            J += 0.5 * float(t.weights @ np.einsum("ki,ki->k", r, r))
        return J

    def term_costs(self, X: Array, U: Array) -> dict[str, float]:
        """Each named term's share of J (for reports)."""
        Ue = self._u_ext(U)
        out: dict[str, float] = {}
        for i, (t, s) in enumerate(zip(self.terms, self._sel, strict=True)):
            r = t.residual.residual(X[s], Ue[s])
            out[t.name or f"term{i}"] = 0.5 * float(t.weights @ np.einsum("ki,ki->k", r, r))
        return out

    def quadratize(self, X: Array, U: Array, ndx: int) -> tuple[float, Array, Array, Array, Array, Array]:
        """Gauss–Newton expansion: J, l_x (N+1, ndx), l_u (N+1, nu), l_xx (N+1, ndx, ndx), l_uu (N+1, nu, nu),
        l_ux (N+1, nu, ndx); row N of the control parts is unused."""
        N, nu = self.N, U.shape[1]
        Ue = self._u_ext(U)
        lx = np.zeros((N + 1, ndx))
        lu = np.zeros((N + 1, nu))
        lxx = np.zeros((N + 1, ndx, ndx))
        luu = np.zeros((N + 1, nu, nu))
        lux = np.zeros((N + 1, nu, ndx))
        J = 0.0
        for t, s in zip(self.terms, self._sel, strict=True):
            r, Jx, Ju = t.residual.jacobians(X[s], Ue[s])
            w = t.weights
            wr = w[:, None] * r
            J += 0.5 * float(np.sum(wr * r))
            if isinstance(t.residual, ControlEffort):  # J_u = I: skip the dense products
                lu[s] += wr
                luu[s] += w[:, None, None] * np.eye(nu)
                continue
            if Jx is not None:
                _gn_add(t.nodes, w, r, Jx, lx, lxx)
            if Ju is not None:
                _gn_add(t.nodes, w, r, Ju, lu, luu)
                if Jx is not None:
                    _gn_cross(t.nodes, w, Ju, Jx, lux)
        return J, lx, lu, lxx, luu, lux
