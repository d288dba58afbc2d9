"""``retinav bench``: the paper's Table 1 in simulation, on eyes the network never trained on.

Navigation: ``--points`` targets on a pixel grid over the visible retina, spread round-robin over the eye
seeds; each target is a fresh episode (its own randomization) with the tip started 1.5–3 mm above a pixel
near it, its shaft not over the target, as a surgeon would bring it. Errors are the landed tip minus the
ray cast of the clicked pixel (world axes: z is the microscope's optical axis, i.e. depth), in mm and in
displayed pixels. Distractor: the same episodes, targets and starts with the forceps in view, so that the
two differ only by the forceps (``vs_navigate`` compares them on the targets both flew). Localization:
the runner's, once per eye (a survey where one frame's grid is too uncertain), fitted with RANSAC.
Vessel: waypoints along a curve on each eye, flown at ``hover_mm`` above the localized retina; hover
error against the true retina along the flight. Near: what a surgeon at the service does, ``--points``
fresh episodes with the tip at the service's start (``NEAR_START_MM`` above the retina) and a click
``NEAR_PX`` from it, away from the port. Localized: navigation's targets and starts on an eye localized
first, as at the service (one episode per eye, the localization's; the tool brought to each start in
turn). Writes DIR/bench.json, DIR/BENCH.md and PNG figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import itertools
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from autonomy.perception import NetPerception, OraclePerception, Perception
from autonomy.robot import EyeMotion, SimRobot
from autonomy.tasks import TaskConfig, TaskRecord, TaskRefused, TaskRunner
from planning.lie import Array
from sim.config import SERVICE_START_HEIGHT_MM, EyeConfig, RenderConfig, SimConfig

DEFAULT_EYES = (3000, 3001, 3002, 3003, 3004)
TASKS = ("navigate", "distractor", "localize", "vessel", "near", "localized")
NEAR_PX = 40.0  # a click near the tip: this far from it (1.6 mm on the retina at 0.04 mm/px)
NEAR_START_MM = SERVICE_START_HEIGHT_MM  # … from the service's start height
PAPER: dict[str, dict[str, Any]] = {  # Table 1 of the paper (phantom experiments), mm and pixels
    "navigate": {"x": (0.072, 1.8), "y": (0.130, 3.26), "sclera": 0.704},
    "distractor": {"x": (0.089, 2.24), "y": (0.118, 2.94), "sclera": 0.613},
    "localize": {"x": 0.53, "y": 0.084, "z": 0.292, "radius": 0.152},
    "vessel": {"x": 0.002, "y": 0.003, "z": 0.006, "sclera": 0.059},
}


def _stats(a: Array, keys: tuple[str, ...] = ("mean", "median", "p95", "max")) -> dict[str, float]:
    """Summary statistics of a 1-D array; NaN for each when it is empty (no task got that far)."""
    a = np.asarray(a, float).ravel()
    fns: dict[str, Callable[[Array], Any]] = {
        "mean": np.mean,
        "median": np.median,
        "p95": lambda v: np.percentile(v, 95),
        "max": np.max,
    }
    return {k: float(fns[k](a)) if a.size else float("nan") for k in keys}


def _axis_means(A: Array) -> dict[str, float]:
    """Per-axis means of rows A (n, 3) as {x, y, z}; NaN when there are none."""
    A = np.asarray(A, float).reshape(-1, 3)
    return {k: _stats(A[:, i], ("mean",))["mean"] for i, k in enumerate("xyz")}


ESTIMATE_BINS_MM = (0.0, 0.25, 0.5, 1.0, 2.0, math.inf)


def estimate_errors(
    predictions: list[dict[str, Any]], path: list[list[float]], p0: Array, goal_at: Callable[[float], Array]
) -> list[list[float]]:
    """Each goal estimate of a navigation (its ``TaskRecord.predictions``) against the truth: rows
    [distance from the tip to the true goal, estimate − true goal (x, y, z), the estimate's largest
    spread] in mm. ``goal_at(t)`` is the true goal at time t (it moves with a moving eye); the tip is where
    the executed ``path`` ([t, x, y, z] per control step) had it then, ``p0`` before the first step."""
    if not predictions:
        return []
    P = np.array([[float(predictions[0]["t"]), *p0]] + list(path))  # the first estimate is made at rest
    T = np.array([float(e["t"]) for e in predictions])
    tips = np.stack([np.interp(T, P[:, 0], P[:, k]) for k in (1, 2, 3)], axis=1)
    out = []
    for e, t, tip in zip(predictions, T, tips, strict=True):
        g = goal_at(float(t))
        err = np.asarray(e["world"][0], float) - g
        if np.all(np.isfinite(err)):
            out.append([float(np.linalg.norm(g - tip)), *err.tolist(), float(np.max(e["spread"][0]))])
    return out


def estimate_error_bins(rows: list[list[float]], max_spread_mm: float) -> list[dict[str, Any]]:
    """``estimate_errors`` rows within the uncertainty bound (those a flight may act on), binned by the
    tip's distance to the true goal: the mean abs error per axis and the mean signed depth error (world z;
    negative: the estimate lies deeper than the retina, the direction that ends in a penetration)."""
    A = np.array(rows, float).reshape(-1, 5)
    A = A[A[:, 4] <= max_spread_mm]
    out = []
    for lo, hi in zip(ESTIMATE_BINS_MM[:-1], ESTIMATE_BINS_MM[1:], strict=True):
        m = (A[:, 0] >= lo) & (A[:, 0] < hi)
        E = A[m, 1:4]
        out.append(
            {
                "from_mm": lo,
                "to_mm": None if math.isinf(hi) else hi,
                "n": int(m.sum()),
                **{f"{a}_abs_mm": _mean_or_none(np.abs(E[:, i])) for i, a in enumerate("xyz")},
                "z_signed_mm": _mean_or_none(E[:, 2]),
            }
        )
    return out


def _mean_or_none(a: Array) -> float | None:
    return float(a.mean()) if a.size else None


def ellipsoid_axis_errors(radii: Array, axes: Array, semi_axes: Array) -> Array:
    """Each fitted radius (3,) less the eye's semi-axis along the world axis its direction (a column of
    ``axes``) matches: the simulator's eye is axis-aligned, and the matching is the permutation that
    aligns the directions best (a sphere's directions are arbitrary, and any permutation then fits)."""
    A = np.abs(np.asarray(axes, float))
    perm = max(itertools.permutations(range(3)), key=lambda q: sum(A[q[i], i] for i in range(3)))
    return np.asarray(radii, float) - np.asarray(semi_axes, float)[list(perm)]


def target_grid(n: int, width: int, height: int, margin: float = 0.15) -> Array:
    """n pixels (n, 2) on a near-square grid over the image inside ``margin`` (row-major, truncated)."""
    cols = int(np.ceil(np.sqrt(n * width / height)))
    rows = int(np.ceil(n / cols))
    us = np.linspace(margin * width, (1 - margin) * width, cols)
    vs = np.linspace(margin * height, (1 - margin) * height, rows)
    return np.array([(u, v) for v in vs for u in us])[:n]


def near_target(
    k: int, tip_uv: Array, port_uv: Array, size: tuple[int, int], px: float = NEAR_PX
) -> tuple[float, float]:
    """The k-th click near the tip: ``px`` from it, away from the port's image, straight on and then to
    one side and the other (the needle hides what lies toward the port, and a click on it is refused),
    kept inside the image's middle 70 %."""
    tip, port = np.asarray(tip_uv, float), np.asarray(port_uv, float)
    away = math.atan2(*(tip - port)[::-1])  # the direction from the port's image through the tip
    a = away + (-0.5, 0.0, 0.5)[k % 3] * math.pi
    w, h = size
    u = float(np.clip(tip[0] + px * math.cos(a), 0.15 * w, 0.85 * w))
    v = float(np.clip(tip[1] + px * math.sin(a), 0.15 * h, 0.85 * h))
    return u, v


def vessel_pixels(width: int, height: int, k: int = 5, phase: float = 0.0) -> Array:
    """k waypoints (k, 2) along a gentle S-curve through the middle of the image (a vessel's course)."""
    s = np.linspace(-1.0, 1.0, k)
    u = width * (0.5 + 0.18 * s)
    v = height * (0.5 + 0.10 * np.sin(np.pi * s + phase))
    return np.stack([u, v], 1)


class Bench:
    def __init__(self, args: argparse.Namespace) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        from sim.simulator import EyeSim

        r = 0.5 * args.eye_diameter_mm
        net = None
        if args.perception == "net":
            from models.predict import DEFAULT_THREADS  # torch only where the network is used

            args.threads = DEFAULT_THREADS if getattr(args, "threads", None) is None else args.threads
            net = NetPerception(args.checkpoint, args.threads or None)  # 0: tuned to the load, as the service
        self.sim_cfg = SimConfig(
            eye=dataclasses.replace(EyeConfig(), semi_axes=(r, r, r)),
            render=net.render if net is not None else RenderConfig(),  # as the network's checkpoint records
        )
        self.sim = EyeSim(self.sim_cfg, eye_seed=args.eye_seeds[0])
        self.robot = SimRobot(self.sim, EyeMotion() if args.moving_eye else None)
        self.perception: Perception = net if net is not None else OraclePerception(self.sim)
        self.cfg = dataclasses.replace(TaskConfig(), max_spread_mm=args.max_spread_mm, **args.task_set)
        self.runner = TaskRunner(
            self.robot,
            self.perception,
            self.cfg,
            truth=lambda: (self.sim.tip_clearance(), self.sim.sclera_error()),
        )
        self.args = args
        self.records: list[TaskRecord] = []
        # one frame per eye for the figures, the needle removed: (eye, forceps in view) → image
        self.images: dict[tuple[int, bool], Any] = {}

    def _keep_frame(self, eye: int, forceps: bool) -> None:
        """The figures' frame of ``eye``, the needle removed: the first episode's of each eye and forceps."""
        if (eye, forceps) not in self.images:
            self.images[eye, forceps] = self.sim.render_without_tool()

    def _start_near(self, uv: Array, rng: np.random.Generator) -> None:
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
        self, distractor: bool, near: bool = False, localized: bool = False
    ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """The grid's targets, each from a start near it; ``near``: clicks near the tip from the service's
        start; ``localized``: the grid's targets and starts on each eye localized first (the localize
        task's episode), the eye's targets one after another in that episode."""
        a = self.args
        w, h = self.sim_cfg.camera.width, self.sim_cfg.camera.height
        rows = []
        grid = target_grid(a.points, w, h)
        n_eyes = len(a.eye_seeds)
        order = sorted(range(a.points), key=lambda i: i % n_eyes) if localized else range(a.points)
        fitted: dict[int, str] = {}  # each localized eye: "" or why its localization failed
        for i in order:
            eye = a.eye_seeds[i % n_eyes]
            if localized and eye not in fitted:
                self.robot.reset(eye, 20_000 + i % n_eyes, False)
                loc = self.runner.localize()
                fitted[eye] = "" if loc.status == "done" else f"localization {loc.status}: {loc.reason}"
            elif not localized:  # the distractor's episode is navigate's, the forceps added
                self.robot.reset(eye, 20_000 * int(near) + i, distractor)
            self._keep_frame(eye, distractor)
            if near:
                self.sim.place_tip_at_start(NEAR_START_MM)
                uv = np.array(near_target(i, *self.sim.tip_and_port_pixels(), (w, h)))
            else:
                uv = grid[i]
                self._start_near(uv, np.random.default_rng([eye, i, 0]))  # 0: the starts of before
            g_eye = (
                self.sim.pixel_to_retina(uv[None])[0] - self.sim.eye_center
            )  # the target moves with the eye
            p0, c0 = self.sim.state.p.copy(), self.robot.eye_centre_at(self.robot.time)
            if fitted.get(eye):  # no eye to navigate on: recorded as refused, nothing flown
                rec = TaskRecord("navigate", {"u": float(uv[0]), "v": float(uv[1])}, "refused", fitted[eye])
            else:
                rec = self.runner.navigate(float(uv[0]), float(uv[1]))
            self.records.append(rec)
            g = g_eye + self.sim.eye_center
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
                }
            )
        rows.sort(key=lambda r: r["i"])
        done = [r for r in rows if r["status"] == "done"]
        E = np.array([r["err"] for r in done]).reshape(-1, 3)
        P = np.array([r["err_px"] for r in done]).reshape(-1, 2)
        e3 = np.linalg.norm(E, axis=1)
        pen = np.array([r["penetration"] for r in rows])
        ok = [
            r["status"] == "done" and np.linalg.norm(r["err"]) <= 0.1 and r["penetration"] <= 0.05
            for r in rows
        ]
        summary = {
            "n": len(rows),
            "done": len(done),
            "x_error_mm": _stats(np.abs(E[:, 0])),
            "y_error_mm": _stats(np.abs(E[:, 1])),
            "z_error_mm": _stats(np.abs(E[:, 2])),
            "xy_error_mm": _stats(np.linalg.norm(E[:, 0:2], axis=1)),
            "xy_px": {k: _stats(P[:, i], ("mean",))["mean"] for i, k in enumerate("xy")},
            "err3d_mm": _stats(e3, ("mean", "p95", "max")),
            "sclera_error_mm": {
                "mean": float(np.mean([r["sclera_mean"] for r in rows])),
                "max": float(np.max([r["sclera_max"] for r in rows])),
            },
            "penetration_mm": {"max": float(pen.max())},
            "success_rate": float(np.mean(ok)),
            "statuses": {s: sum(r["status"] == s for r in rows) for s in {r["status"] for r in rows}},
            "estimates_by_distance": estimate_error_bins(
                [e for r in rows for e in r["estimates"]], self.cfg.max_spread_mm
            ),
        }
        return summary, rows

    def _goal_at(self, g_eye: Array, t: float) -> Array:
        """The true goal at time t: the clicked retina point, which moves with the eye."""
        return g_eye + self.robot.eye_centre_at(t)

    # ---------------------------------------------------------------- localization
    def localize(self) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        rows = []
        for j, eye in enumerate(self.args.eye_seeds):
            self.robot.reset(eye, 20_000 + j, False)
            rec = self.runner.localize()
            self.records.append(rec)
            row: dict[str, Any] = {"eye_seed": eye, "status": rec.status, "reason": rec.reason}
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
            rows.append(row)
        done = [r for r in rows if r["status"] == "done"]
        looked = [r["look_bias_mm"] for r in done if "look_bias_mm" in r]
        anchors = [r["result"]["port_anchor"] for r in done if "port_anchor" in r["result"]]
        ells = [r for r in done if "ellipsoid_radii_err" in r]
        summary = {
            "n": len(rows),
            "done": len(done),
            "center_error_mm": _axis_means(np.abs([r["centre_err"] for r in done])),
            "radius_error_mm": _stats(np.abs([r["radius_err"] for r in done]), ("mean",))["mean"],
            "penetration_mm": {"max": max([r.get("penetration", 0.0) for r in rows], default=0.0)},
            "closest_mm": min([r["closest_mm"] for r in rows if "closest_mm" in r], default=None),
            # the ellipsoid fitted beside the sphere to the same points (the tasks fly on the sphere)
            "ellipsoid": {
                "fitted": len(ells),
                "center_error_mm": _axis_means(np.abs([r["ellipsoid_centre_err"] for r in ells])),
                "radii_error_mm": _stats(np.abs([r["ellipsoid_radii_err"] for r in ells]), ("mean", "max")),
            },
            # the fits anchored at the sclera port, and the most the port moved a fitted retina where its
            # points lie (None: no anchor asked)
            "port_anchor": {
                "used": sum(a["used"] for a in anchors),
                "bend_mm_max": max([a["bend_mm"] or 0.0 for a in anchors], default=None),
            }
            if anchors
            else None,
            # the surveys' points' depth error left after the perception's look bias was taken off (the
            # station under the tip; the pixels round it): the mean over eyes of each eye's median; the
            # perception's own bias is this plus the one applied
            "look_bias_mm": {
                "applied": list(self.perception.look_bias_mm),
                "residual": np.mean(looked, axis=0).tolist() if looked else None,
            },
        }
        return summary, rows

    def _look_bias(self, result: dict[str, Any]) -> list[float]:
        """A survey's points' median depth error (world z, + too shallow) against the ray cast of their
        pixels, for its stations' own pixels and for the pixels round them (a still eye's frame)."""
        P, U = np.array(result["points"]), np.array(result["pixels"])
        dz = P[:, 2] - self.sim.pixel_to_retina(U)[:, 2]
        stations = {tuple(v["uv"]) for v in result["survey"]["visits"] if v["status"] == "done"}
        at = np.array([tuple(u) in stations for u in U.tolist()])
        return [float(np.median(dz[m])) if m.any() else float("nan") for m in (at, ~at)]

    # ---------------------------------------------------------------- vessel following
    def vessel(self) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        a = self.args
        w, h = self.sim_cfg.camera.width, self.sim_cfg.camera.height
        rows = []
        for j, eye in enumerate(a.eye_seeds):
            self.robot.reset(eye, 30_000 + j, False)
            self._keep_frame(eye, False)
            uv = vessel_pixels(w, h, 5, phase=0.7 * j)
            self._start_before(uv)
            # the clicked points move with the eye: kept in the eye's frame, placed at each pass's time
            g = self.sim.pixel_to_retina(uv)
            n = np.array([self.sim.inward_normal(p) for p in g])
            hover_rel = g + a.hover_mm * n - self.sim.eye_center  # true hover points, in the eye's frame
            rec = self.runner.follow_vessel(uv, a.hover_mm)
            self.records.append(rec)
            row: dict[str, Any] = {
                "eye_seed": eye,
                "status": rec.status,
                "reason": rec.reason,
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
                Wp = hover_rel + np.array([self.robot.eye_centre_at(t) for t in t_pass])  # true hover points
                row.update(
                    tracking=np.abs(at - Wp).tolist(),
                    plan_tracking=np.abs(at - np.array(res["planned_waypoints"])).tolist(),
                    hover_err=np.abs(flight[:, 1] - a.hover_mm).tolist(),
                    sclera=tr[:, 2].tolist(),
                    penetration=float(max(0.0, -tr[:, 1].min())),
                    path_px=self.sim.project(path).tolist(),
                    clearance=tr[:, 1].tolist(),
                    path_start=res["path_start"],
                )
            rows.append(row)
        done = [r for r in rows if r["status"] == "done"]

        def cat(key: str) -> Array:
            return np.concatenate([np.ravel(r[key]) for r in done]) if done else np.zeros(0)

        summary = {
            "n": len(rows),
            "done": len(done),
            "tracking_error_mm": _axis_means(cat("tracking")),  # against the true hover points
            "plan_tracking_error_mm": _axis_means(cat("plan_tracking")),  # against the plan's (the paper's)
            "hover_error_mm": _stats(cat("hover_err"), ("mean", "max")),
            "sclera_error_mm": _stats(cat("sclera"), ("mean", "max")),
            "penetration_mm": _stats(cat("penetration"), ("max",)),
        }
        return summary, rows

    def render_ms(self, n: int = 5) -> float:
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            self.sim.render()
            ts.append(time.perf_counter() - t0)
        return 1e3 * float(np.median(ts))


def paired_errors(
    base: list[dict[str, Any]], other: list[dict[str, Any]], resamples: int = 4000
) -> dict[str, Any]:
    """Mean absolute error per axis of two runs of the same targets, over the targets both landed, and
    their ratio (other / base): the difference that the runs' one change makes, without the difference
    in which targets each flew. ``ratio_90``: the ratio's 5th and 95th percentiles over ``resamples``
    bootstrap draws of those targets (seeded: a run repeats), which says how far a few dozen flights can
    tell a 10 % difference; None under 2 targets, where a resample tells nothing."""
    theirs = {r["i"]: r for r in other if r["status"] == "done"}
    both = [(r, theirs[r["i"]]) for r in base if r["status"] == "done" and r["i"] in theirs]
    if not both:
        return {"n": 0}
    E = np.abs(np.array([[a["err"], b["err"]] for a, b in both]))  # (n, 2, 3)
    m = E.mean(axis=0)
    draws = E[np.random.default_rng(0).integers(len(both), size=(resamples, len(both)))].mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):  # a base of 0: no ratio (None)
        r = m[1] / m[0]
        lo, hi = np.percentile(draws[:, 1] / draws[:, 0], [5, 95], axis=0)

    def num(v: float, needs: int = 1) -> float | None:  # needs: targets it rests on, at least
        return float(v) if len(both) >= needs and np.isfinite(v) else None

    return {
        "n": len(both),
        "base_mm": dict(zip("xyz", m[0].tolist(), strict=True)),
        "other_mm": dict(zip("xyz", m[1].tolist(), strict=True)),
        "ratio": {ax: num(r[k]) for k, ax in enumerate("xyz")},
        "ratio_90": {ax: [num(lo[k], 2), num(hi[k], 2)] for k, ax in enumerate("xyz")},
    }


