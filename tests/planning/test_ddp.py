"""The DDP solver: the LQR solution on a linear problem in one step, the reference needle problem's optimum,
warm starts, every status, and plans that the simulator reproduces."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from conftest import GOAL, P0, P_S, reference

from planning import costs
from planning.control import TrackingController, track
from planning.ddp import DDPConfig, DDPStatus, WarmStart, shift_warm_start, solve
from planning.dynamics import LinearDynamics, RigidBodyDynamics
from planning.lie import pack_state
from planning.problems import reach_problem
from sim.tool import RobotConfig, RobotState
from sim.tool import step as sim_step


def _double_integrator(N: int = 25, dt: float = 0.1) -> tuple[costs.Problem, np.ndarray]:
    """3-D point mass, x = (p, v), u = acceleration; quadratic cost towards a target, terminal weight."""
    A = np.block([[np.eye(3), dt * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    B = np.vstack([0.5 * dt * dt * np.eye(3), dt * np.eye(3)])
    dyn = LinearDynamics(A, B)
    target = np.array([1.0, -2.0, 0.5, 0.0, 0.0, 0.0])
    Q = np.diag([1.0, 2.0, 3.0, 0.1, 0.1, 0.1])
    run = costs.LinearResidual(np.sqrt(Q), np.zeros((6, 3)), np.sqrt(Q) @ target)
    fin = costs.LinearResidual(np.eye(6), np.zeros((6, 3)), target)
    terms = (
        costs.running(run, 1.0, N, dt, "state"),
        costs.running(costs.ControlEffort(3), 0.5, N, dt, "u"),
        costs.terminal(fin, 50.0, N, "final"),
    )
    return costs.Problem(dyn, N, terms), np.array([0.0, 0.0, 0.0, 0.3, 0.0, -0.2])


def _batch_least_squares(pb: costs.Problem, x0: np.ndarray) -> np.ndarray:
    """The optimum as one linear least-squares problem in U (N·m,) — an independent route to LQR."""
    dyn = pb.dynamics
    assert isinstance(dyn, LinearDynamics)
    N, n, m = pb.N, dyn.nx, dyn.nu
    # x_k = Φ_k x0 + Γ_k U
    Phi = [np.eye(n)]
    Gam = [np.zeros((n, N * m))]
    for k in range(N):
        Phi.append(dyn.A @ Phi[-1])
        G = dyn.A @ Gam[-1]
        G[:, k * m : (k + 1) * m] += dyn.B
        Gam.append(G)
    rows, rhs = [], []
    for t in pb.terms:
        res = t.residual
        assert isinstance(res, (costs.LinearResidual, costs.ControlEffort))
        for node, w in zip(t.nodes, t.weights, strict=True):
            sw = np.sqrt(w)
            if isinstance(res, costs.ControlEffort):
                S = np.zeros((m, N * m))
                S[:, node * m : (node + 1) * m] = np.eye(m)
                rows.append(sw * S)
                rhs.append(np.zeros(m))
            else:
                Su = np.zeros((res.dim, N * m))
                if node < N:
                    Su[:, node * m : (node + 1) * m] = res.Cu
                rows.append(sw * (res.Cx @ Gam[node] + Su))
                rhs.append(sw * (res.c - res.Cx @ Phi[node] @ x0))
    Uopt, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return Uopt.reshape(N, m)


def test_linear_quadratic_problem_is_solved_by_the_first_step() -> None:
    pb, x0 = _double_integrator()
    U_lqr = _batch_least_squares(pb, x0)
    exact = DDPConfig(reg_init=0.0, reg_min=0.0)  # μ = 1e-9 would bias Q_uu by ~1e-8 relative
    one = solve(pb, x0, config=DDPConfig(max_iterations=1, reg_init=0.0, reg_min=0.0))
    assert one.status is DDPStatus.MAX_ITERATIONS and one.iterations == 1
    assert np.allclose(one.U, U_lqr, atol=1e-9, rtol=0)
    full = solve(pb, x0, config=exact)
    # the second backward pass only certifies it: nothing left to gain
    assert full.status is DDPStatus.CONVERGED and full.iterations == 2
    assert full.expected_decrease < 1e-12 and np.allclose(full.U, U_lqr, atol=1e-9, rtol=0)
    # the gains are the LQR feedback: from a perturbed start, U + K δx is the new optimum
    x1 = x0 + np.array([0.1, -0.05, 0.0, 0.02, 0.0, 0.03])
    X1, U1, _ = pb.dynamics.rollout(x1, full.U, full.X, full.K)  # type: ignore[attr-defined]
    assert np.allclose(U1, _batch_least_squares(pb, x1), atol=1e-9, rtol=0)


@pytest.mark.parametrize("N, J_croc", [(50, 6.3763), (100, 6.3760)])
def test_reference_problem_reaches_crocoddyls_optimum(N: int, J_croc: float) -> None:
    """shared/reference/ddp_crocoddyl/README.md: J = 6.3760 at N = 100, goal error 1e-4 mm, sclera 2.4 µm."""
    pb, x0 = reference(N)
    res = solve(pb, x0)
    assert res.converged
    assert abs(res.cost - J_croc) / J_croc < 1e-3 / 2  # croc prints 4 decimals; the bar is 0.1 %
    assert np.linalg.norm(res.X[-1, 0:3] - GOAL) < 1e-3
    sclera = np.linalg.norm(costs.ScleraRCM(P_S).residual(res.X, res.U), axis=1)
    assert sclera.max() < 0.01
    assert np.linalg.norm(res.X[-1, 12:]) < 1e-2  # at rest: the paper's X_f
    assert res.K.shape == (N, 6, 12) and np.all(np.isfinite(res.K))


def test_eight_mm_reach_keeps_the_shaft_through_the_sclera_port() -> None:
    direction = (GOAL - P0) / np.linalg.norm(GOAL - P0)
    goal = P0 + 8.0 * direction
    pb, x0 = reference(100, goal)
    res = solve(pb, x0)
    assert res.converged and np.linalg.norm(res.X[-1, 0:3] - goal) < 1e-3
    sclera = np.linalg.norm(costs.ScleraRCM(P_S).residual(res.X, res.U), axis=1)
    assert sclera.max() <= 0.01
    # it is a real reach: the tool tilts and the tip travels the full 8 mm
    assert np.degrees(np.arccos(res.X[-1, 3])) > 10.0
    assert np.linalg.norm(res.X[-1, 0:3] - P0) > 7.99


def test_a_moving_port_one_per_node_keeps_the_shaft_through_each() -> None:
    """A moving eye carries the port along: given where it will be at each node, the plan pivots about each
    in turn (residual against that node's port, within what one fixed port gets against a fixed port).
    Planned about the port fixed where it starts, the same flight misses the moving one by the travel."""
    N = 100
    dyn = RigidBodyDynamics(mass=1.0, inertia=(0.2, 1.0, 1.0), dt=1.0 / N)
    x0 = pack_state(P0, np.eye(3))
    t = np.arange(N + 1)[:, None] * dyn.dt
    ports = P_S + t * np.array([0.0, 0.1, 0.1])  # 0.14 mm over the flight, sideways to the shaft
    moving = solve(reach_problem(dyn, N, GOAL, ports), x0)
    fixed = solve(reach_problem(dyn, N, GOAL, P_S), x0)
    assert moving.converged and fixed.converged
    assert np.linalg.norm(moving.X[-1, 0:3] - GOAL) < 1e-3
    off = {
        name: np.linalg.norm(costs.ScleraRCM(ports).residual(r.X, r.U), axis=1)
        for name, r in (("moving", moving), ("fixed", fixed))
    }
    still = np.linalg.norm(costs.ScleraRCM(P_S).residual(fixed.X, fixed.U), axis=1)
    assert off["moving"].max() <= max(2.0 * still.max(), 0.005), (off["moving"].max(), still.max())
    assert off["fixed"][-1] > 0.1  # the shaft stayed where the port was


def test_shifted_warm_start_cut_or_extended_to_another_horizon(ref100) -> None:  # type: ignore[no-untyped-def]
    _, _, cold = ref100
    short, long = shift_warm_start(cold, 10, 40), shift_warm_start(cold, 10, 120)
    assert short.U.shape == (40, cold.U.shape[1]) and short.X.shape[0] == 41 and short.K.shape[0] == 40
    assert np.array_equal(short.U, cold.U[10:50]) and np.array_equal(short.X, cold.X[10:51])
    assert long.U.shape[0] == 120 and long.X.shape[0] == 121
    assert np.array_equal(long.U[:90], cold.U[10:]) and np.array_equal(long.X[:91], cold.X[10:])
    assert np.array_equal(long.U[90:], np.repeat(cold.U[-1:], 30, 0)) and np.array_equal(
        long.X[-1], cold.X[-1]
    )
    assert np.array_equal(shift_warm_start(cold, 10, 90).X, shift_warm_start(cold, 10).X[:91])


def test_warm_start_reaches_the_cold_optimum_in_fewer_iterations(ref100) -> None:  # type: ignore[no-untyped-def]
    pb, _, cold = ref100
    rng = np.random.default_rng(0)
    warm = shift_warm_start(cold)
    assert np.array_equal(warm.U[:-1], cold.U[1:]) and np.array_equal(warm.X[-1], cold.X[-1])
    x1 = cold.X[1].copy()
    x1[0:3] += rng.normal(0, 0.05, 3)
    x1[12:] += rng.normal(0, 0.05, 6)
    goal = GOAL + np.array([0.0, 0.05, 0.0])
    pb2, _ = reference(100, goal)
    hot = solve(pb2, x1, warm)
    fresh = solve(pb2, x1)
    assert hot.converged and fresh.converged
    assert hot.iterations <= 4 < fresh.iterations
    # Gauss–Newton converges only linearly along the roll about the tool axis (a direction only the effort
    # term sees, through the body-frame force), so compare with a solve run far past the stopping rule
    tight = solve(pb2, x1, config=DDPConfig(tol_rel=0.0, tol_abs=1e-12, max_iterations=2000))
    assert abs(hot.cost - tight.cost) / tight.cost < 1e-5
    assert np.max(np.abs(hot.X[:, 0:3] - tight.X[:, 0:3])) < 1e-3


def test_plan_rolled_out_in_the_simulator_follows_the_planned_tip_path(ref100) -> None:  # type: ignore[no-untyped-def]
    pb, x0, plan = ref100
    cfg = RobotConfig(mass=1.0, inertia=(0.2, 1.0, 1.0), dt=0.01)
    s = RobotState(P0.copy(), np.eye(3))
    err = 0.0
    for k in range(pb.N):  # open loop: the planner's model must be the simulator's
        s = sim_step(cfg, s, plan.U[k])
        err = max(err, float(np.linalg.norm(s.p - plan.X[k + 1, 0:3])))
    assert err < 1e-3
    assert np.linalg.norm(s.p - GOAL) < 2e-3


def _sim_plant(cfg: RobotConfig):  # type: ignore[no-untyped-def]
    def plant(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        s = sim_step(cfg, RobotState(x[0:3], x[3:12].reshape(3, 3), x[12:15], x[15:18]), u)
        return pack_state(s.p, s.R, s.v, s.w)

    return plant


def test_tracking_controller_corrects_model_error_and_disturbance(ref100) -> None:  # type: ignore[no-untyped-def]
    pb, x0, plan = ref100
    ctrl = TrackingController(plan, pb.dynamics)
    exact = track(ctrl, _sim_plant(RobotConfig(dt=0.01)))
    assert exact.finite and exact.max_tip_error_mm < 1e-3
    # the simulated tool is 10 % heavier and starts 0.1 mm off: feedback keeps it on the plan
    heavy = _sim_plant(RobotConfig(mass=1.1, inertia=(0.22, 1.1, 1.1), dt=0.01))
    x_off = x0.copy()
    x_off[0:3] += np.array([0.0, 0.1, -0.05])
    closed = track(ctrl, heavy, x_off)
    opened = track(ctrl, heavy, x_off, feedback=False)
    assert closed.finite and opened.finite
    assert opened.final_tip_error_mm > 0.2
    assert closed.final_tip_error_mm < 0.1 * opened.final_tip_error_mm
    # the gains come from the plan's cost, which weighs the end, not the path: mid-path it may drift a little
    assert closed.max_tip_error_mm < 2.0 * float(np.linalg.norm(x_off[0:3] - x0[0:3]))


@dataclass(frozen=True)
class _WrongGradient:
    """A goal residual whose Jacobian has the wrong sign: no step can ever decrease the cost."""

    goal: np.ndarray
    dim: int = 3

    def residual(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return X[:, 0:3] - self.goal

    def jacobians(self, X: np.ndarray, U: np.ndarray):  # type: ignore[no-untyped-def]
        r, J, _ = costs.GoalPosition(self.goal).jacobians(X, U)
        return r, -J, None


def test_statuses_are_never_silent() -> None:
    pb, x0 = reference(20)
    bad = x0.copy()
    bad[0] = np.nan
    r = solve(pb, bad)
    assert r.status is DDPStatus.NON_FINITE and not r.converged
    U0 = np.zeros((20, 6))
    U0[3, 2] = np.inf
    assert solve(pb, x0, U0).status is DDPStatus.NON_FINITE
    assert solve(pb, x0, config=DDPConfig(max_iterations=2)).status is DDPStatus.MAX_ITERATIONS
    dyn = RigidBodyDynamics(dt=0.05)
    wrong = costs.Problem(
        dyn,
        20,
        (costs.running(costs.ControlEffort(), 1e-2, 20, 0.05), costs.terminal(_WrongGradient(GOAL), 1e4, 20)),
    )
    d = solve(wrong, x0)
    assert d.status is DDPStatus.DIVERGED and d.reg > DDPConfig().reg_max
    assert d.cost == pytest.approx(wrong.cost(d.X, d.U))  # the iterate returned is the last good one


def test_inputs_are_checked() -> None:
    pb, x0 = reference(10)
    with pytest.raises(ValueError):
        solve(pb, x0, np.zeros((9, 6)))
    with pytest.raises(ValueError):
        solve(pb, x0, WarmStart(np.zeros((11, 18)), np.zeros((10, 6)), np.zeros((10, 6, 11))))
    with pytest.raises(ValueError):
        DDPConfig(tol_abs=0.0)
    with pytest.raises(ValueError):
        reach_problem(RigidBodyDynamics(), 0, GOAL, P_S)
