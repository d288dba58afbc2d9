"""The tool's rigid-body model against closed forms and an independent SE(3) exponential."""

import numpy as np
import pytest
from scipy.linalg import expm

from planning.lie import hat, so3_exp
from sim import tool
from sim.tool import RobotConfig, RobotState


def test_step_pose_is_the_se3_exponential_of_the_new_twist() -> None:
    """Pose update = M · exp(ν⁺ dt) with the 4×4 twist matrix, computed by scipy's expm."""
    cfg = RobotConfig(dt=0.02)
    rng = np.random.default_rng(1)
    x = RobotState(rng.normal(size=3), so3_exp(rng.normal(size=3)), rng.normal(size=3), rng.normal(size=3))
    u = rng.normal(size=6) * 5
    y = tool.step(cfg, x, u)
    a_v, a_w = tool.body_acceleration(cfg, x.v, x.w, u)
    v, w = x.v + a_v * cfg.dt, x.w + a_w * cfg.dt
    assert np.allclose(y.v, v) and np.allclose(y.w, w)
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = x.R, x.p
    T = np.zeros((4, 4))
    T[:3, :3], T[:3, 3] = hat(w * cfg.dt), v * cfg.dt
    Y = X @ expm(T)
    assert np.allclose(y.R, Y[:3, :3], atol=1e-12)
    assert np.allclose(y.p, Y[:3, 3], atol=1e-12)


def test_constant_force_matches_the_semi_implicit_euler_closed_form() -> None:
    cfg = RobotConfig(mass=2.0, dt=0.01)
    x = RobotState(np.zeros(3), np.eye(3))
    f = np.array([1.0, -2.0, 0.5])
    n = 100
    for _ in range(n):
        x = tool.step(cfg, x, np.concatenate([f, np.zeros(3)]))
    a = f / cfg.mass
    assert np.allclose(x.v, a * n * cfg.dt)
    assert np.allclose(x.p, a * cfg.dt**2 * n * (n + 1) / 2)  # Σ k·a·dt²
    assert np.allclose(x.R, np.eye(3))


def test_free_spin_about_a_principal_axis_keeps_its_rate() -> None:
    cfg = RobotConfig()
    x = RobotState(np.zeros(3), np.eye(3), np.zeros(3), np.array([0.0, 0.0, 2.0]))
    for _ in range(50):
        x = tool.step(cfg, x, np.zeros(6))
    assert np.allclose(x.w, [0, 0, 2.0])
    assert np.allclose(x.R, so3_exp(np.array([0, 0, 2.0 * 50 * cfg.dt])), atol=1e-12)


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError):
        RobotConfig(mass=0.0)
    with pytest.raises(ValueError):
        RobotConfig(inertia=(1.0, -1.0, 1.0))
