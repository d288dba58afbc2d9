"""benchmarks/table1/stats.py: every figure of bench.json against numbers worked out by hand."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from benchmarks.table1.stats import (
    axis_means,
    ellipsoid_axis_errors,
    estimate_error_bins,
    estimate_errors,
    landing_summary,
    localize_summary,
    paired_errors,
    summary,
    timing_summary,
    vessel_summary,
)


def test_summary_of_a_few_numbers_and_of_none() -> None:
    s = summary([[3.0, 1.0], [2.0, 10.0]])  # flattened
    assert s == {"mean": 4.0, "median": 2.5, "p95": pytest.approx(8.95), "max": 10.0}
    assert summary([1.0, 3.0], ("max", "mean")) == {"max": 3.0, "mean": 2.0}
    assert all(math.isnan(v) for v in summary([]).values())  # no task got that far
    assert axis_means([[1.0, 2.0, 3.0], [3.0, 2.0, -3.0]]) == {"x": 2.0, "y": 2.0, "z": 0.0}
    assert all(math.isnan(v) for v in axis_means([]).values())


def test_ellipsoid_axis_errors_match_each_radius_to_its_axis() -> None:
    semi = np.array([12.2, 12.9, 11.8])  # the eye's semi-axes along world x, y, z
    zxy = np.column_stack([[0.0, 0.1, 1.0], [1.0, 0.0, -0.1], [0.1, 1.0, 0.0]])  # ascending radii: z, x, y
    assert np.allclose(ellipsoid_axis_errors([11.81, 12.2, 12.95], zxy, semi), [0.01, 0.0, 0.05])
    # the right lengths along the wrong directions are errors, not a fit
    assert np.allclose(ellipsoid_axis_errors([11.8, 12.2, 12.9], np.eye(3), semi), [-0.4, -0.7, 1.1])


def test_estimate_bins_split_by_distance_and_keep_the_sign() -> None:
    rows = [[0.1, 0.01, 0.0, -0.3, 0.1], [0.2, -0.03, 0.0, 0.1, 0.2], [0.7, 0.0, 0.02, -0.5, 0.3],
            [9.0, 0.0, 0.0, 2.0, 0.4], [0.1, 5.0, 5.0, 5.0, 0.9]]  # fmt: skip
    bins = {(x["from_mm"], x["to_mm"]): x for x in estimate_error_bins(rows, max_spread_mm=0.5)}
    near = bins[(0.0, 0.25)]  # the last row is over the bound: nothing acted on it
    assert near["n"] == 2 and np.isclose(near["x_abs_mm"], 0.02) and np.isclose(near["z_abs_mm"], 0.2)
    assert np.isclose(near["z_signed_mm"], -0.1)  # deeper than the retina on balance
    assert bins[(0.5, 1.0)]["n"] == 1 and np.isclose(bins[(0.5, 1.0)]["y_abs_mm"], 0.02)
    assert bins[(2.0, None)]["n"] == 1
    assert bins[(0.25, 0.5)]["n"] == 0 and bins[(0.25, 0.5)]["z_abs_mm"] is None
    assert [x["n"] for x in estimate_error_bins([], 0.5)] == [0] * 5


def test_estimate_errors_use_the_tip_and_the_goal_at_each_estimates_time() -> None:
    """A moving goal and a moving tip: each estimate is compared with where both were at its time."""
    p0 = np.zeros(3)
    path = [[0.1 * k, 0.0, 0.0, -0.1 * k] for k in range(1, 11)]  # the tip descends 1 mm/s from t = 0

    def goal_at(t: float) -> np.ndarray:
        return np.array([0.3 * t, 0.0, -2.0])  # the eye drifts 0.3 mm/s in x

    spread = [[0.1, 0.2, 0.3]]
    preds = [{"t": t, "world": [[0.3 * t + 0.01, 0.0, -2.05]], "spread": spread} for t in (0.0, 0.5)]
    preds.append({"t": 1.0, "world": [[float("nan")] * 3], "spread": [[0.1] * 3]})  # a pixel off the retina
    rows = estimate_errors(preds, path, p0, goal_at)
    assert len(rows) == 2
    for (dist, ex, ey, ez, widest), t in zip(rows, (0.0, 0.5), strict=True):
        tip = np.array([0.0, 0.0, -t])
        assert np.isclose(dist, np.linalg.norm(goal_at(t) - tip))
        assert np.allclose([ex, ey, ez], [0.01, 0.0, -0.05]) and widest == 0.3
    assert estimate_errors([], path, p0, goal_at) == []


def _landing(i: int, status: str, err: list[float], pen: float = 0.0, **kw: Any) -> dict[str, Any]:
    row = {"i": i, "status": status, "reason": "", "err": err, "err_px": [abs(e) * 25 for e in err[:2]],
           "penetration": pen, "sclera_mean": 0.1 * i, "sclera_max": 0.2 * i, "estimates": [], "time_s": 1.0,
           "compute_s": 0.1}  # fmt: skip
    return row | kw


def test_a_landing_summary_counts_every_target_and_measures_the_finished() -> None:
    rows = [
        _landing(0, "done", [0.03, -0.04, 0.0]),  # 0.05 mm off: a success
        _landing(1, "done", [0.0, 0.0, -0.12], pen=0.01),  # 0.12 mm off: landed, not a success
        _landing(2, "done", [0.01, 0.0, 0.0], pen=0.06),  # too deep on the way: not a success
        _landing(3, "refused", [9.0, 9.0, 9.0], estimates=[[0.1, 0.0, 0.0, -0.02, 0.1]]),
    ]
    s = landing_summary(rows, max_spread_mm=0.5)
    assert s["n"] == 4 and s["done"] == 3 and s["statuses"] == {"done": 3, "refused": 1}
    assert s["success_rate"] == 0.25
    assert s["x_error_mm"]["mean"] == pytest.approx(0.04 / 3) and s["x_error_mm"]["max"] == 0.03
    assert s["z_error_mm"]["median"] == 0.0 and s["z_error_mm"]["max"] == 0.12
    assert s["xy_error_mm"]["max"] == pytest.approx(0.05)
    assert s["xy_px"] == {"x": pytest.approx(25 * 0.04 / 3), "y": pytest.approx(25 * 0.04 / 3)}
    assert s["err3d_mm"]["mean"] == pytest.approx((0.05 + 0.12 + 0.01) / 3) and s["err3d_mm"]["max"] == 0.12
    # the refused target's flight counts in the sclera and penetration figures, as it flew
    assert s["sclera_error_mm"] == {"mean": pytest.approx(0.15), "max": pytest.approx(0.6)}
    assert s["penetration_mm"] == {"max": 0.06}
    (first, *_) = s["estimates_by_distance"]
    assert first["n"] == 1 and first["z_signed_mm"] == -0.02


def test_times_are_of_the_finished_tasks_and_refusals_are_counted_by_reason() -> None:
    rows = [
        _landing(0, "done", [0.0] * 3, time_s=2.0, compute_s=1.0),
        _landing(1, "done", [0.0] * 3, time_s=4.0, compute_s=3.0),
        _landing(2, "done", [0.0] * 3, time_s=12.0, compute_s=5.0),
        _landing(3, "refused", [0.0] * 3, time_s=0.0, compute_s=0.5, reason="spread 1.93 mm above 0.5 mm"),
        _landing(4, "refused", [0.0] * 3, time_s=3.0, compute_s=0.5, reason="spread 2.4 mm above 0.5 mm"),
        _landing(5, "failed", [0.0] * 3, time_s=1.0, compute_s=0.5, reason="tracking: tip 0.2 mm off"),
        _landing(6, "stopped", [0.0] * 3, time_s=1.0, compute_s=0.5, reason="stopped by request"),
    ]
    s = landing_summary(rows, max_spread_mm=0.5)
    assert s["time_s"] == {"median": 4.0, "p95": pytest.approx(4.0 + 0.9 * 8.0)}  # the three landed only
    assert s["compute_s"] == {"median": 3.0, "p95": pytest.approx(3.0 + 0.9 * 2.0)}
    assert s["refusals"] == {"spread # mm above # mm": 2, "tracking: tip # mm off": 1}
    assert list(s["refusals"]) == ["spread # mm above # mm", "tracking: tip # mm off"]  # most first


def test_a_landing_summary_counts_the_landings_the_shadow_fitted_and_their_contact_errors() -> None:
    def shadow(err: float | None) -> dict[str, Any]:
        return {"contact_z": None if err is None else -11.0 + err, "contact_err_mm": err}

    rows = [
        _landing(0, "done", [0.0] * 3, shadow=shadow(0.02)),
        _landing(1, "done", [0.0] * 3, shadow=shadow(-0.06)),
        _landing(2, "done", [0.0] * 3, shadow=shadow(None)),  # no contact fitted
        _landing(3, "done", [0.0] * 3),  # a row from before the shadow was watched
        _landing(4, "refused", [0.0] * 3, shadow=shadow(0.5)),  # not a landing
    ]
    s = landing_summary(rows, max_spread_mm=0.5)["shadow"]
    assert s["fitted"] == 2 and s["landings"] == 4
    assert s["median_mm"] == pytest.approx(-0.02) and s["abs_err_mm"]["max"] == pytest.approx(0.06)


def test_a_landing_summary_with_nothing_landed_is_nan_not_an_error() -> None:
    s = landing_summary([_landing(0, "stopped", [1.0, 1.0, 1.0])], max_spread_mm=0.5)
    assert s["done"] == 0 and s["success_rate"] == 0.0 and math.isnan(s["err3d_mm"]["mean"])


def test_a_localize_summary_of_two_eyes() -> None:
    def eye(centre: list[float], radius: float, **kw: Any) -> dict[str, Any]:
        row = {"status": "done", "reason": "", "time_s": 9.0, "compute_s": 1.0, "centre_err": centre,
               "radius_err": radius, "surface_err": [0.01, 0.03]}  # fmt: skip
        return row | {"result": {}} | kw

    rows = [
        eye([0.1, -0.2, 0.0], -0.04, closest_mm=0.3, penetration=0.0, look_bias_mm=[0.01, -0.03],
            ellipsoid_centre_err=[0.0, 0.1, 0.1], ellipsoid_radii_err=[0.1, -0.3, 0.2],
            result={"port_anchor": {"used": True, "bend_mm": 0.02}}),
        eye([0.3, 0.0, -0.1], 0.02, result={"port_anchor": {"used": False, "bend_mm": None}}),
        {"status": "failed", "reason": "stall", "time_s": 3.0, "compute_s": 2.0, "closest_mm": -0.05,
         "penetration": 0.05},
    ]  # fmt: skip
    s = localize_summary(rows, look_bias_applied=(0.1, 0.2))
    assert s["n"] == 3 and s["done"] == 2
    assert s["time_s"] == {"median": 9.0, "p95": 9.0} and s["refusals"] == {"stall": 1}
    assert s["center_error_mm"] == {
        "x": pytest.approx(0.2),
        "y": pytest.approx(0.1),
        "z": pytest.approx(0.05),
    }
    assert s["radius_error_mm"] == pytest.approx(0.03)
    assert s["surface_error_mm"] == {"mean": pytest.approx(0.02), "max": 0.03}
    assert s["penetration_mm"] == {"max": 0.05} and s["closest_mm"] == -0.05
    ell = s["ellipsoid"]
    assert ell["fitted"] == 1 and ell["radii_error_mm"] == {"mean": pytest.approx(0.2), "max": 0.3}
    assert s["port_anchor"] == {"used": 1, "bend_mm_max": 0.02}
    assert s["look_bias_mm"] == {"applied": [0.1, 0.2], "residual": [0.01, -0.03]}
    none = localize_summary([eye([0.0, 0.0, 0.0], 0.0)], look_bias_applied=())
    assert (
        none["port_anchor"] is None
        and none["closest_mm"] is None
        and none["look_bias_mm"]["residual"] is None
    )


def test_a_vessel_summary_pools_the_waypoints_of_the_finished_flights() -> None:
    done = {"status": "done", "tracking": [[0.01, 0.02, 0.03], [0.03, 0.0, 0.01]],
            "plan_tracking": [[0.001, 0.0, 0.0], [0.003, 0.0, 0.002]], "hover_err": [0.01, 0.03, 0.02],
            "sclera": [0.1, 0.3], "penetration": 0.0, "reason": "", "time_s": 6.0,
            "compute_s": 2.0}  # fmt: skip
    refused = {"status": "refused", "reason": "waypoints not surveyed", "time_s": 0.0, "compute_s": 1.0}
    s = vessel_summary([done, refused])
    assert s["time_s"] == {"median": 6.0, "p95": 6.0} and s["refusals"] == {"waypoints not surveyed": 1}
    assert s["n"] == 2 and s["done"] == 1
    assert s["tracking_error_mm"] == {"x": 0.02, "y": 0.01, "z": 0.02}
    assert s["plan_tracking_error_mm"] == {"x": 0.002, "y": 0.0, "z": 0.001}
    assert s["hover_error_mm"] == {"mean": pytest.approx(0.02), "max": 0.03}
    assert s["sclera_error_mm"] == {"mean": 0.2, "max": 0.3} and s["penetration_mm"] == {"max": 0.0}
    assert math.isnan(vessel_summary([refused])["hover_error_mm"]["max"])


def test_timing_is_medians_and_the_rates_they_allow() -> None:
    t = timing_summary([3.0, 1.0, 2.0], [7.0, 8.0, 100.0, 9.0], render_ms=4.0, bench_seconds=12.5)
    assert t == {"predict_ms": 2.0, "plan_ms": 8.5, "loop_hz": 1e3 / 10.5, "planner_hz": 1e3 / 8.5,
                 "perception_hz": 500.0, "render_ms": 4.0, "bench_seconds": 12.5}  # fmt: skip


def test_paired_errors_compare_only_the_targets_both_runs_landed() -> None:
    def row(i: int, status: str, err: tuple[float, float, float]) -> dict[str, object]:
        return {"i": i, "status": status, "err": list(err)}

    base = [row(0, "done", (0.01, -0.02, 0.03)), row(1, "done", (0.5, 0.5, 0.5))]
    base.append(row(2, "refused", (0, 0, 0)))
    other = [row(0, "done", (-0.02, 0.02, 0.0)), row(1, "refused", (9, 9, 9)), row(2, "done", (7, 7, 7))]
    p = paired_errors(base, other)
    assert p["n"] == 1
    assert np.allclose(list(p["base_mm"].values()), [0.01, 0.02, 0.03])
    assert np.allclose(list(p["other_mm"].values()), [0.02, 0.02, 0.0])
    assert p["ratio"]["x"] == pytest.approx(2.0) and p["ratio"]["z"] == 0.0
    assert paired_errors(base, [row(0, "stopped", (0, 0, 0))]) == {"n": 0}
    one = paired_errors([row(0, "done", (0.0, 0.1, 0.1))], [row(0, "done", (0.1, 0.1, 0.2))])
    assert one["ratio"]["x"] is None and one["ratio"]["z"] == pytest.approx(2.0)  # no ratio to a base of 0
    assert one["ratio_90"] == {ax: [None, None] for ax in "xyz"}  # one target: no interval


def test_the_paired_ratio_s_interval_narrows_with_more_targets() -> None:
    """The bootstrap interval holds the ratio, is seeded, and its width falls about as 1/√n."""
    rng = np.random.default_rng(7)

    def runs(n: int) -> tuple[list[dict[str, object]], list[dict[str, object]]]:
        e = rng.exponential(0.02, size=(n, 3))
        base = [{"i": i, "status": "done", "err": e[i].tolist()} for i in range(n)]
        noisy = e * rng.uniform(0.8, 1.6, size=(n, 3))  # the change makes it 1.2 times worse, on average
        return base, [{"i": i, "status": "done", "err": noisy[i].tolist()} for i in range(n)]

    few, many = runs(15), runs(240)
    small, large = paired_errors(*few), paired_errors(*many)
    assert paired_errors(*few) == small  # seeded: the same flights give the same interval
    for p in (small, large):
        for ax in "xyz":
            lo, hi = p["ratio_90"][ax]
            assert lo < p["ratio"][ax] < hi
    for ax in "xyz":
        w_small = np.subtract(*small["ratio_90"][ax][::-1])
        w_large = np.subtract(*large["ratio_90"][ax][::-1])
        assert 2.0 < w_small / w_large < 8.0  # √(240/15) = 4
        assert large["ratio_90"][ax][0] > 1.0  # 240 pairs tell a 20 % change; 15 need not
