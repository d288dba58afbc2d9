"""``retinav render``: one microscope frame, or a contact sheet of randomized frames, as PNG."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from sim.simulator import EyeSim


def _goal_pixel(sim: EyeSim, episode_seed: int) -> NDArray[np.float64]:
    """A reproducible target pixel in the central field for an episode."""
    rng = np.random.default_rng([episode_seed, 0x60A1])
    w, h = sim.cfg.camera.width, sim.cfg.camera.height
    return np.array([rng.uniform(0.3, 0.7) * w, rng.uniform(0.3, 0.7) * h])


def _label(img: NDArray[np.uint8], text: str) -> NDArray[np.uint8]:
    out = img.copy()
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def render_frame(sim: EyeSim, height_mm: float, uv: NDArray[np.float64] | None = None) -> NDArray[np.uint8]:
    sim.place_tip_above(_goal_pixel(sim, sim.episode.episode_seed) if uv is None else uv, height_mm)
    return sim.render()


def contact_sheet(
    eye_seed: int, episode_seed: int, heights: tuple[float, ...] = (2.0, 0.6, 0.0), rows: int = 3
) -> NDArray[np.uint8]:
    """Rows: different eyes and randomizations (the last with the forceps); columns: tip heights."""
    sim = EyeSim(eye_seed=eye_seed, episode_seed=episode_seed)
    try:
        tiles = []
        for r in range(rows):
            ep = sim.reset(eye_seed + r, episode_seed + r, distractor=(r == rows - 1))
            row = []
            for h in heights:
                img = render_frame(sim, h)
                extra = " +forceps" if ep.distractor else ""
                row.append(_label(img, f"eye {ep.eye_seed}  ep {ep.episode_seed}  tip {h:.1f} mm{extra}"))
            tiles.append(np.concatenate(row, 1))
        return np.concatenate(tiles, 0)
    finally:
        sim.close()


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="retinav render", description=__doc__)
    ap.add_argument("--eye-seed", type=int, default=3000)
    ap.add_argument("--episode-seed", type=int, default=0)
    ap.add_argument("--tip-height-mm", type=float, default=1.0, help="tip height above the retina")
    ap.add_argument("--goal", type=float, nargs=2, metavar=("U", "V"), help="pixel under the tip")
    ap.add_argument("--distractor", action="store_true", help="put the forceps in view")
    ap.add_argument("--no-randomize", action="store_true", help="nominal scene, no domain randomization")
    ap.add_argument("--sheet", action="store_true", help="write a contact sheet of randomized frames")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    if a.sheet:
        img = contact_sheet(a.eye_seed, a.episode_seed)
    else:
        sim = EyeSim(
            eye_seed=a.eye_seed,
            episode_seed=a.episode_seed,
            distractor=a.distractor,
            randomize=not a.no_randomize,
        )
        try:
            img = render_frame(sim, a.tip_height_mm, None if a.goal is None else np.asarray(a.goal))
        finally:
            sim.close()
    if not cv2.imwrite(str(a.out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {a.out}")
    print(f"wrote {a.out} ({img.shape[1]}x{img.shape[0]})")
    return 0
