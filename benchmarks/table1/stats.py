"""The benchmark's statistics, pure functions of the rows that ``runs`` collects: kept apart from the
simulator so that each figure of bench.json can be checked against numbers worked out by hand."""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from planning.lie import Array

ESTIMATE_BINS_MM = (0.0, 0.25, 0.5, 1.0, 2.0, math.inf)  # edges of the tip-to-goal distance bins
SUCCESS_ERR_MM = 0.1  # a landing succeeds within this 3-D error of the goal …
SUCCESS_PENETRATION_MM = 0.05  # … and no deeper than this into the retina on the way


def summary(a: Any, keys: tuple[str, ...] = ("mean", "median", "p95", "max")) -> dict[str, float]:
    """Summary statistics of an array, flattened; NaN for each when it is empty (no task got that far)."""
    a = np.asarray(a, float).ravel()
    fns: dict[str, Callable[[Array], Any]] = {
        "mean": np.mean,
        "median": np.median,
        "p95": lambda v: np.percentile(v, 95),
        "max": np.max,
    }
    return {k: float(fns[k](a)) if a.size else float("nan") for k in keys}


def time_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Of the tasks that finished: robot time from the click to rest (``time_s``), and the perception's and
    planner's wall time in the task (``compute_s``: the simulated robot's clock stands still during a call,
    so a real robot's time lies between the two and their sum)."""
    done = [r for r in rows if r["status"] == "done"]
    return {
        "time_s": summary([r["time_s"] for r in done], ("median", "p95")),
        "compute_s": summary([r["compute_s"] for r in done], ("median", "p95")),
    }


def refusal_counts(rows: list[dict[str, Any]]) -> dict[str, int]:
    """The refusals and faults by reason, their numbers left out (``#``), most frequent first."""
    counts: dict[str, int] = {}
    for r in rows:
        if r["status"] in ("refused", "failed"):
            why = re.sub(r"-?\d+(\.\d+)?", "#", r["reason"])
            counts[why] = counts.get(why, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def shadow_summary(done: list[dict[str, Any]]) -> dict[str, Any]:
    """Of the landings: how many the shadow's watch fitted a contact height for, and that height's error
    against the true goal's [mm] (+: too shallow), signed median and |error| mean / p95 / max."""
    shadows = [r.get("shadow") or {} for r in done]
    errs = np.array([sh["contact_err_mm"] for sh in shadows if sh.get("contact_z") is not None])
    return {
        "fitted": int(errs.size),
        "landings": len(done),
        "median_mm": summary(errs, ("median",))["median"],
        "abs_err_mm": summary(np.abs(errs), ("mean", "p95", "max")),
    }


def axis_means(A: Any) -> dict[str, float]:
    """Per-axis means of rows A (n, 3) as {x, y, z}; NaN when there are none."""
    A = np.asarray(A, float).reshape(-1, 3)
    return {k: summary(A[:, i], ("mean",))["mean"] for i, k in enumerate("xyz")}


def mean_or_none(a: Array) -> float | None:
    """The mean, or None (JSON null) for an empty array: a bin that nothing fell in has no mean."""
    return float(a.mean()) if a.size else None


def estimate_errors(
    predictions: list[dict[str, Any]], path: list[list[float]], p0: Array, goal_at: Callable[[float], Array]
) -> list[list[float]]:
    """Each goal estimate of a navigation (its ``TaskRecord.predictions``) against the truth: rows
    [distance from the tip to the true goal, estimate − true goal (x, y, z), the estimate's largest
    spread] in mm. ``goal_at(t)`` is the true goal at time t (it moves with a moving eye); the tip is where
    the executed ``path`` ([t, x, y, z] per control step) had it then, ``p0`` before the first step. A
    transit hop's looks (marked ``hop``) are of other points and left out."""
    if not predictions:
        return []
    P = np.array([[float(predictions[0]["t"]), *p0]] + list(path))  # the first estimate is made at rest
    T = np.array([float(e["t"]) for e in predictions])
    tips = np.stack([np.interp(T, P[:, 0], P[:, k]) for k in (1, 2, 3)], axis=1)
    out = []
    for e, t, tip in zip(predictions, T, tips, strict=True):
        if "hop" in e:
            continue
        g = goal_at(float(t))
        err = np.asarray(e["world"][0], float) - g
        if np.all(np.isfinite(err)):
            out.append([float(np.linalg.norm(g - tip)), *err.tolist(), float(np.max(e["spread"][0]))])
    return out


def estimate_error_bins(rows: Sequence[Sequence[float]], max_spread_mm: float) -> list[dict[str, Any]]:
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
                **{f"{a}_abs_mm": mean_or_none(np.abs(E[:, i])) for i, a in enumerate("xyz")},
                "z_signed_mm": mean_or_none(E[:, 2]),
            }
        )
    return out


