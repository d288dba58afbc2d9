"""The three tasks of the paper as closed loops over a ``Robot``: navigate, localize, follow a vessel.

Each task validates every plan before the tool moves and records what it did (``TaskRecord``): the
plans, the executed path, the predictions, the timings. A task ends in one of four ways: done; refused
(a plan or an estimate failed a check before anything moved along it — the tool holds where it is);
stopped (the caller's stop flag, checked every control step); failed (a fault: tracking, simulator).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autonomy.perception import Estimate, Perception
from autonomy.pixel_tracker import PixelTracker, TrackerConfig
from autonomy.robot import Robot
from planning import costs
from planning.control import PoseHold, TrackingController
from planning.ddp import DDPConfig, DDPResult, WarmStart, shift_warm_start, solve
from planning.dynamics import RigidBodyDynamics
from planning.fitting import (
    RansacConfig,
    SphereFit,
    SurfaceAnchor,
    fit_ellipsoid,
    fit_sphere_ransac,
)
from planning.lie import Array, unpack_state
from planning.problems import (
    ReachWeights,
    VesselWeights,
    assign_waypoint_nodes,
    reach_problem,
    vessel_problem,
)
from planning.validation import PlanLimits, validate_plan
from sim.simulator import SimFault

_SOLVER_REACH_MM = 1e-3  # how far past its aim a plan's last node may end (the solver's tolerance: 1e-5)


@dataclass(frozen=True)
class TaskConfig:
    """Units mm, s. Horizons are in control steps of the robot's dt."""

    speed_mm_s: float = 6.0  # nominal mean speed: sets a plan's duration from its length
    vessel_speed_mm_s: float = 4.0
    min_nodes: int = 40
    max_nodes: int = 300
    replan_every: int = 10  # control steps between perception + replanning (10 Hz at dt = 0.01 s)
    min_replan_nodes: int = 10  # the last steps of a landing fly the plan as it is
    freeze_depth_mm: float = 0.1  # within this depth of the goal the goal estimate is no longer updated
    # … and within this of it in 3-D as well (≥ ``freeze_depth_mm``): the last stretch is flown blind, and an
    # approach coming in level, to a goal high on the periphery's steep wall, is that near in depth while
    # still far off sideways (frozen 0.86 mm off, one went 0.196 mm into the wall; 0.25, tried, made ordinary
    # landings look on and land deeper: `docs/BENCHMARKS.md`). inf: depth alone, as before 2026-12-20
    freeze_reach_mm: float = 0.5
    # a landing brakes evenly, no harder than this, to rest on its goal: each of its plans takes at least
    # sqrt(2 d / a) for the distance d left (up to ``max_nodes``), so the tool nears the retina at about
    # sqrt(2 a d) at most, and between two frames (``replan_every``) one confident estimate too deep cannot
    # carry it far (0: the nominal speed to the end, 6 mm/s 0.9 mm from the goal and a hard brake. Of 450
    # validation flights 18 went over 0.05 mm into the retina so, 10 braked: `docs/BENCHMARKS.md`)
    land_decel_mm_s2: float = 2.0
    # navigate replans from the tool to the newest goal at the nominal speed each time (the paper's
    # Algorithm 2), so it slows as it closes in and lands on estimates made near the goal, where the
    # network is most accurate; False: the first plan's duration is kept and only its goal updated
    receding: bool = True
    max_navigate_s: float = 20.0  # a receding approach not frozen by then is a fault (robot time)
    min_landing_nodes: int = 5  # the shortest replan of a receding approach closing in fast
    fuse_window: int = 3  # successive goal estimates fused (inverse-variance) into one
    # navigate's fused goal further than this from its first (clicked) estimate is perception following
    # the tool, not the retina (a network shown a tip it cannot see, e.g. inside the retina, keeps putting
    # the goal a step ahead of it): stop. Good benchmark flights moved theirs up to 0.81 mm. A moving eye's
    # travel is taken off (``navigate_port_motion``, with a ``tracker``; without it, it counts: up to 0.6 mm
    # peak to peak for the benchmark's, and such a stop is safe, not silent)
    max_goal_shift_mm: float = 1.0
    spread_floor_mm: float = 0.02  # the weight floor: a zero spread (the oracle) does not dominate alone
    # fusing, an estimate's spread is widened by this fraction of its own distance |d|: the network errs more
    # the further the tip is, more than its spread says (the seventh's bench depth error: 0.03 mm within
    # 0.25 mm of the goal, 0.25–0.3 mm beyond 1 mm), so an early, deep-biased estimate with a modest spread
    # no longer holds a landing's goal down after the nearer ones have corrected it. 0: spreads alone
    fuse_distance_spread: float = 0.5
    max_spread_mm: float = 0.5  # a prediction less certain than this is not acted on
    # a landing on the network alone commits to contact only on an estimate this certain. Near the goal the
    # network's spread says when it cannot see the depth (where the needle's shadow falls out of the frame,
    # say): on the validation eyes 2000–2004 the landings whose last estimate spread more than 0.09 mm were
    # all bad (0.13–1.05 mm short, or 0.07–0.2 mm into the retina: 8 of navigate's and distractor's 60),
    # and of near's 50 only 3 good ones spread more (`docs/BENCHMARKS.md`). While the newest
    # estimate is less certain, the tool aims ``standoff_spreads`` (below) of its spread short of the
    # fused goal, on the line from the start (1 and 1.5 spreads, tried, let a vague estimate too deep take
    # the tip 0.2–0.35 mm in). 0: land on any within ``max_spread_mm``
    land_spread_mm: float = 0.09
    # Within ``freeze_depth_mm`` of the standoff the tool keeps looking, up to this many frames more (one
    # every ``replan_every`` steps, while its plan there lasts) as it settles, and is refused if none is
    # certain enough (or, at a localized sphere's point, none agrees with it): on 2000–2004 that landed 5
    # more navigate flights and 4 more near the tip, none deeper (0: refused on the first frame there)
    land_looks: int = 4
    # navigate from afar, opt-in: a first estimate too uncertain to land on still says roughly where the
    # goal is, and the network is sharper near the retina (its spread and error fall with distance). With
    # ``approach_stages`` > 0 the tool closes in along the line to the estimate, to rest ``standoff_spreads``
    # spreads short of it and at most ``stage_fraction`` of the way, and looks again, up to that many times;
    # a step shorter than ``min_stage_mm`` is not worth the risk: refused. 0 (the default, the rule):
    # an uncertain first estimate is refused before anything moves
    approach_stages: int = 0
    standoff_spreads: float = 2.0
    stage_fraction: float = 1.0 / 3.0
    min_stage_mm: float = 0.25
    max_estimate_age_s: float = 0.25  # an estimate older than this (robot time) is never acted on
    max_compute_s: float = 1.0  # a perception or planning call longer than this (wall) in flight: fault
    max_torque: float = 20.0  # commanded torque clamp (force and speed are clamped to ``limits``)
    track_tolerance_mm: float = 0.15  # tip further than this from the plan …
    track_fault_s: float = 0.05  # … for longer than this is a tracking fault
    vessel_min_clearance_mm: float = 0.05
    hover_band_mm: float = 1.0
    max_goal_off_retina_mm: float = 0.5  # a predicted waypoint this far from the fitted retina is refused
    grid: tuple[int, int] = (8, 6)  # localize: pixels across the image (columns, rows)
    radius_range_mm: tuple[float, float] = (8.0, 16.0)  # a fitted eye outside this is refused (adult eyes)
    grid_margin: float = 0.12  # fraction of the image kept clear of the grid at each border
    # Localizing from one frame needs ``survey_min_points`` of the grid certain enough. From where tasks
    # start, the network's are not: the grid lies 4–11 mm from a tip 4 mm up, beyond the 0.8–6.4 mm its
    # training approaches start from, and 0–2 of 48 pass the bound. Then the tool surveys the retina, as
    # the paper's localization takes "multiple surgical images": it hovers ``survey_hover_mm`` over each
    # station pixel in turn, flown as navigate is (each station's estimate remade from ever nearer) in
    # short hops, nearest station next, so that each is first seen from about as near as a click beside the
    # tip; it drops straight down to ``survey_look_mm`` above the estimate made there and predicts the
    # station and ``survey_patch_dirs`` pixels ``survey_patch_px`` round it, where the network is sharp, and
    # rises back; at the end it flies back to where it began, and the sphere is fit to those points. The
    # network's depth errors are nearly independent 0.3 mm apart and persist from look to look at one
    # point (measured on validation eyes), so more points round each station and more stations help, and
    # a second look at a station would not: 12 at 11 px (within 11 px a pixel's error spreads 0.03–0.08
    # mm; at 22 px 0.13–0.18), 9 × 7 stations (11 × 8 did no better; `docs/BENCHMARKS.md`). Only the
    # descent from where it began may close in on a vague estimate in stages (``survey_first_stages``);
    # hops between stations never are: a stage runs along the line to the estimate, there level with the
    # retina (measured: 4.5 mm into the wall on a 5 mm hop). A station refused is retried once from another
    # rest.
    # The stations: a (columns, rows) grid inside ``survey_margin`` of the image (the periphery's steep
    # retina is where the network is least sure), and a vessel's waypoints. (0, 0): one frame only
    # (refused when it is not enough)
    survey_min_points: int = 24
    survey_grid: tuple[int, int] = (9, 7)
    survey_margin: float = 0.3
    survey_hover_mm: float = 1.0
    survey_look_mm: float = 0.5
    survey_patch_px: float = 11.0
    survey_patch_dirs: int = 12  # the patch: the station and this many pixels evenly round it
    survey_first_stages: int = 3
    # Navigating on a localized eye (the service's flow: localize once, then click), the fitted sphere is
    # one more estimate of the clicked point: the sphere's point seen at the pixel, with spread
    # ``eye_prior_mm`` (the survey's sphere lay 0.01–0.05 mm shallow of the true retina over the surveyed
    # cap on the test eyes, 0.12 at worst), fused with the network's. A first estimate too uncertain is
    # then not refused: the tool closes in on the sphere's point, aiming ``eye_standoff_mm`` short of it on
    # the line from the start, and lands only once a network estimate vouches for it, certain enough and
    # within ``eye_outlier_mm`` of the sphere; those that are not are left out. Coming to rest with none:
    # refused; a first estimate certain of a goal ``max_goal_off_retina_mm`` off the sphere: refused before
    # moving. 0: the sphere only validates (plans' clearance, the first estimate's distance from it)
    eye_prior_mm: float = 0.05
    eye_standoff_mm: float = 0.3
    eye_outlier_mm: float = 0.15
    # The sphere's fit is anchored at the sclera port, which the robot records (the paper's p_s) and which
    # lies on the eye's wall ``port_wall_mm`` outside the retina (0 in this simulator, whose wall is one
    # surface; a real eye's sclera, choroid and retina are ~1 mm). Seen only over the fundus, the points fix
    # the retina's depth there but hardly its curvature: without the port the survey's radius was 0.13 mm
    # off on the test eyes. ``port_spread_mm``: how well the port's distance from the retina is known
    # (chosen on validation eyes; `docs/BENCHMARKS.md`), and it must be known well: a port δ further out
    # than told moves the radius ~1.5 δ (a real eye's wall, known to ~0.1 mm, needs a spread of that
    # size, where the anchor helps little); 0: no anchor. A port that would move the fitted
    # retina more than ``port_bend_mm`` where the points lie is not used (it disagrees with them grossly)
    port_wall_mm: float = 0.0
    port_spread_mm: float = 0.01
    port_bend_mm: float = 0.1
    # A vessel's waypoints hover over where their pixels' rays meet the localized sphere (``sphere_point``),
    # lifted along its normal: over the clicked pixels, whatever the network's sideways error (0.01 mm). The
    # network's points then only check the sphere and follow a moving eye. False: its points, lifted radially
    vessel_on_ray: bool = True
    # On a moving eye a vessel flight moves the localized sphere and its waypoints as the port has moved
    # since the flight was planned, each led on at the port's speed to when the tip gets there: the port
    # rides on the eye, which the stage translates, so that needs no frame (as ``current_eye``; an eye that
    # turned would need the tracker's pixels; ``tracker`` None follows nothing). False: the waypoints where
    # the tracker finds their pixels, and the sphere as the network's view of them did (their median shift;
    # the port's where they are too far to see sharply), whose depth noise refused 4 of 5 benchmark flights
    # (2026-12-18)
    vessel_port_motion: bool = True
    # So does navigate's clicked point: its pixel and each estimate of it move as the port has since (so
    # estimates made as the eye moved still fuse), and the goal, frozen or not, is led on at the port's
    # speed to when the plan ends. False: the tracker's pixel, fusing only estimates made while it stayed
    # within ``fuse_max_shift_px``, and a frozen goal held where it was (the landing then lags the eye by
    # its last 0.1 mm of depth: 0.03 mm sideways with exact perception, 2026-12-18)
    navigate_port_motion: bool = True
    # A plan keeps the shaft through the port where the moving eye will have taken it at each node, led on
    # at its speed over the last steps flown (``_port_path``; as far as ``_lead_s``; a vessel flight planned
    # before its approach is flown, about the port then, is replanned when it starts). False: through the
    # port where it is when the plan is made, which a moving eye carries off the shaft until the next
    # replan (the sclera error's max on the benchmark's moving eye: 0.05–0.07 mm, 2026-12-18)
    port_lead: bool = True
    # Between tasks the tool rides with the eye, at rest in its frame (``ride``). False: zero wrench, still
    # in the world, as before 2026-12-18 (session 21): within 5 s a moving eye slid the port off the shaft by
    # up to 0.48 mm, and a landed tip 0.5 mm across the retina and 0.16 mm into it (``benchmarks.idle_ride``)
    ride_idle: bool = True
    # the roll term (``ReachWeights.roll``): a plan about a moving port turns the shaft all along, and DDP,
    # unchecked, spun the tool about it to turn it gyroscopically (a survey hop: 2.6 rad/s, over the
    # limit, after 300 iterations, refusing a localization; with it, 0.7 rad/s at most and 7 iterations)
    reach: ReachWeights = field(default_factory=lambda: ReachWeights(sclera=1e4, roll=10.0))
    vessel: VesselWeights = field(default_factory=lambda: VesselWeights(sclera=1e4))
    ddp: DDPConfig = field(default_factory=lambda: DDPConfig(max_iterations=300))  # long first plans
    # long vessel horizons converge slowly at the last digits; 1e-5 of J keeps the hover error < 2 µm
    vessel_ddp: DDPConfig = field(default_factory=lambda: DDPConfig(max_iterations=300, tol_rel=1e-5))
    ransac: RansacConfig = field(default_factory=RansacConfig)
    limits: PlanLimits = field(
        default_factory=lambda: PlanLimits(
            max_sclera_mm=0.05, landing_radius_mm=2.0, start_radius_mm=1.0, sclera_recovery_nodes=20
        )
    )
    # navigate and vessel flights follow the clicked retina points through the frames as the eye moves;
    # None: aim at the clicked pixels as they are (what they show now) and fly vessel plans unchanged
    tracker: TrackerConfig | None = field(default_factory=TrackerConfig)
    fuse_max_shift_px: float = 0.5  # estimates made before the tracked point moved further are not fused
    port_replan_mm: float = 0.01  # a vessel flight is replanned when the port has moved this far
    # a clicked pixel this close to the image of the needle's shaft (from ``tip_free_mm`` behind the tip to
    # the port) is refused: the retina there is hidden, and the network, shown the shaft, answers for a
    # point it cannot see (measured: landings 1.3–1.4 mm off it). The tip itself may cover the goal (every
    # approach in the training data ends so)
    tool_clear_px: float = 8.0
    tip_free_mm: float = 0.6
    max_retract_mm: float = 5.0  # retract: the longest back-out along the shaft in one task
    min_insertion_mm: float = 3.0  # … which leaves the tip at least this far past the port

    def __post_init__(self) -> None:
        if not (self.speed_mm_s > 0 and self.vessel_speed_mm_s > 0 and 0 < self.min_nodes <= self.max_nodes):
            raise ValueError(f"bad task speeds/horizons: {self}")
        replanning = self.replan_every >= 1 and self.fuse_window >= 1 and self.max_spread_mm > 0
        replanning = replanning and self.fuse_distance_spread >= 0
        landing = 0 <= self.land_spread_mm <= self.max_spread_mm and self.land_looks >= 0
        landing = landing and self.land_decel_mm_s2 >= 0  # (NaN fails too)
        landing = landing and self.freeze_reach_mm >= self.freeze_depth_mm > 0
        if not (replanning and landing and self.max_goal_shift_mm > 0):
            raise ValueError(f"bad replanning settings: {self}")
        if not (self.track_tolerance_mm > 0 and self.track_fault_s >= 0 and self.max_estimate_age_s > 0):
            raise ValueError(f"bad fault settings: {self}")
        if not (self.min_insertion_mm > 0 and self.max_retract_mm > 0 and self.tool_clear_px >= 0):
            raise ValueError(f"bad retract settings: {self}")
        staging = self.approach_stages >= 0 and self.standoff_spreads > 0 and self.min_stage_mm > 0
        if not (staging and 0 < self.stage_fraction < 1):
            raise ValueError(f"bad approach staging: {self}")
        surveying = self.survey_min_points >= 1 and min(self.survey_grid) >= 0
        surveying = surveying and self.survey_hover_mm > 0 and self.survey_patch_px >= 0
        surveying = surveying and self.survey_first_stages >= 0 and self.survey_patch_dirs >= 0
        surveying = surveying and 0 < self.survey_look_mm <= self.survey_hover_mm
        if not (surveying and 0 <= self.survey_margin < 0.5):
            raise ValueError(f"bad survey settings: {self}")
        if not (self.eye_prior_mm >= 0 and self.eye_standoff_mm >= 0 and self.eye_outlier_mm > 0):
            raise ValueError(f"bad eye-prior settings: {self}")
        if not (self.port_spread_mm >= 0 and self.port_bend_mm >= 0 and math.isfinite(self.port_wall_mm)):
            raise ValueError(f"bad port-anchor settings: {self}")


