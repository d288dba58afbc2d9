"""Rendering speed of the simulator: 640×480 microscope frames per second on the machine it runs on.

Prints one JSON line: median/p95 per-frame time of the full frame (MuJoCo render + lens remap),
the MuJoCo render alone, and the frame rate from the median, for the default render and, measured in
the same run with frames interleaved, for sim.config.FIRST_RENDER (2048²
shadow map, 2× MSAA, the retina in the map). As a reference it also times MuJoCo's render of the
first render's scene with every geom drawn and in the shadow map (the sclera included, which the
microscope's render leaves out: the same pixels). The tool moves between frames so no frame is a
cached repeat.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import asdict
from typing import Any

import numpy as np


def main(argv: list[str]) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sim.config import FIRST_RENDER, RenderConfig, SimConfig
    from sim.scene import scene_option
    from sim.simulator import EyeSim

    ap = argparse.ArgumentParser(prog="retinav bench-render", description=__doc__)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--eye-seed", type=int, default=3000)
    ap.add_argument("--distractor", action="store_true")
    a = ap.parse_args(argv)
    renders = {"default": RenderConfig(), "first": FIRST_RENDER}
    sims = {
        k: EyeSim(SimConfig(render=r), eye_seed=a.eye_seed, episode_seed=0, distractor=a.distractor)
        for k, r in renders.items()
    }
    try:
        uv = np.array([320.0, 240.0])
        full: dict[str, list[float]] = {k: [] for k in sims}
        pin: dict[str, list[float]] = {k: [] for k in sims}
        every: list[float] = []  # MuJoCo's render of every geom, each in the shadow map, first render
        every_group = scene_option(every_geom=True)
        for sim in sims.values():
            sim.place_tip_above(uv, 1.0)
            sim.render()  # first frame builds the GL context and shadow map
        for i in range(a.frames):
            at, height = uv + [40 * np.sin(i / 10), 30 * np.cos(i / 13)], 0.2 + 2.0 * (i % 20) / 20
            for k, sim in sims.items():
                sim.place_tip_above(at, height)
                t0 = time.perf_counter()
                sim.render()
                full[k].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                sim.render_pinhole()
                pin[k].append(time.perf_counter() - t0)
            ref = sims["first"]
            t0 = time.perf_counter()
            ref.renderer.update_scene(ref.data, camera="microscope", scene_option=every_group)
            ref.distort(ref.renderer.render())
            every.append(time.perf_counter() - t0)

        def stats(k: str) -> dict[str, Any]:
            med = float(np.median(full[k]))
            return {
                "frame_ms_median": round(1e3 * med, 2),
                "frame_ms_p95": round(1e3 * float(np.percentile(full[k], 95)), 2),
                "mujoco_ms_median": round(1e3 * float(np.median(pin[k])), 2),
                "fps": round(1.0 / med, 1),
                **asdict(renders[k]),
            }

        cam = sims["default"].cfg.camera
        base, first = stats("default"), stats("first")
        every_ms = 1e3 * float(np.median(every))
        out = {
            "bench": "render",
            "width": cam.width,
            "height": cam.height,
            "frames": a.frames,
            **base,
            "first_render": first,
            "speedup_over_first_render": round(first["frame_ms_median"] / base["frame_ms_median"], 2),
            "first_render_every_geom_ms_median": round(every_ms, 2),
            "speedup_of_leaving_out_the_sclera": round(every_ms / first["frame_ms_median"], 2),
            "gl": os.environ.get("MUJOCO_GL"),
            "cpus": os.cpu_count(),
            "machine": platform.machine(),
        }
        print(json.dumps(out))
    finally:
        for sim in sims.values():
            sim.close()
    return 0