def ellipsoid_axis_errors(radii: Any, axes: Any, semi_axes: Any) -> Array:
    """Each fitted radius (3,) less the eye's semi-axis along the world axis its direction (a column of
    ``axes``) matches: the simulator's eye is axis-aligned, and the matching is the permutation that
    aligns the directions best (a sphere's directions are arbitrary, and any permutation then fits)."""
    A = np.abs(np.asarray(axes, float))
    perm = max(itertools.permutations(range(3)), key=lambda q: sum(A[q[i], i] for i in range(3)))
    return np.asarray(radii, float) - np.asarray(semi_axes, float)[list(perm)]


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


def landing_summary(rows: list[dict[str, Any]], max_spread_mm: float) -> dict[str, Any]:
    """A navigation task's figures from its rows (one per target, as ``runs`` collects them): errors of
    the landings that finished, the whole task's sclera error and penetration, and the success rate over
    every target (a refused or stopped one counts as a failure)."""
    done = [r for r in rows if r["status"] == "done"]
    E = np.array([r["err"] for r in done]).reshape(-1, 3)
    P = np.array([r["err_px"] for r in done]).reshape(-1, 2)
    e3 = np.linalg.norm(E, axis=1)
    pen = np.array([r["penetration"] for r in rows])
    ok = [
        r["status"] == "done"
        and np.linalg.norm(r["err"]) <= SUCCESS_ERR_MM
        and r["penetration"] <= SUCCESS_PENETRATION_MM
        for r in rows
    ]
    return {
        "n": len(rows),
        "done": len(done),
        "x_error_mm": summary(np.abs(E[:, 0])),
        "y_error_mm": summary(np.abs(E[:, 1])),
        "z_error_mm": summary(np.abs(E[:, 2])),
        "xy_error_mm": summary(np.linalg.norm(E[:, 0:2], axis=1)),
        "xy_px": {k: summary(P[:, i], ("mean",))["mean"] for i, k in enumerate("xy")},
        "err3d_mm": summary(e3, ("mean", "p95", "max")),
        "sclera_error_mm": {
            "mean": float(np.mean([r["sclera_mean"] for r in rows])),
            "max": float(np.max([r["sclera_max"] for r in rows])),
        },
        "penetration_mm": {"max": float(pen.max())},
        "success_rate": float(np.mean(ok)),
        "statuses": {s: sum(r["status"] == s for r in rows) for s in {r["status"] for r in rows}},
        **time_summary(rows),
        "refusals": refusal_counts(rows),
        "shadow": shadow_summary(done),
        "estimates_by_distance": estimate_error_bins(
            [e for r in rows for e in r["estimates"]], max_spread_mm
        ),
    }


