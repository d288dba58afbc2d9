"""Rendering speed of the simulator: 640×480 microscope frames per second on this machine.

Prints one JSON line: median/p95 per-frame time of the full frame (MuJoCo render + lens remap),
the MuJoCo render alone, and the frame rate from the median. The tool moves between frames so no
frame is a cached repeat.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np


def main(argv: list[str]) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sim.simulator import EyeSim

    ap = argparse.ArgumentParser(prog="retinav bench-render", description=__doc__)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--eye-seed", type=int, default=3000)
    ap.add_argument("--distractor", action="store_true")
    a = ap.parse_args(argv)
    sim = EyeSim(eye_seed=a.eye_seed, episode_seed=0, distractor=a.distractor)
    try:
        uv = np.array([320.0, 240.0])
        sim.place_tip_above(uv, 1.0)
        sim.render()  # first frame builds the GL context and shadow map
        full, pin = [], []
        for i in range(a.frames):
            sim.place_tip_above(uv + [40 * np.sin(i / 10), 30 * np.cos(i / 13)], 0.2 + 2.0 * (i % 20) / 20)
            t0 = time.perf_counter()
            sim.render()
            full.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            sim.render_pinhole()
            pin.append(time.perf_counter() - t0)
        w, h = sim.cfg.camera.width, sim.cfg.camera.height
        med = float(np.median(full))
        print(
            json.dumps(
                {
                    "bench": "render",
                    "width": w,
                    "height": h,
                    "frames": a.frames,
                    "frame_ms_median": round(1e3 * med, 2),
                    "frame_ms_p95": round(1e3 * float(np.percentile(full, 95)), 2),
                    "mujoco_ms_median": round(1e3 * float(np.median(pin)), 2),
                    "fps": round(1.0 / med, 1),
                    "shadow_size": sim.cfg.render.shadow_size,
                    "msaa": sim.cfg.render.samples,
                    "gl": os.environ.get("MUJOCO_GL"),
                    "cpus": os.cpu_count(),
                    "machine": platform.machine(),
                }
            )
        )
    finally:
        sim.close()
    return 0
