"""Plan validation refuses, with a reason, every plan that breaks a limit, and passes the reference plan."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import GOAL, P0, P_S, reference
from scipy.optimize import brentq

from planning.ddp import DDPConfig, solve
from planning.dynamics import RigidBodyDynamics
from planning.fitting import EllipsoidFit, SphereFit
from planning.lie import pack_state
from planning.problems import reach_problem
from planning.validation import RATE_MARGIN, PlanLimits, rate_excess, signed_clearance, validate_plan

DT = 0.01


def _sphere(centre: np.ndarray, radius: float) -> SphereFit:
    return SphereFit(np.asarray(centre, dtype=float), radius, np.ones(1, bool), 0.0, 0)


EYE = _sphere(np.zeros(3), 12.0)  # the reference problem's eye


def test_the_reference_plan_is_accepted(ref100) -> None:  # type: ignore[no-untyped-def]
    _, _, plan = ref100
    rep = validate_plan(plan, DT, PlanLimits(), P_S, EYE)
    assert rep.ok and rep.reasons == ()
    assert rep.metrics["max_sclera_mm"] < 0.003 and rep.metrics["min_clearance_mm"] == pytest.approx(5.0)


@pytest.mark.parametrize(
    "change, reason",
    [
        (dict(max_speed_mm_s=5.0), "tip speed"),
        (dict(max_angular_speed=0.1), "angular speed"),
        (dict(max_accel_mm_s2=10.0), "tip acceleration"),
        (dict(max_sclera_mm=0.001), "sclera error"),
        (dict(min_clearance_mm=5.5, landing_clearance_mm=-0.02), "retina clearance"),
        (dict(max_insertion_mm=1.0), "deeper than any eye"),  # the tip past the port: a runaway
    ],
)
def test_each_broken_limit_is_refused_with_its_reason(ref100, change: dict, reason: str) -> None:  # type: ignore[no-untyped-def]
    _, _, plan = ref100
    rep = validate_plan(plan, DT, dataclasses.replace(PlanLimits(), **change), P_S, EYE)
    assert not rep.ok and len(rep.reasons) == 1 and reason in rep.reasons[0]


def test_geometry_that_breaks_the_plan_is_refused(ref100) -> None:  # type: ignore[no-untyped-def]
    _, _, plan = ref100
    lim = PlanLimits()
    # the port is not where the plan assumed: the shaft would lever the sclera
    rep = validate_plan(plan, DT, lim, P_S + np.array([0.0, 0.1, 0.0]), EYE)
    assert not rep.ok and "sclera error" in rep.reasons[0]
    # a smaller eye estimate: the start is 0.05 mm from the wall
    rep = validate_plan(plan, DT, lim, P_S, _sphere(np.zeros(3), 7.05))
    assert not rep.ok and any("retina clearance" in r and "node 0" in r for r in rep.reasons)
    # a port ahead of the tip: the tool would have left the eye
    rep = validate_plan(
        plan, DT, dataclasses.replace(lim, max_sclera_mm=100.0), np.array([3.0, 0.0, 0.0]), None
    )
    assert not rep.ok and any("leaves the eye" in r for r in rep.reasons)


def test_a_landing_may_reach_the_surface_only_where_it_lands(ref100) -> None:  # type: ignore[no-untyped-def]
    _, _, plan = ref100
    n = (GOAL - P0) / np.linalg.norm(GOAL - P0)
    eye = _sphere(GOAL - 12.0 * n, 12.0)  # the goal lies on this retina
    assert not validate_plan(plan, DT, PlanLimits(), P_S, eye).ok
    landing = PlanLimits(landing_radius_mm=1.0, landing_clearance_mm=-0.01)
    rep = validate_plan(plan, DT, landing, P_S, eye)
    assert rep.ok, rep.reasons
    # but a deeper landing is still refused, even one less deep than a negative landing_clearance_mm
    for beyond in (0.05, 0.005):  # the goal this far into the retina
        rep = validate_plan(plan, DT, landing, P_S, _sphere(GOAL - (12.0 + beyond) * n, 12.0))
        assert not rep.ok and "retina clearance" in rep.reasons[0], beyond


def test_non_finite_and_unconverged_plans_are_refused(ref100) -> None:  # type: ignore[no-untyped-def]
    _, _, plan = ref100
    X = plan.X.copy()
    X[40, 13] = np.nan
    rep = validate_plan(dataclasses.replace(plan, X=X), DT, PlanLimits(), P_S, EYE)
    assert not rep.ok and len(rep.reasons) == 1 and "non-finite" in rep.reasons[0]
    pb, x0 = reference(100)
    early = solve(pb, x0, config=DDPConfig(max_iterations=2))
    rep = validate_plan(early, DT, PlanLimits(), P_S, EYE)
    assert not rep.ok and any("max_iterations" in r for r in rep.reasons)


def _ellipsoid_distance(q: np.ndarray, r: np.ndarray) -> float:
    """Exact distance from q (ellipsoid axes) to the surface of diag(r): the foot is x_i = r_i² q_i/(r_i² + t)
    with t the root of Σ (r_i q_i/(r_i² + t))² = 1 (t < 0 inside, > 0 outside)."""

    def g(t: float) -> float:
        return float(np.sum((r * q / (r * r + t)) ** 2) - 1.0)

    lo = -(np.min(r) ** 2) * (1 - 1e-12) if g(0.0) < 0 else 0.0
    hi = 0.0 if g(0.0) < 0 else 1e4
    t = brentq(g, lo, hi, xtol=1e-14)
    return float(np.linalg.norm(q - r * r * q / (r * r + t)))


def test_ellipsoid_clearance_never_overstates_the_true_distance() -> None:
    rng = np.random.default_rng(0)
    w = np.array([0.3, -0.2, 0.4])
    th = np.linalg.norm(w)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / th
    V = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    radii = np.array([11.0, 12.0, 13.5])
    c = np.array([0.5, 0.0, -0.3])
    ell = EllipsoidFit(c, V, radii, np.ones(1, bool), 0.0, 0)
    P = c + rng.uniform(-14, 14, size=(300, 3))
    Q = (P - c) @ V
    inside = np.linalg.norm(Q / radii, axis=1) < 1
    true = np.array([_ellipsoid_distance(q, radii) for q in Q]) * np.where(inside, 1.0, -1.0)
    bound = signed_clearance(P, ell)
    assert np.all(bound <= true + 1e-9)
    # and no looser than the eye's eccentricity makes it: within r_min/r_max of the truth inside,
    # r_max/r_min outside
    q = radii.min() / radii.max()
    assert np.all(bound[inside] >= q * true[inside] - 1e-9)
    assert np.all(bound[~inside] >= true[~inside] / q - 1e-9)
    # exact for a sphere
    s = _sphere(c, 12.0)
    assert np.allclose(signed_clearance(P, s), 12.0 - np.linalg.norm(P - c, axis=1))


def test_an_ellipsoid_estimate_is_checked_like_a_sphere(ref100) -> None:  # type: ignore[no-untyped-def]
    _, _, plan = ref100
    round_eye = EllipsoidFit(np.zeros(3), np.eye(3), np.full(3, 12.0), np.ones(1, bool), 0.0, 0)
    a = validate_plan(plan, DT, PlanLimits(), P_S, round_eye)
    assert a.ok and a.metrics["min_clearance_mm"] == pytest.approx(EYE.radius - 7.0)
    flat = EllipsoidFit(np.zeros(3), np.eye(3), np.array([7.05, 12.0, 12.0]), np.ones(1, bool), 0.0, 0)
    rep = validate_plan(plan, DT, PlanLimits(), P_S, flat)  # the start is 0.05 mm from its x-pole
    assert not rep.ok and "retina clearance" in rep.reasons[0]


def test_limits_are_validated() -> None:
    with pytest.raises(ValueError):
        PlanLimits(max_speed_mm_s=0.0)
    with pytest.raises(ValueError):
        PlanLimits(min_clearance_mm=0.1, landing_clearance_mm=0.2)


def test_a_plan_may_leave_from_contact_only_by_moving_away(ref100) -> None:  # type: ignore[no-untyped-def]
    _, _, plan = ref100
    n = (GOAL - P0) / np.linalg.norm(GOAL - P0)
    away = _sphere(P0 + 12.0 * n, 12.0)  # the start touches this retina; the plan heads into the eye
    assert not validate_plan(plan, DT, PlanLimits(), P_S, away).ok
    assert validate_plan(plan, DT, PlanLimits(start_radius_mm=1.0), P_S, away).ok
    graze = _sphere(P0 - 12.0 * n, 12.0)  # the same start on a retina the plan would cut through
    rep = validate_plan(plan, DT, PlanLimits(start_radius_mm=1.0), P_S, graze)
    assert not rep.ok and "retina clearance" in rep.reasons[0]


def test_a_plan_may_start_off_a_moved_port_only_if_it_recovers(ref100) -> None:  # type: ignore[no-untyped-def]
    """The eye moved the port 0.1 mm under the tool: a replan starts with that sclera error. It may, if the
    error falls back within the limit over the recovery nodes; the old plan, which ignores the move, not."""
    from planning.problems import reach_problem

    problem, x0, old = ref100
    port = P_S + np.array([0.0, 0.1, 0.0])
    fixed = solve(reach_problem(problem.dynamics, 100, GOAL, port), x0, config=DDPConfig(max_iterations=300))
    strict, lenient = PlanLimits(), PlanLimits(sclera_recovery_nodes=20)
    rep = validate_plan(fixed, DT, strict, port, EYE)
    assert not rep.ok and "sclera error" in rep.reasons[0] and "node 0" in rep.reasons[0]
    assert validate_plan(fixed, DT, lenient, port, EYE).ok
    rep = validate_plan(old, DT, lenient, port, EYE)
    assert not rep.ok and "sclera error" in rep.reasons[0]
    with pytest.raises(ValueError):
        PlanLimits(sclera_recovery_nodes=-1)


def test_a_plan_stretched_by_its_rate_excess_keeps_within_the_rate_limits() -> None:
    # the reference flight (10.8 mm) in 0.4 s at the robot's step, against limits it breaks in each rate
    dyn = RigidBodyDynamics(mass=1.0, inertia=(0.2, 1.0, 1.0), dt=DT)
    x0 = pack_state(P0, np.eye(3))
    fast = solve(reach_problem(dyn, 40, GOAL, P_S), x0)
    m = validate_plan(fast, DT, PlanLimits(), P_S).metrics
    limits = dataclasses.replace(
        PlanLimits(),
        max_speed_mm_s=m["max_speed_mm_s"] / 1.5,
        max_angular_speed=m["max_angular_speed"] / 2.0,
        max_accel_mm_s2=m["max_accel_mm_s2"] / 3.0,
    )
    rep = validate_plan(fast, DT, limits, P_S)
    assert not rep.ok and len(rep.reasons) == 3
    s = rate_excess(rep, limits)
    assert s == pytest.approx(2.0)  # the angular speed asks most: 2, against 1.5 and √3
    slow = validate_plan(
        solve(reach_problem(dyn, math.ceil(40 * s * RATE_MARGIN), GOAL, P_S), x0), DT, limits, P_S
    )
    assert slow.ok and rate_excess(slow, limits) <= 1.0
    assert rate_excess(validate_plan(fast, DT, PlanLimits(), P_S), PlanLimits()) <= 1.0
    assert rate_excess(dataclasses.replace(rep, metrics={}), limits) == 0.0  # a plan that was not finite
