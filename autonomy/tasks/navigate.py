"""Navigate: fly to the retina point at a clicked pixel and land on it, or hover above it.

The paper's Algorithm 2: receding replans at the perception rate, each from the tool to the newest fused
estimate of the goal at the nominal speed, so the tool slows as it closes in and lands on estimates made
near the goal, where the network is sharpest. Within ``freeze_depth_mm`` of it in depth (and
``freeze_reach_mm`` in 3-D) the goal freezes and the last stretch is flown as planned. A landing brakes
evenly (``land_decel_mm_s2``) and on the network alone commits to contact only on an estimate sharper than
``land_spread_mm``; less certain, the tool rests at a standoff short of the goal and keeps looking. A
landing that commits to contact takes its depth from the network's fused with where the needle's shadow
meets its tip (``contact.py``), and stops, refused, where the two disagree.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from autonomy.perception import Estimate
from autonomy.robot import Robot
from autonomy.tasks import working
from autonomy.tasks.contact import ShadowContact
from autonomy.tasks.fusion import fuse, off_sphere, short_of, spread
from autonomy.tasks.records import TaskFault, TaskRecord, TaskRefused
from planning.ddp import shift_warm_start
from planning.fitting import SphereFit
from planning.lie import Array, unpack_state

if TYPE_CHECKING:
    from collections.abc import Callable

    from autonomy.tasks.runner import PointTracker, TaskRunner

SOLVER_REACH_MM = 1e-3  # how far past its aim a plan's last node may end (the solver's tolerance: 1e-5)


class RidingPixels:
    """Clicked retina points followed by the sclera port's travel instead of through the image
    (``EyeMotionConfig.navigate_port_motion``): the port rides on the eye, which the stage translates, so
    each point is where the port's shift since the click took it, and its pixel is the shifted point's.
    That needs the point's depth only roughly (the microscope is 150 mm above the eye: 1 mm of depth
    changes its scale by 0.7 %, 0.05 px on a 0.3 mm shift). ``update`` mirrors ``PixelTracker.update``."""

    def __init__(self, robot: Robot, uv: Array, project: Callable[[Array], Array]) -> None:
        self.robot, self.clicked = robot, np.atleast_2d(np.asarray(uv, float)).copy()
        self.project = project  # the runner's calibration (``TaskRunner.project``)
        self.port = robot.sclera_point().copy()
        self.points: Array | None = None  # (K, 3) the points where they were at the click

    def shift(self) -> Array:
        """How far the port, and with it every point, has moved since the click (3,)."""
        return np.asarray(self.robot.sclera_point() - self.port, float)

    def see(self, world: Array) -> None:
        """Estimates (K, 3) of the points, made now: the depths the pixels follow by (the first finite)."""
        if self.points is None and np.all(np.isfinite(world)):
            self.points = np.asarray(world, float) - self.shift()

    def update(self, frame: NDArray[np.uint8] | None = None) -> tuple[Array, NDArray[np.bool_]]:
        """The points' pixels now, every one found (no frame is needed)."""
        s, found = self.shift(), np.ones(len(self.clicked), bool)
        if not np.any(s):
            return self.clicked.copy(), found
        if self.points is None:
            raise RuntimeError("a riding pixel moved before its point was seen")
        P = self.project(np.vstack([self.points, self.points + s]))
        K = len(self.clicked)
        return self.clicked + (P[K:] - P[:K]), found


def approach_nodes(run: TaskRunner, d: float, landing: bool) -> int:
    """Nodes of a plan over distance d at the nominal speed; a landing's at least those of braking evenly
    at ``land_decel_mm_s2`` from d to rest."""
    cfg = run.cfg
    n = run.horizon(d, cfg.flight.speed_mm_s)
    if landing and cfg.landing.land_decel_mm_s2 > 0:
        t = math.sqrt(2.0 * d / cfg.landing.land_decel_mm_s2)
        n = min(max(n, math.ceil(t / run.robot.config.dt)), cfg.flight.max_nodes)
    return n


