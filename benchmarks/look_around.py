"""``python -m benchmarks.look_around``: does GoalNet's depth error at a pixel depend on where the tip looks
from? If it does, looks from a few places round the goal, fused, would be deeper-safe where one look is not.

For each eye (the validation eyes by default: this is for choosing a landing, so it must not read the test
eyes), the tip is put at rest above the true retina point under each of a 4 × 3 grid of pixels in the middle
40 % of the image (the localize task's episode seeds, 20000 + j, as ``benchmarks.survey_look``), at each
height: straight above it, and offset sideways by ``--offset-mm`` in 4 directions, shaft through the port.
The network predicts the pixel's retina point from each look; a look is scored by its depth error in world
z (+: too shallow, −: too deep) against the ray cast of that pixel. Prints one JSON object: per height, the
errors of the single look straight above, of every single look, and of the mean and the median of the 5 looks
at each pixel (mean absolute error, the deepest, and the share more than 0.05 mm too deep), and how much of
the error's spread is between pixels and how much between looks at one pixel.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
TOO_DEEP_MM = 0.05


def _scores(e: Array) -> dict[str, float]:
    return {
        "mean_abs_mm": float(np.abs(e).mean()),
        "deepest_mm": float(e.min()),
        "too_deep": float(np.mean(e < -TOO_DEEP_MM)),
    }


def look_stats(E: Array) -> dict[str, Any]:
    """E (pixels, looks) depth errors [mm], look 0 straight above: the scores of one look and of the fused."""
    return {
        "pixels": int(E.shape[0]),
        "above": _scores(E[:, 0]),
        "each": _scores(E.ravel()),
        "mean": _scores(E.mean(1)),
        "median": _scores(np.median(E, 1)),
        "std_between_pixels_mm": float(E.mean(1).std()),
        "std_between_looks_mm": float(np.median(E.std(1))),  # the median pixel's
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--eye-seeds", default="2000,2001,2002,2003,2004")
    ap.add_argument("--heights", default="0.3,0.6", help="tip heights above the retina point [mm]")
    ap.add_argument("--offset-mm", type=float, default=0.2)
    ap.add_argument("--checkpoint", default=None)
    a = ap.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported
    from autonomy.perception import NetPerception
    from autonomy.robot import SimRobot
    from models.predict import DEFAULT_THREADS
    from sim.config import EyeConfig, SimConfig
    from sim.simulator import EyeSim

    net = NetPerception(a.checkpoint, DEFAULT_THREADS)
    sim = EyeSim(dataclasses.replace(SimConfig(), eye=EyeConfig(), render=net.render))
    robot = SimRobot(sim)
    heights = [float(s) for s in a.heights.split(",")]
    turns = np.arange(4) * np.pi / 2
    sideways = np.vstack([np.zeros(3), a.offset_mm * np.stack([np.cos(turns), np.sin(turns), 0 * turns], 1)])
    w, h = sim.cfg.camera.width, sim.cfg.camera.height
    errors: dict[float, list[list[float]]] = {height: [] for height in heights}
    try:
        for j, eye in enumerate(int(s) for s in a.eye_seeds.split(",")):
            robot.reset(eye, 20_000 + j, False)
            for u in np.linspace(0.3 * w, 0.7 * w, 4):
                for v in np.linspace(0.3 * h, 0.7 * h, 3):
                    uv = np.array([[u, v]])
                    g = sim.pixel_to_retina(uv)[0]
                    for height in heights:
                        row = []
                        for o in sideways:
                            sim.insert_tool(g + np.array([0.0, 0.0, height]) + o)
                            frame = dataclasses.replace(robot.camera(), image=sim.render())
                            row.append(float(net.predict(frame, uv, robot.state()).world[0, 2] - g[2]))
                        errors[height].append(row)
    finally:
        sim.close()
    report = {"offset_mm": a.offset_mm, "eyes": a.eye_seeds}
    report |= {f"height_{height:g}": look_stats(np.array(rows)) for height, rows in errors.items()}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
