"""A short benchmark runs end to end and its JSON has every key the issue names."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from autonomy.bench import (
    ellipsoid_axis_errors,
    estimate_error_bins,
    estimate_errors,
    main,
    paired_errors,
    parse_task_set,
)
from autonomy.robot import EyeMotion

XYZ = {"x", "y", "z"}
STATS = {"mean", "median", "p95", "max"}
_LANDING = {
    "n": None,
    "x_error_mm": STATS,
    "y_error_mm": STATS,
    "z_error_mm": STATS,
    "xy_px": {"x", "y"},
    "err3d_mm": {"mean", "p95", "max"},
    "sclera_error_mm": {"mean", "max"},
    "penetration_mm": {"max"},
    "success_rate": None,
}
# the keys (and plan_tracking_error_mm, the paper's tracking error): each task's key maps to
# None (the value is a number) or to the sub-keys its dict must hold, numbers each
KEYS: dict[str, dict[str, set[str] | None]] = {
    "navigate": _LANDING,
    "distractor": _LANDING,
    "localize": {"center_error_mm": XYZ, "radius_error_mm": None},
    "vessel": {"tracking_error_mm": XYZ, "plan_tracking_error_mm": XYZ, "hover_error_mm": {"mean", "max"},
               "sclera_error_mm": {"mean", "max"}, "penetration_mm": {"max"}},
    "timing": {"predict_ms": None, "plan_ms": None, "loop_hz": None},
}  # fmt: skip


def missing_keys(b: dict[str, Any]) -> list[str]:
    """The issue's keys that ``b`` lacks, or holds as something other than a finite number."""

    def num(x: Any) -> bool:
        return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)

    bad = []
    for task, keys in KEYS.items():
        for k, sub in keys.items():
            v = b.get(task, {}).get(k)
            if sub is None and not num(v):
                bad.append(f"{task}.{k}")
            elif sub is not None:
                bad += [f"{task}.{k}.{s}" for s in sorted(sub) if not (isinstance(v, dict) and num(v.get(s)))]
    return bad


def test_the_key_check_finds_a_missing_or_bad_key() -> None:
    b = {t: {k: (dict.fromkeys(sub, 0.1) if sub else 0.1) for k, sub in ks.items()} for t, ks in KEYS.items()}
    assert missing_keys(b) == []
    del b["distractor"]["sclera_error_mm"]["max"]
    b["vessel"]["hover_error_mm"]["mean"] = float("nan")
    b["timing"]["loop_hz"] = None
    bad = ["distractor.sclera_error_mm.max", "vessel.hover_error_mm.mean", "timing.loop_hz"]
    assert missing_keys(b) == bad


def test_short_bench_writes_every_key(tmp_path: Path) -> None:
    main(["--perception", "oracle", "--points", "2", "--eye-seeds", "3003", "--out", str(tmp_path)])
    b = json.loads((tmp_path / "bench.json").read_text())
    assert missing_keys(b) == []
    # near: from the service's start, a click beside the tip; localized: the targets on an eye localized first
    for task in ("navigate", "distractor", "near", "localized"):
        assert set(b[task]["err3d_mm"]) >= {"mean", "p95", "max"}
        assert set(b[task]["xy_px"]) == {"x", "y"} and b[task]["n"] == 2
        assert b[task]["success_rate"] == 1.0 and b[task]["penetration_mm"]["max"] <= 0.0
    # the distractor flies navigation's episodes with the forceps added, which the oracle does not see
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert [r["err"] for r in rows["distractor"]] == [r["err"] for r in rows["navigate"]]
    vs = b["distractor"]["vs_navigate"]
    assert vs["n"] == 2 and vs["base_mm"] == vs["other_mm"] and vs["ratio"] == {"x": 1.0, "y": 1.0, "z": 1.0}
    assert vs["ratio_90"] == {ax: [1.0, 1.0] for ax in "xyz"}
    assert set(b["localize"]["center_error_mm"]) == {"x", "y", "z"}
    assert set(b["vessel"]["tracking_error_mm"]) == {"x", "y", "z"}
    assert b["vessel"]["hover_error_mm"]["max"] <= 0.01
    assert b["config"]["eye_seeds"] == [3003] and b["config"]["perception"] == "oracle"
    assert np.isfinite(b["timing"]["loop_hz"])
    for task in ("navigate", "distractor"):  # the oracle's estimates are the truth at every distance
        bins = b[task]["estimates_by_distance"]
        assert sum(x["n"] for x in bins) >= 2 * b[task]["n"] and bins[0]["n"] > 0  # a replan at least
        # (to within where the tracker puts the clicked point: ~1e-4 mm on some targets of other eyes)
        assert all(x[f"{ax}_abs_mm"] < 1e-3 for x in bins if x["n"] for ax in "xyz")
    figures = (
        "navigate.png",
        "distractor.png",
        "localized.png",
        "estimates.png",
        "localize.png",
        "vessel.png",
    )
    for name in ("BENCH.md", *figures):
        assert (tmp_path / name).stat().st_size > 0
    md = (tmp_path / "BENCH.md").read_text()
    assert "0.072" in md  # the paper's numbers beside ours
    assert "near the tip (40 px from it, the tip 2 mm up" in md
    assert "navigation on an eye localized first" in md
    assert "the ellipsoid fitted beside the sphere to the same points (1 of 1 fits)" in md


