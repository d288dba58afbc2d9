"""GoalNet: (microscope frame, clicked pixel) → binned vector from the tip to the goal, in the label
frame (``models/labels.py``: the paper's tool frame, or the camera frame)."""

from __future__ import annotations

import torch
from torch import nn

from models.bins import BinSpec
from models.inputs import InputConfig
from models.labels import LABEL_FRAMES
from models.resnet import ResNet18


class GoalNet(nn.Module):
    """ResNet-18 trunk with a 4-channel stem and three classification heads (x, y, z bins).

    In ``foveated`` mode the same trunk encodes the context frame and the crop (and the mid-scale crop);
    their features are concatenated before the heads, in ``InputConfig.streams`` order. Inputs:
    {"context": (B, 4, h, w)[, "fovea": (B, 4, f, f)[, "mid": (B, 4, f, f)]]}.
    """

    def __init__(self, inputs: InputConfig, bins: BinSpec, label_frame: str = "tool") -> None:
        super().__init__()
        if label_frame not in LABEL_FRAMES:
            raise ValueError(f"unknown label frame {label_frame!r}")
        self.inputs = inputs
        self.label_frame = label_frame
        self.bins = bins
        self.trunk = ResNet18(in_channels=4)
        feat = ResNet18.feature_dim * len(inputs.streams)
        self.heads = nn.ModuleList([nn.Linear(feat, a.n) for a in bins.axes])

    def forward(self, batch: dict[str, torch.Tensor]) -> list[torch.Tensor]:
        z = self.features(batch).float()
        with torch.autocast(z.device.type, enabled=False):  # the heads in fp32 under a caller's autocast:
            return [h(z) for h in self.heads]  # bf16 logits are too coarse for sub-bin decoding

    def features(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The trunk's features of the streams, concatenated in ``InputConfig.streams`` order (B, 512·S).
        Out of training, streams of one shape (the fovea and the mid crop) pass the trunk as one batch:
        the same features (its batch norms then use their running statistics), in fewer, larger calls."""
        streams = self.inputs.streams
        if self.training:
            return torch.cat([self.trunk(batch[k]) for k in streams], 1)
        same: dict[tuple[int, ...], list[str]] = {}
        for k in streams:
            same.setdefault(tuple(batch[k].shape), []).append(k)
        out: dict[str, torch.Tensor] = {}
        for ks in same.values():
            f = self.trunk(torch.cat([batch[k] for k in ks]) if len(ks) > 1 else batch[ks[0]])
            out.update(zip(ks, f.chunk(len(ks)), strict=True))
        return torch.cat([out[k] for k in streams], 1)

    def loss(
        self, logits: list[torch.Tensor], d: torch.Tensor, weight: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The batch's mean of ``sample_losses``, weighted by ``weight`` (B,) where given."""
        per = self.sample_losses(logits, d)
        return per.mean() if weight is None else (per * weight).sum() / weight.sum()

    def sample_losses(self, logits: list[torch.Tensor], d: torch.Tensor) -> torch.Tensor:
        """Each sample's (B,) cross-entropy (the paper's), summed over the three axes, against the bins'
        targets for d (B, 3)."""
        ce = nn.functional.cross_entropy
        targets = self.bins.targets(d)
        return sum(
            (ce(lg, q, reduction="none") for lg, q in zip(logits, targets, strict=True)),
            torch.zeros(d.shape[0], device=d.device),
        )

    @torch.no_grad()
    def predict(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(label (B, 3) [mm], spread (B, 3) [mm]), in ``label_frame``."""
        return self.bins.decode(self(batch))
