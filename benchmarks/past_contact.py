"""``python -m benchmarks.past_contact DIR``: does GoalNet see a tip that has reached the retina, or gone
past it? Could a landing stop on what the network sees at contact, rather than fly blind to its goal?

DIR is a dataset that pushes on past contact in fine steps, e.g. the validation episodes made with
``retinav collect --split val --episodes 40 --past-contact-frames 6 --past-contact-mm 0.15 --out DIR``
(the rendering flags as the checkpoint records). For every frame with the tip within ``--near-mm`` of the
retina, the tip's progress still to go along its approach (the label projected on the line from the
episode's first tip to its goal; negative: past contact, in the retina) is compared with the network's.
Prints one JSON object: per band of true progress the count, the network's median progress, its error's
median and 10th / 90th percentiles, and for each margin m the share of frames it puts more than m past
contact (above contact: a false alarm; in the retina: a detection).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

# the edges inside fall between the depths of a collection's frames past contact (0.025 mm apart in the
# example above), so that float round-off does not split one depth between two bands
BANDS_MM = (
    (-0.16, -0.1125),
    (-0.1125, -0.0375),
    (-0.0375, -0.001),
    (-0.001, 0.001),
    (0.001, 0.05),
    (0.05, 0.1),
    (0.1, 0.3),
)
MARGINS_MM = (0.0, 0.01, 0.02, 0.03, 0.04)


def progress(d: Array, R: Array, line: Array) -> float:
    """How far a tool-frame vector to the goal d (3,) = R_tipᵀ (p_goal − p_tip) reaches along the world unit
    ``line`` (3,): R d is the world vector."""
    return float((np.asarray(R) @ np.asarray(d)) @ np.asarray(line))


def progress_table(
    true: Array,
    pred: Array,
    bands: Sequence[tuple[float, float]] = BANDS_MM,
    margins: Sequence[float] = MARGINS_MM,
) -> list[dict[str, Any]]:
    """Per band [lo, hi) of true progress (mm): the network's progress and how often it says "past"."""
    out = []
    for lo, hi in bands:
        m = (true >= lo) & (true < hi)
        if not m.any():
            continue
        e = pred[m] - true[m]
        out.append(
            {
                "band_mm": [lo, hi],
                "n": int(m.sum()),
                "pred_median_mm": float(np.median(pred[m])),
                "error_mm": {
                    q: float(np.percentile(e, p)) for q, p in (("p10", 10), ("median", 50), ("p90", 90))
                },
                "past_by": {f"{mm:g}": float(np.mean(pred[m] < -mm)) for mm in margins},
            }
        )
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--near-mm", type=float, default=0.3)
    a = ap.parse_args(argv)
    from models.data import decode_frame
    from models.predict import DEFAULT_THREADS, GoalPredictor

    net = GoalPredictor(a.checkpoint, DEFAULT_THREADS)
    true, pred = [], []
    for f in sorted(a.data.glob("ep-*.npz")):
        z = dict(np.load(f))  # each read of an npz member decompresses it again
        line = z["goal_p"] - z["tip_p"][0]
        line = line / np.linalg.norm(line)  # the approach, in the world
        for i in np.flatnonzero(z["clearance"] <= a.near_mm):
            R = z["tip_R"][i]
            d = net.predict(decode_frame(z["jpeg"], z["offsets"], int(i)), z["goal_uv"][i][None], R).d[0]
            true.append(progress(z["d"][i], R, line))
            pred.append(progress(d, R, line))
    print(
        json.dumps({"frames": len(true), "bands": progress_table(np.array(true), np.array(pred))}, indent=1)
    )


if __name__ == "__main__":
    main()