class TaskRefused(Exception):
    """A check failed before the tool moved along the offending plan or estimate."""


class TaskFault(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code


class TaskStopped(Exception):
    pass


@dataclass
class TaskRecord:
    """Everything a task did, in plain lists (JSON-ready through ``to_dict``)."""

    kind: str
    request: dict[str, Any]
    status: str = "pending"
    reason: str = ""
    fault: str = ""
    result: dict[str, Any] = field(default_factory=dict)
    plans: list[dict[str, Any]] = field(default_factory=list)
    path: list[list[float]] = field(default_factory=list)  # [t, x, y, z] per control step
    truth: list[list[float]] = field(default_factory=list)  # [t, clearance, sclera error] (sim only)
    predictions: list[dict[str, Any]] = field(default_factory=list)
    timings: dict[str, list[float]] = field(default_factory=lambda: {"predict_ms": [], "plan_ms": []})

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "request": self.request,
            "status": self.status,
            "reason": self.reason,
            "fault": self.fault,
            "result": self.result,
            "plans": self.plans,
            "path": self.path,
            "truth": self.truth,
            "predictions": self.predictions,
            "timings": self.timings,
        }


StepHook = Callable[[], None]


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
        self.eye_port = np.zeros(3)
        self._hold = PoseHold(rc.mass, rc.inertia)
        # what ``ride`` keeps: (episode, the state its last step left, where the tip rests and its rotation,
        # the port then)
        self._rest: tuple[int, Array, Array, Array, Array] | None = None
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
        record.status = "running"
        self._rest = None  # the tool rides on from wherever the task leaves it
        try:
            record.result = body(record)
            record.status = "done"
        except TaskRefused as e:
            record.status, record.reason = "refused", str(e)
            self.robot.hold()
        except TaskStopped:
            record.status, record.reason = "stopped", "stopped by request"
            self.robot.hold()
        except TaskFault as e:
            record.status, record.reason, record.fault = "failed", str(e), e.code
            self._hold_quietly()
        except SimFault as e:  # a NaN or a MuJoCo warning: the task faults, the tool stays where it was
            record.status, record.reason, record.fault = "failed", f"simulator fault: {e}", "simulator"
            self._hold_quietly()
        except Exception as e:  # a bug: fail loudly, stop the tool
            record.status, record.reason, record.fault = "failed", f"{type(e).__name__}: {e}", "internal"
            self._hold_quietly()
        return record

    def ride(self, steps: int) -> None:
        """Idle for ``steps`` control steps at rest on the eye: the tool keeps its pose in the eye's frame,
        following the sclera port, which rides on the eye and whose position the robot knows (the
        simulator's eye translates). Held still in the world instead, a moving eye slides its port off the
        shaft (up to 0.48 mm of sclera error within 5 s at 0.3 mm and 0.2 Hz; riding, 0.007) and its
        retina under a tip that landed (0.5 mm across it, 0.16 mm into it: ``benchmarks.idle_ride``). On a
        still eye the wrench is exactly zero. A latched stop does not end the ride: it halts a task, and
        what is left at rest on the eye stays at rest on it (braked in the world, the tool would do the
        harm above; the service brakes in the world only on a fault while idle). Moved by anything else
        since its last step (a task, a reset), it rides on from where it is now."""
        robot = self.robot
        for _ in range(steps):
            if not self.cfg.ride_idle:
                robot.apply(np.zeros(6))
                continue
            x, port, v_port = robot.state(), robot.sclera_point(), robot.sclera_velocity()
            r = self._rest
            if r is None or r[0] != robot.episode or not np.array_equal(r[1], x):  # moved by another since
                r = (robot.episode, x, x[0:3].copy(), x[3:12].reshape(3, 3).copy(), port.copy())
            # the rest moved as the port has since: exactly the rest itself on a still eye, where the hold's
            # wrench is then exactly zero (port + (tip − port) is not: round-off set a stopped tool creeping)
            u = self._hold.control(x, r[2] + (port - r[4]), v_port, r[3])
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

    def sphere_point(self, eye: SphereFit, uv: Array, start: Array | None = None) -> Array | None:
        """The point of the sphere's retina side seen at pixel uv (2,), or None where none is: Gauss–Newton
        on the sphere's tangent plane with the camera's calibration (``Robot.project``), from ``start`` (a
        rough estimate of it) or the sphere's bottom, below the microscope."""
        c, r = eye.centre, eye.radius
        n = np.array([0.0, 0.0, -1.0]) if start is None or not np.all(np.isfinite(start)) else start - c
        n = n / np.linalg.norm(n)
        h = 1e-4  # rad: a step along the sphere for the Jacobian (~1 µm)
        for _ in range(30):
            t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(n, t1)
            uvs = self.robot.project(c + r * np.array([n, n + h * t1, n + h * t2]))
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
    def _check_stop(self) -> None:
        if self.stop():
            raise TaskStopped()

    def perceive(self, record: TaskRecord, goals_uv: Array) -> Estimate:
        frame = self.robot.camera()
        x = self.robot.state()
        t0 = time.perf_counter()
        est = self.perception.predict(frame, goals_uv, x)
        dt = time.perf_counter() - t0
        record.timings["predict_ms"].append(1e3 * dt)
        self._check_stall("perception", dt, x)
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

    def _check_stall(self, what: str, seconds: float, x: Array) -> None:
        """A slow call while the tool moves stalls the control loop; at rest (a localization's batch of
        predictions, a first plan) it only keeps the surgeon waiting."""
        if seconds > self.cfg.max_compute_s and np.any(x[12:18] != 0.0):
            raise TaskFault(
                "stall", f"{what} took {seconds:.2f} s (limit {self.cfg.max_compute_s} s): the loop stalled"
            )

    def check_fresh(self, est: Estimate) -> None:
        """Property: no motion on a stale estimate (too old, or from before a reset)."""
        if est.episode != self.robot.episode:
            raise TaskRefused("the estimate is from before a reset")
        age = self.robot.time - est.time
        if age > self.cfg.max_estimate_age_s:
            raise TaskRefused(f"the estimate is {age:.3f} s old (limit {self.cfg.max_estimate_age_s} s)")

    def check_on_retina(self, points: Array) -> None:
        """Property: a predicted goal far off the localized retina is not acted on (pause and ask)."""
        eye = self.current_eye()
        if eye is None:
            return
        off = _off_sphere(np.atleast_2d(points), eye)
        if off.max() > self.cfg.max_goal_off_retina_mm:
            raise TaskRefused(
                f"predicted goal {off.max():.3f} mm off the localized retina (limit "
                f"{self.cfg.max_goal_off_retina_mm} mm): paused, confirm the goal or localize again"
            )

    def _insertion(self) -> tuple[Array, Array, float]:
        """The tip, the shaft's axis (from the port toward the tip) and the tip's depth past the port [mm]."""
        p, R, _, _ = unpack_state(self.robot.state())
        axis = R[:, 0]
        return p, axis, float(axis @ (p - self.robot.sclera_point()))

    def check_off_the_needle(self, uv: Array) -> None:
        """Property: no pixel of a task lies on the needle's own image (``TaskConfig.tool_clear_px``): the
        shaft from ``tip_free_mm`` behind the tip to the port; a pixel on the tip itself is allowed."""
        uv = np.atleast_2d(uv)
        on, d = self._on_the_needle(uv)
        if np.any(on):
            k = int(np.argmax(on))
            raise TaskRefused(
                f"pixel ({uv[k, 0]:.0f}, {uv[k, 1]:.0f}) is on the needle ({d[k]:.1f} px from its shaft): "
                "the retina there is hidden; click beside the needle"
            )

    def _on_the_needle(self, uv: Array) -> tuple[NDArray[np.bool_], Array]:
        """Which pixels uv (K, 2) lie on the needle's shaft, and each one's distance from it [px]."""
        cfg = self.cfg
        if cfg.tool_clear_px == 0:
            return np.zeros(len(uv), bool), np.full(len(uv), np.inf)
        p, axis, length = self._insertion()
        s = np.arange(cfg.tip_free_mm, max(length, cfg.tip_free_mm) + 0.05, 0.05)  # ~1 px apart
        tip, *shaft = self.robot.project(p - np.r_[0.0, s][:, None] * axis)  # the tip, then the shaft
        d = np.min(np.linalg.norm(uv[:, None, :] - np.array(shaft)[None, :, :], axis=2), axis=1)
        return (d < cfg.tool_clear_px) & (np.linalg.norm(uv - tip, axis=1) >= cfg.tool_clear_px), d

    def horizon(self, length_mm: float, speed: float) -> int:
        n = math.ceil(length_mm / speed / self.robot.config.dt)
        return int(min(max(n, self.cfg.min_nodes), self.cfg.max_nodes))

    def _port_path(self, n: int) -> Array:
        """Where the port will be at each node 0..n (n+1, 3) of a plan made now: led on at its velocity
        (``_lead_s``), so that the shaft a plan keeps through it does not trail a moving eye."""
        port = self.robot.sclera_point()
        if not self.cfg.port_lead:
            return np.broadcast_to(port, (n + 1, 3))
        return port + self._port_ahead(np.arange(n + 1) * self.robot.config.dt)

    def _port_ahead(self, seconds: NDArray[np.floating[Any]] | float) -> Array:
        """How far the port (and all that rides on the eye with it) will have moved ``seconds`` from now
        (… , 3), at its velocity and led at most as far as ``_lead_s``: one rule for the port a plan pivots
        about, a navigate goal and a vessel's waypoints."""
        return np.asarray(self._lead_s(seconds)[..., None] * self.robot.sclera_velocity(), float)

    def _lead_s(self, seconds: NDArray[np.floating[Any]] | float) -> Array:
        """How far ahead (s) a point riding on the moving eye is led: to when the tip gets there, but at
        most one replan and the unreplanned end (``min_replan_nodes``, flown as planned) away: until then
        the next replan leads it again, from the port's newer speed."""
        horizon = (self.cfg.replan_every + self.cfg.min_replan_nodes) * self.robot.config.dt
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
        t0 = time.perf_counter()
        res = solve(problem, x0, init, ddp or self.cfg.ddp)
        ms = 1e3 * (time.perf_counter() - t0)
        self._check_stall("planning", ms / 1e3, x0)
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
        the plan is flown, ``_port_path``), validated."""
        ports = self._port_path(n)
        problem = reach_problem(self.dynamics, n, goal, ports, self.cfg.reach)
        res = self.plan(record, problem, x0, init, label)
        self.validate(record, res, limits, retina, ports)
        return res

    def validate(
        self,
        record: TaskRecord,
        res: DDPResult,
        limits: PlanLimits,
        retina: SphereFit | None,
        ports: Array,
    ) -> None:
        """Refuse a plan that breaks a limit, about the ports its problem was made for: (3,), or one per
        node (N+1, 3) where a moving eye will have taken it (``_port_path``)."""
        rep = validate_plan(res, self.robot.config.dt, limits, ports, retina)
        record.plans[-1]["validation"] = {"ok": rep.ok, "reasons": list(rep.reasons), **rep.metrics}
        if not rep.ok:
            raise TaskRefused("plan refused: " + "; ".join(rep.reasons))

    def clamp(self, u: Array, x: Array) -> Array:
        """The commanded wrench u (6,) at state x (18,) within the limits: the next speed at most
        ``limits.max_speed_mm_s``, the force at most mass · ``limits.max_accel_mm_s2``, the torque at most
        ``max_torque`` (directions kept)."""
        u = np.array(u, float)
        lim, rc = self.cfg.limits, self.robot.config
        v, w = x[12:15], x[15:18]
        coriolis = np.cross(w, v)
        v_next = v + (u[0:3] / rc.mass - coriolis) * rc.dt
        s = float(np.linalg.norm(v_next))
        if s > lim.max_speed_mm_s:  # brake to the speed limit along the commanded direction
            u[0:3] = rc.mass * ((v_next * (lim.max_speed_mm_s / s) - v) / rc.dt + coriolis)
        for sl, cap in ((slice(0, 3), rc.mass * lim.max_accel_mm_s2), (slice(3, 6), self.cfg.max_torque)):
            n = float(np.linalg.norm(u[sl]))
            if n > cap:
                u[sl] *= cap / n
        return u

    def execute(self, record: TaskRecord, plan: DDPResult, k0: int, k1: int) -> None:
        """Fly nodes k0 → k1 of ``plan`` with its feedback gains, watching stop and tracking."""
        ctl = TrackingController(plan, self.dynamics)
        off_since: float | None = None
        x = self.robot.state()
        for k in range(k0, k1):
            self._check_stop()
            u = self.clamp(ctl.control(k, x), x)
            x = self.robot.apply(u)
            t = self.robot.time
            record.path.append([t, *x[0:3].tolist()])
            if self.truth is not None:
                record.truth.append([t, *self.truth()])
            speed = float(np.linalg.norm(x[12:15]))
            if speed > self.cfg.limits.max_speed_mm_s * (1 + 1e-6):  # only an outside push gets here
                raise TaskFault(
                    "speed", f"tip speed {speed:.2f} mm/s above {self.cfg.limits.max_speed_mm_s} mm/s"
                )
            err = float(np.linalg.norm(x[0:3] - plan.X[k + 1, 0:3]))
            if err > self.cfg.track_tolerance_mm:
                off_since = t if off_since is None else off_since
                if t - off_since >= self.cfg.track_fault_s:
                    raise TaskFault("tracking", f"tip {err:.3f} mm off the plan for {t - off_since:.3f} s")
            else:
                off_since = None
            if self.on_step is not None:
                self.on_step()

    # ------------------------------------------------------------------ the tasks
    def navigate(self, u: float, v: float, record: TaskRecord | None = None) -> TaskRecord:
        rec = record or TaskRecord("navigate", {"u": u, "v": v})
        return self.run(rec, lambda r: self._navigate(r, np.array([[u, v]], float)))

    def _tracker(self, uv: Array) -> PixelTracker | None:
        """A tracker of the pixels uv (K, 2) from the current frame, or None when tracking is off."""
        cfg = self.cfg.tracker
        return None if cfg is None else PixelTracker(self.robot.camera().image, uv, cfg)

    def _fuse(self, ests: list[Estimate], prior: tuple[Array, float] | None = None) -> tuple[Array, float]:
        """The newest ``fuse_window`` estimates of the goal, and a prior (point, spread) if given, fused by
        inverse variance; with the fused spread."""
        recent = ests[-self.cfg.fuse_window :]
        G = np.array([e.world[0] for e in recent]).reshape(-1, 3)
        S = np.array([max(_spread(e), self.cfg.spread_floor_mm) for e in recent])
        D = np.array([float(np.linalg.norm(e.d[0])) for e in recent])
        w = 1.0 / (S**2 + (self.cfg.fuse_distance_spread * D) ** 2)
        if prior is not None:
            G, w = np.vstack([G, prior[0]]), np.r_[w, 1.0 / prior[1] ** 2]
        return (w[:, None] * G).sum(0) / w.sum(), float(1.0 / math.sqrt(w.sum()))

    def _vouches(self, est: Estimate, eye: SphereFit | None) -> bool:
        """An estimate is fused: certain enough and, on a localized eye, within ``eye_outlier_mm`` of it."""
        if not self._good(est):
            return False
        return eye is None or _off_sphere(est.world[0:1], eye)[0] <= self.cfg.eye_outlier_mm

    def _eye_prior(self, eye: SphereFit, uv: Array, near: Array) -> tuple[Array, float]:
        """The localized sphere's point seen at pixel uv (2,), searched for from ``near`` (the last one, or
        an estimate), as an estimate of the goal with its spread."""
        q = self.sphere_point(eye, uv, near)
        if q is None:
            raise TaskRefused(f"pixel ({uv[0]:.0f}, {uv[1]:.0f}) does not see the localized retina")
        return q, self.cfg.eye_prior_mm

    def _good(self, est: Estimate) -> bool:
        return bool(np.all(self._certain(est)))

    def _require_usable(self, est: Estimate, what: str) -> None:
        """Before moving: every pixel sees the retina and the prediction is certain enough."""
        if not np.all(np.isfinite(est.world)):
            raise TaskRefused(f"{what} does not see the retina")
        if not self._good(est):
            raise TaskRefused(
                f"{what}: prediction uncertainty {float(np.max(est.spread)):.3f} mm is above "
                f"{self.cfg.max_spread_mm} mm: click nearer the tip, localize the eye first (a click on a "
                "localized eye may be flown from afar), or retract the tool and click again"
            )

    def _approach_nodes(self, d: float, landing: bool) -> int:
        """Nodes of a plan over distance d at the nominal speed; a landing's at least those of braking
        evenly at ``land_decel_mm_s2`` from d to rest."""
        n = self.horizon(d, self.cfg.speed_mm_s)
        if landing and self.cfg.land_decel_mm_s2 > 0:
            t = math.sqrt(2.0 * d / self.cfg.land_decel_mm_s2)
            n = min(max(n, math.ceil(t / self.robot.config.dt)), self.cfg.max_nodes)
        return n

    def _receding_horizon(self, goal: Array, x: Array, landing: bool) -> int:
        """Nodes of a replan from state x to ``goal``: the nominal speed's duration, but short enough that
        the least-effort flight does not overshoot. Arriving at rest after T from distance d at speed v
        towards the goal passes the goal when v·T > 3d (the cubic of a double integrator); the retina lies
        just beyond the goal, so T ≤ 2 d / v, which makes the least-effort flight an even deceleration
        (far below the acceleration limit there)."""
        p, R, v, _ = unpack_state(x)
        to_goal = goal - p
        d = float(np.linalg.norm(to_goal))
        n = self._approach_nodes(d, landing)
        v_to = float((R @ v) @ to_goal) / max(d, 1e-12)
        if v_to > 0:
            n = min(n, max(self.cfg.min_landing_nodes, int(2.0 * d / v_to / self.robot.config.dt)))
        return n

    def _stage_point(self, est: Estimate, p: Array) -> Array | None:
        """Where to close in to from tip p on an estimate too uncertain to land on: on the line to it,
        ``standoff_spreads`` spreads short of it (an estimate that much too deep still leaves the tip
        above the retina) and at most ``stage_fraction`` of the way; None for a step below min_stage_mm."""
        cfg = self.cfg
        g = est.world[0]
        L = float(np.linalg.norm(g - p))
        standoff = max(cfg.standoff_spreads * _spread(est), (1.0 - cfg.stage_fraction) * L)
        if L - standoff < cfg.min_stage_mm:
            return None
        return _short_of(g, p, standoff)

    def _close_in(
        self, rec: TaskRecord, point: Array, tracker: PixelTracker | _RidingPixels | None, uv: Array
    ) -> Array:
        """Fly to rest at ``point`` (validated first, with no landing allowance: it is not a landing),
        replanning when the moving eye takes the port along, and keep tracking the clicked pixel; returns
        where the pixel is now."""
        cfg, robot = self.cfg, self.robot
        limits = dataclasses.replace(cfg.limits, landing_radius_mm=0.0)
        x = robot.state()
        n = self.horizon(float(np.linalg.norm(point - x[0:3])), cfg.speed_mm_s)
        port = robot.sclera_point()
        plan = self.plan_reach(rec, n, point, x, None, "stage", limits, self.current_eye())
        k = 0
        while k < plan.U.shape[0]:
            steps = min(cfg.replan_every, plan.U.shape[0] - k)
            self.execute(rec, plan, k, k + steps)
            k += steps
            if tracker is not None:
                uv, _ = tracker.update(robot.camera().image)
            plan, k, port = self._follow_port(rec, plan, k, port, point, "stage", limits, self.current_eye)
        robot.hold()
        return uv

    def _follow_port(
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
        """(plan, k, port): the rest of the plan from node k replanned about the port (led, ``_port_path``;
        the same nodes, warm), when the moving eye has taken it ``port_replan_mm`` from ``port``, where the
        plan was made, and enough nodes are left; else the plan as it is."""
        remaining = plan.U.shape[0] - k
        now = self.robot.sclera_point()
        if remaining < self.cfg.min_replan_nodes or np.linalg.norm(now - port) <= self.cfg.port_replan_mm:
            return plan, k, port
        warm = shift_warm_start(plan, k, remaining)
        return self.plan_reach(rec, remaining, aim, self.robot.state(), warm, label, limits, retina()), 0, now

    def _fly_to(self, rec: TaskRecord, point: Array) -> None:
        """Fly to rest at ``point``, validated, with no pixel to track (retract; the survey's moves)."""
        self._close_in(rec, point, None, np.zeros((0, 2)))

    def _first_estimate(
        self, rec: TaskRecord, uv: Array, tracker: PixelTracker | _RidingPixels | None, max_stages: int
    ) -> tuple[Estimate, Array, int]:
        """The first estimate of the clicked point certain enough to fly on, closing in on it in up to
        ``max_stages`` stages while it is not; with the pixel where it was seen and the stages flown."""
        self.check_off_the_needle(uv)
        est = self.perceive(rec, uv)
        if isinstance(tracker, _RidingPixels):
            tracker.see(est.world)
        stages = 0
        while stages < max_stages and np.all(np.isfinite(est.world)) and not self._good(est):
            self.check_fresh(est)
            point = self._stage_point(est, self.robot.state()[0:3])
            if point is None:
                break
            uv = self._close_in(rec, point, tracker, uv)
            self._check_stop()
            stages += 1
            self.check_off_the_needle(uv)
            est = self.perceive(rec, uv)
        self._require_usable(est, "the clicked pixel" + (f" after closing in {stages}×" if stages else ""))
        return est, uv, stages

    def _navigate(
        self, rec: TaskRecord, uv: Array, hover_mm: float = 0.0, max_stages: int | None = None
    ) -> dict[str, Any]:
        """Land on the retina point at pixel uv (1, 2), or with ``hover_mm`` > 0 come to rest that far
        above it (world z is up, towards the microscope): the survey's stations."""
        cfg, robot = self.cfg, self.robot
        riding = _RidingPixels(robot, uv) if cfg.navigate_port_motion and cfg.tracker is not None else None
        tracker = riding or self._tracker(uv)

        def travel() -> Array:  # how far the eye has taken the clicked point since the click (riding)
            return np.zeros(3) if riding is None else riding.shift()

        eye = self.current_eye()
        landing = hover_mm == 0  # not a hover: braked, and checked against a localized eye
        # a landing on a localized eye: the sphere is an estimate too, and uncertain ones are left out
        on_eye = eye is not None and cfg.eye_prior_mm > 0 and landing
        if on_eye:
            assert eye is not None
            self.check_off_the_needle(uv)
            est, stages = self.perceive(rec, uv), 0
            self.check_fresh(est)
            if self._good(est):  # sure of a goal far off the sphere: one of the two is wrong, ask
                self.check_on_retina(est.world)
        else:
            stages_max = cfg.approach_stages if max_stages is None else max_stages
            est, uv, stages = self._first_estimate(rec, uv, tracker, stages_max)
            self.check_fresh(est)
            self.check_on_retina(est.world)
        prior = self._eye_prior(eye, uv[0], est.world[0]) if on_eye and eye is not None else None
        if riding is not None:  # the depth its pixel follows by: the first estimate, else the sphere's point
            riding.see(est.world[0:1])
            if prior is not None:
                riding.see(prior[0][None])

        def held(e: Estimate) -> Estimate:  # an estimate of the point where it was at the click
            return dataclasses.replace(e, world=e.world - travel()) if riding is not None else e

        def fuse() -> tuple[Array, float]:
            """The fused goal where the eye has taken it now, and its spread: the estimates (and the prior)
            are held as of the click, so those made as a moving eye carried the point fuse."""
            at_click = None if prior is None else (prior[0] - travel(), prior[1])
            g, s = self._fuse([e for e, _ in fused], at_click)
            return g + travel(), s

        # the estimates fused (each held as of the click), each with where the point was then
        fused: list[tuple[Estimate, Array]] = []
        if not on_eye or self._vouches(est, eye):
            fused.append((held(est), uv[0].copy()))
        vouched, skipped = bool(fused), 1 - len(fused)  # a network estimate was fused; those left out
        goal, sigma = fuse()
        goal_then = goal - travel()  # as of the click
        goal0 = goal_then.copy()  # the guard below counts perception's drift, not the eye's travel

        start = robot.state()[0:3] - travel()  # as of the click (staging may have flown while the eye moved)
        careful = landing and not on_eye and cfg.land_spread_mm > 0  # a landing on the network alone

        def standoff(newest: Estimate) -> float:
            """How far short of the goal a landing on the network alone stays, along the line from the
            start: 0 on a certain enough newest estimate, else ``standoff_spreads`` of its spread
            (``land_spread_mm``). An estimate that much too deep along the line leaves the tip short of it."""
            spread = _spread(newest)
            return cfg.standoff_spreads * spread if careful and spread > cfg.land_spread_mm else 0.0

        def aim_at(goal: Array, newest: Estimate) -> Array:
            """Where to fly: the goal, or ``hover_mm`` above it; short of it on the line from the start, as
            the network's training approaches come in, by ``eye_standoff_mm`` on the sphere alone and by the
            standoff of an estimate too uncertain to land on (a standoff straight above, tried on the sphere,
            left the network's estimates there 0.04–0.07 mm too shallow; this, 0.02–0.03)."""
            short = standoff(newest) if vouched else cfg.eye_standoff_mm
            return _short_of(goal, start + travel(), short) + np.array([0.0, 0.0, hover_mm])

        def too_uncertain_to_land(newest: Estimate, what: str) -> TaskRefused:
            return TaskRefused(
                f"the prediction's uncertainty near the goal, {_spread(newest):.3f} mm, is "
                f"above {cfg.land_spread_mm} mm for a landing: {what} (a standoff of "
                f"{standoff(newest):.2f} mm); localize the eye (a landing on it is checked against the "
                "sphere), or confirm the goal"
            )

        # no nearer to look from: do not move
        if 0 < standoff(est) >= float(np.linalg.norm(goal - start - travel())):
            raise too_uncertain_to_land(est, "not moved, the tip is that near the estimate already")

        def wall(goal: Array, now: SphereFit | None) -> SphereFit | None:
            """The retina a plan is validated on, the sphere ``now`` where the eye is: on the localized eye a
            landing may go as deep as its goal (fused from estimates within ``eye_outlier_mm`` of the
            sphere, and the sphere's point), and a micron beyond: the plan's last node reaches its aim only
            to the solver's tolerance, either side (a goal exactly on the wall refused a plan ending 1e-5 mm
            past it)."""
            if now is None or not on_eye:
                return eye
            reach = float(np.linalg.norm(goal - now.centre)) + _SOLVER_REACH_MM
            return dataclasses.replace(now, radius=max(now.radius, reach))

        def wall_now() -> SphereFit | None:  # the wall for the goal flown to, where the eye is now
            return wall(ahead, self.current_eye() if on_eye else None)

        def led(goal: Array, nodes: int) -> Array:
            """Where a riding goal is when a plan of ``nodes`` ends (``_lead_s``), at the port's speed."""
            if riding is None:
                return goal
            return goal + self._port_ahead(nodes * robot.config.dt)

        x = robot.state()
        N = self._approach_nodes(float(np.linalg.norm(aim_at(goal, est) - x[0:3])), landing)
        limits = cfg.limits
        # the goal flown to: as it is now for the first plan, led by the replans (leading the first plans
        # too moved a survey's points enough to put a later vessel waypoint 0.032 mm off, not 0.019; left)
        ahead = goal
        aim, port = aim_at(ahead, est), robot.sclera_point()
        plan = self.plan_reach(rec, N, aim, x, None, "reach", limits, wall(ahead, eye))
        k, frozen, n_est, flown, looks = 0, False, 1, 0, 0
        while k < plan.U.shape[0]:
            steps = min(cfg.replan_every, plan.U.shape[0] - k)
            self.execute(rec, plan, k, k + steps)
            k, flown = k + steps, flown + steps
            if not frozen and flown * robot.config.dt > cfg.max_navigate_s:
                raise TaskFault(
                    "timeout",
                    f"not within {cfg.freeze_depth_mm} mm of the goal in depth and {cfg.freeze_reach_mm} mm "
                    f"in 3-D after {cfg.max_navigate_s} s",
                )
            remaining = plan.U.shape[0] - k
            if remaining == 0:
                continue
            if frozen:  # the goal is frozen, but the shaft keeps to the port the moving eye takes along
                if riding is not None:  # and the goal rides on the eye as well, led to the plan's end
                    goal = goal_then + travel()
                    ahead = led(goal, remaining)
                    aim = aim_at(ahead, est)
                plan, k, port = self._follow_port(rec, plan, k, port, aim, "port", limits, wall_now)
                continue
            if tracker is not None:  # the clicked point where the moving eye has taken it
                uv, _ = tracker.update(robot.camera().image)
            est = self.perceive(rec, uv)
            if not on_eye and not self._good(est):  # flying on would aim at a goal the newest frame no
                robot.hold()  # longer vouches for
                raise TaskRefused(
                    f"prediction uncertainty {float(np.max(est.spread)):.3f} mm above {cfg.max_spread_mm} mm "
                    "in flight: stopped, confirm the goal"
                )
            self.check_fresh(est)
            # fusing assumes one target: estimates from before the tracked eye moved it are of a stale
            # position (riding ones are held as of the click)
            if riding is None:
                fused = [f for f in fused if np.linalg.norm(f[1] - uv[0]) <= cfg.fuse_max_shift_px]
            now = self.current_eye() if on_eye else None  # the sphere where the eye is now
            if now is None or self._vouches(est, now):
                fused.append((held(est), uv[0].copy()))
                vouched = True
            else:
                skipped += 1
            if now is not None and prior is not None:  # from the last: a step or none on a still eye
                prior = self._eye_prior(now, uv[0], prior[0])
            n_est += 1
            goal, sigma = fuse()
            goal_then = goal - travel()
            shift = float(np.linalg.norm(goal_then - goal0))
            if shift > cfg.max_goal_shift_mm:
                robot.hold()
                raise TaskRefused(
                    f"the goal estimate moved {shift:.2f} mm during the approach (limit "
                    f"{cfg.max_goal_shift_mm} mm): perception is not following the retina; stopped, "
                    "confirm the goal"
                )
            x, aim = robot.state(), aim_at(goal, est)
            # a landing freezes on depth, once near in 3-D too; a hover may start at its height, so it freezes
            # on distance
            dist = float(np.linalg.norm(aim - x[0:3]))
            gap = dist if hover_mm > 0 else abs(aim[2] - x[2])
            # at a standoff (an estimate too uncertain to land on, or the localized sphere's point with no
            # estimate agreeing yet) the tool never freezes: it keeps looking as it settles within
            # ``freeze_depth_mm`` of it in depth (counted in 3-D, more validation flights went in:
            # `docs/BENCHMARKS.md`), and is refused below if no frame will do; a frame there may be the
            # first to agree, and the braked landing, arriving slowly, may look last just before it
            at_standoff = standoff(est) > 0 or not vouched
            if gap < cfg.freeze_depth_mm:
                if at_standoff:
                    looks += 1
                    if looks > cfg.land_looks:
                        break
                elif dist < cfg.freeze_reach_mm:
                    frozen = True
            # near a plan's end a replan is not worth its cost, unless the plan would end off the newest aim
            # (the first estimate to agree with a localized eye's sphere, or the first sharp enough to land
            # on, may come at a standoff, and freeze the goal there: replanned once to it)
            ends_off = float(np.linalg.norm(plan.X[-1, 0:3] - aim_at(led(goal, remaining), est)))
            if remaining < cfg.min_replan_nodes and ends_off <= cfg.freeze_depth_mm:
                continue
            n = self._receding_horizon(aim, x, landing) if cfg.receding else remaining
            # A led goal lies off the sphere where the eye is now, as far as the lead's travel crosses it
            # (0.02 mm on the slope of a benchmark landing), but on it when the plan ends: the wall checked
            # takes it in (as a localized landing's goal on the sphere's inside)
            ahead = led(goal, n)
            aim, warm, port = aim_at(ahead, est), shift_warm_start(plan, k, n), robot.sclera_point()
            plan, k = self.plan_reach(rec, n, aim, x, warm, "replan", limits, wall(ahead, now)), 0
        robot.hold()  # at the goal: brake to exactly zero velocity
        goal = goal_then + travel()  # where the eye has taken it by now
        if riding is not None:  # and its pixel (a survey looks round it next)
            uv, _ = riding.update()
        self._check_stop()
        if not vouched:  # at rest above the sphere's point: no network estimate agreed with it
            raise TaskRefused(
                f"closed in to {cfg.eye_standoff_mm} mm of the localized retina's point, and no prediction "
                f"was within {cfg.max_spread_mm} mm and {cfg.eye_outlier_mm} mm of the sphere: stopped, "
                "confirm the goal or localize again"
            )
        if standoff(est) > 0:  # at rest short of an estimate too uncertain to land on
            raise too_uncertain_to_land(est, "stopped short of the estimate")
        p = robot.state()[0:3]
        short = float(np.linalg.norm(aim_at(goal, est) - p))
        if short > cfg.freeze_depth_mm:  # never reported as a landing (or a hover) where it is not one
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
            "eye_prior": prior is not None,  # the localized sphere was fused in
            "skipped": skipped,  # estimates left out (too uncertain, or too far off the sphere)
        }

    def retract(self, mm: float, record: TaskRecord | None = None) -> TaskRecord:
        rec = record or TaskRecord("retract", {"mm": mm})
        return self.run(rec, lambda r: self._retract(r, mm))

    def _retract(self, rec: TaskRecord, mm: float) -> dict[str, Any]:
        """Back the tip out ``mm`` along the shaft, toward the port, to rest: no perception is needed (the
        robot knows its axis), so it works where the network is unsure, e.g. on the retina after a landing
        (the shaft leaves the wall at an angle: backing out raises the tip). Validated like any flight."""
        cfg, robot = self.cfg, self.robot
        if not (math.isfinite(mm) and 0 < mm <= cfg.max_retract_mm):
            raise TaskRefused(f"retract by {mm} mm: must be above 0 and at most {cfg.max_retract_mm} mm")
        p, axis, inside = self._insertion()
        if inside - mm < cfg.min_insertion_mm:
            raise TaskRefused(
                f"retracting {mm} mm would leave the tip {inside - mm:.1f} mm past the port "
                f"(at least {cfg.min_insertion_mm} mm)"
            )
        self._fly_to(rec, p - mm * axis)
        self._check_stop()
        tip = robot.state()[0:3]
        return {"tip": tip.tolist(), "retracted_mm": float(axis @ (p - tip))}

    def localize(self, record: TaskRecord | None = None) -> TaskRecord:
        rec = record or TaskRecord("localize", {})
        return self.run(rec, self._localize)

    def _image_grid(self, counts: tuple[int, int], margin: float) -> Array:
        """(K, 2) pixels of a (columns, rows) grid inside ``margin`` of the camera's frame, row by row."""
        h, w = self.robot.camera().image.shape[:2]
        us = np.linspace(margin * w, (1 - margin) * w, counts[0])
        vs = np.linspace(margin * h, (1 - margin) * h, counts[1])
        return np.array([(u, v) for v in vs for u in us]).reshape(-1, 2)

    def grid_pixels(self) -> Array:
        """(K, 2) pixels of the localization grid, on the camera's frame."""
        return self._image_grid(self.cfg.grid, self.cfg.grid_margin)

    def _certain(self, est: Estimate) -> NDArray[np.bool_]:
        """Per pixel: it sees the retina and its prediction is within the uncertainty bound."""
        finite = np.all(np.isfinite(est.world), axis=1)
        return finite & (np.max(est.spread, axis=1) <= self.cfg.max_spread_mm)

    def _survey(self, rec: TaskRecord, stations: Array) -> dict[str, Any]:
        """Hover over each station pixel in turn, the nearest to the tip's image next, drop to look at it
        and a patch round it from nearer, rise back; then fly back to where the survey began. The hops join
        rests inside the eye, whose ball is convex: none passes nearer the retina than the rests at its
        ends. A station refused (its estimate too uncertain even close in, the goal drifting, a plan over a
        limit) is skipped with the tool at rest, and retried once from another rest; a fault ends the task.
        Returns the certain points and pixels, and each station's retina estimate (None where refused)."""
        cfg, robot = self.cfg, self.robot
        start = robot.state()[0:3].copy()
        port0 = robot.sclera_point().copy()

        def moved() -> Array:  # how far the eye has moved since the survey began: the port rides on it
            return robot.sclera_point() - port0

        h, w = robot.camera().image.shape[:2]
        turns = 2 * np.pi * np.arange(cfg.survey_patch_dirs) / max(cfg.survey_patch_dirs, 1)
        ring = cfg.survey_patch_px * np.stack([np.cos(turns), np.sin(turns)], 1)
        patch = np.vstack([np.zeros((1, 2)), np.round(ring, 9)])  # (1 + dirs, 2): the station first
        retina: list[list[float] | None] = [None] * len(stations)
        pts, pix, visits = [np.zeros((0, 3))], [np.zeros((0, 2))], []
        todo, again = list(range(len(stations))), list[int]()  # this pass's stations; the refused, to retry
        been: list[tuple[Array, Array]] = []  # (pixel, tip in the eye's frame at the start) of each rest
        at, tried = -1, dict[int, int]()  # the rest the tool is at (-1: none); each station's first rest
        while todo or again:
            retry = not todo
            if retry:
                todo, again = again, []
            here = robot.project(robot.state()[None, 0:3])[0]
            i = min(todo, key=lambda j: float(np.linalg.norm(stations[j] - here)))
            todo.remove(i)
            self._check_stop()
            # set out from the station's rest nearest this one (a hop from far off would be too uncertain
            # to fly), flying there between rests already made, inside the eye; a retry, from another
            # rest (the shaft lies elsewhere, the view differs)
            rests = [k for k in range(len(been)) if not (retry and k == tried[i])]
            if retry and not rests:
                continue
            if rests:
                k = min(rests, key=lambda k: float(np.linalg.norm(stations[i] - been[k][0])))
                nearer = np.linalg.norm(stations[i] - been[k][0]) < np.linalg.norm(stations[i] - here) - 1.0
                if k != at and (retry or nearer):
                    self._fly_to(rec, been[k][1] + moved())
                    at = k
            tried.setdefault(i, at)
            visit: dict[str, Any] = {"station": i, "uv": stations[i].tolist(), "retry": retry}
            visits.append(visit)
            try:
                stages = 0 if been else cfg.survey_first_stages  # from the start: a descent
                out = self._navigate(rec, stations[i][None], cfg.survey_hover_mm, max_stages=stages)
            except TaskRefused as e:
                robot.hold()
                visit.update(status="refused", reason=str(e))
                if at >= 0 and np.linalg.norm(robot.state()[0:3] - moved() - been[at][1]) > 1e-6:
                    at = -1  # stopped in flight, between rests
                if not retry:
                    again.append(i)
                continue
            at, rest = len(been), robot.state()[0:3].copy()
            been.append((stations[i], rest - moved()))
            # look from nearer: straight down to ``survey_look_mm`` above the estimate made from the hover
            # (near the goal the network errs ~0.1 mm, well inside the drop), and back up before the next hop
            look = np.asarray(out["goal"]) + np.array([0.0, 0.0, cfg.survey_look_mm])
            if look[2] < rest[2]:
                self._fly_to(rec, look)
            uv = np.asarray(out["goal_uv"]) + patch
            uv = uv[(uv >= 0).all(1) & (uv[:, 0] < w) & (uv[:, 1] < h)]
            uv = uv[~self._on_the_needle(uv)[0]]
            est = self.perceive(rec, uv)
            self.check_fresh(est)
            # the perception's look is biased in depth (the network's: too shallow), the station under the
            # tip otherwise than the pixels beside it
            beside = np.any(uv != np.asarray(out["goal_uv"]), axis=1)
            world = est.world - np.outer(
                np.asarray(self.perception.look_bias_mm)[beside.astype(int)], [0, 0, 1]
            )
            ok, back = self._certain(est), moved()  # on a moving eye: all in the eye's frame at the start
            pts.append(world[ok] - back)
            pix.append(uv[ok])
            seen = (world[0] if ok[0] else np.asarray(out["goal"])) - back  # the station, from nearest
            retina[i] = seen.tolist()
            if look[2] < rest[2]:
                self._fly_to(rec, rest)
            visit.update(status="done", points=int(ok.sum()), tip=out["tip"], retina=retina[i])
        self._fly_to(rec, start + moved())
        now = moved()  # … and back to where the eye is now
        retina = [None if q is None else (np.asarray(q) + now).tolist() for q in retina]
        return {"points": np.vstack(pts) + now, "pixels": np.vstack(pix), "retina": retina, "visits": visits}

    def _localize(self, rec: TaskRecord, extra: Array | None = None) -> dict[str, Any]:
        """Fit the retina's sphere to the grid's predictions from this frame, or, too few of them certain,
        survey the ``survey_grid`` stations and fit to the survey's points. ``extra`` pixels (a vessel's
        waypoints) are surveyed too, after the grid's: their retina estimates come last in the result's
        ``survey.retina``."""
        cfg = self.cfg
        uv = self.grid_pixels()
        est = self.perceive(rec, uv)
        self.check_fresh(est)
        # points the network is unsure of are left out of the fit (the oracle's spread is 0)
        ok = self._certain(est)
        pts, pix = est.world[ok], uv[ok]
        survey: dict[str, Any] | None = None
        what = f"{int(ok.sum())} of {len(uv)} grid pixels predicted within a spread of {cfg.max_spread_mm} mm"
        if ok.sum() < cfg.survey_min_points and min(cfg.survey_grid) > 0:
            stations = self._image_grid(cfg.survey_grid, cfg.survey_margin)
            if extra is not None:
                stations = np.vstack([stations, extra])
            survey = self._survey(rec, stations)
            pts, pix = survey["points"], survey["pixels"]
            flown = sum(v["status"] == "done" for v in survey["visits"])
            what = f"surveyed {flown} of {len(stations)} stations: {len(pts)} points certain"
        t0 = time.perf_counter()
        port = self.robot.sclera_point().copy()  # where the port is now, as are the points
        anchor = None
        if cfg.port_spread_mm > 0:
            anchor = SurfaceAnchor(port[None], cfg.port_wall_mm, cfg.port_spread_mm, cfg.port_bend_mm)
        try:
            sphere = fit_sphere_ransac(pts, cfg.ransac, anchor)
        except ValueError as e:
            raise TaskRefused(f"no sphere fits the predicted retina points ({what}): {e}") from e
        try:  # beside the sphere, which the tasks fly on; a failure is recorded, not a refusal
            fit = fit_ellipsoid(pts, self.cfg.ransac)
            ell: dict[str, Any] = {
                "centre": fit.centre.tolist(),
                "radii": fit.radii.tolist(),
                "axes": fit.axes.tolist(),  # the radii's directions, as columns
                "rms_mm": fit.rms_mm,
            }
        except ValueError as e:
            ell = {"error": str(e)}
        rec.timings["fit_ms"] = [1e3 * (time.perf_counter() - t0)]
        lo, hi = self.cfg.radius_range_mm
        if not lo <= sphere.radius <= hi:
            raise TaskRefused(f"fitted eye radius {sphere.radius:.2f} mm is outside {lo}–{hi} mm: not used")
        self.eye, self.eye_episode = sphere, self.robot.episode
        self.eye_port = port  # where the port was when the eye was fitted
        out: dict[str, Any] = {
            "centre": sphere.centre.tolist(),
            "radius": sphere.radius,
            "rms_mm": sphere.rms_mm,
            "inliers": int(sphere.inliers.sum()),
            "points": pts.tolist(),
            "pixels": pix.tolist(),
            "inlier_mask": sphere.inliers.tolist(),
            "frame_id": est.frame_id,
        }
        if sphere.anchor_residual_mm is not None:  # the port, its signed distance off the retina less its
            # wall, and how far it moved the fitted retina where the points lie
            out["port_anchor"] = {
                "used": sphere.anchored,
                "point": port.tolist(),
                "residual_mm": float(sphere.anchor_residual_mm[0]),
                "bend_mm": sphere.anchor_bend_mm,
            }
        if survey is not None:
            out["survey"] = {"retina": survey["retina"], "visits": survey["visits"]}
        out["ellipsoid"] = ell
        return out

    def _fly_vessel(
        self,
        rec: TaskRecord,
        plan: DDPResult,
        approach: bool,
        f: _Follow,
        tracker: PixelTracker | None,
        limits: PlanLimits,
    ) -> None:
        """Fly the approach (to rest over waypoint 0) or the flight (through the others). Where the eye has
        moved (the port; with a tracker, the waypoints' pixels too), move the fitted sphere and the waypoints
        ahead with it (``_follow_eye``) and replan the rest, validated before it is flown. A still eye flies
        the plan unchanged."""
        cfg, robot = self.cfg, self.robot
        k, done = 0, 0  # steps into the current plan; steps flown since this phase began
        while k < plan.U.shape[0]:
            remaining = plan.U.shape[0] - k
            ahead = np.zeros(len(f.uv), bool)  # the waypoints still to reach
            if approach:
                ahead[0] = True
            else:
                ahead[1:] = f.nodes > done
            if cfg.tracker is not None and remaining >= cfg.min_replan_nodes:
                steps_to = np.array([remaining]) if approach else f.nodes[ahead[1:]] - done  # each one ahead
                W = self._follow_eye(rec, f, tracker, ahead, steps_to.astype(float) * robot.config.dt)
                if W is not None:
                    port = self._port_path(remaining)
                    if approach:
                        problem = reach_problem(self.dynamics, remaining, W[0], port, cfg.reach)
                    else:
                        hover = costs.RetinaHover(f.centre, f.eye.radius, f.hover_mm, band=cfg.hover_band_mm)
                        nodes = f.nodes[ahead[1:]] - done
                        problem = vessel_problem(self.dynamics, remaining, W, nodes, port, hover, cfg.vessel)
                    warm = shift_warm_start(plan, k, remaining)
                    label = "approach-replan" if approach else "vessel-replan"
                    new = self.plan(
                        rec, problem, robot.state(), warm, label, cfg.ddp if approach else cfg.vessel_ddp
                    )
                    self.validate(rec, new, limits, f.sphere(), port)
                    plan, k, remaining = new, 0, new.U.shape[0]
            steps = min(cfg.replan_every, remaining)
            self.execute(rec, plan, k, k + steps)
            k += steps
            done += steps

    def _follow_eye(
        self, rec: TaskRecord, f: _Follow, tracker: PixelTracker | None, ahead: NDArray[np.bool_], lead: Array
    ) -> Array | None:
        """Hover points of the waypoints ``ahead`` where the eye has taken them (without a tracker, where it
        will have when the tip gets there, ``lead`` seconds from now, one each), or None if it has not moved
        (the port within ``port_replan_mm``, and the tracker's pixels, if it has one, within
        ``fuse_max_shift_px``)."""
        cfg, robot = self.cfg, self.robot
        port = robot.sclera_point()
        # the eye translates, and the port rides on it: the sphere and the waypoints move as it did since
        # the flight was planned (``vessel_port_motion``); else the tracker's pixels, on the sphere moved as
        # the network's view of the waypoints ahead did (the median: robust to one) where it sees them sharply
        shift = port - f.port0
        if tracker is None:
            if np.linalg.norm(port - f.port) <= cfg.port_replan_mm:
                return None
            # Each waypoint goes where the eye's present speed takes it by the time the tip passes, at most
            # one replan and the unreplanned end later: a waypoint passed before the next replan, or in the
            # last nodes, which fly as planned, otherwise lags (0.07 mm at the end of a benchmark flight).
            # The sphere is not led: sideways motion hardly moves the retina under the fundus's waypoints
            W = f.first[ahead] + shift + self._port_ahead(lead)
        else:
            uvs, _ = tracker.update(robot.camera().image, ahead)
            moved = float(np.max(np.linalg.norm(uvs[ahead] - f.uv[ahead], axis=1)))
            if moved <= cfg.fuse_max_shift_px and np.linalg.norm(port - f.port) <= cfg.port_replan_mm:
                return None
            est = self.perceive(rec, uvs[ahead])
            self.check_fresh(est)
            world = f.world[ahead] + shift
            if self._good(est):
                world = est.world
                shift = np.median(est.world - f.world[ahead], axis=0)
            f.uv[ahead] = uvs[ahead]
            moved_eye = dataclasses.replace(f.eye, centre=f.eye.centre + shift)
            seen = self._waypoints_seen(moved_eye, uvs[ahead], world)
            W = _hover_points(seen, moved_eye.centre, f.eye.radius, f.hover_mm)
        f.centre, f.port = f.eye.centre + shift, port.copy()
        f.targets[ahead] = W
        return W

    def _waypoints_seen(self, eye: SphereFit, uv: Array, world: Array) -> Array:
        """The waypoints' retina points (K, 3): with ``vessel_on_ray``, where each pixel's ray meets the
        sphere (from the network's point, which stays where no such point is found); else the network's."""
        if not self.cfg.vessel_on_ray:
            return world
        seen = [self.sphere_point(eye, u, w) for u, w in zip(uv, world, strict=True)]
        return np.array([w if q is None else q for q, w in zip(seen, world, strict=True)])

    def follow_vessel(
        self, waypoints_uv: Array, hover_mm: float = 0.2, record: TaskRecord | None = None
    ) -> TaskRecord:
        W = np.asarray(waypoints_uv, float)
        rec = record or TaskRecord("vessel", {"waypoints": W.tolist(), "hover_mm": hover_mm})
        return self.run(rec, lambda r: self._vessel(r, W, hover_mm))

    def _vessel(self, rec: TaskRecord, uv: Array, hover_mm: float) -> dict[str, Any]:
        cfg, robot = self.cfg, self.robot
        if uv.ndim != 2 or uv.shape[1] != 2 or len(uv) < 1:
            raise TaskRefused("waypoints must be a (K, 2) list of pixels")
        self.check_off_the_needle(uv)
        clicked_port = robot.sclera_point().copy()  # the eye where the clicked frame showed it
        eye = self.current_eye()
        survey: dict[str, Any] | None = None  # a survey's retina estimates and visits, the waypoints' last
        if eye is None:  # the hover height needs the retina: localize, surveying the waypoints if need be
            survey = self._localize(rec, extra=uv).get("survey")
        if survey is None:
            est = self.perceive(rec, uv)
            self.check_fresh(est)
            if self._good(est) or min(cfg.survey_grid) == 0:
                self._require_usable(est, "a waypoint pixel")
                world = est.world
            else:  # too far to see them sharply from here: hover over each and look from there
                survey = self._survey(rec, uv)
        if survey is not None:
            first = len(survey["retina"]) - len(uv)
            got = survey["retina"][first:]
            missing = [k for k, q in enumerate(got) if q is None]
            if missing:
                why = {v["station"] - first: v["reason"] for v in survey["visits"] if v["status"] != "done"}
                listed = "; ".join(f"{k}: {why.get(k, 'not reached')}" for k in missing)
                raise TaskRefused(f"waypoints not surveyed: {listed}")
            world = np.array(got, float)
        self.check_on_retina(world)
        # A moving eye has carried the clicked points on since the click (a survey flies a while): seen on
        # the clicked pixels' rays where the eye was then, and moved as the port has since (it rides on the
        # eye). A tracker (``vessel_port_motion`` off) starts from where they are in the frame now
        eye = self.current_eye()  # where the eye is now, after any survey
        assert eye is not None
        travel = robot.sclera_point() - clicked_port
        then = dataclasses.replace(eye, centre=eye.centre - travel)
        seen = self._waypoints_seen(then, uv, world - travel) + travel
        now_uv = robot.project(seen) if np.any(travel) else uv
        tracker = None if cfg.vessel_port_motion else self._tracker(now_uv)
        c, rho = eye.centre, eye.radius
        W = _hover_points(seen, c, rho, hover_mm)  # each at hover height
        clearance = min(cfg.vessel_min_clearance_mm, 0.5 * hover_mm)
        # the flight never lands: hover clearance all along, no landing or leaving ramps
        limits = dataclasses.replace(
            cfg.limits, min_clearance_mm=clearance, landing_radius_mm=0.0, start_radius_mm=0.0
        )
        # Approach: come to rest at hover height over the first waypoint (the hover term's gate is then
        # on from the first node of the flight, which keeps DDP's Gauss–Newton steps well conditioned).
        x = robot.state()
        N0 = self.horizon(float(np.linalg.norm(W[0] - x[0:3])), cfg.speed_mm_s)
        approach_limits = dataclasses.replace(limits, start_radius_mm=1.0)
        approach = self.plan_reach(rec, N0, W[0], x, None, "approach", approach_limits, eye)
        # Plan (and check) the flight from where the approach comes to rest before anything moves.
        x1 = approach.X[-1].copy()
        x1[12:18] = 0.0
        nodes = np.zeros(0, np.intp)
        flight: DDPResult | None = None
        if len(W) > 1:
            length = float(np.linalg.norm(np.diff(W, axis=0), axis=1).sum())
            N = max(self.horizon(length, cfg.vessel_speed_mm_s), len(W) - 1)
            nodes = assign_waypoint_nodes(x1[0:3], W[1:], N)
            hover = costs.RetinaHover(c, rho, hover_mm, band=cfg.hover_band_mm)
            problem = vessel_problem(self.dynamics, N, W[1:], nodes, robot.sclera_point(), hover, cfg.vessel)
            flight = self.plan(rec, problem, x1, None, "vessel", cfg.vessel_ddp)
            self.validate(rec, flight, limits, eye, robot.sclera_point())  # flown after the approach
        f = _Follow(now_uv.copy(), world.copy(), eye, robot.sclera_point().copy(), nodes, hover_mm, W)
        self._fly_vessel(rec, approach, True, f, tracker, dataclasses.replace(limits, start_radius_mm=1.0))
        start = len(rec.path)
        if flight is not None:
            f.port = f.port0.copy()  # the flight was planned about the port before the approach: replanned
            self._fly_vessel(rec, flight, False, f, tracker, limits)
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


