"""Vessel following: five waypoints at hover height, passed without stopping, at rest only at the last."""

from __future__ import annotations

import numpy as np
import pytest

from planning import costs
from planning.ddp import solve
from planning.dynamics import RigidBodyDynamics
from planning.lie import pack_state
from planning.problems import VesselWeights, assign_waypoint_nodes, tool_pose_through, vessel_problem

RHO, HOVER = 12.0, 0.2
CENTRE = np.array([0.4, -0.3, 0.2])
PORT = CENTRE + RHO * np.array([-np.sin(np.radians(50)), 0.0, np.cos(np.radians(50))])


def _on_hover_sphere(polar_deg: float, azimuth_deg: float) -> np.ndarray:
    """A point at hover height above the fundus (the eye's bottom, −z, seen by the microscope)."""
    t, a = np.radians(polar_deg), np.radians(azimuth_deg)
    return CENTRE + (RHO - HOVER) * np.array([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), -np.cos(t)])


def _fundus_flight(
    N: int, seconds: float, weights: VesselWeights | None = None
) -> tuple[costs.Problem, np.ndarray, np.ndarray, np.ndarray]:
    """Five waypoints across the fundus at hover height, flown in ``seconds`` over N nodes: the problem, the
    start state (the shaft through the port), the waypoints (5, 3) and their nodes."""
    start = _on_hover_sphere(2, 180)
    W = np.array([_on_hover_sphere(t, a) for t, a in [(3, 120), (5, 80), (7, 60), (9, 45), (11, 40)]])
    nodes = assign_waypoint_nodes(start, W, N)
    hover = costs.RetinaHover(CENTRE, RHO, HOVER, band=1.0)
    pb = vessel_problem(RigidBodyDynamics(dt=seconds / N), N, W, nodes, PORT, hover, weights)
    return pb, pack_state(start, tool_pose_through(PORT, start)), W, nodes


def test_vessel_plan_passes_every_waypoint_at_hover_height() -> None:
    pb, x0, W, nodes = _fundus_flight(100, 1.0)
    res = solve(pb, x0)
    assert res.converged
    tips = res.X[nodes, 0:3]
    assert np.all(np.linalg.norm(tips - W, axis=1) <= 0.005)
    # at hover height at each waypoint, and never much off it between them
    assert np.all(np.abs(np.linalg.norm(tips - CENTRE, axis=1) - (RHO - HOVER)) <= 0.005)
    assert np.max(np.abs(np.linalg.norm(res.X[:, 0:3] - CENTRE, axis=1) - (RHO - HOVER))) < 0.02
    # flies through: moving at the intermediate waypoints, at rest at the last
    speeds = np.linalg.norm(res.X[nodes, 12:15], axis=1)
    assert np.all(speeds[:-1] > 1.0) and speeds[-1] < 0.01
    sclera = np.linalg.norm(costs.ScleraRCM(PORT).residual(res.X, res.U), axis=1)
    assert sclera.max() <= 0.01


def test_the_roll_term_keeps_the_tool_from_spinning_about_its_shaft() -> None:
    """The spin about the shaft moves neither the tip nor the shaft's line: left to effort alone, DDP spins a
    slender tool to turn it gyroscopically. Damped, the flight costs no more, to the third digit."""
    plain, x0, W, nodes = _fundus_flight(300, 3.0, VesselWeights(roll=0.0))
    out = {}
    for roll in (0.0, VesselWeights().roll):
        res = solve(_fundus_flight(300, 3.0, VesselWeights(roll=roll))[0], x0)
        assert res.converged
        out[roll] = (float(np.abs(res.X[:, 15]).max()), plain.cost(res.X, res.U), res.X[nodes, 0:3])
    (spun, j0, _), (damped, j1, tips) = out.values()
    assert damped < 0.5 * spun, out
    assert j1 <= 1.001 * j0, out  # the damping costs next to nothing in the undamped problem's terms
    assert np.all(np.linalg.norm(tips - W, axis=1) <= 0.005)


def test_waypoint_nodes_follow_arc_length() -> None:
    start = np.zeros(3)
    W = np.array([[1.0, 0, 0], [3.0, 0, 0], [4.0, 0, 0]])
    assert assign_waypoint_nodes(start, W, 40).tolist() == [10, 30, 40]
    # crowded waypoints still get distinct, increasing nodes ending at N
    crowd = np.array([[1.0, 0, 0], [1.0 + 1e-6, 0, 0], [1.0 + 2e-6, 0, 0], [2.0, 0, 0]])
    nodes = assign_waypoint_nodes(start, crowd, 10)
    assert nodes[-1] == 10 and np.all(np.diff(nodes) > 0) and nodes[0] >= 1
    with pytest.raises(ValueError):
        assign_waypoint_nodes(start, np.zeros((0, 3)), 10)
    with pytest.raises(ValueError):
        assign_waypoint_nodes(start, np.ones((11, 3)), 10)
    with pytest.raises(ValueError):
        vessel_problem(
            RigidBodyDynamics(), 10, W, np.array([3, 3, 10]), PORT, costs.RetinaHover(CENTRE, RHO, HOVER)
        )
