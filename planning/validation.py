"""The last check before anything moves: a plan is refused, with every reason, unless it keeps the shaft
through the sclera port, stays clear of the estimated retina, respects speed and acceleration limits and
is finite throughout."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planning.costs import ScleraRCM
from planning.ddp import DDPResult, DDPStatus
from planning.fitting import EllipsoidFit, SphereFit
from planning.lie import Array, rotations, tool_axes


@dataclass(frozen=True)
class PlanLimits:
    """Limits in mm, s, rad. Clearance is the tip's distance inside the retina surface. Within
    ``landing_radius_mm`` of the plan's final tip (a navigation landing) the clearance needed falls linearly
    with the distance to that tip, from ``min_clearance_mm`` down to 0 at the tip: a landing may reach the
    surface there and nowhere else, and never go into it. ``landing_clearance_mm`` floors the ramp: a value
    above 0 keeps that clearance even at the tip (a hover); at or below 0, the default, it never binds (a
    negative value does not allow contact depth). Likewise
    within ``start_radius_mm`` of the start the clearance needed rises from the start's own clearance to
    ``min_clearance_mm``: a plan may leave from contact, but only by moving away from the wall. A plan that
    starts with more sclera error than ``max_sclera_mm`` (the moving eye took the port along) must bring it
    within the limit, falling linearly over ``sclera_recovery_nodes`` nodes, and never exceed its start
    value; 0 refuses such a start."""

    max_sclera_mm: float = 0.05
    min_clearance_mm: float = 0.1
    landing_radius_mm: float = 0.0
    landing_clearance_mm: float = -0.02
    start_radius_mm: float = 0.0  # > 0: a plan may leave from closer than min_clearance (e.g. from contact)
    sclera_recovery_nodes: int = 0
    max_speed_mm_s: float = 40.0
    max_angular_speed: float = 2.0  # rad/s
    max_accel_mm_s2: float = 400.0
    max_insertion_mm: float = (
        27.0  # the tip never deeper past the port along its axis than an adult eye is long
    )
    require_converged: bool = True

    def __post_init__(self) -> None:
        pos = [self.max_sclera_mm, self.max_speed_mm_s, self.max_angular_speed, self.max_accel_mm_s2]
        pos.append(self.max_insertion_mm)
        if (
            min(pos) <= 0
            or min(self.landing_radius_mm, self.start_radius_mm, self.sclera_recovery_nodes) < 0
            or self.landing_clearance_mm > self.min_clearance_mm
        ):
            raise ValueError(f"limits must be positive and landing_clearance ≤ min_clearance: {self}")


@dataclass(frozen=True)
class ValidationReport:
    ok: bool
    reasons: tuple[str, ...]
    metrics: dict[str, float] = field(default_factory=dict)


def signed_clearance(P: Array, retina: SphereFit | EllipsoidFit) -> Array:
    """Distance of each point P (K, 3) inside the retina surface (negative outside), in mm.

    Exact for a sphere. For an ellipsoid with normalized radius s = ‖diag(1/r)Vᵀ(p − c)‖ it is (1 − s)·r_min
    inside and (1 − s)·r_max outside: never more than the true clearance (a ball of radius (1 − s)r_min about
    p lies inside the ellipsoid), so validation errs on the safe side."""
    P = np.atleast_2d(np.asarray(P, dtype=float))
    if isinstance(retina, SphereFit):
        return np.asarray(retina.radius - np.linalg.norm(P - retina.centre, axis=1))
    q = (P - retina.centre) @ retina.axes / retina.radii
    s = np.linalg.norm(q, axis=1)
    return np.where(s <= 1.0, (1.0 - s) * retina.radii.min(), (1.0 - s) * retina.radii.max())


def validate_plan(
    plan: DDPResult,
    dt: float,
    limits: PlanLimits,
    sclera_point: Array,
    retina: SphereFit | EllipsoidFit | None = None,
) -> ValidationReport:
    """Check the plan's states X (N+1, 18) and controls about ``sclera_point``, (3,) or one per node (N+1,
    3) where a moving eye will have taken it; ``retina`` None skips the clearance check (a plan made before
    the eye is localized). Returns ok and every reason for refusal, with the metrics."""
    reasons: list[str] = []
    metrics: dict[str, float] = {}
    X, U = plan.X, plan.U
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U)) and np.all(np.isfinite(plan.K))):
        return ValidationReport(False, ("plan contains non-finite numbers",), metrics)
    if plan.status in (DDPStatus.NON_FINITE, DDPStatus.DIVERGED) or (
        limits.require_converged and plan.status is not DDPStatus.CONVERGED
    ):
        reasons.append(f"solver status is {plan.status.value}")

    sclera = np.linalg.norm(ScleraRCM(np.asarray(sclera_point, dtype=float)).residual(X, U), axis=1)
    metrics["max_sclera_mm"] = float(sclera.max())
    allowed = np.full(len(X), limits.max_sclera_mm)
    if limits.sclera_recovery_nodes > 0 and sclera[0] > limits.max_sclera_mm:
        f = np.clip(1.0 - np.arange(len(X)) / limits.sclera_recovery_nodes, 0.0, 1.0)
        allowed = limits.max_sclera_mm + (sclera[0] + 1e-6 - limits.max_sclera_mm) * f
    if np.any(sclera > allowed):
        k = int(np.argmax(sclera - allowed))
        reasons.append(f"sclera error {sclera[k]:.4f} mm at node {k} exceeds {allowed[k]:.4f} mm")
    depth = np.einsum("ki,ki->k", tool_axes(X), X[:, 0:3] - sclera_point)
    metrics["min_insertion_mm"] = float(depth.min())
    if depth.min() <= 0:
        reasons.append("the tip leaves the eye: it is behind the sclera port along the tool axis")
    metrics["max_insertion_mm"] = float(depth.max())
    if depth.max() > limits.max_insertion_mm:
        reasons.append(
            f"the tip {depth.max():.2f} mm past the sclera port along the tool axis is deeper than any eye "
            f"({limits.max_insertion_mm} mm)"
        )

    if retina is not None:
        clear = signed_clearance(X[:, 0:3], retina)
        need = np.full(len(X), limits.min_clearance_mm)
        if limits.landing_radius_mm > 0.0:
            # a ramp: the closer a node is to the landing point, the closer to the wall it may come
            s = np.linalg.norm(X[:, 0:3] - X[-1, 0:3], axis=1) / limits.landing_radius_mm
            need = np.clip(limits.min_clearance_mm * s, limits.landing_clearance_mm, limits.min_clearance_mm)
        if limits.start_radius_mm > 0.0:
            s0 = np.clip(np.linalg.norm(X[:, 0:3] - X[0, 0:3], axis=1) / limits.start_radius_mm, 0.0, 1.0)
            c0 = min(float(clear[0]), limits.min_clearance_mm) - 1e-3
            need = np.minimum(need, c0 + (limits.min_clearance_mm - c0) * s0)
        metrics["min_clearance_mm"] = float(clear.min())
        bad = np.flatnonzero(clear < need)
        if bad.size:
            k = int(bad[np.argmin(clear[bad] - need[bad])])
            reasons.append(f"retina clearance {clear[k]:.4f} mm at node {k} is below {need[k]} mm")

    speed = np.linalg.norm(X[:, 12:15], axis=1)
    wspeed = np.linalg.norm(X[:, 15:18], axis=1)
    v_world = np.einsum("kij,kj->ki", rotations(X), X[:, 12:15])
    accel = np.linalg.norm(np.diff(v_world, axis=0), axis=1) / dt
    metrics.update(
        max_speed_mm_s=float(speed.max()),
        max_angular_speed=float(wspeed.max()),
        max_accel_mm_s2=float(accel.max()) if accel.size else 0.0,
    )
    if speed.max() > limits.max_speed_mm_s:
        reasons.append(f"tip speed {speed.max():.2f} mm/s exceeds {limits.max_speed_mm_s} mm/s")
    if wspeed.max() > limits.max_angular_speed:
        reasons.append(f"angular speed {wspeed.max():.3f} rad/s exceeds {limits.max_angular_speed} rad/s")
    if accel.size and accel.max() > limits.max_accel_mm_s2:
        reasons.append(f"tip acceleration {accel.max():.1f} mm/s² exceeds {limits.max_accel_mm_s2} mm/s²")
    return ValidationReport(not reasons, tuple(reasons), metrics)


# a plan made again over a longer time to keep within its rate limits takes this much more than the stretch
# they ask (``rate_excess``): the solver's profile over the longer time is not exactly the first one stretched
RATE_MARGIN = 1.1


def rate_excess(report: ValidationReport, limits: PlanLimits) -> float:
    """How many times longer a plan would have to take for its speed, angular speed and acceleration to keep
    within ``limits``: a rest-to-rest flight stretched in time by s has its speeds divided by s and its
    accelerations by s². At most 1 where they keep within them (or the plan was not finite)."""
    m = report.metrics
    if "max_speed_mm_s" not in m:
        return 0.0
    return max(
        m["max_speed_mm_s"] / limits.max_speed_mm_s,
        m["max_angular_speed"] / limits.max_angular_speed,
        math.sqrt(m["max_accel_mm_s2"] / limits.max_accel_mm_s2),
    )
