"""Execute a DDP plan on a plant (the simulator, or later a robot) with the plan's feedback gains.

u_k = Ū_k + K_k (x_k ⊖ X̄_k): the time-varying LQR law around the plan that DDP's last backward pass
produced, so small disturbances and model error are corrected instead of accumulating open loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planning.ddp import DDPResult
from planning.dynamics import Dynamics
from planning.lie import Array, so3_log, unpack_state

Plant = Callable[[Array, Array], Array]  # (x (nx,), u (nu,)) -> x⁺ (nx,)


@dataclass(frozen=True)
class TrackingController:
    """The plan's feedback law; ``u_max`` (optional) clips each control component to ±u_max."""

    plan: DDPResult
    dynamics: Dynamics
    u_max: float | None = None

    def __post_init__(self) -> None:
        if self.u_max is not None and not self.u_max > 0:
            raise ValueError("u_max must be positive")

    def control(self, k: int, x: Array) -> Array:
        """u (nu,) at node k (0 ≤ k < N) for the measured state x (nx,)."""
        dx = self.dynamics.difference(np.asarray(x, dtype=float)[None], self.plan.X[k][None])[0]
        u = self.plan.U[k] + self.plan.K[k] @ dx
        return u if self.u_max is None else np.clip(u, -self.u_max, self.u_max)


@dataclass(frozen=True)
class PoseHold:
    """Hold the tool at a reference pose that moves at a known velocity: a PD law, critically damped at
    ``omega_n`` [rad/s] in translation and rotation, with the reference's velocity fed forward. It keeps
    the tool at rest in a frame that translates (a moving eye's) between plans; on a reference at rest
    and a tool resting on it, the wrench is exactly zero."""

    mass: float
    inertia: tuple[float, float, float]
    # dt ωn = 0.3; a step in the reference's velocity of 0.38 mm/s (a moving eye under a braked tool) lags
    # 0.007 mm at most
    omega_n: float = 30.0

    def control(self, x: Array, p_ref: Array, v_ref: Array, R_ref: Array) -> Array:
        """u (6,) = body-frame (f, τ) at state x (18,) toward world position p_ref (3,), world velocity
        v_ref (3,) and rotation R_ref (3, 3)."""
        p, R, v, w = unpack_state(np.asarray(x, float))
        kp, kd = self.omega_n**2, 2.0 * self.omega_n
        # world acceleration is R f / m exactly (the body frame's ω × v cancels in d(Rv)/dt)
        accel = kp * (np.asarray(p_ref) - p) + kd * (np.asarray(v_ref) - R @ v)
        inertia = np.asarray(self.inertia, float)
        alpha = kp * so3_log(R.T @ np.asarray(R_ref)) - kd * w
        return np.concatenate([self.mass * (R.T @ accel), inertia * alpha + np.cross(w, inertia * w)])


@dataclass(frozen=True)
class TrackingReport:
    """X (N+1, nx) and U (N, nu) as executed; tip_error_mm (N+1,) = ‖p_k − p̄_k‖; state_error (N+1,) the
    tangent-norm ‖x_k ⊖ x̄_k‖ (mixed units, for diagnosis)."""

    X: Array
    U: Array
    tip_error_mm: Array
    state_error: Array
    finite: bool

    @property
    def max_tip_error_mm(self) -> float:
        return float(np.max(self.tip_error_mm))

    @property
    def final_tip_error_mm(self) -> float:
        return float(self.tip_error_mm[-1])


def track(
    controller: TrackingController, plant: Plant, x0: Array | None = None, feedback: bool = True
) -> TrackingReport:
    """Run the whole plan on ``plant`` from x0 (default: the plan's start). ``feedback=False`` replays Ū
    open loop (the baseline the gains are measured against). Stops early, with finite=False, on a
    non-finite state."""
    plan = controller.plan
    N = plan.U.shape[0]
    X = np.empty_like(plan.X)
    U = np.empty_like(plan.U)
    X[0] = plan.X[0] if x0 is None else np.asarray(x0, dtype=float)
    finite = True
    last = N
    for k in range(N):
        U[k] = controller.control(k, X[k]) if feedback else plan.U[k]
        X[k + 1] = plant(X[k], U[k])
        if not np.all(np.isfinite(X[k + 1])):
            finite, last = False, k + 1
            break
    if not finite:
        X[last + 1 :] = np.nan
        U[last:] = np.nan
    tip = np.linalg.norm(X[:, 0:3] - plan.X[:, 0:3], axis=1)
    ok = np.all(np.isfinite(X), axis=1)
    dev = np.full(N + 1, np.nan)
    dev[ok] = np.linalg.norm(controller.dynamics.difference(X[ok], plan.X[ok]), axis=1)
    return TrackingReport(X, U, tip, dev, finite)
