"""``retinav bench-planner``: time planning.ddp on the crocoddyl reference problem.

Exactly the problem and protocol of shared/reference/ddp_crocoddyl (README.md, croc_bench.py): tip from
(−7, 0, 0) at rest, R = I, to (2, 4, 3) in T = 1 s, sclera point (−12, 0, 0), weights goal 1e4, terminal
velocity 1e3, effort 1e-2, sclera 1e2 (running·dt and terminal). Cold: all controls 0, median of --reps
solves. Warm: an MPC loop of --mpc replans, each shifting the previous solution one node, adding N(0, 0.05)
to the new start's position and velocity (numpy default_rng(seed), as croc_bench.py) and moving the goal
+0.05 mm in y. Prints one JSON line per N. Problem construction is outside the timers, as in the reference.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from planning.costs import ScleraRCM
from planning.ddp import DDPConfig, DDPResult, shift_warm_start, solve
from planning.dynamics import RigidBodyDynamics
from planning.lie import pack_state
from planning.problems import reach_problem

P_S = np.array([-12.0, 0.0, 0.0])
P0 = np.array([-7.0, 0.0, 0.0])
GOAL = np.array([2.0, 4.0, 3.0])


def _metrics(res: DDPResult, goal: np.ndarray) -> tuple[float, float]:
    sclera = np.linalg.norm(ScleraRCM(P_S).residual(res.X, res.U), axis=1)
    return float(np.linalg.norm(res.X[-1, 0:3] - goal)), float(sclera.max())


def bench(N: int, reps: int, mpc: int, seed: int, cfg: DDPConfig) -> dict[str, object]:
    dyn = RigidBodyDynamics(mass=1.0, inertia=(0.2, 1.0, 1.0), dt=1.0 / N)
    problem = reach_problem(dyn, N, GOAL, P_S)
    x0 = pack_state(P0, np.eye(3))
    times, iters = [], []
    res = solve(problem, x0, None, cfg)
    for _ in range(reps):
        t0 = time.perf_counter()
        res = solve(problem, x0, None, cfg)
        times.append(time.perf_counter() - t0)
        iters.append(res.iterations)
    goal_err, max_sclera = _metrics(res, GOAL)
    out: dict[str, object] = dict(
        impl="retinav",
        N=N,
        cold_ms=1e3 * float(np.median(times)),
        cold_iters=int(np.median(iters)),
        cold_status=res.status.value,
        cost=res.cost,
        goal_err_mm=goal_err,
        max_sclera_mm=max_sclera,
    )
    rng = np.random.default_rng(seed)
    goal = GOAL.copy()
    wt, wi, statuses = [], [], set()
    for _ in range(mpc):
        warm = shift_warm_start(res)
        x = res.X[1].copy()
        x[0:3] += rng.normal(0, 0.05, 3)  # 0.05 mm position disturbance
        x[12:18] += rng.normal(0, 0.05, 6)  # velocity disturbance
        goal = goal + np.array([0.0, 0.05, 0.0])  # moving target
        pb = reach_problem(dyn, N, goal, P_S)
        t0 = time.perf_counter()
        res = solve(pb, x, warm, cfg)
        wt.append(time.perf_counter() - t0)
        wi.append(res.iterations)
        statuses.add(res.status.value)
    warm_goal_err, warm_sclera = _metrics(res, goal)
    # the disturbances walk the start itself off the tool axis; the plan inherits that at node 0
    start_sclera = float(np.linalg.norm(ScleraRCM(P_S).residual(res.X[:1], res.U[:1])))
    out.update(
        warm_ms=1e3 * float(np.median(wt)),
        warm_iters=float(np.median(wi)),
        warm_ms_p90=1e3 * float(np.percentile(wt, 90)),
        warm_statuses=sorted(statuses),
        warm_goal_err_mm=warm_goal_err,
        warm_max_sclera_mm=warm_sclera,
        warm_start_sclera_mm=start_sclera,
    )
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="retinav bench-planner", description=__doc__.split("\n")[0])
    ap.add_argument("--N", type=int, nargs="+", default=[50, 100])
    ap.add_argument("--reps", type=int, default=15, help="cold solves per N (median reported)")
    ap.add_argument("--mpc", type=int, default=40, help="warm-started replans per N (median reported)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--maxiter", type=int, default=200)
    ap.add_argument("--tol-rel", type=float, default=DDPConfig.tol_rel)
    ap.add_argument("--tol-abs", type=float, default=DDPConfig.tol_abs)
    a = ap.parse_args(argv)
    cfg = DDPConfig(max_iterations=a.maxiter, tol_rel=a.tol_rel, tol_abs=a.tol_abs)
    # first call in this process: numba loads its cached machine code (or compiles it, in a fresh clone)
    t0 = time.perf_counter()
    dyn = RigidBodyDynamics(dt=0.1)
    solve(reach_problem(dyn, 10, GOAL, P_S), pack_state(P0, np.eye(3)), None, DDPConfig(max_iterations=2))
    first_ms = 1e3 * (time.perf_counter() - t0)
    for N in a.N:
        row = bench(N, a.reps, a.mpc, a.seed, cfg)
        row["first_call_ms"] = first_ms
        print(json.dumps({k: round(v, 5) if isinstance(v, float) else v for k, v in row.items()}), flush=True)
    return 0
