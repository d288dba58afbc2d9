"""GoalNet on the CPU it runs on: load the shipped checkpoint, then time single-frame predictions (median)."""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def main(argv: list[str]) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    ap = argparse.ArgumentParser(prog="retinav bench-predict", description=__doc__)
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--goals", type=int, default=64, help="goal pixels for the batched (localize) case")
    a = ap.parse_args(argv)
    from models.predict import GoalPredictor
    from sim.config import SimConfig
    from sim.simulator import EyeSim

    t0 = time.perf_counter()
    pred = GoalPredictor(a.checkpoint)
    load_ms = 1e3 * (time.perf_counter() - t0)
    sim = EyeSim(SimConfig(render=pred.render), eye_seed=3000, episode_seed=0)  # a frame like its training
    try:
        sim.place_tip_above(np.array([320.0, 240.0]), 1.0)
        frame = sim.render()
        R = sim.state.R  # the tool's rotation: a camera-frame network needs it for the tool-frame answer
    finally:
        sim.close()
    goal = np.array([[320.0, 240.0]])
    # the reference in the same run, interleaved (a machine's speed drifts): the module as trained
    plain = GoalPredictor(a.checkpoint, fold_bn=False)
    one: list[float] = []
    ref: list[float] = []
    for p in (pred, plain):
        p.predict(frame, goal, R)  # warm-up
    for _ in range(a.reps):
        for p, out in [(pred, one), (plain, ref)]:
            t = time.perf_counter()
            p.predict(frame, goal, R)
            out.append(time.perf_counter() - t)
    grid = np.stack(np.meshgrid(np.linspace(100, 540, 8), np.linspace(80, 400, a.goals // 8)), -1).reshape(
        -1, 2
    )
    t = time.perf_counter()
    pred.predict(frame, grid, R)
    batch_ms = 1e3 * (time.perf_counter() - t)
    print(
        json.dumps(
            {
                "bench": "predict",
                "inputs": pred.net.inputs.to_dict(),
                "load_ms": round(load_ms, 1),
                "predict_ms_median": round(1e3 * float(np.median(one)), 2),
                "predict_ms_p95": round(1e3 * float(np.percentile(one, 95)), 2),
                "hz": round(1.0 / float(np.median(one)), 1),
                "unfused_predict_ms_median": round(1e3 * float(np.median(ref)), 2),
                "speedup_of_folding": round(float(np.median(np.array(ref) / np.array(one))), 2),
                f"batch_{len(grid)}_goals_ms": round(batch_ms, 1),
                "torch_threads": pred.tuner.best(),  # the tuned count, and each count's recent median
                "thread_ms_median": {
                    n: round(1e3 * float(np.median(t)), 2) for n, t in pred.tuner.times.items()
                },
                "cpus": os.cpu_count(),
            }
        )
    )
    return 0
