"""benchmarks/table1/report.py: BENCH.md's table built from a known bench dict holds each number in its
cell, and the files written read back as the bench dict and rows."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from benchmarks.table1.report import PAPER, bench_markdown, write_outputs

CONFIG = {"perception": "oracle", "eye_seeds": [3000], "eye_diameter_mm": 25.4, "moving_eye": None,
          "max_spread_mm": 0.5, "task_set": {}}  # fmt: skip
TIMING = {"predict_ms": 1.0, "plan_ms": 2.0, "loop_hz": 333.3, "planner_hz": 500.0, "perception_hz": 1e3,
          "render_ms": 5.0}  # fmt: skip


def _landing(x: float, y: float, z: float, px: tuple[float, float], sclera: float) -> dict[str, Any]:
    return {f"{ax}_error_mm": {"mean": v} for ax, v in zip("xyz", (x, y, z), strict=True)} | {
        "xy_px": dict(zip("xy", px, strict=True)),
        "sclera_error_mm": {"mean": sclera},
    }


def bench() -> dict[str, Any]:
    return {
        "navigate": _landing(0.0111, 0.0112, 0.0113, (0.51, 0.52), 0.0114),
        "distractor": _landing(0.0221, 0.0222, 0.0223, (0.61, 0.62), 0.0224),
        "localize": {"center_error_mm": {"x": 0.0331, "y": 0.0332, "z": 0.0333}, "radius_error_mm": 0.0334},
        "vessel": {
            "tracking_error_mm": {"x": 0.0441, "y": 0.0442, "z": 0.0443},
            "sclera_error_mm": {"mean": 0.0444},
        },
        "timing": TIMING,
        "config": CONFIG,
    }


def table(md: str) -> dict[str, list[str]]:
    """BENCH.md's Table 1: each row's cells by its first cell, the header's under "error"."""
    rows = [line.strip("|").split("|") for line in md.splitlines() if line.startswith("|")]
    return {cells[0].strip(): [c.strip() for c in cells[1:]] for cells in rows if "---" not in cells[0]}


def paper_nav(task: str, ax: str) -> str:
    mm, px = PAPER[task][ax]
    return f"{mm}, {px} px"


def test_the_table_holds_each_figure_in_its_cell() -> None:
    t = table(bench_markdown(bench()))
    assert t["error"] == ["paper nav", "ours nav", "paper distractor", "ours distractor", "paper localize",
                          "ours localize", "paper vessel", "ours vessel"]  # fmt: skip
    for k, ax in enumerate("xy", start=1):
        assert t[ax] == [paper_nav("navigate", ax), f"0.011{k}, 0.5{k} px", paper_nav("distractor", ax),
                         f"0.022{k}, 0.6{k} px", str(PAPER["localize"][ax]), f"0.033{k}",
                         str(PAPER["vessel"][ax]), f"0.044{k}"]  # fmt: skip
    # depth: the paper has no navigation figure, ours has no pixels (a depth is not on the image)
    assert t["z"] == ["NA", "0.0113", "NA", "0.0223", str(PAPER["localize"]["z"]), "0.0333",
                      str(PAPER["vessel"]["z"]), "0.0443"]  # fmt: skip
    sclera = {task: str(PAPER[task]["sclera"]) for task in ("navigate", "distractor", "vessel")}
    assert t["sclera (mean)"] == [sclera["navigate"], "0.0114", sclera["distractor"], "0.0224", "NA", "NA",
                                  sclera["vessel"], "0.0444"]  # fmt: skip
    assert t["radius"] == ["NA", "NA", "NA", "NA", str(PAPER["localize"]["radius"]), "0.0334", "NA", "NA"]


def test_a_task_left_out_or_without_a_figure_is_a_dash() -> None:
    b = bench()
    del b["distractor"], b["vessel"]
    b["navigate"]["x_error_mm"]["mean"] = math.nan  # nothing landed
    b["localize"]["radius_error_mm"] = None
    t = table(bench_markdown(b))
    assert t["x"][1] == "—, 0.51 px" and t["x"][3] == "—" and t["x"][7] == "—"
    assert t["sclera (mean)"][3] == "—" and t["sclera (mean)"][7] == "—"
    assert t["radius"][5] == "—"


def test_the_outputs_read_back_as_written(tmp_path: Path) -> None:
    b = bench() | {"near": {"n": 0, "err3d_mm": {"mean": math.nan}}}  # NaN: no task got that far
    rows = {"navigate": [{"i": 0, "err": [0.1, 0.2, 0.3], "uv": [1.5, 2.5]}]}
    write_outputs(tmp_path / "new", b, rows)
    back = json.loads((tmp_path / "new" / "bench.json").read_text())
    assert math.isnan(back["near"]["err3d_mm"]["mean"]) and list(back) == list(b)
    back["near"]["err3d_mm"]["mean"] = b["near"]["err3d_mm"]["mean"] = None
    assert back == b
    assert json.loads((tmp_path / "new" / "rows.json").read_text()) == rows
    assert (tmp_path / "new" / "BENCH.md").read_text() == bench_markdown(b)


def test_times_and_refusals_are_listed_by_task() -> None:
    b = bench()
    b["navigate"] |= {"time_s": {"median": 4.25, "p95": 9.5}, "compute_s": {"median": 1.5, "p95": 3.0},
                      "refusals": {"spread # mm": 3, "tracking": 1, "stall": 1, "fourth": 1}}  # fmt: skip
    b["localize"] |= {"time_s": {"median": 20.0, "p95": 31.0}, "compute_s": {"median": 5.0, "p95": 6.0},
                      "refusals": {}}  # fmt: skip
    lines = bench_markdown(b).splitlines()
    (times,) = [x for x in lines if x.startswith("- time from the click to rest")]
    assert times.endswith("navigate 4.2 / 9.5 s [1.5 / 3.0]; localize 20.0 / 31.0 s [5.0 / 6.0]"), times
    (why,) = [x for x in lines if x.startswith("- refused or failed")]
    assert why.endswith("navigate: 3× spread # mm, 1× tracking, 1× stall"), why
    del b["navigate"]["refusals"]
    (why,) = [x for x in bench_markdown(b).splitlines() if x.startswith("- refused or failed")]
    assert why.endswith(": none")