def localize_summary(rows: list[dict[str, Any]], look_bias_applied: Sequence[float]) -> dict[str, Any]:
    """The localization task's figures from its rows (one per eye); ``look_bias_applied``: the depth bias
    the perception takes off its points (station, round it), reported beside what was left."""
    done = [r for r in rows if r["status"] == "done"]
    looked = [r["look_bias_mm"] for r in done if "look_bias_mm" in r]
    anchors = [r["result"]["port_anchor"] for r in done if "port_anchor" in r["result"]]
    ells = [r for r in done if "ellipsoid_radii_err" in r]
    return {
        "n": len(rows),
        "done": len(done),
        **time_summary(rows),
        "refusals": refusal_counts(rows),
        "center_error_mm": axis_means(np.abs([r["centre_err"] for r in done])),
        "radius_error_mm": summary(np.abs([r["radius_err"] for r in done]), ("mean",))["mean"],
        # the fitted sphere against the true retina where the camera sees it (the tasks' use of it): a
        # sphere's centre and radius mean little for an eye that is not one
        "surface_error_mm": summary(
            np.concatenate([r["surface_err"] for r in done] or [[]]), ("mean", "max")
        ),
        "penetration_mm": {"max": max([r.get("penetration", 0.0) for r in rows], default=0.0)},
        "closest_mm": min([r["closest_mm"] for r in rows if "closest_mm" in r], default=None),
        # the ellipsoid fitted beside the sphere to the same points (the tasks fly on the sphere)
        "ellipsoid": {
            "fitted": len(ells),
            "center_error_mm": axis_means(np.abs([r["ellipsoid_centre_err"] for r in ells])),
            "radii_error_mm": summary(np.abs([r["ellipsoid_radii_err"] for r in ells]), ("mean", "max")),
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
            "applied": list(look_bias_applied),
            "residual": np.mean(looked, axis=0).tolist() if looked else None,
        },
    }


def worked_summary(rows: list[dict[str, Any]], look_bias_applied: Sequence[float]) -> dict[str, Any]:
    """Localize after work (one row per eye): the localization's figures as the localize task's, how many
    survey stations the clicks before it left known, and the clicks themselves: landed, their error, the
    nearest any came to the retina, and their refusals."""
    out = localize_summary(rows, look_bias_applied)
    known = [r["result"]["known"]["stations_known"] for r in rows if r["status"] == "done"]
    out["stations_known"] = summary(known, ("median",))["median"]
    clicks = [c for r in rows for c in r["clicks"]]
    landed = [c for c in clicks if c["status"] == "done"]
    closest = [c["closest_mm"] for c in clicks if c["closest_mm"] is not None]
    out["clicks"] = {
        "n": len(clicks),
        "landed": len(landed),
        "err_mm": axis_means(np.abs([c["err"] for c in landed])),
        "deepest_mm": max(0.0, -min(closest, default=0.0)),
        "refusals": refusal_counts(clicks),
    }
    return out


def vessel_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The vessel task's figures from its rows (one per eye), over every waypoint and step of the flights
    that finished."""
    done = [r for r in rows if r["status"] == "done"]

    def cat(key: str) -> Array:
        return np.concatenate([np.ravel(r[key]) for r in done]) if done else np.zeros(0)

    return {
        "n": len(rows),
        "done": len(done),
        **time_summary(rows),
        "refusals": refusal_counts(rows),
        "tracking_error_mm": axis_means(cat("tracking")),  # against the true hover points
        "plan_tracking_error_mm": axis_means(cat("plan_tracking")),  # against the plan's (the paper's)
        "hover_error_mm": summary(cat("hover_err"), ("mean", "max")),
        "sclera_error_mm": summary(cat("sclera"), ("mean", "max")),
        "penetration_mm": summary(cat("penetration"), ("max",)),
    }


def timing_summary(
    predict_ms: Sequence[float], plan_ms: Sequence[float], render_ms: float, bench_seconds: float
) -> dict[str, float]:
    """Medians of every prediction's and plan's time over the run, and the rates they allow: one perceive
    and replan cycle makes the loop (rendering excluded: it is the camera's cost, not the method's)."""
    p_ms = summary(np.array(predict_ms), ("median",))["median"]
    q_ms = summary(np.array(plan_ms), ("median",))["median"]
    return {
        "predict_ms": p_ms,
        "plan_ms": q_ms,
        "loop_hz": 1e3 / (p_ms + q_ms),
        "planner_hz": 1e3 / q_ms,
        "perception_hz": 1e3 / p_ms,
        "render_ms": render_ms,
        "bench_seconds": bench_seconds,
    }
