"""``python -m benchmarks.survey_look``: the network's depth error at a survey's look, by the pixel's offset
from the tip and by the look's height, on the eyes given (validation eyes by default: this chose the
survey's patch, so it must not read the test eyes).

For each eye (the localize task's episode seeds, 20000 + j), the tip is put straight above the true retina
point under each of a 4 × 3 grid of pixels inside the middle 40 % of the image, at each height, shaft
through the port and at rest, as a survey's look is; the network predicts the pixel under the tip and
``--dirs`` pixels evenly round it at each ``--radii`` offset. A pixel is scored by its depth error in world z
(+: the estimate lies above the retina, too shallow) against the ray cast of that pixel. Pixels on the
needle's image are left out, but near the tip (``GuardConfig.tool_clear_px``), as the survey does. Prints
one JSON object: per height and offset the count, the median error, its robust spread (1.4826 × MAD) and
the spread of each look's mean over the pixels at that offset.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

import numpy as np

from autonomy.perception import NetPerception
from autonomy.robot import SimRobot
from autonomy.tasks import TaskConfig
from sim.config import EyeConfig, SimConfig


def _robust(x: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if x.size else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.survey_look", description=__doc__.split("\n")[0])
    ap.add_argument("--eye-seeds", default="2000,2001,2002,2003,2004")
    ap.add_argument("--heights", default="0.4,0.6,0.8,1.0", help="tip above the retina point [mm]")
    ap.add_argument("--radii", default="0,6,11,15,22", help="offsets from the tip's pixel [px]")
    ap.add_argument("--dirs", type=int, default=8)
    ap.add_argument("--checkpoint", default=None)
    a = ap.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from models.predict import DEFAULT_THREADS
    from sim.simulator import EyeSim

    eyes = [int(s) for s in a.eye_seeds.split(",")]
    heights = [float(s) for s in a.heights.split(",")]
    radii = [float(s) for s in a.radii.split(",")]
    net = NetPerception(a.checkpoint, DEFAULT_THREADS)
    sim = EyeSim(dataclasses.replace(SimConfig(), eye=EyeConfig(), render=net.render))
    robot = SimRobot(sim)
    turns = 2 * np.pi * np.arange(a.dirs) / a.dirs
    offsets = [np.zeros((1, 2))] + [r * np.stack([np.cos(turns), np.sin(turns)], 1) for r in radii if r > 0]
    ring = np.concatenate([np.full(len(o), i) for i, o in enumerate(offsets)])  # (P,) which offset
    offs = np.vstack(offsets)  # (P, 2)
    w, h = sim.cfg.camera.width, sim.cfg.camera.height
    clear = TaskConfig().guards.tool_clear_px  # the survey keeps the pixels this near the tip, needle or not
    errors: dict[tuple[float, int], list[np.ndarray]] = {}
    try:
        for j, eye in enumerate(eyes):
            robot.reset(eye, 20_000 + j, False)
            for u in np.linspace(0.3 * w, 0.7 * w, 4):
                for v in np.linspace(0.3 * h, 0.7 * h, 3):
                    g = sim.pixel_to_retina(np.array([[u, v]]))[0]
                    for height in heights:
                        sim.insert_tool(g + np.array([0.0, 0.0, height]))
                        image = sim.render()
                        tip_uv = sim.tip_pixel()
                        uv = tip_uv + offs
                        seen = (uv >= 0).all(1) & (uv[:, 0] < w - 1) & (uv[:, 1] < h - 1)
                        seg = sim.segmentation()
                        iu = np.clip(np.round(uv).astype(int), 0, [w - 1, h - 1])
                        on_tool = np.isin(seg[iu[:, 1], iu[:, 0]], list(sim.tool_geoms))
                        seen &= ~(on_tool & (np.linalg.norm(offs, axis=1) >= clear))  # as the survey
                        frame = dataclasses.replace(robot.camera(), image=image)
                        est = net.predict(frame, uv, robot.state())
                        dz = est.world[:, 2] - sim.pixel_to_retina(uv)[:, 2]
                        for i in range(len(offsets)):
                            m = seen & (ring == i)
                            errors.setdefault((height, i), []).append(dz[m])
    finally:
        sim.close()
    out: dict[str, dict[str, dict[str, float]]] = {}
    names = ["0"] + [f"{r:g}" for r in radii if r > 0]
    for (height, i), looks in sorted(errors.items()):
        allz = np.concatenate(looks)
        means = np.array([x.mean() for x in looks if x.size])
        out.setdefault(f"{height:g} mm", {})[f"{names[i]} px"] = {
            "n": int(allz.size),
            "median_mm": float(np.median(allz)) if allz.size else float("nan"),
            "spread_mm": _robust(allz),
            "look_mean_spread_mm": _robust(means),
        }
    print(
        json.dumps({"eyes": eyes, "dirs": a.dirs, "threads": DEFAULT_THREADS, "depth_error": out}, indent=1)
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
