"""The paper's two planning problems built from the cost terms: reach a goal (navigation) and fly through
waypoints at hover height (vessel following). Weights default to the crocoddyl reference problem's."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planning import costs
from planning.dynamics import RigidBodyDynamics
from planning.lie import Array


@dataclass(frozen=True)
class ReachWeights:
    """Weights of ½w‖r‖² (running ones are also multiplied by dt)."""

    goal: float = 1e4
    velocity: float = 1e3
    effort: float = 1e-2
    sclera: float = 1e2  # running and terminal
    hover: float = 1e3  # only with a retina estimate
    # running, on the spin about the shaft (``costs.RollRate``, as ``VesselWeights.roll``); 0: the paper's
    # problem, which the crocoddyl reference solves
    roll: float = 0.0

    def __post_init__(self) -> None:
        if min(self.goal, self.velocity, self.effort, self.sclera, self.hover, self.roll) < 0:
            raise ValueError(f"weights must be ≥ 0: {self}")


@dataclass(frozen=True)
class VesselWeights:
    waypoint: float = 1e5
    goal: float = 1e5  # the last waypoint, at node N
    velocity: float = 1e3
    effort: float = 1e-2
    sclera: float = 1e2
    hover: float = 1e3
    # running, on the spin about the shaft (``costs.RollRate``): without it, flights spin the tool up to
    # ±2 rad/s for no gain in cost; 10 keeps it under 0.5 rad/s, and DDP converges in a third of the time
    roll: float = 10.0

    def __post_init__(self) -> None:
        vals = (self.waypoint, self.goal, self.velocity, self.effort, self.sclera, self.hover, self.roll)
        if min(vals) < 0:
            raise ValueError(f"weights must be ≥ 0: {self}")


def _shaft_through(
    sclera_point: Array, weight: float, N: int, dt: float
) -> tuple[costs.CostTerm, costs.CostTerm]:
    """The RCM terms, running and terminal: the shaft through the sclera point at every node 0..N, one point
    (3,) or where a moving eye will have taken it by each node (N+1, 3)."""
    P = np.broadcast_to(np.asarray(sclera_point, dtype=float), (N + 1, 3))
    return (
        costs.running(costs.ScleraRCM(P[:N]), weight, N, dt, "sclera"),
        costs.terminal(costs.ScleraRCM(P[N]), weight, N, "sclera_terminal"),
    )


def reach_problem(
    dynamics: RigidBodyDynamics,
    N: int,
    goal: Array,
    sclera_point: Array,
    weights: ReachWeights | None = None,
    hover: costs.RetinaHover | None = None,
) -> costs.Problem:
    """Navigation: tip at ``goal`` and at rest at node N, the shaft through the sclera point all along (one
    or one per node, ``_shaft_through``), least effort; with ``hover`` the retina term runs at every node too
    (keeping the tip off the wall)."""
    w = weights or ReachWeights()
    dt = dynamics.dt
    rcm, rcm_end = _shaft_through(sclera_point, w.sclera, N, dt)
    terms = [
        costs.running(costs.ControlEffort(), w.effort, N, dt, "effort"),
        rcm,
        costs.terminal(costs.GoalPosition(np.asarray(goal, dtype=float)), w.goal, N, "goal"),
        costs.terminal(costs.ZeroVelocity(), w.velocity, N, "velocity"),
        rcm_end,
    ]
    if hover is not None:
        terms.append(costs.running(hover, w.hover, N, dt, "hover"))
    if w.roll > 0:
        terms.append(costs.running(costs.RollRate(), w.roll, N, dt, "roll"))
    return costs.Problem(dynamics, N, tuple(terms))


def assign_waypoint_nodes(start: Array, waypoints: Array, N: int) -> NDArray[np.intp]:
    """Node index (K,) of each waypoint (K, 3), spread by arc length along start → w_1 → … → w_K so the tip
    moves at a roughly even speed; the last is node N, and indices strictly increase (K ≤ N)."""
    W = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    K = W.shape[0]
    if K < 1 or K > N:
        raise ValueError(f"need 1 ≤ number of waypoints ≤ N, got {K} for N = {N}")
    pts = np.vstack([np.asarray(start, dtype=float).reshape(1, 3), W])
    s = np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))
    if not np.all(np.isfinite(s)) or s[-1] <= 0:
        raise ValueError("waypoints must be finite and not all at the start")
    nodes = np.rint(N * s / s[-1]).astype(np.intp)
    nodes[-1] = N
    for i in range(K - 2, -1, -1):  # keep them distinct and ≥ 1, counting back from N
        nodes[i] = min(nodes[i], nodes[i + 1] - 1)
    for i in range(K):
        nodes[i] = max(nodes[i], i + 1)
    return nodes


def vessel_problem(
    dynamics: RigidBodyDynamics,
    N: int,
    waypoints: Array,
    nodes: Array | NDArray[np.intp],
    sclera_point: Array,
    hover: costs.RetinaHover,
    weights: VesselWeights | None = None,
) -> costs.Problem:
    """Vessel following: pass waypoint i (K, 3) at node ``nodes[i]`` without stopping, come to rest at the
    last one (node N), keep hover height above the retina estimate and the shaft through the sclera point
    (one or one per node, ``_shaft_through``)."""
    w = weights or VesselWeights()
    W = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    nd = np.asarray(nodes, dtype=np.intp)
    if nd.shape != (W.shape[0],) or nd[-1] != N or np.any(np.diff(nd) <= 0) or nd[0] < 1:
        raise ValueError("nodes must increase strictly from ≥ 1, one per waypoint, ending at N")
    dt = dynamics.dt
    rcm, rcm_end = _shaft_through(sclera_point, w.sclera, N, dt)
    terms = [
        costs.running(costs.ControlEffort(), w.effort, N, dt, "effort"),
        rcm,
        costs.running(hover, w.hover, N, dt, "hover"),
        costs.terminal(costs.GoalPosition(W[-1]), w.goal, N, "goal"),
        costs.terminal(costs.ZeroVelocity(), w.velocity, N, "velocity"),
        rcm_end,
    ]
    if W.shape[0] > 1:
        terms.append(costs.at_nodes(costs.Waypoints(W[:-1]), nd[:-1], w.waypoint, "waypoints"))
    if w.roll > 0:
        terms.append(costs.running(costs.RollRate(), w.roll, N, dt, "roll"))
    return costs.Problem(dynamics, N, tuple(terms))


def tool_pose_through(sclera_point: Array, tip: Array, up: Array | None = None) -> Array:
    """A rotation R (3, 3) whose tool axis R e_x points from the sclera point to the tip (roll set by
    ``up``)."""
    a = np.asarray(tip, dtype=float) - np.asarray(sclera_point, dtype=float)
    n = np.linalg.norm(a)
    if not n > 0:
        raise ValueError("tip and sclera point coincide")
    a = a / n
    ref = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=float)
    if abs(a @ ref) > 0.99 * np.linalg.norm(ref):
        ref = np.array([0.0, 1.0, 0.0])
    y = np.cross(ref, a)
    y /= np.linalg.norm(y)
    return np.column_stack([a, y, np.cross(a, y)])
