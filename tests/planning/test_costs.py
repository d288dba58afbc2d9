"""Every residual's Jacobian against central finite differences in the tangent (δp world, δθ right), the
Gauss–Newton expansion against the gradient of the summed cost, and the hover term's smooth activation."""

from __future__ import annotations

import numpy as np
import pytest

from planning import costs
from planning.dynamics import RigidBodyDynamics
from planning.lie import NDX, pack_state, so3_exp, state_retract

rng0 = np.random.default_rng(11)
CENTRE = np.array([0.3, -0.2, 0.1])

RESIDUALS = {
    "effort": costs.ControlEffort(),
    "goal": costs.GoalPosition(np.array([2.0, 4.0, 3.0])),
    "velocity": costs.ZeroVelocity(),
    "roll": costs.RollRate(),
    "sclera": costs.ScleraRCM(np.array([-12.0, 0.0, 0.0])),
    "hover": costs.RetinaHover(CENTRE, radius=12.0, hover=0.2, band=1.0),
    "waypoints": costs.Waypoints(rng0.normal(size=(5, 3))),
}


def _states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    X = np.empty((n, 18))
    for i in range(n):
        # tips at radii spread over the hover gate (10.8 … 11.8 … 12) and beyond, for the hover term
        d = rng.normal(size=3)
        p = CENTRE + d / np.linalg.norm(d) * rng.uniform(10.75, 12.3)
        X[i] = pack_state(p, so3_exp(rng.normal(size=3)), rng.normal(size=3), rng.normal(size=3))
    return X


@pytest.mark.parametrize("name", sorted(RESIDUALS))
def test_residual_jacobians_match_finite_differences(name: str) -> None:
    res = RESIDUALS[name]
    X = _states(5, seed=1)
    U = np.random.default_rng(2).normal(size=(5, 6))
    r, Jx, Ju = res.jacobians(X, U)
    assert np.allclose(r, res.residual(X, U))
    h = 1e-6
    num_x = np.zeros((5, r.shape[1], NDX))
    for i in range(NDX):
        e = np.zeros(NDX)
        e[i] = h
        Xp = np.array([state_retract(x, e) for x in X])
        Xm = np.array([state_retract(x, -e) for x in X])
        num_x[:, :, i] = (res.residual(Xp, U) - res.residual(Xm, U)) / (2 * h)
    num_u = np.stack(
        [(res.residual(X, U + h * e) - res.residual(X, U - h * e)) / (2 * h) for e in np.eye(6)], axis=2
    )
    for ana, num in ((Jx, num_x), (Ju, num_u)):
        if ana is None:
            assert np.all(num == 0.0)  # "does not depend on it" must be true
        else:
            for k in range(5):
                scale = max(np.linalg.norm(num[k]), 1e-12)
                assert np.linalg.norm(ana[k] - num[k]) / scale < 1e-6, (name, k)


def test_hover_residual_follows_the_paper_and_switches_on_smoothly() -> None:
    hov = RESIDUALS["hover"]
    assert isinstance(hov, costs.RetinaHover)
    c = hov.radius - hov.hover
    direction = np.array([0.6, 0.0, -0.8])

    def r_at(radius: float) -> float:
        X = pack_state(CENTRE + radius * direction, np.eye(3))[None]
        return float(hov.residual(X, np.zeros((1, 6)))[0, 0])

    # active part: |r| = ‖d − (ρ−h) d/‖d‖‖, the paper's residual, wherever the gate is fully on
    for radius in (c - 0.4, c, c + 0.15, hov.radius):
        d = radius * direction
        assert np.isclose(abs(r_at(radius)), np.linalg.norm(d - c * d / np.linalg.norm(d)), atol=1e-12)
    assert r_at(c - hov.band - 1e-9) == 0.0 and r_at(5.0) == 0.0
    # C¹: no jump at either end of the gate, and a bounded slope through it
    radii = np.linspace(c - hov.band - 0.05, c, 4001)
    vals = np.array([r_at(s) for s in radii])
    assert np.max(np.abs(np.diff(vals))) < 1e-3
    slopes = np.diff(vals) / np.diff(radii)
    assert np.max(np.abs(np.diff(slopes))) < 0.01


def test_gauss_newton_expansion_is_the_gradient_of_the_cost() -> None:
    N = 6
    dyn = RigidBodyDynamics(dt=0.1)
    terms = (
        costs.running(costs.ControlEffort(), 1e-1, N, dyn.dt, "u"),
        costs.running(RESIDUALS["sclera"], 10.0, N, dyn.dt, "s"),
        costs.running(RESIDUALS["hover"], 3.0, N, dyn.dt, "h"),
        costs.at_nodes(costs.Waypoints(np.ones((2, 3))), [2, 4], 7.0, "w"),
        costs.terminal(RESIDUALS["goal"], 5.0, N, "g"),
        costs.terminal(RESIDUALS["velocity"], 2.0, N, "v"),
    )
    pb = costs.Problem(dyn, N, terms)
    X = _states(N + 1, seed=5)
    U = np.random.default_rng(6).normal(size=(N, 6))
    J, lx, lu, lxx, luu, lux = pb.quadratize(X, U, NDX)
    assert np.isclose(J, pb.cost(X, U))
    assert np.isclose(sum(pb.term_costs(X, U).values()), J)
    h = 1e-5  # J is ~1e3 here: a smaller step drowns the difference in round-off
    for k in (0, 2, N):
        g = np.zeros(NDX)
        for i in range(NDX):
            e = np.zeros(NDX)
            e[i] = h
            Xp, Xm = X.copy(), X.copy()
            Xp[k] = state_retract(X[k], e)
            Xm[k] = state_retract(X[k], -e)
            g[i] = (pb.cost(Xp, U) - pb.cost(Xm, U)) / (2 * h)
        assert np.linalg.norm(lx[k] - g) / np.linalg.norm(g) < 1e-6, k
    # u enters only the quadratic effort, for which a central difference is exact at any step; its gradient
    # (~0.02) is small beside J, so h = 1e-5 left round-off of ~1e-6 relative (failed on one CPU): a wide step
    hu = 1e-2
    gu = np.zeros(6)
    for i in range(6):
        Up, Um = U.copy(), U.copy()
        Up[1, i] += hu
        Um[1, i] -= hu
        gu[i] = (pb.cost(X, Up) - pb.cost(X, Um)) / (2 * hu)
    assert np.linalg.norm(lu[1] - gu) / np.linalg.norm(gu) < 1e-6
    assert np.all(lxx[N] == lxx[N].T) and np.all(np.linalg.eigvalsh(lxx[2]) > -1e-9)  # JᵀJ is PSD
    assert np.all(lux == 0) and np.allclose(luu[:N], 1e-1 * dyn.dt * np.eye(6))


def test_cost_terms_reject_bad_nodes() -> None:
    dyn = RigidBodyDynamics()
    with pytest.raises(ValueError):
        costs.Problem(dyn, 5, (costs.at_nodes(costs.ZeroVelocity(), [3, 6], 1.0),))
    with pytest.raises(ValueError):
        costs.at_nodes(costs.ZeroVelocity(), [2, 2], 1.0)
    with pytest.raises(ValueError):
        costs.RetinaHover(CENTRE, radius=12.0, hover=0.2, band=12.0)
