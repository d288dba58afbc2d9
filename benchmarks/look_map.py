"""``python -m benchmarks.look_map``: where across the frame GoalNet's look at the pixel under the tip, and a
little ahead of it, can be trusted, and where its spread says so (validation eyes by default).

The survey and guarded transit look at the pixel the tip covers and at pixels just ahead of it, from 0.5–2
mm up: a transit rests 1 mm over the click and lands from there. ``benchmarks.survey_look`` measures those
looks in the middle 40 % of the image; this measures them over the whole field the benchmark clicks (a 9 × 7
grid inside 15 % of the border, ``benchmarks.table1.targets.target_grid``). For each eye (the localize
task's episode seeds, 20000 + j), the tip is put at rest straight above the true retina point of each grid
pixel at each height, shaft through the port; the network predicts the tip's own pixel and the pixels
``--ahead`` px further on, away from the port's image (where a hop or a landing's approach looks). A look is
scored by its depth error in world z (+: too shallow) against the ray cast of its pixel, beside its spread
(the largest per-axis spread, as the tasks' guards read it). A look is **trusted** when that spread passes
the tasks' bound (``GuardConfig.max_spread_mm``), and **confidently wrong** when it is trusted and its depth
error is over twice its spread; **landable** when the spread is under ``LandingConfig.land_spread_mm``.

Prints one JSON object (per height and look: by third of the image's width and over all, the looks, the
share trusted, the share confidently wrong, the trusted looks' median |error| and the landable looks more
than 0.05 mm off) and with ``--png`` writes a map of the tip's own pixel's |error| and spread per cell.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
GRID = (9, 7)  # columns, rows of the field's pixels (the benchmark's target grid)
OFF_MM = 0.05  # a landable look further off than this would land past the reach bar


def look_scores(dz: Array, spread: Array, max_spread_mm: float, land_spread_mm: float) -> dict[str, Any]:
    """Looks' depth errors dz (n,) [mm] and their spreads (n,) [mm] → how many there are, the share the
    guard trusts, the share confidently wrong (trusted and |dz| > 2 spreads), the trusted looks' median
    |dz| and the share of all looks that are landable and more than ``OFF_MM`` off."""
    dz, spread = np.asarray(dz, float), np.asarray(spread, float)
    trusted = spread <= max_spread_mm
    wrong = trusted & (np.abs(dz) > 2.0 * spread)
    landable_off = (spread <= land_spread_mm) & (np.abs(dz) > OFF_MM)
    n = len(dz)
    return {
        "n": n,
        "trusted": float(trusted.mean()) if n else math.nan,
        "confidently_wrong": float(wrong.mean()) if n else math.nan,
        "trusted_median_abs_mm": float(np.median(np.abs(dz[trusted]))) if trusted.any() else math.nan,
        "landable_off": float(landable_off.mean()) if n else math.nan,
    }


def by_third(u: Array, width: int, dz: Array, spread: Array, guards: tuple[float, float]) -> dict[str, Any]:
    """``look_scores`` over the looks whose tip pixel u (n,) lies in each third of the image's width, and
    over all."""
    third = np.clip((np.asarray(u) / width * 3).astype(int), 0, 2)
    out = {
        name: look_scores(dz[third == k], spread[third == k], *guards)
        for k, name in enumerate(("left", "middle", "right"))
    }
    return out | {"all": look_scores(dz, spread, *guards)}


def _map_png(path: Path, cells: dict[float, Array]) -> None:
    """One panel per height: each cell's |error| (colour, 0–1 mm) of the tip's own pixel, its spread
    written in it (the median over the eyes)."""
    import cv2

    cols, rows = GRID
    side = 56
    panels = []
    for height, C in cells.items():  # C (eyes, rows, cols, 2): |dz|, spread
        med = np.nanmedian(C, axis=0)
        level = np.clip(np.nan_to_num(med[..., 0], nan=1.0), 0, 1)
        img = cv2.applyColorMap((255 * level).astype(np.uint8), cv2.COLORMAP_INFERNO)
        img = cv2.resize(img, (cols * side, rows * side), interpolation=cv2.INTER_NEAREST)
        for r in range(rows):
            for c in range(cols):
                txt = f"{med[r, c, 0]:.2f}/{med[r, c, 1]:.2f}"
                cv2.putText(
                    img, txt, (c * side + 2, r * side + 32), cv2.FONT_HERSHEY_PLAIN, 0.75, (0, 255, 0), 1
                )
        cv2.putText(
            img, f"{height:g} mm up: |dz| / spread", (4, 14), cv2.FONT_HERSHEY_PLAIN, 1.0, (255, 255, 255), 1
        )
        panels.append(img)
    cv2.imwrite(str(path), np.vstack(panels))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.look_map", description=__doc__.split("\n")[0])
    ap.add_argument("--eye-seeds", default="2000,2001,2002,2003,2004")
    ap.add_argument("--heights", default="0.5,1,2", help="tip above the retina point [mm]")
    ap.add_argument("--ahead", default="20,40", help="looks this far ahead of the tip's pixel [px]")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--png", type=Path, default=None, help="write the map of the tip's own pixel here")
    a = ap.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from autonomy.perception import NetPerception
    from autonomy.robot import SimRobot
    from autonomy.tasks import TaskConfig
    from benchmarks.table1.targets import target_grid
    from models.predict import DEFAULT_THREADS
    from sim.config import EyeConfig, SimConfig
    from sim.simulator import EyeSim

    eyes = [int(s) for s in a.eye_seeds.split(",")]
    heights = [float(s) for s in a.heights.split(",")]
    ahead = np.array([0.0] + [float(s) for s in a.ahead.split(",")])
    cfg = TaskConfig()
    guards = (cfg.guards.max_spread_mm, cfg.landing.land_spread_mm)
    net = NetPerception(a.checkpoint, DEFAULT_THREADS)
    sim = EyeSim(dataclasses.replace(SimConfig(), eye=EyeConfig(), render=net.render))
    robot = SimRobot(sim)
    w, h = sim.cfg.camera.width, sim.cfg.camera.height
    grid = target_grid(GRID[0] * GRID[1], w, h)
    looks: dict[
        tuple[float, float], list[tuple[float, float, float]]
    ] = {}  # (height, ahead) → (u, dz, spread)
    cells = {height: np.full((len(eyes), GRID[1], GRID[0], 2), np.nan) for height in heights}
    try:
        for j, eye in enumerate(eyes):
            robot.reset(eye, 20_000 + j, False)
            for k, uv in enumerate(grid):
                g = sim.pixel_to_retina(uv[None])[0]
                if not np.all(np.isfinite(g)):
                    continue
                for height in heights:
                    sim.insert_tool(g + np.array([0.0, 0.0, height]))
                    tip, port = sim.tip_and_port_pixels()
                    away = (tip - port) / max(float(np.linalg.norm(tip - port)), 1e-9)
                    q = tip + ahead[:, None] * away
                    inside = np.all((q >= 0) & (q <= [w - 1, h - 1]), axis=1)
                    frame = dataclasses.replace(robot.camera(), image=sim.render())
                    est = net.predict(frame, q[inside], robot.state())
                    dz = est.world[:, 2] - sim.pixel_to_retina(q[inside])[:, 2]
                    spread = est.spread.max(1)
                    for off, e, s in zip(ahead[inside], dz, spread, strict=True):
                        if np.isfinite(e):
                            looks.setdefault((height, float(off)), []).append(
                                (float(tip[0]), float(e), float(s))
                            )
                    if inside[0] and np.isfinite(dz[0]):
                        cells[height][j, k // GRID[0], k % GRID[0]] = (abs(dz[0]), spread[0])
    finally:
        sim.close()
    out: dict[str, dict[str, Any]] = {}
    for (height, off), rows in sorted(looks.items()):
        L = np.array(rows)
        name = "tip's pixel" if off == 0 else f"{off:g} px ahead"
        out.setdefault(f"{height:g} mm", {})[name] = by_third(L[:, 0], w, L[:, 1], L[:, 2], guards)
    if a.png is not None:
        _map_png(a.png, cells)
    print(json.dumps({"eyes": eyes, "guards_mm": guards, "looks": out}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
