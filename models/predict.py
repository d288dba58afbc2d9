"""Inference with a trained GoalNet: one frame, one or many goal pixels."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from models.checkpoint import checkpoint_render, load_goalnet
from models.inputs import make_inputs
from models.labels import spread_to_tool, to_tool
from models.resnet import fused_for_inference


@dataclass(frozen=True)
class Prediction:
    d: NDArray[np.float64]  # (N, 3) tip → goal in the tool frame [mm]
    spread: NDArray[np.float64]  # (N, 3) per-axis standard deviation of the binned distribution [mm]


class GoalPredictor:
    """Loads a checkpoint once; ``predict`` maps (frame, goal pixels) to vectors-to-goal."""

    def __init__(
        self, checkpoint: Path | str | None = None, threads: int | None = None, fold_bn: bool = True
    ) -> None:
        if threads is not None:
            torch.set_num_threads(threads)
        self.net, self.meta = load_goalnet(checkpoint)
        # the network is most of the loop's time; fold_bn False: the module as trained (a reference)
        self.memory_format = torch.channels_last if fold_bn else torch.contiguous_format
        if fold_bn:
            self.net.trunk = fused_for_inference(self.net.trunk)
        self.render = checkpoint_render(self.meta)  # show it frames made as its checkpoint records

    @torch.inference_mode()
    def predict(
        self,
        frame: NDArray[np.uint8],
        goals_uv: NDArray[np.floating],
        tip_R: NDArray[np.floating] | None = None,
        batch_size: int = 32,
    ) -> Prediction:
        """frame (H, W, 3) uint8 RGB; goals_uv (N, 2) pixels; tip_R (3, 3) the tool's rotation when the
        frame was taken (needed by a camera-frame network) → Prediction (tool frame) with (N, 3) arrays."""
        goals = np.atleast_2d(np.asarray(goals_uv, float))
        if goals.shape[1] != 2 or not np.all(np.isfinite(goals)):
            raise ValueError("goal pixels must be finite (N, 2)")
        ds, ss = [], []
        for i in range(0, len(goals), batch_size):
            xs = [make_inputs(frame, g, self.net.inputs) for g in goals[i : i + batch_size]]
            batch = {
                k: torch.from_numpy(np.stack([x[k] for x in xs])).contiguous(memory_format=self.memory_format)
                for k in xs[0]
            }
            d, s = self.net.predict(batch)
            ds.append(d.double().numpy())
            ss.append(s.double().numpy())
        lf = self.net.label_frame
        R = None if tip_R is None else np.asarray(tip_R, np.float64)
        return Prediction(to_tool(np.concatenate(ds), R, lf), spread_to_tool(np.concatenate(ss), R, lf))