def test_bench_runs_on_other_eyes_and_diameters(tmp_path: Path) -> None:
    main(["--perception", "oracle", "--tasks", "navigate,localize,vessel", "--points", "1",
          "--eye-seeds", "3040", "--eye-diameter-mm", "22", "--set", "approach_stages=1",
          "--out", str(tmp_path)])  # fmt: skip
    b = json.loads((tmp_path / "bench.json").read_text())
    assert b["config"]["eye_diameter_mm"] == 22.0
    assert b["config"]["task_set"] == {"approach_stages": 1}
    assert b["config"]["task_config"]["approach_stages"] == 1
    assert b["navigate"]["success_rate"] == 1.0 and b["navigate"]["penetration_mm"]["max"] <= 0.0
    loc = b["localize"]
    assert loc["radius_error_mm"] <= 0.02 and "distractor" not in b
    assert loc["ellipsoid"]["fitted"] == 1 and loc["ellipsoid"]["radii_error_mm"]["max"] <= 0.02
    assert max(loc["ellipsoid"]["center_error_mm"].values()) <= 0.02
    assert b["vessel"]["done"] == 1 and b["vessel"]["hover_error_mm"]["max"] <= 0.01
    assert b["vessel"]["penetration_mm"]["max"] <= 0.0


def test_bench_runs_on_a_moving_eye(tmp_path: Path) -> None:
    main(["--perception", "oracle", "--tasks", "navigate", "--points", "1", "--eye-seeds", "3003",
          "--moving-eye", "--out", str(tmp_path)])  # fmt: skip
    b = json.loads((tmp_path / "bench.json").read_text())
    assert b["config"]["moving_eye"] == json.loads(json.dumps(dataclasses.asdict(EyeMotion())))
    nav = b["navigate"]
    assert nav["success_rate"] == 1.0 and nav["err3d_mm"]["max"] <= 0.02  # on the goal where it went
    (row,) = json.loads((tmp_path / "rows.json").read_text())["navigate"]
    assert row["eye_travel_mm"] > 0.05  # the eye moved under the flight
    assert "moving eye: True" in (tmp_path / "BENCH.md").read_text()


def test_a_surveyed_localization_reports_the_look_bias_left(tmp_path: Path) -> None:
    """Forced to survey (more certain points asked for than the grid has), the oracle's points are exact:
    none of its look bias (0) is left."""
    main(["--perception", "oracle", "--tasks", "localize", "--eye-seeds", "3003", "--set",
          "survey_min_points=49", "--set", "survey_grid=4,3", "--out", str(tmp_path)])  # fmt: skip
    loc = json.loads((tmp_path / "bench.json").read_text())["localize"]
    assert loc["done"] == 1 and loc["closest_mm"] is not None  # it surveyed
    assert loc["look_bias_mm"]["applied"] == [0.0, 0.0]
    assert np.allclose(loc["look_bias_mm"]["residual"], 0.0, atol=1e-3)
    assert loc["port_anchor"]["used"] == 1 and loc["port_anchor"]["bend_mm_max"] < 1e-3  # exact: no bend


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
    for (dist, ex, ey, ez, spread), t in zip(rows, (0.0, 0.5), strict=True):
        tip = np.array([0.0, 0.0, -t])
        assert np.isclose(dist, np.linalg.norm(goal_at(t) - tip))
        assert np.allclose([ex, ey, ez], [0.01, 0.0, -0.05]) and spread == 0.3


def test_task_settings_are_typed_like_their_defaults_and_checked() -> None:
    got = parse_task_set(["approach_stages=2", "standoff_spreads=3", "receding=false", "survey_grid=9,7"])
    assert got == {"approach_stages": 2, "standoff_spreads": 3.0, "receding": False, "survey_grid": (9, 7)}
    assert type(got["standoff_spreads"]) is float
    for bad in ["approach_stages=2.5", "nonsense=1", "ddp=1", "approach_stages", "receding=maybe",
                "stage_fraction=1.5", "survey_grid=9", "survey_grid=9,7.5", "survey_grid=9,-1"]:  # fmt: skip
        with pytest.raises(ValueError):
            parse_task_set([bad])


def test_the_bench_renders_as_the_networks_checkpoint_records(monkeypatch: pytest.MonkeyPatch) -> None:
    import autonomy.bench as bench
    from models.predict import DEFAULT_THREADS
    from sim.config import FIRST_RENDER, RenderConfig

    class Trained:  # a network whose checkpoint records the first datasets' render, not the default
        name = "net"
        render = FIRST_RENDER

        def __init__(self, checkpoint: object, threads: int | None = None) -> None:
            self.threads = threads

    monkeypatch.setattr(bench, "NetPerception", Trained)
    args = argparse.Namespace(
        eye_diameter_mm=25.4, eye_seeds=[3003], moving_eye=False, perception="net", checkpoint=None,
        max_spread_mm=0.5, task_set={},
    )  # fmt: skip
    b = bench.Bench(args)
    try:
        assert b.sim.cfg.render == Trained.render != RenderConfig() and b.perception.render == Trained.render
        # the network's threads pinned by default (its round-off, and a survey's path, depend on the count)
        assert b.perception.threads == args.threads == DEFAULT_THREADS  # type: ignore[attr-defined]
    finally:
        b.sim.close()
    args.threads = 0  # tuned to the load, as the service does
    b = bench.Bench(args)
    try:
        assert b.perception.threads is None  # type: ignore[attr-defined]
    finally:
        b.sim.close()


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
