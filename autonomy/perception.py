"""Perception: from a frame and goal pixels to vectors from the tip to the retina, in the tool frame.

``NetPerception`` is GoalNet (the product); ``OraclePerception`` reads the simulator's ground truth (the
ray cast of each pixel through the lens), for tests and as the upper bound the benchmark compares with.
Both return the paper's label d = R_tipᵀ (p_goal − p_tip) and a per-axis spread (0 for the oracle).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from autonomy.robot import Frame
from planning.lie import Array, unpack_state
from sim.simulator import EyeSim


@dataclass(frozen=True)
class Estimate:
    """d (K, 3) tip → goal in the tool frame at the frame's time [mm]; spread (K, 3) [mm]; goals in world
    (K, 3) for the tool state x the frame was taken at; NaN rows where a pixel sees no retina."""

    d: Array
    spread: Array
    world: Array
    frame_id: int
    time: float
    episode: int


class Perception(Protocol):
    name: str
    # the depth bias (world z, mm; positive: too shallow) of its estimates from a survey's look, 0.5 mm
    # straight above a station: of the station's pixel under the tip, and of the pixels round it
    look_bias_mm: tuple[float, float]

    def predict(self, frame: Frame, goals_uv: Array, x: Array) -> Estimate: ...


def _estimate(d: Array, spread: Array, frame: Frame, x: Array) -> Estimate:
    p, R, _, _ = unpack_state(x)
    return Estimate(d, spread, p + d @ R.T, frame.frame_id, frame.time, frame.episode)


class NetPerception:
    name = "net"

    def __init__(self, checkpoint: Path | str | None = None, threads: int | None = None) -> None:
        from models.predict import GoalPredictor  # torch only where the network is used

        self.predictor = GoalPredictor(checkpoint, threads)
        self.render = self.predictor.render  # the simulator must render as its checkpoint records
        # the survey's look bias (station, pixels round it) [mm, too shallow], as the checkpoint records it:
        # the median depth error of the survey's points on the validation eyes 2000–2004 with the survey's
        # default patch (`retinav bench --tasks localize --eye-seeds 2000,…,2004` reports what is left);
        # one that records none is unknown: none is assumed
        bias = self.predictor.meta.get("look_bias_mm", (0.0, 0.0))
        self.look_bias_mm: tuple[float, float] = (float(bias[0]), float(bias[1]))

    def predict(self, frame: Frame, goals_uv: Array, x: Array) -> Estimate:
        _, R, _, _ = unpack_state(x)
        pred = self.predictor.predict(frame.image, np.atleast_2d(np.asarray(goals_uv, float)), R)
        return _estimate(pred.d, pred.spread, frame, x)


class OraclePerception:
    """Ground truth at the frame's time (the frame must be the simulator's current one)."""

    name = "oracle"
    look_bias_mm = (0.0, 0.0)

    def __init__(self, sim: EyeSim) -> None:
        self.sim = sim

    def predict(self, frame: Frame, goals_uv: Array, x: Array) -> Estimate:
        if frame.time != self.sim.time:
            raise ValueError("the oracle can only read the simulator's current frame")
        p, R, _, _ = unpack_state(x)
        g = self.sim.pixel_to_retina(np.atleast_2d(np.asarray(goals_uv, float)))
        d = (g - p) @ R
        return _estimate(d, np.zeros_like(d), frame, x)