def receding_horizon(run: TaskRunner, goal: Array, x: Array, landing: bool) -> int:
    """Nodes of a replan from state x to ``goal``: the nominal speed's duration, but short enough that the
    least-effort flight does not overshoot. Arriving at rest after T from distance d at speed v towards
    the goal passes the goal when v·T > 3d (the cubic of a double integrator); the retina lies just beyond
    the goal, so T ≤ 2 d / v, which makes the least-effort flight an even deceleration (far below the
    acceleration limit there)."""
    p, R, v, _ = unpack_state(x)
    to_goal = goal - p
    d = float(np.linalg.norm(to_goal))
    n = approach_nodes(run, d, landing)
    v_to = float((R @ v) @ to_goal) / max(d, 1e-12)
    if v_to > 0:
        n = min(n, max(run.cfg.flight.min_landing_nodes, int(2.0 * d / v_to / run.robot.config.dt)))
    return n


def stage_point(run: TaskRunner, est: Estimate, p: Array) -> Array | None:
    """Where to close in to from tip p on an estimate too uncertain to land on: on the line to it,
    ``standoff_spreads`` spreads short of it (an estimate that much too deep still leaves the tip above
    the retina) and at most ``stage_fraction`` of the way; None for a step below ``min_stage_mm``."""
    cfg = run.cfg.landing
    g = est.world[0]
    L = float(np.linalg.norm(g - p))
    standoff = max(cfg.standoff_spreads * spread(est), (1.0 - cfg.stage_fraction) * L)
    if L - standoff < cfg.min_stage_mm:
        return None
    return short_of(g, p, standoff)


def first_estimate(
    run: TaskRunner,
    rec: TaskRecord,
    uv: Array,
    tracker: PointTracker | None,
    max_stages: int,
    under_tip: bool = False,
    looked: Estimate | None = None,
) -> tuple[Estimate, Array, int]:
    """The first estimate of the clicked point certain enough to fly on, closing in on it in up to
    ``max_stages`` stages while it is not; with the pixel where it was seen and the stages flown.
    ``under_tip``: the tool rests over the point, so the shaft's mask (off there by the calibration's
    error) is not asked whether it hides it; ``looked``: its estimate from this frame, already made."""
    if not under_tip:
        run.check_off_the_needle(uv)
    est = run.perceive(rec, uv) if looked is None else looked
    if isinstance(tracker, RidingPixels):
        tracker.see(est.world)
    stages = 0
    while stages < max_stages and np.all(np.isfinite(est.world)) and not run.good(est):
        run.check_fresh(est)
        if run.current_eye() is None:
            working.check_on_known(
                run, est.world
            )  # never closed in on a depth the known retina says is wrong
        point = stage_point(run, est, run.robot.state()[0:3])
        if point is None:
            break
        uv = run.close_in(rec, point, tracker, uv)
        run.check_stop()
        stages += 1
        run.check_off_the_needle(uv)
        est = run.perceive(rec, uv)
    run.require_usable(est, "the clicked pixel" + (f" after closing in {stages}×" if stages else ""))
    return est, uv, stages


