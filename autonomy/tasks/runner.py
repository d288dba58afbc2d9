"""The task runner: one robot, one perception, and the building blocks every task is made of.

It perceives, plans, validates and flies, and checks as it goes: a stale or uncertain estimate, a pixel on
the needle, a goal off the localized retina, a slow call, a tip off its plan. The tasks themselves live
beside it (``navigate``, ``localize``, ``vessel``); each validates every plan before the tool moves and
records what it did (``TaskRecord``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autonomy.calibration import ImageCorrection
from autonomy.perception import Estimate, Perception
from autonomy.pixel_tracker import PixelTracker
from autonomy.robot import Robot
from autonomy.tasks import localize, transit, vessel
from autonomy.tasks.config import TaskConfig
from autonomy.tasks.fusion import certain, off_sphere
from autonomy.tasks.known import KnownRetina
from autonomy.tasks.navigate import RidingPixels
from autonomy.tasks.records import TaskFault, TaskRecord, TaskRefused, TaskStatus, TaskStopped
from planning import costs
from planning.control import PoseHold, TrackingController
from planning.ddp import DDPConfig, DDPResult, WarmStart, shift_warm_start, solve
from planning.dynamics import RigidBodyDynamics
from planning.fitting import SphereFit, SurfaceAnchor
from planning.lie import Array, unpack_state
from planning.problems import reach_problem, vessel_problem
from planning.validation import RATE_MARGIN, PlanLimits, ValidationReport, rate_excess, validate_plan
from sim.simulator import SimFault

PointTracker = PixelTracker | RidingPixels  # follows clicked pixels as the eye moves


StepHook = Callable[[], None]


def refusal(rep: ValidationReport) -> TaskRefused:
    """The refusal of a plan its validation did not pass, with every reason."""
    return TaskRefused("plan refused: " + "; ".join(rep.reasons))


class TaskRunner:
    """Runs tasks on one robot with one perception; ``stop`` is polled every control step and ``on_step``
    called after each (the service publishes state there); ``truth`` (sim only) returns the true
    (clearance, sclera error) of the tool for the record."""

    def __init__(
        self,
        robot: Robot,
        perception: Perception,
        cfg: TaskConfig | None = None,
        stop: Callable[[], bool] | None = None,
        on_step: StepHook | None = None,
        truth: Callable[[], tuple[float, float]] | None = None,
    ) -> None:
        self.robot = robot
        self.perception = perception
        self.cfg = cfg or TaskConfig()
        self.stop = stop or (lambda: False)
        self.on_step = on_step
        self.truth = truth
        rc = robot.config
        self.dynamics = RigidBodyDynamics(mass=rc.mass, inertia=rc.inertia, dt=rc.dt)
        self.eye: SphereFit | None = None  # the latest localization, used to validate clearance
        self.eye_episode = -1
        # the nominal calibration's correction fitted at this episode's latest localization (None: nominal)
        self.correction: tuple[int, ImageCorrection] | None = None
        self.eye_port = np.zeros(3)
        self._known = KnownRetina()  # the retina points the tasks have seen sharply (``known_retina``)
        self._hold = PoseHold(rc.mass, rc.inertia)
        # what ``ride`` keeps: (episode, the state its last step left, where the tip rests and its rotation,
        # the port then)
        self._rest: tuple[int, Array, Array, Array, Array] | None = None
        self.braked = False  # a slow call braked the tool in flight: no plan made before flies on
        self._warm_up()

    def _warm_up(self) -> None:
        """Solve a tiny reach and vessel problem once: numba compiles the planner's kernels on first use
        (seconds on a fresh install), which must not happen inside a task's compute budget."""
        x0 = np.zeros(18)
        x0[3:12] = np.eye(3).ravel()
        port = np.array([-12.0, 0.0, 0.0])
        solve(
            reach_problem(self.dynamics, 3, np.array([0.5, 0.0, 0.0]), port),
            x0,
            None,
            DDPConfig(max_iterations=2),
        )
        hover = costs.RetinaHover(np.array([0.0, 0.0, 12.0]), 12.5, 0.2, band=1.0)
        W = np.array([[0.2, 0.0, 0.0], [0.4, 0.0, 0.0]])
        vessel = vessel_problem(self.dynamics, 3, W, np.array([1, 3]), port, hover)
        solve(vessel, x0, None, DDPConfig(max_iterations=2))

    # ------------------------------------------------------------------ running a task
    def run(self, record: TaskRecord, body: Callable[[TaskRecord], dict[str, Any]]) -> TaskRecord:
        record.status = TaskStatus.RUNNING
        self._rest = None  # the tool rides on from wherever the task leaves it
        self.braked = False
        try:
            record.result = body(record)
            record.status = TaskStatus.DONE
        except TaskRefused as e:
            record.status, record.reason = TaskStatus.REFUSED, str(e)
            self.robot.hold()
        except TaskStopped:
            record.status, record.reason = TaskStatus.STOPPED, "stopped by request"
            self.robot.hold()
        except TaskFault as e:
            record.status, record.reason, record.fault = TaskStatus.FAILED, str(e), e.code
            self._hold_quietly()
        except SimFault as e:  # a NaN or a MuJoCo warning: the task faults, the tool stays where it was
            record.status, record.reason, record.fault = (
                TaskStatus.FAILED,
                f"simulator fault: {e}",
                "simulator",
            )
            self._hold_quietly()
        except Exception as e:  # a bug: fail loudly, stop the tool
            record.status, record.reason, record.fault = (
                TaskStatus.FAILED,
                f"{type(e).__name__}: {e}",
                "internal",
            )
            self._hold_quietly()
        return record

    def ride(self, steps: int) -> None:
        """Idle for ``steps`` control steps at rest on the eye: the tool keeps its pose in the eye's frame,
        following the sclera port as the robot senses it, which rides on the eye: held still in the world, a
        moving eye would slide its port off the shaft and its retina under a tip that landed
        (``benchmarks.idle_ride`` measures both). The port carries the eye's translation, not its turn about
        its centre, which moves a landed tip's retina point otherwise: on a turning eye a riding landed tip
        goes into the retina (docs/SAFETY.md, property 13). Within ``ride_deadband_mm`` of where
        it was at the rest the tool holds still (the trocar's noise is not followed: on a still eye the
        wrench is exactly zero); from twice that on it follows the port in full, and between the two ever
        more of it. A latched stop does not end the ride: it halts a task, and what is left
        at rest on the eye stays at rest on it. Moved by anything else since its last step (a task, a
        reset), it rides on from where it is now."""
        robot = self.robot
        for _ in range(steps):
            x, port, v_port = robot.state(), robot.sclera_point(), robot.sclera_velocity()
            r = self._rest
            if r is None or r[0] != robot.episode or not np.array_equal(r[1], x):  # moved by another since
                r = (robot.episode, x, x[0:3].copy(), x[3:12].reshape(3, 3).copy(), port.copy())
            # the rest moved as the port has since, the trocar's noise (``ride_deadband_mm``) left out:
            # exactly the rest itself on a still eye, where the hold's wrench is then exactly zero (port +
            # (tip − port) is not: round-off set a stopped tool creeping); the port's full motion from twice
            # the band on, so that a moving eye's tool does not trail it by the band
            moved, band = port - r[4], self.cfg.flight.ride_deadband_mm
            share = float(np.clip(np.linalg.norm(moved) / band - 1.0, 0.0, 1.0)) if band > 0 else 1.0
            u = self._hold.control(x, r[2] + share * moved, share * v_port, r[3])
            self._rest = (r[0], robot.apply(self.clamp(u, x)), r[2], r[3], r[4])

    def _hold_quietly(self) -> None:
        try:
            self.robot.hold()
        except Exception:  # noqa: BLE001 — the robot itself faulted; nothing more to command
            pass

    def current_eye(self) -> SphereFit | None:
        """This episode's latest localization where the eye is now: moved as the port has since, which
        rides on the eye (a still eye's port does not move)."""
        if self.eye is None or self.eye_episode != self.robot.episode:
            return None
        shift = self.robot.sclera_point() - self.eye_port
        return dataclasses.replace(self.eye, centre=self.eye.centre + shift) if np.any(shift) else self.eye

    def known_retina(self) -> KnownRetina:
        """This episode's known retina points and the running sphere fitted to them (``known.py``)."""
        if self._known.episode != self.robot.episode:
            self._known = KnownRetina(self.robot.episode)
        return self._known

    def port_anchor(self, port: Array) -> SurfaceAnchor | None:
        """The sclera port as a sphere fit's anchor: on the wall's outer surface, a wall's thickness (the
        adult mean, with its spread) outside the retina; None where the fit is not anchored."""
        loc = self.cfg.localize
        if loc.port_spread_mm <= 0:
            return None
        P = np.asarray(port, float)[None]
        return SurfaceAnchor(P, loc.port_wall_mm, loc.port_spread_mm, loc.port_bend_mm)

    def project(self, points: Array) -> Array:
        """World points (K, 3) → pixels (K, 2): the robot's nominal calibration, corrected as this episode's
        localization measured it (``autonomy.calibration``)."""
        uv = self.robot.project(points)
        c = self.correction
        return c[1].apply(uv) if c is not None and c[0] == self.robot.episode else uv

    def sphere_point(self, eye: SphereFit, uv: Array, start: Array | None = None) -> Array | None:
        """The point of the sphere's retina side seen at pixel uv (2,), or None where none is: Gauss–Newton
        on the sphere's tangent plane with the camera's calibration (``project``), from ``start`` (a
        rough estimate of it) or the sphere's bottom, below the microscope."""
        c, r = eye.centre, eye.radius
        n = np.array([0.0, 0.0, -1.0]) if start is None or not np.all(np.isfinite(start)) else start - c
        n = n / np.linalg.norm(n)
        h = 1e-4  # rad: a step along the sphere for the Jacobian (~1 µm)
        for _ in range(30):
            t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(n, t1)
            uvs = self.project(c + r * np.array([n, n + h * t1, n + h * t2]))
            e = uvs[0] - uv
            if float(np.linalg.norm(e)) < 1e-3:  # px
                return c + r * n if n[2] < 0 else None  # the far side, below the centre
            J = (uvs[1:] - uvs[0]).T / h
            try:
                step = np.linalg.solve(J, -e)
            except np.linalg.LinAlgError:
                return None
            step *= min(1.0, 0.2 / max(float(np.linalg.norm(step)), 1e-12))  # at most ~2.5 mm a step
            n = n + step[0] * t1 + step[1] * t2
            n /= np.linalg.norm(n)
        return None

    # ------------------------------------------------------------------ building blocks
    def check_stop(self) -> None:
        if self.stop():
            raise TaskStopped()

    def perceive(self, record: TaskRecord, goals_uv: Array) -> Estimate:
        frame = self.robot.camera()
        x = self.robot.state()
        t0 = time.perf_counter()
        est = self.perception.predict(frame, goals_uv, x)
        dt = time.perf_counter() - t0
        record.timings["predict_ms"].append(1e3 * dt)
        self._brake_if_slow(record, "perception", dt, x)
        record.predictions.append(
            {
                "frame_id": est.frame_id,
                "t": est.time,
                "uv": np.asarray(goals_uv, float).tolist(),
                "d": est.d.tolist(),
                "spread": est.spread.tolist(),
                "world": est.world.tolist(),
            }
        )
        return est

    def _brake_if_slow(self, record: TaskRecord, what: str, seconds: float, x: Array) -> bool:
        """A call slower than ``guards.max_compute_s`` while the tool moves leaves the arm without a command
        in time: it brakes (a real arm's command watchdog; at once here), the record's ``holds`` says so,
        and the task goes on from rest: its next plan starts there, and no plan made before flies on
        (``braked``). At rest a slow call only keeps the surgeon waiting. True where it braked."""
        if seconds <= self.cfg.guards.max_compute_s or not np.any(x[12:18] != 0.0):
            return False
        self.robot.hold()
        self.braked = True
        record.holds.append({"t": self.robot.time, "what": what, "s": seconds})
        return True

    def check_fresh(self, est: Estimate) -> None:
        """Property: no motion on a stale estimate (too old, or from before a reset)."""
        if est.episode != self.robot.episode:
            raise TaskRefused("the estimate is from before a reset")
        age = self.robot.time - est.time
        if age > self.cfg.guards.max_estimate_age_s:
            raise TaskRefused(
                f"the estimate is {age:.3f} s old (limit {self.cfg.guards.max_estimate_age_s} s)"
            )

    def check_on_retina(self, points: Array) -> None:
        """Property: a predicted goal far off the localized retina is not acted on (pause and ask)."""
        eye = self.current_eye()
        if eye is None:
            return
        off = off_sphere(np.atleast_2d(points), eye)
        if off.max() > self.cfg.guards.max_goal_off_retina_mm:
            raise TaskRefused(
                f"predicted goal {off.max():.3f} mm off the localized retina (limit "
                f"{self.cfg.guards.max_goal_off_retina_mm} mm): paused, confirm the goal or localize again"
            )

    def insertion(self) -> tuple[Array, Array, float]:
        """The tip, the shaft's axis (from the port toward the tip) and the tip's depth past the port [mm]."""
        p, R, _, _ = unpack_state(self.robot.state())
        axis = R[:, 0]
        return p, axis, float(axis @ (p - self.robot.sclera_point()))

    def check_off_the_needle(self, uv: Array) -> None:
        """Property: no pixel of a task lies on the needle's own image (``GuardConfig.tool_clear_px``): the
        shaft from ``tip_free_mm`` behind the tip to the port; a pixel on the tip itself is allowed."""
        uv = np.atleast_2d(uv)
        on, d = self.on_the_needle(uv)
        if np.any(on):
            k = int(np.argmax(on))
            raise TaskRefused(
                f"pixel ({uv[k, 0]:.0f}, {uv[k, 1]:.0f}) is on the needle ({d[k]:.1f} px from its shaft): "
                "the retina there is hidden; click beside the needle"
            )

    def on_the_needle(self, uv: Array) -> tuple[NDArray[np.bool_], Array]:
        """Which pixels uv (K, 2) lie on the needle's shaft, and each one's distance from it [px]."""
        cfg = self.cfg
        if cfg.guards.tool_clear_px == 0:
            return np.zeros(len(uv), bool), np.full(len(uv), np.inf)
        p, axis, length = self.insertion()
        s = np.arange(cfg.guards.tip_free_mm, max(length, cfg.guards.tip_free_mm) + 0.05, 0.05)  # ~1 px apart
        tip, *shaft = self.project(p - np.r_[0.0, s][:, None] * axis)  # the tip, then the shaft
        d = np.min(np.linalg.norm(uv[:, None, :] - np.array(shaft)[None, :, :], axis=2), axis=1)
        return (d < cfg.guards.tool_clear_px) & (
            np.linalg.norm(uv - tip, axis=1) >= cfg.guards.tool_clear_px
        ), d

    def horizon(self, length_mm: float, speed: float, watching: bool = True) -> int:
        """Nodes of a plan over ``length_mm`` at ``speed``: at least ``min_nodes`` for a flight that acts on
        what it sees as it flies, ``min_blind_nodes`` for a move that watches nothing."""
        n = math.ceil(length_mm / speed / self.robot.config.dt)
        least = self.cfg.flight.min_nodes if watching else self.cfg.flight.min_blind_nodes
        return int(min(max(n, least), self.cfg.flight.max_nodes))

    def port_path(self, n: int) -> Array:
        """Where the port will be at each node 0..n (n+1, 3) of a plan made now: led on at its velocity
        (``lead_s``), so that the shaft a plan keeps through it does not trail a moving eye."""
        port = self.robot.sclera_point()
        return port + self.port_ahead(np.arange(n + 1) * self.robot.config.dt)

    def port_ahead(self, seconds: NDArray[np.floating[Any]] | float) -> Array:
        """How far the port (and all that rides on the eye with it) will have moved ``seconds`` from now
        (… , 3), at its velocity and led at most as far as ``lead_s``: one rule for the port a plan pivots
        about, a navigate goal and a vessel's waypoints."""
        return np.asarray(self.lead_s(seconds)[..., None] * self.robot.sclera_velocity(), float)

    def lead_s(self, seconds: NDArray[np.floating[Any]] | float) -> Array:
        """How far ahead (s) a point riding on the moving eye is led: to when the tip gets there, but at
        most one replan and the unreplanned end (``min_replan_nodes``, flown as planned) away: until then
        the next replan leads it again, from the port's newer speed."""
        horizon = (self.cfg.flight.replan_every + self.cfg.flight.min_replan_nodes) * self.robot.config.dt
        return np.minimum(np.asarray(seconds, float), horizon)

    def plan(
        self,
        record: TaskRecord,
        problem: costs.Problem,
        x0: Array,
        init: WarmStart | None,
        label: str,
        ddp: DDPConfig | None = None,
    ) -> DDPResult:
        if self.braked and not np.array_equal(x0, self.robot.state()):
            raise TaskFault("internal", "a plan was asked from a state the brake has since changed")
        t0 = time.perf_counter()
        res = solve(problem, x0, init, ddp or self.cfg.flight.ddp)
        ms = 1e3 * (time.perf_counter() - t0)
        if self._brake_if_slow(record, "planning", ms / 1e3, x0):  # solved again from rest
            record.timings["plan_ms"].append(ms)
            x0 = self.robot.state()
            finite = np.all(np.isfinite(res.X)) and np.all(np.isfinite(res.U)) and np.all(np.isfinite(res.K))
            warm = WarmStart(res.X, res.U, res.K) if finite else init  # warm from the slow plan if it is one
            t0 = time.perf_counter()
            res = solve(problem, x0, warm, ddp or self.cfg.flight.ddp)
            ms = 1e3 * (time.perf_counter() - t0)
        self.braked = False  # this plan starts where the tool is
        record.timings["plan_ms"].append(ms)
        record.plans.append(
            {
                "label": label,
                "t": self.robot.time,
                "path_index": len(record.path),  # control steps flown before this plan
                "N": problem.N,
                "status": res.status.value,
                "iterations": res.iterations,
                "cost": res.cost if math.isfinite(res.cost) else None,
                "ms": ms,
                "tip": np.where(np.isfinite(res.X[:, 0:3]), res.X[:, 0:3], 0.0).tolist(),
            }
        )
        return res

    def plan_reach(
        self,
        record: TaskRecord,
        n: int,
        goal: Array,
        x0: Array,
        init: WarmStart | None,
        label: str,
        limits: PlanLimits,
        retina: SphereFit | None,
    ) -> DDPResult:
        """A reach plan of n nodes from x0 to rest at ``goal`` about the port (where a moving eye takes it as
        the plan is flown, ``port_path``), validated. A plan too fast for a rate limit (a short move that
        turns the tool far) is made again, from cold, over the time that keeps its rates within them."""
        flight = self.cfg.flight
        ports = self.port_path(n)
        res = self.plan(record, reach_problem(self.dynamics, n, goal, ports, flight.reach), x0, init, label)
        rep = self.validate(record, res, limits, retina, ports, refuse=False)
        stretch = rate_excess(rep, limits)
        if stretch > 1 and n < flight.max_nodes:
            n = min(math.ceil(n * stretch * RATE_MARGIN), flight.max_nodes)
            ports = self.port_path(n)
            res = self.plan(
                record, reach_problem(self.dynamics, n, goal, ports, flight.reach), x0, None, label
            )
            self.validate(record, res, limits, retina, ports)
        elif not rep.ok:
            raise refusal(rep)
        return res

    def validate(
        self,
        record: TaskRecord,
        res: DDPResult,
        limits: PlanLimits,
        retina: SphereFit | None,
        ports: Array,
        refuse: bool = True,
    ) -> ValidationReport:
        """The plan's validation about the ports its problem was made for: (3,), or one per node (N+1, 3)
        where a moving eye will have taken it (``port_path``), recorded with the plan; a plan that breaks a
        limit is refused unless ``refuse`` is False (the caller decides)."""
        rep = validate_plan(res, self.robot.config.dt, limits, ports, retina)
        record.plans[-1]["validation"] = {"ok": rep.ok, "reasons": list(rep.reasons), **rep.metrics}
        if refuse and not rep.ok:
            raise refusal(rep)
        return rep

    def clamp(self, u: Array, x: Array) -> Array:
        """The commanded wrench u (6,) at state x (18,) within the limits: the next speed at most
        ``limits.max_speed_mm_s``, the force at most mass · ``limits.max_accel_mm_s2``, the torque at most
        ``max_torque`` (directions kept)."""
        u = np.array(u, float)
        lim, rc = self.cfg.flight.limits, self.robot.config
        v, w = x[12:15], x[15:18]
        coriolis = np.cross(w, v)
        v_next = v + (u[0:3] / rc.mass - coriolis) * rc.dt
        s = float(np.linalg.norm(v_next))
        if s > lim.max_speed_mm_s:  # brake to the speed limit along the commanded direction
            u[0:3] = rc.mass * ((v_next * (lim.max_speed_mm_s / s) - v) / rc.dt + coriolis)
        for sl, cap in (
            (slice(0, 3), rc.mass * lim.max_accel_mm_s2),
            (slice(3, 6), self.cfg.flight.max_torque),
        ):
            n = float(np.linalg.norm(u[sl]))
            if n > cap:
                u[sl] *= cap / n
        return u

    def execute(self, record: TaskRecord, plan: DDPResult, k0: int, k1: int) -> None:
        """Fly nodes k0 → k1 of ``plan`` with its feedback gains, watching stop and tracking."""
        if self.braked:  # a task's bug, not the tool's: its next plan had to start from rest
            raise TaskFault("internal", "a plan made before the tool braked was about to fly on")
        ctl = TrackingController(plan, self.dynamics)
        off_since: float | None = None
        x = self.robot.state()
        for k in range(k0, k1):
            self.check_stop()
            u = self.clamp(ctl.control(k, x), x)
            x = self.robot.apply(u)
            t = self.robot.time
            record.path.append([t, *x[0:3].tolist()])
            if self.truth is not None:
                record.truth.append([t, *self.truth()])
            speed = float(np.linalg.norm(x[12:15]))
            if speed > self.cfg.flight.limits.max_speed_mm_s * (1 + 1e-6):  # only an outside push gets here
                raise TaskFault(
                    "speed", f"tip speed {speed:.2f} mm/s above {self.cfg.flight.limits.max_speed_mm_s} mm/s"
                )
            err = float(np.linalg.norm(x[0:3] - plan.X[k + 1, 0:3]))
            if err > self.cfg.guards.track_tolerance_mm:
                off_since = t if off_since is None else off_since
                if t - off_since >= self.cfg.guards.track_fault_s:
                    raise TaskFault("tracking", f"tip {err:.3f} mm off the plan for {t - off_since:.3f} s")
            else:
                off_since = None
            if self.on_step is not None:
                self.on_step()

    def make_tracker(self, uv: Array) -> PixelTracker | None:
        """A tracker of the pixels uv (K, 2) from the current frame, or None when tracking is off."""
        cfg = self.cfg.eye_motion.tracker
        return None if cfg is None else PixelTracker(self.robot.camera().image, uv, cfg)

    def certain(self, est: Estimate) -> NDArray[np.bool_]:
        """Per pixel: it sees the retina and its prediction is within the uncertainty bound."""
        return certain(est, self.cfg.guards.max_spread_mm)

    def good(self, est: Estimate) -> bool:
        """Every pixel of the estimate is certain enough to act on."""
        return bool(np.all(self.certain(est)))

    def require_usable(self, est: Estimate, what: str) -> None:
        """Before moving: every pixel sees the retina and the prediction is certain enough."""
        if not np.all(np.isfinite(est.world)):
            raise TaskRefused(f"{what} does not see the retina")
        if not self.good(est):
            raise TaskRefused(
                f"{what}: prediction uncertainty {float(np.max(est.spread)):.3f} mm is above "
                f"{self.cfg.guards.max_spread_mm} mm: click nearer the tip, localize the eye first (a click "
                "on a localized eye may be flown from afar), or retract the tool and click again"
            )

    def close_in(self, rec: TaskRecord, point: Array, tracker: PointTracker | None, uv: Array) -> Array:
        """Fly to rest at ``point`` (validated first, with no landing allowance: it is not a landing),
        replanning when the moving eye takes the port along, and keep tracking the clicked pixel; returns
        where the pixel is now."""
        cfg, robot = self.cfg, self.robot
        limits = dataclasses.replace(cfg.flight.limits, landing_radius_mm=0.0)
        x = robot.state()
        n = self.horizon(float(np.linalg.norm(point - x[0:3])), cfg.flight.speed_mm_s, tracker is not None)
        port = robot.sclera_point()
        plan = self.plan_reach(rec, n, point, x, None, "stage", limits, self.current_eye())
        k = 0
        while k < plan.U.shape[0]:
            steps = min(cfg.flight.replan_every, plan.U.shape[0] - k)
            self.execute(rec, plan, k, k + steps)
            k += steps
            if tracker is not None:
                uv, _ = tracker.update(robot.camera().image)
            plan, k, port = self.follow_port(rec, plan, k, port, point, "stage", limits, self.current_eye)
        robot.hold()
        return uv

    def follow_port(
        self,
        rec: TaskRecord,
        plan: DDPResult,
        k: int,
        port: Array,
        aim: Array,
        label: str,
        limits: PlanLimits,
        retina: Callable[[], SphereFit | None],
    ) -> tuple[DDPResult, int, Array]:
        """(plan, k, port): the rest of the plan from node k replanned about the port (led, ``port_path``;
        the same nodes, warm), when the moving eye has taken it ``port_replan_mm`` from ``port``, where the
        plan was made, and enough nodes are left; else the plan as it is."""
        remaining = plan.U.shape[0] - k
        now = self.robot.sclera_point()
        flight = self.cfg.flight
        if remaining < flight.min_replan_nodes or np.linalg.norm(now - port) <= flight.port_replan_mm:
            return plan, k, port
        warm = shift_warm_start(plan, k, remaining)
        return self.plan_reach(rec, remaining, aim, self.robot.state(), warm, label, limits, retina()), 0, now

    def fly_to(self, rec: TaskRecord, point: Array) -> None:
        """Fly to rest at ``point``, validated, with no pixel to track (retract; the survey's moves)."""
        self.close_in(rec, point, None, np.zeros((0, 2)))

    # ------------------------------------------------------------------ the tasks
    def navigate(self, u: float, v: float, record: TaskRecord | None = None) -> TaskRecord:
        """Land on the retina point at pixel (u, v); on an eye not yet localized a click too uncertain to fly
        on is reached by guarded transit first (``transit.py``)."""
        rec = record or TaskRecord("navigate", {"u": u, "v": v})
        return self.run(rec, lambda r: transit.navigate(self, r, np.array([[u, v]], float)))

    def retract(self, mm: float, record: TaskRecord | None = None) -> TaskRecord:
        rec = record or TaskRecord("retract", {"mm": mm})
        return self.run(rec, lambda r: self._retract(r, mm))

    def _retract(self, rec: TaskRecord, mm: float) -> dict[str, Any]:
        """Back the tip out ``mm`` along the shaft, toward the port, to rest: no perception is needed (the
        robot knows its axis), so it works where the network is unsure, e.g. on the retina after a landing
        (the shaft leaves the wall at an angle: backing out raises the tip). Validated like any flight."""
        cfg, robot = self.cfg, self.robot
        if not (math.isfinite(mm) and 0 < mm <= cfg.guards.max_retract_mm):
            raise TaskRefused(
                f"retract by {mm} mm: must be above 0 and at most {cfg.guards.max_retract_mm} mm"
            )
        p, axis, inside = self.insertion()
        if inside - mm < cfg.guards.min_insertion_mm:
            raise TaskRefused(
                f"retracting {mm} mm would leave the tip {inside - mm:.1f} mm past the port "
                f"(at least {cfg.guards.min_insertion_mm} mm)"
            )
        self.fly_to(rec, p - mm * axis)
        self.check_stop()
        tip = robot.state()[0:3]
        return {"tip": tip.tolist(), "retracted_mm": float(axis @ (p - tip))}

    def localize(self, record: TaskRecord | None = None) -> TaskRecord:
        """Fit the eye's sphere from one frame, or from a survey where one frame is not enough."""
        rec = record or TaskRecord("localize", {})
        return self.run(rec, lambda r: localize.localize(self, r))

    def grid_pixels(self) -> Array:
        """(K, 2) pixels of the localization grid, on the camera's frame."""
        return localize.image_grid(self, self.cfg.localize.grid, self.cfg.localize.grid_margin)

    def follow_vessel(
        self, waypoints_uv: Array, hover_mm: float = 0.2, record: TaskRecord | None = None
    ) -> TaskRecord:
        W = np.asarray(waypoints_uv, float)
        rec = record or TaskRecord("vessel", {"waypoints": W.tolist(), "hover_mm": hover_mm})
        return self.run(rec, lambda r: vessel.follow_vessel(self, r, W, hover_mm))
