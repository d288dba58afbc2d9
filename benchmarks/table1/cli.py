"""``retinav bench``: the paper's Table 1 in simulation, on eyes the network never trained on.

Writes DIR/bench.json, DIR/rows.json, DIR/BENCH.md and PNG figures, and prints bench.json less its config.
"""

from __future__ import annotations

import argparse
import json

from autonomy.tasks import TaskConfig
from benchmarks.table1.config import DEFAULT_EYES, PERCEPTIONS, TASKS, BenchConfig, parse_task_set


def parse_args(argv: list[str] | None) -> BenchConfig:
    """The command line as a BenchConfig; a bad flag or value exits through ``argparse``'s error."""
    ap = argparse.ArgumentParser(prog="retinav bench", description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--eye-seeds", default=",".join(map(str, DEFAULT_EYES)))
    ap.add_argument(
        "--eye-diameter-mm",
        type=float,
        default=None,
        help="every eye a sphere of this diameter (default: each "
        "eye's own size and shape, drawn from its seed)",
    )
    ap.add_argument("--perception", choices=list(PERCEPTIONS), default="net")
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
        default=TaskConfig().guards.max_spread_mm,
        help="uncertainty bound above which tasks refuse (a safety setting: raise it only to study a net)",
    )
    ap.add_argument(
        "--set",
        dest="task_set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="change a number or flag of TaskConfig as GROUP.FIELD=VALUE, e.g. landing.approach_stages=2 "
        "(repeat)",
    )
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    try:
        eye_seeds = [int(s) for s in a.eye_seeds.split(",") if s]
        return BenchConfig(
            out=a.out,
            tasks=tuple(t for t in a.tasks.split(",") if t),
            eye_seeds=tuple(eye_seeds),
            eye_diameter_mm=a.eye_diameter_mm,
            perception=a.perception,
            checkpoint=a.checkpoint,
            points=a.points,
            threads=a.threads,
            hover_mm=a.hover_mm,
            moving_eye=a.moving_eye,
            max_spread_mm=a.max_spread_mm,
            task_set=parse_task_set(a.task_set),
        )
    except ValueError as e:
        ap.error(str(e))


def main(argv: list[str] | None = None) -> int:
    cfg = parse_args(argv)
    from benchmarks.table1.figures import bench_figures  # matplotlib only here
    from benchmarks.table1.report import write_outputs
    from benchmarks.table1.runs import run_bench

    run = run_bench(cfg)
    write_outputs(cfg.out, run.bench, run.rows)
    bench_figures(cfg, run.rows, run.images, cfg.out)
    print(json.dumps({k: v for k, v in run.bench.items() if k != "config"}, indent=1))
    return 0
