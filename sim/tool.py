"""The tool as the paper's fully actuated rigid body, integrated at a fixed step.

Conventions (shared with ``planning/`` and the crocoddyl reference problem):
state x = (p, R, v, ω) with p the tip in world [mm], R the tool orientation (columns = tool axes in
world, +x along the shaft in the direction of insertion), v and ω the body-frame linear and angular
velocity [mm/s, rad/s]; control u = (f, τ), the body-frame wrench. Newton–Euler in the body frame,
    a_v = f/m − ω × v,    a_ω = I⁻¹(τ − ω × Iω),
then semi-implicit Euler: ν⁺ = ν + a·dt and the pose moves by the SE(3) exponential of ν⁺·dt
(pinocchio's ``integrate`` on a free flyer). The planner's dynamics must be this same map; both take
Exp and J_l from ``planning.lie``, the one SO(3) implementation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from planning.lie import so3_exp, so3_left_jacobian

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RobotConfig:
    """Rigid-body parameters of the tool; the planner is handed exactly these."""

    mass: float = 1.0
    inertia: tuple[float, float, float] = (0.2, 1.0, 1.0)  # principal, about the tip, tool axes
    dt: float = 0.01  # [s] control and integration step

    def __post_init__(self) -> None:
        if not (self.mass > 0 and all(i > 0 for i in self.inertia) and self.dt > 0):
            raise ValueError(f"robot parameters must be positive: {self}")


@dataclass
class RobotState:
    """x = (p, R, v, ω); v, ω in the body frame. Shapes: p (3,), R (3, 3), v (3,), w (3,)."""

    p: Array
    R: Array
    v: Array = field(default_factory=lambda: np.zeros(3))
    w: Array = field(default_factory=lambda: np.zeros(3))

    def copy(self) -> RobotState:
        return RobotState(self.p.copy(), self.R.copy(), self.v.copy(), self.w.copy())

    @property
    def axis(self) -> Array:
        """Tool axis r = R e_x, pointing from the sclera port toward the tip."""
        return self.R[:, 0].copy()

    def is_finite(self) -> bool:
        return bool(
            np.all(np.isfinite(self.p))
            and np.all(np.isfinite(self.R))
            and np.all(np.isfinite(self.v))
            and np.all(np.isfinite(self.w))
        )


def body_acceleration(cfg: RobotConfig, v: Array, w: Array, u: Array) -> tuple[Array, Array]:
    """Newton–Euler in the body frame; u = (f, τ) (6,)."""
    inertia = np.asarray(cfg.inertia)
    a_v = u[:3] / cfg.mass - np.cross(w, v)
    a_w = (u[3:] - np.cross(w, inertia * w)) / inertia
    return a_v, a_w


def step(cfg: RobotConfig, x: RobotState, u: Array) -> RobotState:
    """One step of the tool dynamics (semi-implicit Euler, SE(3) exponential)."""
    a_v, a_w = body_acceleration(cfg, x.v, x.w, u)
    v = x.v + a_v * cfg.dt
    w = x.w + a_w * cfg.dt
    phi = w * cfg.dt
    R = x.R @ so3_exp(phi)
    p = x.p + x.R @ (so3_left_jacobian(phi) @ (v * cfg.dt))
    return RobotState(p, R, v, w)


def world_wrench_to_body(x: RobotState, force_world: Array, torque_world: Array | None = None) -> Array:
    """An external wrench given in world axes, expressed as the body-frame u it adds (6,)."""
    tw = np.zeros(3) if torque_world is None else torque_world
    return np.concatenate([x.R.T @ force_world, x.R.T @ tw])
