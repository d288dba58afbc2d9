"""The Table 1 benchmark's runs, on eyes the network never trained on: each task's episodes flown in the
simulator, one row per target or eye, summarised by ``stats``.

Navigation: ``points`` targets on a pixel grid over the visible retina, spread round-robin over the eye
seeds; each target is a fresh episode (its own randomization) with the tip started 1.5–3 mm above a pixel
near it, its shaft not over the target, as a surgeon would bring it. Errors are the landed tip minus the
ray cast of the clicked pixel (world axes: z is the microscope's optical axis, i.e. depth), in mm and in
displayed pixels. Distractor: the same episodes, targets and starts with the forceps in view, so that the
two differ only by the forceps (``vs_navigate`` compares them on the targets both flew). Localization:
the runner's, once per eye (a survey where one frame's grid is too uncertain), fitted with RANSAC.
Vessel: waypoints along a curve on each eye, flown at ``hover_mm`` above the localized retina; hover
error against the true retina along the flight. Near: what a surgeon at the service does, ``points``
fresh episodes with the tip at the service's start (``NEAR_START_MM`` above the retina) and a click
``NEAR_PX`` from it, away from the port; far: the same from ``FAR_PX`` away, across the image (reached by
guarded transit). Localized: navigation's targets and starts on an eye localized
first, as at the service (one episode per eye, the localization's; the tool brought to each start in
turn). Worked: Localize on each eye after ten clicks across it in a row, reusing what they saw.
Frame-localize: the paper's localization, each eye's sphere fitted to one frame's grid of predictions
however uncertain, no survey flown.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
from typing import Any

import numpy as np

from autonomy.perception import NetPerception, OraclePerception, Perception
from autonomy.robot import EyeMotion, SimRobot
from autonomy.tasks import TaskRecord, TaskRefused, TaskRunner, TaskStatus
from benchmarks.table1.config import BenchConfig, task_config
from benchmarks.table1.report import config_record
from benchmarks.table1.stats import (
    ellipsoid_axis_errors,
    estimate_errors,
    landing_summary,
    localize_summary,
    paired_errors,
    timing_summary,
    vessel_summary,
    worked_summary,
)
from benchmarks.table1.targets import (
    FAR_PX,
    NEAR_START_MM,
    near_target,
    target_grid,
    vessel_pixels,
    work_clicks,
)
from planning.lie import Array
from sim.config import AnatomyConfig, EyeConfig, RenderConfig, SimConfig

NAVIGATIONS = ("navigate", "distractor", "near", "far", "localized")  # the tasks that land on clicked targets


@dataclasses.dataclass
class BenchRun:
    """What a run produced: bench.json's content, every task's rows, and one frame per eye for the figures
    ((eye, forceps in view) → the frame with the needle removed)."""

    bench: dict[str, Any]
    rows: dict[str, Any]
    images: dict[tuple[int, bool], Any]


class Bench:
    """One simulator, robot, perception and task runner for a whole run: the tasks' episodes reset the
    simulator rather than making a new one, and the records of every task are kept for the timings."""

    def __init__(self, cfg: BenchConfig) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported
        from sim.simulator import EyeSim

        net = None
        self.threads = cfg.threads  # the network's torch threads as resolved (bench.json records them)
        if cfg.perception == "net":
            from models.predict import DEFAULT_THREADS  # torch only where the network is used

            # pinned by default: the count changes the float round-off, and a survey's path with it
            self.threads = DEFAULT_THREADS if cfg.threads is None else cfg.threads
            net = NetPerception(cfg.checkpoint, self.threads or None)  # 0: tuned to the load, as the service
        d = cfg.eye_diameter_mm
        self.sim_cfg = SimConfig(  # each eye its own anatomy, or every eye a sphere of the diameter given
            eye=EyeConfig() if d is None else dataclasses.replace(EyeConfig(), semi_axes=(0.5 * d,) * 3),
            anatomy=AnatomyConfig() if d is None else None,
            render=net.render if net is not None else RenderConfig(),  # as the network's checkpoint records
        )
        self.sim = EyeSim(self.sim_cfg, eye_seed=cfg.eye_seeds[0])
        self.robot = SimRobot(self.sim, EyeMotion() if cfg.moving_eye else None)
        self.perception: Perception = net if net is not None else OraclePerception(self.sim)
        self.cfg = task_config(cfg)  # the tasks' config; the run's own is bench_cfg
        self.runner = TaskRunner(
            self.robot,
            self.perception,
            self.cfg,
            truth=lambda: (self.sim.tip_clearance(), self.sim.sclera_error()),
        )
        self.bench_cfg = cfg
        self.records: list[TaskRecord] = []
        # one frame per eye for the figures, the needle removed: (eye, forceps in view) → image
        self.images: dict[tuple[int, bool], Any] = {}

    def _keep_frame(self, eye: int, forceps: bool) -> None:
        """The figures' frame of ``eye``, the needle removed: the first episode's of each eye and forceps."""
        if (eye, forceps) not in self.images:
            self.images[eye, forceps] = self.sim.render_without_tool()

    def _start_near(self, uv: Array, rng: np.random.Generator) -> None:
        """The tip 1.5–3 mm above a pixel within 60 px of target ``uv``, on the retina and off the image's
        edge, with the shaft clear of the target: where a surgeon would bring the tool before clicking."""
        w, h = self.sim_cfg.camera.width, self.sim_cfg.camera.height
        for _ in range(50):
            s = uv + rng.uniform(-60, 60, 2)
            if (
                20 <= s[0] < w - 20
                and 20 <= s[1] < h - 20
                and np.all(np.isfinite(self.sim.pixel_to_retina(s[None])))
            ):
                self.sim.place_tip_above(s, float(rng.uniform(1.5, 3.0)))
                try:  # a start whose shaft hides the target would be a click on the needle: refused
                    self.runner.check_off_the_needle(uv[None])
                except TaskRefused:
                    continue
                return
        raise RuntimeError(f"no start near {uv}")

    def _start_before(self, uv: Array) -> None:
        """The tip 2 mm up, 36 px short of the first waypoint: toward the port's image if the shaft then
        hides none of the waypoints, else the first of eight directions round it that hides none."""
        for turn in np.pi / 4 * np.array([0, 1, -1, 2, -2, 3, -3, 4]):
            self.sim.place_tip_short_of(uv[0], 36.0, 2.0, float(turn))
            try:
                self.runner.check_off_the_needle(uv)
            except TaskRefused:
                continue
            return
        raise RuntimeError(f"every start near {uv[0]} has the shaft over a waypoint")

    # ---------------------------------------------------------------- navigation
    def navigate(
        self, distractor: bool, near: bool = False, localized: bool = False, far: bool = False
    ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """The grid's targets, each from a start near it; ``near`` / ``far``: clicks near the tip / across
        the image from it, from the service's start; ``localized``: the grid's targets and starts on each
        eye localized first (the localize task's episode), the eye's targets one after another in that
        episode."""
        cfg = self.bench_cfg
        w, h = self.sim_cfg.camera.width, self.sim_cfg.camera.height
        rows = []
        grid = target_grid(cfg.points, w, h)
        n_eyes = len(cfg.eye_seeds)
        order = sorted(range(cfg.points), key=lambda i: i % n_eyes) if localized else range(cfg.points)
        fitted: dict[int, str] = {}  # each localized eye: "" or why its localization failed
        for i in order:
            eye = cfg.eye_seeds[i % n_eyes]
            if localized and eye not in fitted:
                self.robot.reset(eye, 20_000 + i % n_eyes, False)
                loc = self.runner.localize()
                fitted[eye] = "" if loc.status == "done" else f"localization {loc.status}: {loc.reason}"
            elif not localized:  # the distractor's episode is navigate's, the forceps added
                self.robot.reset(eye, 20_000 * int(near) + 30_000 * int(far) + i, distractor)
            self._keep_frame(eye, distractor)
            if near or far:
                self.sim.place_tip_at_start(NEAR_START_MM)
                uv = np.array(near_target(i, *self.sim.tip_and_port_pixels(), (w, h), *([FAR_PX] * far)))
            else:
                uv = grid[i]
                self._start_near(uv, np.random.default_rng([eye, i, 0]))  # this target's own start draws
            g_eye = self.sim.to_eye(self.sim.pixel_to_retina(uv[None])[0])  # the target moves with the eye
            p0, c0 = self.sim.state.p.copy(), self.robot.eye_centre_at(self.robot.time)
            t_click = self.robot.time
            if fitted.get(eye):  # no eye to navigate on: recorded as refused, nothing flown
                rec = TaskRecord(
                    "navigate", {"u": float(uv[0]), "v": float(uv[1])}, TaskStatus.REFUSED, fitted[eye]
                )
            else:
                rec = self.runner.navigate(float(uv[0]), float(uv[1]))
            self.records.append(rec)
            g = self.sim.from_eye(g_eye)
            p = self.sim.state.p
            tr = np.array(rec.truth) if rec.truth else np.zeros((0, 3))
            px = np.abs(self.sim.project(p[None])[0] - self.sim.project(g[None])[0])
            rows.append(
                {
                    "i": i,
                    "eye_seed": eye,
                    "uv": uv.tolist(),
                    "status": rec.status,
                    "reason": rec.reason,
                    **_times(rec, self.robot.time - t_click),
                    "err": (p - g).tolist(),
                    # the most the eye moved from where it was when the task began (0 on a still eye)
                    "eye_travel_mm": max(
                        (float(np.linalg.norm(self.robot.eye_centre_at(q[0]) - c0)) for q in rec.path),
                        default=0.0,
                    ),
                    "err_px": px.tolist(),
                    "landing_px": self.sim.project(p[None])[0].tolist(),
                    "sclera_mean": float(tr[:, 2].mean()) if len(tr) else 0.0,
                    "sclera_max": float(tr[:, 2].max()) if len(tr) else 0.0,
                    "penetration": float(max(0.0, -tr[:, 1].min())) if len(tr) else 0.0,
                    "predict_ms": rec.timings["predict_ms"],
                    "plan_ms": rec.timings["plan_ms"],
                    "estimates": estimate_errors(
                        rec.predictions, rec.path, p0, functools.partial(self._goal_at, g_eye)
                    ),
                    # the shadow's watch on the landing and its contact height's error
                    "shadow": _shadow_row(rec.result, g[2]),
                }
            )
        rows.sort(key=lambda r: r["i"])
        return landing_summary(rows, self.cfg.guards.max_spread_mm), rows

    def _goal_at(self, g_eye: Array, t: float) -> Array:
        """The true goal at time t: the clicked retina point, which moves with the eye."""
        return self.robot.eye_point_at(g_eye, t)

    # ---------------------------------------------------------------- localization
    def localize(self) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """The runner's localization once per eye, each fit against the eye's true centre, radius and
        semi-axes, and a survey's points against the ray casts of their pixels."""
        rows = []
        for j, eye in enumerate(self.bench_cfg.eye_seeds):
            self.robot.reset(eye, 20_000 + j, False)
            t_click = self.robot.time
            rows.append(self._localized(self.runner.localize(), eye, t_click))
        return localize_summary(rows, self.perception.look_bias_mm), rows

    def frame_localize(self) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """The paper's localization on each eye, from the localize task's start: every pixel of one frame's
        grid as the network predicts it, however uncertain (RANSAC leaves the outliers out), fitted by the
        sphere anchored at the port; no survey is flown. Reported with the localize task's keys."""
        one = dataclasses.replace(
            self.cfg,
            localize=dataclasses.replace(self.cfg.localize, survey_grid=(0, 0)),
            guards=dataclasses.replace(self.cfg.guards, max_spread_mm=float("inf")),
        )
        rows, tasks = [], self.runner.cfg
        try:
            self.runner.cfg = one
            for j, eye in enumerate(self.bench_cfg.eye_seeds):
                self.robot.reset(eye, 20_000 + j, False)
                t_click = self.robot.time
                rows.append(self._localized(self.runner.localize(), eye, t_click))
        finally:
            self.runner.cfg = tasks
        return localize_summary(rows, self.perception.look_bias_mm), rows

    def _localized(self, rec: TaskRecord, eye: int, t_click: float) -> dict[str, Any]:
        """A localization's row: its fit against the eye's true centre, radius and semi-axes, and a survey's
        points against the ray casts of their pixels."""
        self.records.append(rec)
        row: dict[str, Any] = {
            "eye_seed": eye,
            "status": rec.status,
            "reason": rec.reason,
            **_times(rec, self.robot.time - t_click),
        }
        if rec.truth:  # a survey flew (none: closest_mm None): how near the retina it came
            clear = float(np.array(rec.truth)[:, 1].min())
            row.update(closest_mm=clear, penetration=max(0.0, -clear))
        if rec.status == "done":
            c = np.array(rec.result["centre"])
            row.update(
                centre_err=(c - self.sim.eye_center).tolist(),
                radius_err=rec.result["radius"] - self.sim.radius,
                true_centre=self.sim.eye_center.tolist(),
                true_radius=self.sim.radius,
                surface_err=self._surface_errors(c, rec.result["radius"]),
                result=rec.result,
            )
            if "survey" in rec.result:
                row["look_bias_mm"] = self._look_bias(rec.result)
            ell = rec.result["ellipsoid"]
            if "centre" in ell:
                row.update(
                    ellipsoid_centre_err=(np.array(ell["centre"]) - self.sim.eye_center).tolist(),
                    ellipsoid_radii_err=ellipsoid_axis_errors(
                        ell["radii"], ell["axes"], self.sim.semi_axes
                    ).tolist(),
                )
        return row

    def worked(self) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """Localize after work: on each eye from the service's start, ``work_clicks`` navigated in a row
        (each from where the last left the tool, by guarded transit where need be; the next in turn that
        the needle does not cover, as a surgeon would click), then Localize, which
        reuses the retina points they left known; its row as the localize task's, with the clicks'."""
        w, h = self.sim_cfg.camera.width, self.sim_cfg.camera.height
        rows = []
        for j, eye in enumerate(self.bench_cfg.eye_seeds):
            self.robot.reset(eye, 40_000 + j, False)
            self._keep_frame(eye, False)
            self.sim.place_tip_at_start(NEAR_START_MM)
            clicks, todo = [], list(work_clicks(w, h))
            while todo:  # as a surgeon works: the next target in turn that the needle does not cover
                hidden = self.runner.on_the_needle(np.array(todo))[0]
                uv = todo.pop(int(np.argmin(hidden)))
                g_eye = self.sim.to_eye(self.sim.pixel_to_retina(uv[None])[0])
                rec = self.runner.navigate(float(uv[0]), float(uv[1]))
                self.records.append(rec)
                err = self.sim.state.p - self.sim.from_eye(g_eye)
                clear = [t[1] for t in rec.truth]
                row = {"status": rec.status, "reason": rec.reason, "err": err.tolist()}
                clicks.append({**row, "closest_mm": min(clear, default=None)})
            t_click = self.robot.time
            row = self._localized(self.runner.localize(), eye, t_click)
            row["clicks"] = clicks
            rows.append(row)
        return worked_summary(rows, self.perception.look_bias_mm), rows

    def _surface_errors(self, centre: Array, radius: float) -> list[float]:
        """The fitted sphere's distance [mm] from the true retina at the localization grid's pixels: the
        retina the camera sees, where the tasks use the fit."""
        g = self.sim.pixel_to_retina(self.runner.grid_pixels())
        g = g[np.all(np.isfinite(g), axis=1)]
        return np.abs(np.linalg.norm(g - centre, axis=1) - radius).tolist()

    def _look_bias(self, result: dict[str, Any]) -> list[float]:
        """A survey's points' median depth error (world z, + too shallow) against the ray cast of their
        pixels, for its stations' own pixels and for the pixels round them (a still eye's frame)."""
        P, U = np.array(result["points"]), np.array(result["pixels"])
        dz = P[:, 2] - self.sim.pixel_to_retina(U)[:, 2]
        stations = {tuple(v["looked_uv"]) for v in result["survey"]["visits"] if v["status"] == "done"}
        at = np.array([tuple(u) in stations for u in U.tolist()])
        return [float(np.median(dz[m])) if m.any() else float("nan") for m in (at, ~at)]

    # ---------------------------------------------------------------- vessel following
    def vessel(self) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """One vessel flight per eye along ``vessel_pixels`` (its phase turned per eye), each waypoint's tip
        against the true hover point there at the time it passed, which moves with a moving eye."""
        cfg = self.bench_cfg
        w, h = self.sim_cfg.camera.width, self.sim_cfg.camera.height
        rows = []
        for j, eye in enumerate(cfg.eye_seeds):
            self.robot.reset(eye, 30_000 + j, False)
            self._keep_frame(eye, False)
            uv = vessel_pixels(w, h, 5, phase=0.7 * j)
            self._start_before(uv)
            # the clicked points move with the eye: kept in the eye's frame, placed at each pass's time
            g = self.sim.pixel_to_retina(uv)
            n = np.array([self.sim.inward_normal(p) for p in g])
            hover_rel = self.sim.to_eye(g + cfg.hover_mm * n)  # true hover points, in the eye's frame
            t_click = self.robot.time
            rec = self.runner.follow_vessel(uv, cfg.hover_mm)
            self.records.append(rec)
            row: dict[str, Any] = {
                "eye_seed": eye,
                "status": rec.status,
                "reason": rec.reason,
                **_times(rec, self.robot.time - t_click),
                "uv": uv.tolist(),
            }
            if rec.status == "done":
                res = rec.result
                tr = np.array(rec.truth)
                flight = tr[res["path_start"] :]
                at = np.array(res["tip_at_waypoints"])
                path = np.array(rec.path)[:, 1:4]
                passes = np.r_[res["path_start"] - 1, res["path_start"] + np.array(res["nodes"], int) - 1]
                t_pass = np.array(rec.path)[passes, 0]
                # the true hover points when the tip passed them
                Wp = np.array([self.robot.eye_point_at(q, t) for q, t in zip(hover_rel, t_pass, strict=True)])
                row.update(
                    tracking=np.abs(at - Wp).tolist(),
                    plan_tracking=np.abs(at - np.array(res["planned_waypoints"])).tolist(),
                    hover_err=np.abs(flight[:, 1] - cfg.hover_mm).tolist(),
                    sclera=tr[:, 2].tolist(),
                    penetration=float(max(0.0, -tr[:, 1].min())),
                    path_px=self.sim.project(path).tolist(),
                    clearance=tr[:, 1].tolist(),
                    path_start=res["path_start"],
                )
            rows.append(row)
        return vessel_summary(rows), rows

    def render_ms(self, n: int = 5) -> float:
        """The median of ``n`` renders of the current frame, in ms: the camera's cost beside the loop's."""
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            self.sim.render()
            ts.append(time.perf_counter() - t0)
        return 1e3 * float(np.median(ts))


def _shadow_row(result: dict[str, Any] | None, goal_z: float) -> dict[str, Any] | None:
    """A landing's shadow report (``ShadowContact.report``) with the fitted contact height's error [mm]
    against the goal's true height (+: too shallow); None where the task left no landing."""
    shadow = (result or {}).get("shadow")
    if shadow is None:
        return None
    z = shadow["contact_z"]
    return {**shadow, "contact_err_mm": None if z is None else z - goal_z}


def _times(rec: TaskRecord, robot_s: float) -> dict[str, float]:
    """A task's robot time from the click to rest, and its perception's and planner's wall time."""
    return {"time_s": robot_s, "compute_s": 1e-3 * sum(rec.timings["predict_ms"] + rec.timings["plan_ms"])}


def run_bench(cfg: BenchConfig) -> BenchRun:
    """Every task of ``cfg`` in its order, on one simulator, then the run's timings and config."""
    b = Bench(cfg)
    out: dict[str, Any] = {}
    rows: dict[str, Any] = {}
    t0 = time.time()
    try:
        for task in cfg.tasks:
            if task in NAVIGATIONS:
                out[task], rows[task] = b.navigate(
                    task == "distractor", task == "near", task == "localized", task == "far"
                )
            elif task == "localize":
                out[task], rows[task] = b.localize()
            elif task == "worked":
                out[task], rows[task] = b.worked()
            elif task == "frame-localize":
                out["frame_localize"], rows["frame_localize"] = b.frame_localize()
            elif task == "vessel":
                out[task], rows[task] = b.vessel()
        if "navigate" in rows and "distractor" in rows:
            out["distractor"]["vs_navigate"] = paired_errors(rows["navigate"], rows["distractor"])
        out["timing"] = timing_summary(
            [t for r in b.records for t in r.timings["predict_ms"]],
            [t for r in b.records for t in r.timings["plan_ms"]],
            b.render_ms(),
            time.time() - t0,
        )
        out["config"] = config_record(cfg, b.sim_cfg, b.robot.given, b.threads, b.cfg)
    finally:
        b.sim.close()
    return BenchRun(out, rows, b.images)