def run_bench(args: argparse.Namespace) -> dict[str, Any]:
    b = Bench(args)
    out: dict[str, Any] = {}
    rows: dict[str, Any] = {}
    t0 = time.time()
    for task in args.tasks:
        if task in ("navigate", "distractor", "near", "localized"):
            out[task], rows[task] = b.navigate(
                task == "distractor", near=task == "near", localized=task == "localized"
            )
        elif task == "localize":
            out[task], rows[task] = b.localize()
        elif task == "vessel":
            out[task], rows[task] = b.vessel()
    if "navigate" in rows and "distractor" in rows:
        out["distractor"]["vs_navigate"] = paired_errors(rows["navigate"], rows["distractor"])
    pred = [t for r in b.records for t in r.timings["predict_ms"]]
    plan = [t for r in b.records for t in r.timings["plan_ms"]]
    p_ms = _stats(np.array(pred), ("median",))["median"]
    q_ms = _stats(np.array(plan), ("median",))["median"]
    out["timing"] = {
        "predict_ms": p_ms,
        "plan_ms": q_ms,
        "loop_hz": 1e3 / (p_ms + q_ms),  # one perceive + replan cycle, rendering excluded (the camera's cost)
        "planner_hz": 1e3 / q_ms,
        "perception_hz": 1e3 / p_ms,
        "render_ms": b.render_ms(),
        "bench_seconds": time.time() - t0,
    }
    out["config"] = {
        "perception": args.perception,
        "checkpoint": str(args.checkpoint) if args.perception == "net" else None,
        "threads": getattr(args, "threads", None),
        "render": dataclasses.asdict(b.sim_cfg.render),
        "eye_seeds": list(args.eye_seeds),
        "eye_diameter_mm": args.eye_diameter_mm,
        "points": args.points,
        "moving_eye": dataclasses.asdict(EyeMotion()) if args.moving_eye else None,
        "hover_mm": args.hover_mm,
        "max_spread_mm": args.max_spread_mm,
        "task_set": dict(args.task_set),
        "tasks": list(args.tasks),
        "task_config": _jsonable(dataclasses.asdict(b.cfg)),
    }
    b.sim.close()
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    (outdir / "bench.json").write_text(json.dumps(out, indent=2, allow_nan=True))
    (outdir / "rows.json").write_text(json.dumps(rows))
    (outdir / "BENCH.md").write_text(bench_markdown(out))
    from autonomy.figures import bench_figures  # matplotlib only here

    bench_figures(args, rows, b.images, outdir)
    return out


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def bench_markdown(b: dict[str, Any]) -> str:
    def f(x: Any, nd: int = 4) -> str:
        return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"

    lines = [
        "# RetiNav benchmark: the paper's Table 1 and ours",
        "",
        f"Perception: **{b['config']['perception']}**; eyes {b['config']['eye_seeds']} "
        f"(diameter {b['config']['eye_diameter_mm']} mm); moving eye: {bool(b['config']['moving_eye'])}; "
        f"uncertainty bound {b['config']['max_spread_mm']} mm; task settings changed: "
        f"{b['config'].get('task_set') or 'none'}. "
        "Paper numbers are its phantom experiments (Table 1); ours are simulation on held-out eyes. "
        "Errors are mean absolute per axis (z = depth along the optical axis, which the paper does not "
        "report).",
        "",
        "| error | paper nav | ours nav | paper distractor | ours distractor | paper localize "
        "| ours localize | paper vessel | ours vessel |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    nav, dis, near = b.get("navigate", {}), b.get("distractor", {}), b.get("near", {})
    lzd = b.get("localized", {})
    loc, ves = b.get("localize", {}), b.get("vessel", {})
    ell = loc.get("ellipsoid")

    def paired(vs: dict[str, Any]) -> str:  # the distractor against navigation, on the targets both landed
        if not vs.get("n"):
            return ""
        xyz = lambda key, nd=4: " / ".join(f(vs[key][ax], nd) for ax in "xyz")  # noqa: E731
        interval = " / ".join("–".join(f(v, 2) for v in vs["ratio_90"][ax]) for ax in "xyz")
        return (
            f"; on the {vs['n']} targets both landed, x / y / z mean {xyz('other_mm')} mm against "
            f"navigation's {xyz('base_mm')} (ratio {xyz('ratio', 2)}; 90 % bootstrap interval {interval})"
        )

    def nav_cell(s: dict[str, Any], ax: str) -> str:
        if not s:
            return "—"
        mm = s[f"{ax}_error_mm"]["mean"]
        px = s["xy_px"][ax] if ax in ("x", "y") else None
        return f"{f(mm)}" + (f", {f(px, 2)} px" if px is not None else "")

    for ax in ("x", "y", "z"):
        pn = PAPER["navigate"].get(ax)
        pdx = PAPER["distractor"].get(ax)
        lines.append(
            f"| {ax} | {f'{pn[0]}, {pn[1]} px' if pn else 'NA'} | {nav_cell(nav, ax)} | "
            f"{f'{pdx[0]}, {pdx[1]} px' if pdx else 'NA'} | {nav_cell(dis, ax)} | {PAPER['localize'][ax]} | "
            f"{f(loc.get('center_error_mm', {}).get(ax))} | {PAPER['vessel'][ax]} | "
            f"{f(ves.get('tracking_error_mm', {}).get(ax), 4)} |"
        )
    lines.append(
        f"| sclera (mean) | {PAPER['navigate']['sclera']} | "
        f"{f(nav.get('sclera_error_mm', {}).get('mean'), 4)} | "
        f"{PAPER['distractor']['sclera']} | {f(dis.get('sclera_error_mm', {}).get('mean'), 4)} | NA | NA | "
        f"{PAPER['vessel']['sclera']} | {f(ves.get('sclera_error_mm', {}).get('mean'), 4)} |"
    )
    lines.append(
        f"| radius | NA | NA | NA | NA | {PAPER['localize']['radius']} | {f(loc.get('radius_error_mm'))} "
        "| NA | NA |"
    )
    t = b["timing"]
    lines += [
        "",
        "Beyond the paper's table:",
        "",
        f"- navigation: 3-D error mean {f(nav.get('err3d_mm', {}).get('mean'))} mm, p95 "
        f"{f(nav.get('err3d_mm', {}).get('p95'))}, max {f(nav.get('err3d_mm', {}).get('max'))}; "
        f"max penetration {f(nav.get('penetration_mm', {}).get('max'), 4)} mm; success rate "
        f"{f(nav.get('success_rate'), 2)}; sclera max {f(nav.get('sclera_error_mm', {}).get('max'), 4)} mm",
        f"- distractor (navigation's episodes, the forceps added): 3-D error mean "
        f"{f(dis.get('err3d_mm', {}).get('mean'))} mm; max penetration "
        f"{f(dis.get('penetration_mm', {}).get('max'), 4)} mm; success rate {f(dis.get('success_rate'), 2)}"
        + paired(dis.get("vs_navigate", {})),
        f"- near the tip ({NEAR_PX:g} px from it, the tip {NEAR_START_MM:g} mm up, as at the service): flown "
        f"{near.get('done', '—')} of {near.get('n', '—')}; x / y / z mean "
        + " / ".join(f(near.get(f"{ax}_error_mm", {}).get("mean")) for ax in "xyz")
        + f" mm; max penetration {f(near.get('penetration_mm', {}).get('max'), 4)} mm; success rate "
        f"{f(near.get('success_rate'), 2)}",
        f"- navigation on an eye localized first (the service's flow; the grid's targets and starts): flown "
        f"{lzd.get('done', '—')} of {lzd.get('n', '—')}; x / y / z mean "
        + " / ".join(f(lzd.get(f"{ax}_error_mm", {}).get("mean")) for ax in "xyz")
        + f" mm; max penetration {f(lzd.get('penetration_mm', {}).get('max'), 4)} mm; success rate "
        f"{f(lzd.get('success_rate'), 2)}",
        "- navigate's goal estimates within the uncertainty bound, depth error by the tip's distance to the "
        "goal, mean abs / mean signed (negative: inside the retina): "
        + "; ".join(
            f"{x['from_mm']:g}–{'∞' if x['to_mm'] is None else format(x['to_mm'], 'g')} mm: "
            f"{f(x['z_abs_mm'], 3)} / {f(x['z_signed_mm'], 3)} (n {x['n']})"
            for x in nav.get("estimates_by_distance", [])
        ),
        f"- localization: {loc.get('done', 0)} of {loc.get('n', 0)} done; "
        + (
            "each from one frame (no survey)"
            if loc.get("closest_mm") is None
            else f"the surveys came within {f(loc['closest_mm'], 3)} mm of the retina, max penetration "
            f"{f(loc.get('penetration_mm', {}).get('max'), 4)} mm; their points' depth bias (station / "
            "round it) after the perception's look bias "
            + " / ".join(f(v, 3) for v in loc.get("look_bias_mm", {}).get("applied", []))
            + " mm was taken off: "
            + " / ".join(f(v, 3) for v in (loc.get("look_bias_mm", {}).get("residual") or []))
            + " mm"
        )
        + (
            "; not anchored at the sclera port"
            if not loc.get("port_anchor")
            else f"; anchored at the sclera port in {loc['port_anchor']['used']} of {loc.get('done', 0)}, "
            f"which moved the fitted retina where its points lie by at most "
            f"{f(loc['port_anchor']['bend_mm_max'], 3)} mm"
        )
        + (
            f"; the ellipsoid fitted beside the sphere to the same points ({ell['fitted']} of "
            f"{loc.get('done', 0)} fits): centre "
            + " / ".join(f(ell["center_error_mm"][ax], 3) for ax in "xyz")
            + f" mm, semi-axes {f(ell['radii_error_mm']['mean'], 3)} mm mean, "
            f"{f(ell['radii_error_mm']['max'], 3)} max (unused: the tasks fly on the sphere)"
            if ell
            else ""
        ),
        "- vessel: the table's tracking error is the tip's at each waypoint against the true hover point "
        "there; against the plan's waypoint (the paper's trajectory tracking) it is x / y / z "
        + " / ".join(f(ves.get("plan_tracking_error_mm", {}).get(ax), 5) for ax in "xyz")
        + f" mm; hover error vs the true retina mean "
        f"{f(ves.get('hover_error_mm', {}).get('mean'), 4)} mm, "
        "max "
        f"{f(ves.get('hover_error_mm', {}).get('max'), 4)} mm; max penetration "
        f"{f(ves.get('penetration_mm', {}).get('max'), 4)} mm",
        f"- timing (medians): predict {f(t['predict_ms'], 1)} ms, plan {f(t['plan_ms'], 2)} ms, "
        f"perceive+plan loop {f(t['loop_hz'], 1)} Hz (planner {f(t['planner_hz'], 0)} Hz, perception "
        f"{f(t['perception_hz'], 1)} Hz); "
        f"render {f(t['render_ms'], 1)} ms",
        "",
    ]
    return "\n".join(lines)


def parse_task_set(items: list[str]) -> dict[str, Any]:
    """``FIELD=VALUE`` strings → TaskConfig overrides, each typed as the field's default (int, float or
    bool, or a tuple of numbers written ``A,B``); anything else is a ValueError."""
    defaults = TaskConfig()
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        default = getattr(defaults, name, None)
        if sep and isinstance(default, tuple) and all(isinstance(v, (int, float)) for v in default):
            parts = text.split(",")
            if len(parts) != len(default):
                raise ValueError(f"--set {item!r}: {name} takes {len(default)} numbers, comma-separated")
            out[name] = tuple(type(v)(t) for v, t in zip(default, parts, strict=True))
        elif not sep or not isinstance(default, (int, float)):  # bool is an int
            raise ValueError(f"--set {item!r}: not FIELD=VALUE for a number or flag of TaskConfig")
        elif isinstance(default, bool):
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"--set {item!r}: {name} is true or false")
            out[name] = text.lower() in ("true", "1")
        else:
            out[name] = type(default)(text)  # int("2.5") raises: an int field takes an int
    dataclasses.replace(defaults, **out)  # TaskConfig checks the values together
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="retinav bench", description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--eye-seeds", default=",".join(map(str, DEFAULT_EYES)))
    ap.add_argument("--eye-diameter-mm", type=float, default=25.4)
    ap.add_argument("--perception", choices=["net", "oracle"], default="net")
    ap.add_argument("--checkpoint", default=None, help="GoalNet checkpoint (default: the shipped one)")
    ap.add_argument("--points", type=int, default=50)
    ap.add_argument(
        "--threads",
        type=int,
        default=None,
        help="the network's torch threads, pinned (default: torch's count). The count changes the float "
        "round-off, and a survey's path with it: pinned, a run repeats to the digit (0: tuned to the load)",
    )
    ap.add_argument("--hover-mm", type=float, default=0.2)
    ap.add_argument("--moving-eye", action="store_true")
    ap.add_argument(
        "--max-spread-mm",
        type=float,
        default=TaskConfig().max_spread_mm,
        help="uncertainty bound above which tasks refuse (a safety setting: raise it only to study a net)",
    )
    ap.add_argument(
        "--set",
        dest="task_set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="change a number or flag of TaskConfig, e.g. approach_stages=2 (repeat)",
    )
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    a.tasks = [t for t in a.tasks.split(",") if t]
    bad = set(a.tasks) - set(TASKS)
    if bad:
        ap.error(f"unknown tasks {sorted(bad)}; choose from {TASKS}")
    a.eye_seeds = [int(s) for s in a.eye_seeds.split(",") if s]
    try:
        a.task_set = parse_task_set(a.task_set)
    except ValueError as e:
        ap.error(str(e))
    if not a.eye_seeds or a.points < 1 or a.eye_diameter_mm <= 0 or (a.threads or 0) < 0:
        ap.error("need at least one eye seed, one point, a positive diameter and threads ≥ 0")
    out = run_bench(a)
    print(json.dumps({k: v for k, v in out.items() if k != "config"}, indent=1))
    return 0
