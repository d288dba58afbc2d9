"""Follow a vessel: fly through the clicked waypoints at a set hover height above the localized retina.

The waypoints hover over where their pixels' rays meet the localized sphere (``TaskRunner.sphere_point``),
lifted along its normal: over the clicked pixels, whatever the network's sideways error. The network's
points only check the sphere. The eye is localized first where it is not yet, surveying the waypoints too.
The approach comes to rest over the first waypoint; the flight through the others is planned and
validated before anything moves, and neither lands. On a moving eye the sphere and the waypoints move as
the port has (it rides on the eye), each led on to when the tip gets there, and the rest is replanned.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from autonomy.pixel_tracker import PixelTracker
from autonomy.tasks.fusion import hover_points
from autonomy.tasks.localize import localize, survey
from autonomy.tasks.records import TaskRecord, TaskRefused
from planning import costs
from planning.ddp import DDPResult, shift_warm_start
from planning.fitting import SphereFit
from planning.lie import Array
from planning.problems import assign_waypoint_nodes, reach_problem, vessel_problem
from planning.validation import PlanLimits

if TYPE_CHECKING:
    from autonomy.tasks.runner import TaskRunner


@dataclass
class Follow:
    """What a vessel flight was planned on, and last replanned on. Given: every waypoint's pixel (then where
    the tracker last found it), its retina point, the localized sphere and the port, all as they were when
    the flight was planned; the nodes of waypoints 1… counted from the flight's start, the hover height,
    and the hover points (K, 3) it was first planned through. Kept since: the sphere's centre and the port
    at the last replan, and the hover points it was last planned through."""

    uv: Array
    world: Array
    eye: SphereFit
    port0: Array
    nodes: NDArray[np.intp]
    hover_mm: float
    first: Array
    centre: Array = field(init=False)
    port: Array = field(init=False)
    targets: Array = field(init=False)

    def __post_init__(self) -> None:
        self.centre, self.port = self.eye.centre.copy(), self.port0.copy()
        self.targets = self.first.copy()

    def sphere(self) -> SphereFit:
        """The localized sphere moved with the eye since (its centre where the flight last put it)."""
        return dataclasses.replace(self.eye, centre=self.centre)


def fly_vessel(
    run: TaskRunner,
    rec: TaskRecord,
    plan: DDPResult,
    approach: bool,
    f: Follow,
    tracker: PixelTracker | None,
    limits: PlanLimits,
) -> None:
    """Fly the approach (to rest over waypoint 0) or the flight (through the others). Where the eye has
    moved (the port; with a tracker, the waypoints' pixels too), move the fitted sphere and the waypoints
    ahead with it (``_follow_eye``) and replan the rest, validated before it is flown. A still eye flies
    the plan unchanged."""
    cfg, robot = run.cfg, run.robot
    k, done = 0, 0  # steps into the current plan; steps flown since this phase began
    while k < plan.U.shape[0]:
        remaining = plan.U.shape[0] - k
        ahead = np.zeros(len(f.uv), bool)  # the waypoints still to reach
        if approach:
            ahead[0] = True
        else:
            ahead[1:] = f.nodes > done
        if cfg.eye_motion.tracker is not None and remaining >= cfg.flight.min_replan_nodes:
            steps_to = np.array([remaining]) if approach else f.nodes[ahead[1:]] - done  # each one ahead
            W = follow_eye(run, rec, f, tracker, ahead, steps_to.astype(float) * robot.config.dt)
            if W is not None:
                port = run.port_path(remaining)
                if approach:
                    problem = reach_problem(run.dynamics, remaining, W[0], port, cfg.flight.reach)
                else:
                    hover = costs.RetinaHover(
                        f.centre, f.eye.radius, f.hover_mm, band=cfg.vessel.hover_band_mm
                    )
                    nodes = f.nodes[ahead[1:]] - done
                    problem = vessel_problem(
                        run.dynamics, remaining, W, nodes, port, hover, cfg.vessel.weights
                    )
                warm = shift_warm_start(plan, k, remaining)
                label = "approach-replan" if approach else "vessel-replan"
                new = run.plan(
                    rec,
                    problem,
                    robot.state(),
                    warm,
                    label,
                    cfg.flight.ddp if approach else cfg.vessel.vessel_ddp,
                )
                run.validate(rec, new, limits, f.sphere(), port)
                plan, k, remaining = new, 0, new.U.shape[0]
        steps = min(cfg.flight.replan_every, remaining)
        run.execute(rec, plan, k, k + steps)
        k += steps
        done += steps


def follow_eye(
    run: TaskRunner,
    rec: TaskRecord,
    f: Follow,
    tracker: PixelTracker | None,
    ahead: NDArray[np.bool_],
    lead: Array,
) -> Array | None:
    """Hover points of the waypoints ``ahead`` where the eye has taken them (without a tracker, where it
    will have when the tip gets there, ``lead`` seconds from now, one each), or None if it has not moved
    (the port within ``port_replan_mm``, and the tracker's pixels, if it has one, within
    ``fuse_max_shift_px``)."""
    cfg, robot = run.cfg, run.robot
    port = robot.sclera_point()
    # the eye translates, and the port rides on it: the sphere and the waypoints move as it did since
    # the flight was planned (``vessel_port_motion``); else the tracker's pixels, on the sphere moved as
    # the network's view of the waypoints ahead did (the median: robust to one) where it sees them sharply
    shift = port - f.port0
    if tracker is None:
        if np.linalg.norm(port - f.port) <= cfg.flight.port_replan_mm:
            return None
        # Each waypoint goes where the eye's present speed takes it by the time the tip passes, at most
        # one replan and the unreplanned end later: a waypoint passed before the next replan, or in the
        # last nodes, which fly as planned, otherwise lags (0.07 mm at the end of a benchmark flight).
        # The sphere is not led: sideways motion hardly moves the retina under the fundus's waypoints
        W = f.first[ahead] + shift + run.port_ahead(lead)
    else:
        uvs, _ = tracker.update(robot.camera().image, ahead)
        moved = float(np.max(np.linalg.norm(uvs[ahead] - f.uv[ahead], axis=1)))
        if (
            moved <= cfg.eye_motion.fuse_max_shift_px
            and np.linalg.norm(port - f.port) <= cfg.flight.port_replan_mm
        ):
            return None
        est = run.perceive(rec, uvs[ahead])
        run.check_fresh(est)
        world = f.world[ahead] + shift
        if run.good(est):
            world = est.world
            shift = np.median(est.world - f.world[ahead], axis=0)
        f.uv[ahead] = uvs[ahead]
        moved_eye = dataclasses.replace(f.eye, centre=f.eye.centre + shift)
        seen = waypoints_seen(run, moved_eye, uvs[ahead], world)
        W = hover_points(seen, moved_eye.centre, f.eye.radius, f.hover_mm)
    f.centre, f.port = f.eye.centre + shift, port.copy()
    f.targets[ahead] = W
    return W


def waypoints_seen(run: TaskRunner, eye: SphereFit, uv: Array, world: Array) -> Array:
    """The waypoints' retina points (K, 3): where each pixel's ray meets the sphere, searched for from the
    network's point, which stays where no such point is found."""
    seen = [run.sphere_point(eye, u, w) for u, w in zip(uv, world, strict=True)]
    return np.array([w if q is None else q for q, w in zip(seen, world, strict=True)])


def follow_vessel(run: TaskRunner, rec: TaskRecord, uv: Array, hover_mm: float) -> dict[str, Any]:
    """Fly through the waypoints' pixels uv (K, 2) at ``hover_mm`` above the retina."""
    cfg, robot = run.cfg, run.robot
    if uv.ndim != 2 or uv.shape[1] != 2 or len(uv) < 1:
        raise TaskRefused("waypoints must be a (K, 2) list of pixels")
    run.check_off_the_needle(uv)
    clicked_port = robot.sclera_point().copy()  # the eye where the clicked frame showed it
    eye = run.current_eye()
    surveyed: dict[str, Any] | None = None  # a survey's retina estimates and visits, the waypoints' last
    if eye is None:  # the hover height needs the retina: localize, surveying the waypoints if need be
        surveyed = localize(run, rec, extra=uv).get("survey")
    if surveyed is None:
        est = run.perceive(rec, uv)
        run.check_fresh(est)
        if run.good(est) or min(cfg.localize.survey_grid) == 0:
            run.require_usable(est, "a waypoint pixel")
            world = est.world
        else:  # too far to see them sharply from here: hover over each and look from there
            surveyed = survey(run, rec, uv)
    if surveyed is not None:
        first = len(surveyed["retina"]) - len(uv)
        got = surveyed["retina"][first:]
        missing = [k for k, q in enumerate(got) if q is None]
        if missing:
            why = {v["station"] - first: v["reason"] for v in surveyed["visits"] if v["status"] != "done"}
            listed = "; ".join(f"{k}: {why.get(k, 'not reached')}" for k in missing)
            raise TaskRefused(f"waypoints not surveyed: {listed}")
        world = np.array(got, float)
    run.check_on_retina(world)
    # A moving eye has carried the clicked points on since the click (a survey flies a while): seen on
    # the clicked pixels' rays where the eye was then, and moved as the port has since (it rides on the
    # eye). A tracker (``vessel_port_motion`` off) starts from where they are in the frame now
    eye = run.current_eye()  # where the eye is now, after any survey
    assert eye is not None
    travel = robot.sclera_point() - clicked_port
    then = dataclasses.replace(eye, centre=eye.centre - travel)
    seen = waypoints_seen(run, then, uv, world - travel) + travel
    now_uv = run.project(seen) if np.any(travel) else uv
    tracker = None if cfg.eye_motion.vessel_port_motion else run.make_tracker(now_uv)
    c, rho = eye.centre, eye.radius
    W = hover_points(seen, c, rho, hover_mm)  # each at hover height
    clearance = min(cfg.vessel.vessel_min_clearance_mm, 0.5 * hover_mm)
    # the flight never lands: hover clearance all along, no landing or leaving ramps
    limits = dataclasses.replace(
        cfg.flight.limits, min_clearance_mm=clearance, landing_radius_mm=0.0, start_radius_mm=0.0
    )
    # Approach: come to rest at hover height over the first waypoint (the hover term's gate is then
    # on from the first node of the flight, which keeps DDP's Gauss–Newton steps well conditioned).
    x = robot.state()
    N0 = run.horizon(float(np.linalg.norm(W[0] - x[0:3])), cfg.flight.speed_mm_s)
    approach_limits = dataclasses.replace(limits, start_radius_mm=1.0)
    approach = run.plan_reach(rec, N0, W[0], x, None, "approach", approach_limits, eye)
    # Plan (and check) the flight from where the approach comes to rest before anything moves.
    x1 = approach.X[-1].copy()
    x1[12:18] = 0.0
    nodes = np.zeros(0, np.intp)
    flight: DDPResult | None = None
    if len(W) > 1:
        length = float(np.linalg.norm(np.diff(W, axis=0), axis=1).sum())
        N = max(run.horizon(length, cfg.vessel.vessel_speed_mm_s), len(W) - 1)
        nodes = assign_waypoint_nodes(x1[0:3], W[1:], N)
        hover = costs.RetinaHover(c, rho, hover_mm, band=cfg.vessel.hover_band_mm)
        problem = vessel_problem(
            run.dynamics, N, W[1:], nodes, robot.sclera_point(), hover, cfg.vessel.weights
        )
        flight = run.plan(rec, problem, x1, None, "vessel", cfg.vessel.vessel_ddp)
        run.validate(rec, flight, limits, eye, robot.sclera_point())  # flown after the approach
    f = Follow(now_uv.copy(), world.copy(), eye, robot.sclera_point().copy(), nodes, hover_mm, W)
    fly_vessel(run, rec, approach, True, f, tracker, dataclasses.replace(limits, start_radius_mm=1.0))
    start = len(rec.path)
    if flight is not None:
        f.port = f.port0.copy()  # the flight was planned about the port before the approach: replanned
        fly_vessel(run, rec, flight, False, f, tracker, limits)
    robot.hold()
    path = np.array(rec.path)[:, 1:4]
    at = np.vstack([path[start - 1 : start], path[start + nodes - 1]])  # path[i]: the state after step i
    return {
        "waypoints": W.tolist(),
        "nodes": nodes.tolist(),
        "tip_at_waypoints": at.tolist(),
        "planned_waypoints": f.targets.tolist(),  # where the last plan through each put it
        "path_start": start,
        "hover_mm": hover_mm,
    }
