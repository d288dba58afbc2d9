"""Shared fixtures: the crocoddyl reference problem (shared/reference/ddp_crocoddyl/README.md)."""

from __future__ import annotations

import numpy as np
import pytest

from planning.dynamics import RigidBodyDynamics
from planning.lie import pack_state
from planning.problems import reach_problem

P_S = np.array([-12.0, 0.0, 0.0])
P0 = np.array([-7.0, 0.0, 0.0])
GOAL = np.array([2.0, 4.0, 3.0])


def reference(N: int, goal: np.ndarray = GOAL):  # type: ignore[no-untyped-def]
    dyn = RigidBodyDynamics(mass=1.0, inertia=(0.2, 1.0, 1.0), dt=1.0 / N)
    return reach_problem(dyn, N, goal, P_S), pack_state(P0, np.eye(3))


@pytest.fixture(scope="session")
def ref100():  # type: ignore[no-untyped-def]
    from planning.ddp import solve

    problem, x0 = reference(100)
    return problem, x0, solve(problem, x0)