class Navigation:
    """One flight to the retina point at pixel uv (1, 2): a landing, or with ``hover_mm`` > 0 a rest that
    far above it (world z is up, towards the microscope: the survey's stations). ``max_stages`` overrides
    ``approach_stages``; ``under_tip``: the tool rests over uv (transit's last hop); ``looked``: uv's
    estimate from this frame, already made (transit's first look). Its state is what every replan reads:
    the estimates fused so far, the localized eye's prior, whether a network estimate has vouched for the
    goal, and the goal flown to."""

    def __init__(
        self,
        run: TaskRunner,
        rec: TaskRecord,
        uv: Array,
        hover_mm: float = 0.0,
        max_stages: int | None = None,
        under_tip: bool = False,
        looked: Estimate | None = None,
    ) -> None:
        self.runner, self.rec, self.uv, self.hover_mm, self.max_stages = run, rec, uv, hover_mm, max_stages
        self.under_tip, self.looked = under_tip, looked
        motion = run.cfg.eye_motion
        # the clicked point rides on the port as the eye moves (None: image-tracked or not followed)
        self.riding = (
            RidingPixels(run.robot, uv, run.project)
            if motion.navigate_port_motion and motion.tracker is not None
            else None
        )
        self.eye = run.current_eye()
        self.landing = hover_mm == 0  # not a hover: braked, and checked against a localized eye
        # a landing on a localized eye: the sphere is an estimate too, and uncertain ones are left out
        self.on_eye = self.eye is not None and run.cfg.landing.eye_prior_mm > 0 and self.landing
        # a landing on the network alone: it commits to contact only on a sharp enough estimate
        self.careful = self.landing and not self.on_eye and run.cfg.landing.land_spread_mm > 0
        self.prior: tuple[Array, float] | None = None  # the localized sphere's point, as an estimate
        self.fused: list[tuple[Estimate, Array]] = []  # each held as of the click, with its pixel then
        self.vouched = False  # a network estimate was fused
        self.start = np.zeros(3)  # where the tip set out, as of the click
        self.ahead = np.zeros(3)  # the goal flown to (led to the plan's end on a moving eye)
        self.aimed = np.zeros(3)  # where the plan flying ends (the goal, short of it, or moved by the shadow)
        self.shadow = ShadowContact(run) if self.landing else None  # the shadow meeting the tip

    # ------------------------------------------------------------------ the goal as of the click, and now
    def travel(self) -> Array:
        """How far the eye has taken the clicked point since the click (riding; else zero)."""
        return np.zeros(3) if self.riding is None else self.riding.shift()

    def held(self, e: Estimate) -> Estimate:
        """An estimate of the point where it was at the click."""
        return dataclasses.replace(e, world=e.world - self.travel()) if self.riding is not None else e

    def fuse(self) -> tuple[Array, float]:
        """The fused goal where the eye has taken it now, and its spread: the estimates (and the prior) are
        held as of the click, so those made as a moving eye carried the point fuse."""
        at_click = None if self.prior is None else (self.prior[0] - self.travel(), self.prior[1])
        g, s = fuse([e for e, _ in self.fused], self.runner.cfg.fusion, at_click)
        return g + self.travel(), s

    def led(self, goal: Array, nodes: int) -> Array:
        """Where a riding goal is when a plan of ``nodes`` ends (``lead_s``), at the port's speed."""
        if self.riding is None:
            return goal
        return goal + self.runner.port_ahead(nodes * self.runner.robot.config.dt)

    # ------------------------------------------------------------------ where to fly, and on what wall
    def standoff(self, newest: Estimate) -> float:
        """How far short of the goal a landing on the network alone stays, along the line from the start:
        0 on a certain enough newest estimate, else ``standoff_spreads`` of its spread. An estimate that
        much too deep along the line leaves the tip short of it."""
        cfg = self.runner.cfg.landing
        s = spread(newest)
        return cfg.standoff_spreads * s if self.careful and s > cfg.land_spread_mm else 0.0

    def aim_at(self, goal: Array, newest: Estimate, shadowed: bool = True) -> Array:
        """Where to fly: the goal, or ``hover_mm`` above it; short of it on the line from the start, as the
        network's training approaches come in, by ``eye_standoff_mm`` on the sphere alone and by the
        standoff of an estimate too uncertain to land on. A landing that commits to contact moves in depth
        toward the height where the needle's shadow meets its tip, once fitted (``shadowed``)."""
        short = self.standoff(newest) if self.vouched else self.runner.cfg.landing.eye_standoff_mm
        start = self.start + self.travel()
        aim = short_of(goal, start, short) + np.array([0.0, 0.0, self.hover_mm])
        if shadowed and self.shadow is not None and short == 0:
            # weighed by the newest estimate's spread: the fused one would count estimates that err alike as
            # independent (exact perception's, 0, keeps its own depth)
            return self.shadow.aim(aim, spread(newest), self.travel())
        return aim

    def check_shadow(self, goal: Array, newest: Estimate) -> None:
        """Property: a landing whose shadow meets the tip more than ``shadow_sigmas`` of their spreads from
        the network's depth stops where it is: one of the two is wrong."""
        if self.shadow is None:
            return
        net = self.aim_at(goal, newest, False) - self.travel()
        apart = self.shadow.apart(float(net[2]), spread(newest))
        limit = self.runner.cfg.landing.shadow_sigmas
        if apart > limit:
            self.runner.robot.hold()
            assert self.shadow.check is not None
            dz = self.shadow.check[0] - float(net[2])
            raise TaskRefused(
                f"the needle's shadow meets its tip {dz:+.2f} mm in depth from "
                f"the network's estimate of the goal, {apart:.1f} spreads apart (limit {limit}): one of the "
                "two is wrong; stopped, confirm the goal"
            )

    def too_uncertain_to_land(self, newest: Estimate, what: str) -> TaskRefused:
        return TaskRefused(
            f"the prediction's uncertainty near the goal, {spread(newest):.3f} mm, is "
            f"above {self.runner.cfg.landing.land_spread_mm} mm for a landing: {what} (a standoff of "
            f"{self.standoff(newest):.2f} mm); localize the eye (a landing on it is checked against the "
            "sphere), or confirm the goal"
        )

    def wall(self, aim: Array, now: SphereFit | None) -> SphereFit | None:
        """The retina a plan to ``aim`` is validated on, the sphere ``now`` where the eye is: on the
        localized eye a landing may go as deep as its aim (its goal fused from estimates within
        ``eye_outlier_mm`` of the sphere and the sphere's point, moved in depth toward the shadow's contact),
        and a micron beyond: the plan's last node reaches its aim only to the solver's tolerance, either
        side."""
        if now is None or not self.on_eye:
            return self.eye
        reach = float(np.linalg.norm(aim - now.centre)) + SOLVER_REACH_MM
        return dataclasses.replace(now, radius=max(now.radius, reach))

    def wall_now(self) -> SphereFit | None:
        """The wall for the aim flown to, where the eye is now."""
        return self.wall(self.aimed, self.runner.current_eye() if self.on_eye else None)

    # ------------------------------------------------------------------ estimates
    def vouches(self, est: Estimate, eye: SphereFit | None) -> bool:
        """An estimate is fused: certain enough and, on a localized eye, within ``eye_outlier_mm`` of it."""
        if not self.runner.good(est):
            return False
        return eye is None or off_sphere(est.world[0:1], eye)[0] <= self.runner.cfg.landing.eye_outlier_mm

    def eye_prior(self, eye: SphereFit, uv: Array, near: Array) -> tuple[Array, float]:
        """The localized sphere's point seen at pixel uv (2,), searched for from ``near`` (the last one, or
        an estimate), as an estimate of the goal with its spread."""
        q = self.runner.sphere_point(eye, uv, near)
        if q is None:
            raise TaskRefused(f"pixel ({uv[0]:.0f}, {uv[1]:.0f}) does not see the localized retina")
        return q, self.runner.cfg.landing.eye_prior_mm

    # ------------------------------------------------------------------ the flight
    def run(self) -> dict[str, Any]:
        run, rec, uv, hover_mm = self.runner, self.rec, self.uv, self.hover_mm
        cfg, robot = run.cfg, run.robot
        riding, eye, on_eye, landing = self.riding, self.eye, self.on_eye, self.landing
        tracker: PointTracker | None = riding or run.make_tracker(uv)
        if on_eye:
            assert eye is not None
            run.check_off_the_needle(uv)
            est, stages = run.perceive(rec, uv), 0
            run.check_fresh(est)
            if run.good(est):  # sure of a goal far off the sphere: one of the two is wrong, ask
                run.check_on_retina(est.world)
        else:
            stages_max = cfg.landing.approach_stages if self.max_stages is None else self.max_stages
            est, uv, stages = first_estimate(run, rec, uv, tracker, stages_max, self.under_tip, self.looked)
            run.check_fresh(est)
            run.check_on_retina(est.world)
            if eye is None:
                working.check_on_known(run, est.world)
        self.prior = self.eye_prior(eye, uv[0], est.world[0]) if on_eye and eye is not None else None
        if riding is not None:  # the depth its pixel follows by: the first estimate, else the sphere's point
            riding.see(est.world[0:1])
            if self.prior is not None:
                riding.see(self.prior[0][None])

        if not on_eye or self.vouches(est, eye):
            self.fused.append((self.held(est), uv[0].copy()))
        self.vouched, skipped = bool(self.fused), 1 - len(self.fused)  # estimates left out
        goal, sigma = self.fuse()
        goal_then = goal - self.travel()  # as of the click
        goal0 = goal_then.copy()  # the drift guard counts perception's drift, not the eye's travel
        # as of the click (staging may have flown while the eye moved)
        self.start = robot.state()[0:3] - self.travel()

        # no nearer to look from: do not move
        if 0 < self.standoff(est) >= float(np.linalg.norm(goal - self.start - self.travel())):
            raise self.too_uncertain_to_land(est, "not moved, the tip is that near the estimate already")

        x = robot.state()
        N = approach_nodes(run, float(np.linalg.norm(self.aim_at(goal, est) - x[0:3])), landing)
        limits = cfg.flight.limits
        # the goal flown to: as it is now for the first plan, led by the replans
        self.ahead = goal
        aim, port = self.aim_at(self.ahead, est), robot.sclera_point()
        self.aimed = aim
        plan = run.plan_reach(rec, N, aim, x, None, "reach", limits, self.wall(aim, eye))
        k, frozen, n_est, flown, looks = 0, False, 1, 0, 0
        while k < plan.U.shape[0]:
            steps = min(cfg.flight.replan_every, plan.U.shape[0] - k)
            run.execute(rec, plan, k, k + steps)
            k, flown = k + steps, flown + steps
            if not frozen and flown * robot.config.dt > cfg.flight.max_navigate_s:
                raise TaskFault(
                    "timeout",
                    f"not within {cfg.landing.freeze_depth_mm} mm of the goal in depth and "
                    f"{cfg.landing.freeze_reach_mm} mm in 3-D after {cfg.flight.max_navigate_s} s",
                )
            remaining = plan.U.shape[0] - k
            if self.shadow is not None and riding is not None:  # the goal's pixel, for the shadow's patch
                uv, _ = riding.update()
            shadow_moved = self.shadow is not None and self.shadow.see(uv[0], self.travel())
            if shadow_moved:
                self.check_shadow(goal_then + self.travel(), est)
            if remaining == 0:
                continue
            if frozen:  # the goal is frozen, but the shaft keeps to the port the moving eye takes along
                if riding is not None:  # and the goal rides on the eye as well, led to the plan's end
                    goal = goal_then + self.travel()
                    self.ahead = self.led(goal, remaining)
                    aim = self.aimed = self.aim_at(self.ahead, est)
                if shadow_moved:  # the contact the shadow fits moved the aim: replanned to it
                    x = robot.state()
                    aim = self.aimed = self.aim_at(self.ahead, est)
                    n = receding_horizon(run, aim, x, landing)
                    warm, port = shift_warm_start(plan, k, n), robot.sclera_point()
                    plan, k = run.plan_reach(rec, n, aim, x, warm, "shadow", limits, self.wall_now()), 0
                    continue
                plan, k, port = run.follow_port(rec, plan, k, port, aim, "port", limits, self.wall_now)
                continue
            if tracker is not None:  # the clicked point where the moving eye has taken it
                uv, _ = tracker.update(robot.camera().image)
            est = run.perceive(rec, uv)
            if not on_eye and not run.good(est):  # flying on would aim at a goal the newest frame no
                robot.hold()  # longer vouches for
                raise TaskRefused(
                    f"prediction uncertainty {float(np.max(est.spread)):.3f} mm above "
                    f"{cfg.guards.max_spread_mm} mm in flight: stopped, confirm the goal"
                )
            run.check_fresh(est)
            if eye is None:
                working.check_on_known(run, est.world, brake=True)
            # fusing assumes one target: estimates from before the image-tracked eye moved it are of a
            # stale position (riding ones are held as of the click)
            if riding is None:
                max_px = cfg.eye_motion.fuse_max_shift_px
                self.fused = [f for f in self.fused if np.linalg.norm(f[1] - uv[0]) <= max_px]
            now = run.current_eye() if on_eye else None  # the sphere where the eye is now
            if now is None or self.vouches(est, now):
                self.fused.append((self.held(est), uv[0].copy()))
                self.vouched = True
            else:
                skipped += 1
            if now is not None and self.prior is not None:  # from the last: a step or none on a still eye
                self.prior = self.eye_prior(now, uv[0], self.prior[0])
            n_est += 1
            goal, sigma = self.fuse()
            goal_then = goal - self.travel()
            shift = float(np.linalg.norm(goal_then - goal0))
            if shift > cfg.fusion.max_goal_shift_mm:
                robot.hold()
                raise TaskRefused(
                    f"the goal estimate moved {shift:.2f} mm during the approach (limit "
                    f"{cfg.fusion.max_goal_shift_mm} mm): perception is not following the retina; stopped, "
                    "confirm the goal"
                )
            self.check_shadow(goal, est)
            x, aim = robot.state(), self.aim_at(goal, est)
            # a landing freezes on depth, once near in 3-D too; a hover may start at its height, so it
            # freezes on distance
            dist = float(np.linalg.norm(aim - x[0:3]))
            gap = dist if hover_mm > 0 else abs(aim[2] - x[2])
            # at a standoff (an estimate too uncertain to land on, or the localized sphere's point with no
            # estimate agreeing yet) the tool never freezes: it keeps looking as it settles within
            # ``freeze_depth_mm`` of it in depth, and is refused below if no frame will do; a frame there may
            # be the first to agree, and the braked landing, arriving slowly, may look last just before it
            at_standoff = self.standoff(est) > 0 or not self.vouched
            if gap < cfg.landing.freeze_depth_mm:
                if at_standoff:
                    looks += 1
                    if looks > cfg.landing.land_looks:
                        break
                elif dist < cfg.landing.freeze_reach_mm:
                    frozen = True
            # near a plan's end a replan is not worth its cost, unless the plan would end off the newest aim
            # (the first estimate to agree with a localized eye's sphere, or the first sharp enough to land
            # on, may come at a standoff, and freeze the goal there: replanned once to it)
            ends_off = float(np.linalg.norm(plan.X[-1, 0:3] - self.aim_at(self.led(goal, remaining), est)))
            if (
                remaining < cfg.flight.min_replan_nodes
                and ends_off <= cfg.landing.freeze_depth_mm
                and not run.braked  # braked by a slow call: replanned from rest
                and not shadow_moved
            ):
                continue
            n = receding_horizon(run, aim, x, landing)
            # A led goal lies off the sphere where the eye is now, as far as the lead's travel crosses it,
            # but on it when the plan ends: the wall checked takes it in (as a localized landing's goal on
            # the sphere's inside)
            self.ahead = self.led(goal, n)
            aim, warm, port = self.aim_at(self.ahead, est), shift_warm_start(plan, k, n), robot.sclera_point()
            self.aimed = aim
            plan, k = run.plan_reach(rec, n, aim, x, warm, "replan", limits, self.wall(aim, now)), 0
        robot.hold()  # at the goal: brake to exactly zero velocity
        goal = goal_then + self.travel()  # where the eye has taken it by now
        if riding is not None:  # and its pixel (a survey looks round it next)
            uv, _ = riding.update()
        run.check_stop()
        if not self.vouched:  # at rest above the sphere's point: no network estimate agreed with it
            raise TaskRefused(
                f"closed in to {cfg.landing.eye_standoff_mm} mm of the localized retina's point, and no "
                f"prediction was within {cfg.guards.max_spread_mm} mm and {cfg.landing.eye_outlier_mm} mm "
                "of the sphere: stopped, confirm the goal or localize again"
            )
        if self.standoff(est) > 0:  # at rest short of an estimate too uncertain to land on
            raise self.too_uncertain_to_land(est, "stopped short of the estimate")
        p = robot.state()[0:3]
        short = float(np.linalg.norm(self.aim_at(goal, est) - p))
        if short > cfg.landing.freeze_depth_mm:  # never reported as a landing (or a hover) where it is not
            raise TaskRefused(
                f"came to rest {short:.2f} mm from the goal's latest estimate: stopped, confirm the goal"
            )
        return {
            "goal": goal.tolist(),
            "goal_sigma_mm": sigma,
            "tip": p.tolist(),
            "frames": n_est,
            "approach_stages": stages,
            "goal_uv": uv[0].tolist(),  # where the clicked point was last seen
            "eye_prior": self.prior is not None,  # the localized sphere was fused in
            "skipped": skipped,  # estimates left out (too uncertain, or too far off the sphere)
            **({} if self.shadow is None else {"shadow": self.shadow.report(self.travel())}),
        }
