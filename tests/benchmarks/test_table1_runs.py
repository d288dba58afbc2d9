"""benchmarks/table1/runs.py through the command line: a short benchmark runs end to end, its JSON has every
key the issue names, and the oracle's figures are what ground truth must give."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import benchmarks.table1.runs as runs
from autonomy.robot import EyeMotion
from benchmarks.table1.cli import main
from benchmarks.table1.config import BenchConfig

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
    "time_s": {"median", "p95"},
}
# the keys (and plan_tracking_error_mm, the paper's tracking error): each task's key maps to
# None (the value is a number) or to the sub-keys its dict must hold, numbers each
KEYS: dict[str, dict[str, set[str] | None]] = {
    "navigate": _LANDING,
    "distractor": _LANDING,
    "localize": {"center_error_mm": XYZ, "radius_error_mm": None, "time_s": {"median", "p95"}},
    "vessel": {"tracking_error_mm": XYZ, "plan_tracking_error_mm": XYZ, "hover_error_mm": {"mean", "max"},
               "sclera_error_mm": {"mean", "max"}, "penetration_mm": {"max"}, "time_s": {"median", "p95"}},
    "worked": {"center_error_mm": XYZ, "radius_error_mm": None, "time_s": {"median", "p95"},
               "stations_known": None},
    "frame_localize": {"center_error_mm": XYZ, "radius_error_mm": None, "time_s": {"median", "p95"},
                       "compute_s": {"median", "p95"}},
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
    b: dict[str, dict[str, Any]] = {
        t: {k: (dict.fromkeys(sub, 0.1) if sub else 0.1) for k, sub in ks.items()} for t, ks in KEYS.items()
    }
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
    # near / far: from the service's start, a click beside the tip / across the image; localized: the
    # targets on an eye localized first
    for task in ("navigate", "distractor", "near", "far", "localized"):
        assert set(b[task]["err3d_mm"]) >= {"mean", "p95", "max"}
        assert set(b[task]["xy_px"]) == {"x", "y"} and b[task]["n"] == 2
        # the honest robot: the port's registration and sensing move even exact estimates' goals a little
        assert b[task]["success_rate"] == 1.0 and b[task]["penetration_mm"]["max"] <= 0.05
    # the distractor flies navigation's episodes with the forceps added, which the oracle does not see
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert [r["err"] for r in rows["distractor"]] == [r["err"] for r in rows["navigate"]]
    vs = b["distractor"]["vs_navigate"]
    assert vs["n"] == 2 and vs["base_mm"] == vs["other_mm"] and vs["ratio"] == {"x": 1.0, "y": 1.0, "z": 1.0}
    assert vs["ratio_90"] == {ax: [1.0, 1.0] for ax in "xyz"}
    assert set(b["localize"]["center_error_mm"]) == {"x", "y", "z"}
    assert set(b["vessel"]["tracking_error_mm"]) == {"x", "y", "z"}
    assert b["vessel"]["hover_error_mm"]["max"] <= 0.02  # the sensed port's noise moves the sphere a little
    assert b["config"]["eye_seeds"] == [3003] and b["config"]["perception"] == "oracle"
    assert set(b["config"]) == {"perception", "checkpoint", "threads", "render", "eye_seeds",
                                "eye_diameter_mm", "anatomy", "robot", "points", "moving_eye", "hover_mm",
                                "max_spread_mm",
                                "task_set", "tasks", "task_config"}  # fmt: skip
    assert np.isfinite(b["timing"]["loop_hz"])
    for task in ("navigate", "distractor"):  # the oracle's estimates are the truth at every distance
        bins = b[task]["estimates_by_distance"]
        assert sum(x["n"] for x in bins) >= 2 * b[task]["n"] and bins[0]["n"] > 0  # a replan at least
        # (to within where the sensed port moves the clicked point: ~0.01 mm)
        assert all(x[f"{ax}_abs_mm"] < 0.03 for x in bins if x["n"] for ax in "xyz")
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
    assert b["localize"]["ellipsoid"]["fitted"] == 1
    # localize after ten clicks in a row: each landed (exact estimates), each landing a known retina point
    wk = b["worked"]
    assert wk["done"] == 1 and wk["clicks"]["landed"] == wk["clicks"]["n"] == 10
    assert wk["clicks"]["deepest_mm"] <= 0.05 and wk["surface_error_mm"]["max"] <= 0.05
    # the localize task's sphere through this eye (not a sphere itself): the exact frame, as sharp as a
    # landing's look, is fitted with the ten landings, and no survey flies
    assert all(abs(wk["center_error_mm"][ax] - b["localize"]["center_error_mm"][ax]) < 0.02 for ax in "xyz")
    (row,) = rows["worked"]
    assert row["result"]["known"] == {"reused": {"landing": 10}, "stations_known": 0}
    assert "survey" not in row["result"]
    # the paper's one-frame localization: exact estimates from one frame are the localize task's fit
    fl = b["frame_localize"]
    assert fl["done"] == 1 and fl["closest_mm"] is None and fl["time_s"]["median"] == 0.0
    assert fl["center_error_mm"] == b["localize"]["center_error_mm"]
    assert "one-frame localization" in (tmp_path / "BENCH.md").read_text()


def test_bench_runs_on_other_eyes_and_diameters(tmp_path: Path) -> None:
    main(["--perception", "oracle", "--tasks", "navigate,localize,vessel", "--points", "1",
          "--eye-seeds", "3040", "--eye-diameter-mm", "22", "--set", "landing.approach_stages=1",
          "--out", str(tmp_path)])  # fmt: skip
    b = json.loads((tmp_path / "bench.json").read_text())
    assert b["config"]["eye_diameter_mm"] == 22.0
    assert b["config"]["task_set"] == {"landing.approach_stages": 1}
    assert b["config"]["task_config"]["landing"]["approach_stages"] == 1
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
    # on the goal where it went, to what the port's sensing and the eye's turn leave (~0.03 mm)
    assert nav["success_rate"] == 1.0 and nav["err3d_mm"]["max"] <= 0.06
    (row,) = json.loads((tmp_path / "rows.json").read_text())["navigate"]
    assert row["eye_travel_mm"] > 0.05  # the eye moved under the flight


def test_a_surveyed_localization_reports_the_look_bias_left(tmp_path: Path) -> None:
    """Forced to survey (more certain points asked for than the grid has), the oracle's points are exact:
    none of its look bias (0) is left."""
    main(["--perception", "oracle", "--tasks", "localize", "--eye-seeds", "3003",
          "--set", "localize.survey_min_points=49", "--set", "localize.survey_grid=4,3",
          "--out", str(tmp_path)])  # fmt: skip
    loc = json.loads((tmp_path / "bench.json").read_text())["localize"]
    assert loc["done"] == 1 and loc["closest_mm"] is not None  # it surveyed
    assert loc["look_bias_mm"]["applied"] == [0.0, 0.0]
    # to the sensed port's noise (the points ride on it) and the bend of a wall of unknown thickness; each
    # station's own pixel is kept, though through the nominal calibration the shaft's mask may cover it
    station, round_it = loc["look_bias_mm"]["residual"]
    assert abs(station) < 0.01 and abs(round_it) < 0.01
    assert loc["port_anchor"]["used"] == 1 and loc["port_anchor"]["bend_mm_max"] < 0.05


def test_the_bench_renders_as_the_networks_checkpoint_records(monkeypatch: pytest.MonkeyPatch) -> None:
    from models.predict import DEFAULT_THREADS
    from sim.config import FIRST_RENDER, RenderConfig

    class Trained:  # a network whose checkpoint records the first datasets' render, not the default
        name = "net"
        render = FIRST_RENDER

        def __init__(self, checkpoint: object, threads: int | None = None) -> None:
            self.threads = threads

    monkeypatch.setattr(runs, "NetPerception", Trained)
    cfg = BenchConfig(out=Path("unused"), eye_seeds=(3003,), perception="net")
    b = runs.Bench(cfg)
    try:
        assert b.sim.cfg.render == Trained.render != RenderConfig()
        assert b.perception.render == Trained.render  # type: ignore[attr-defined]
        # the network's threads pinned by default (its round-off, and a survey's path, depend on the count)
        assert b.perception.threads == b.threads == DEFAULT_THREADS  # type: ignore[attr-defined]
    finally:
        b.sim.close()
    b = runs.Bench(dataclasses.replace(cfg, threads=0))  # tuned to the load, as the service does
    try:
        assert b.perception.threads is None and b.threads == 0  # type: ignore[attr-defined]
    finally:
        b.sim.close()
