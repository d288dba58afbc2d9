"""The planner's SE(3) rigid body: Lie helpers, Jacobians against finite differences, and agreement with the
simulator's step (sim/tool.py), which is the map the planner must optimize through."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from planning.dynamics import LinearDynamics, RigidBodyDynamics
from planning.lie import (
    hat,
    left_jacobian_times_diff,
    pack_state,
    so3_exp,
    so3_left_jacobian,
    so3_log,
    state_difference,
    state_retract,
)
from sim.tool import RobotConfig, RobotState
from sim.tool import step as sim_step


def _fd_state(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Central differences of f: state (18,) -> state, in the tangent at x and at f(x)."""
    f0 = f(x)
    cols = []
    for i in range(12):
        e = np.zeros(12)
        e[i] = h
        cols.append(
            (state_difference(f(state_retract(x, e)), f0) - state_difference(f(state_retract(x, -e)), f0))
            / (2 * h)
        )
    return np.column_stack(cols)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def _random_state(rng: np.random.Generator, w_scale: float = 2.0) -> np.ndarray:
    return pack_state(
        rng.normal(size=3) * 5,
        so3_exp(rng.normal(size=3)),
        rng.normal(size=3) * 3,
        rng.normal(size=3) * w_scale,
    )


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 0.05, 0.3, 2.0, np.pi - 1e-3, np.pi - 1e-8])
def test_so3_exp_log_round_trip(angle: float) -> None:
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    R = so3_exp(angle * axis)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.allclose(so3_exp(so3_log(R)), R, atol=1e-12)
    if angle < np.pi - 1e-3:
        assert np.allclose(so3_log(R), angle * axis, atol=1e-12)


def test_so3_exp_is_the_matrix_exponential_and_log_inverts_it() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        phi = rng.normal(size=3)
        phi *= rng.uniform(1e-8, 3.0) / np.linalg.norm(phi)  # the log inverts the exp below π
        R = so3_exp(phi)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        assert np.allclose(so3_log(R), phi, atol=1e-9)
        assert np.allclose(R, expm(hat(phi)), atol=1e-12)


@pytest.mark.parametrize("scale", [1e-4, 0.05, 0.09, 0.11, 1.5])  # both sides of the series switch at 0.1
def test_left_jacobian_derivative_matches_finite_differences(scale: float) -> None:
    rng = np.random.default_rng(3)
    phi = rng.normal(size=3)
    phi *= scale / np.linalg.norm(phi)
    w = rng.normal(size=3)
    h = 1e-6 * max(scale, 1e-2)
    num = np.column_stack(
        [
            (so3_left_jacobian(phi + h * e) @ w - so3_left_jacobian(phi - h * e) @ w) / (2 * h)
            for e in np.eye(3)
        ]
    )
    assert _rel(left_jacobian_times_diff(phi, w), num) < 1e-6
    # J_l is the left Jacobian of Exp: Exp(φ + δ) ≈ Exp(J_l δ) Exp(φ)
    d = 1e-7 * rng.normal(size=3)
    assert np.allclose(so3_exp(phi + d), so3_exp(so3_left_jacobian(phi) @ d) @ so3_exp(phi), atol=1e-13)


@pytest.mark.parametrize("seed", range(4))
def test_dynamics_jacobians_match_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dyn = RigidBodyDynamics(mass=1.3, inertia=(0.2, 1.1, 0.9), dt=0.01)
    x = _random_state(rng, w_scale=40.0 if seed == 3 else 2.0)  # seed 3: large rotation per step
    u = rng.normal(size=6) * 3
    A, B = dyn.linearize(x[None], u[None])
    assert _rel(A[0], _fd_state(lambda z: dyn.step(z, u), x)) < 1e-6
    f0 = dyn.step(x, u)
    h = 1e-5
    Bn = np.column_stack(
        [
            (state_difference(dyn.step(x, u + h * e), f0) - state_difference(dyn.step(x, u - h * e), f0))
            / (2 * h)
            for e in np.eye(6)
        ]
    )
    assert _rel(B[0], Bn) < 1e-6


def test_dynamics_is_the_simulator_step() -> None:
    """200 steps under random wrenches: the planner's map and sim.tool.step agree to round-off."""
    rng = np.random.default_rng(7)
    cfg = RobotConfig(mass=1.0, inertia=(0.2, 1.0, 1.0), dt=0.01)
    dyn = RigidBodyDynamics(cfg.mass, cfg.inertia, cfg.dt)
    s = RobotState(np.array([-7.0, 0.0, 0.0]), np.eye(3))
    x = pack_state(s.p, s.R)
    U = rng.normal(size=(200, 6)) * np.array([20, 20, 20, 2, 2, 2])
    X, _, ok = dyn.rollout(x, U)
    assert ok
    for k in range(200):
        s = sim_step(cfg, s, U[k])
        assert np.allclose(X[k + 1, 0:3], s.p, atol=1e-10, rtol=0)
        assert np.allclose(X[k + 1, 3:12], s.R.ravel(), atol=1e-12, rtol=0)
        assert np.allclose(X[k + 1, 12:], np.r_[s.v, s.w], atol=1e-10, rtol=0)
    assert abs(np.linalg.norm(X[-1, 0:3] - X[0, 0:3])) > 1.0  # it really moved


def test_closed_loop_rollout_applies_the_feedback_law() -> None:
    rng = np.random.default_rng(2)
    dyn = RigidBodyDynamics()
    x0 = _random_state(rng)
    Uref = rng.normal(size=(20, 6))
    Xref, _, _ = dyn.rollout(x0, Uref)
    K = rng.normal(size=(20, 6, 12)) * 0.1
    x1 = state_retract(x0, rng.normal(size=12) * 0.01)
    X, U, ok = dyn.rollout(x1, Uref, Xref, K)
    assert ok
    for k in range(20):
        assert np.allclose(U[k], Uref[k] + K[k] @ state_difference(X[k], Xref[k]), atol=1e-12)
        assert np.allclose(X[k + 1], dyn.step(X[k], U[k]), atol=1e-12)


def test_rollout_reports_non_finite_states() -> None:
    dyn = RigidBodyDynamics()
    U = np.zeros((10, 6))
    U[4, 0] = np.inf
    _, _, ok = dyn.rollout(pack_state(np.zeros(3), np.eye(3)), U)
    assert not ok


def test_configs_are_validated() -> None:
    with pytest.raises(ValueError):
        RigidBodyDynamics(mass=0.0)
    with pytest.raises(ValueError):
        RigidBodyDynamics(inertia=(0.2, -1.0, 1.0))
    with pytest.raises(ValueError):
        LinearDynamics(np.eye(2), np.ones((3, 1)))