class _RidingPixels:
    """Clicked retina points followed by the sclera port's travel instead of through the image
    (``navigate_port_motion``): the port rides on the eye, which the stage translates, so each point is
    where the port's shift since the click took it, and its pixel is the shifted point's. That needs the
    point's depth only roughly (the microscope is 150 mm above the eye: 1 mm of depth changes its scale by
    0.7 %, 0.05 px on a 0.3 mm shift). ``update`` mirrors ``PixelTracker.update``."""

    def __init__(self, robot: Robot, uv: Array) -> None:
        self.robot, self.clicked = robot, np.atleast_2d(np.asarray(uv, float)).copy()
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
        P = self.robot.project(np.vstack([self.points, self.points + s]))
        K = len(self.clicked)
        return self.clicked + (P[K:] - P[:K]), found


@dataclass
class _Follow:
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


def _spread(est: Estimate) -> float:
    """The spread of an estimate's first (clicked) point, its least certain axis (mm)."""
    return float(np.max(est.spread[0]))


def _short_of(goal: Array, towards: Array, mm: float) -> Array:
    """The point ``mm`` short of ``goal`` on the line from it towards ``towards`` (the goal itself at 0)."""
    back = towards - goal
    return np.asarray(goal + back * (mm / max(float(np.linalg.norm(back)), 1e-9)), float)


def _off_sphere(points: Array, eye: SphereFit) -> Array:
    """Each point's (K, 3) distance from the sphere's surface [mm]."""
    return np.abs(np.linalg.norm(points - eye.centre, axis=1) - eye.radius)


def _hover_points(world: Array, centre: Array, rho: float, hover_mm: float) -> Array:
    """Retina points (K, 3) lifted radially to ``hover_mm`` inside the sphere (centre, rho)."""
    radial = np.linalg.norm(world - centre, axis=1)
    return centre + (rho - hover_mm) * (world - centre) / radial[:, None]
