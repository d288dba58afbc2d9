"""Binned regression: each axis of d is a classification over bins, decoded by a local soft-argmax.

The paper discretizes x, y, z into 580, 1345 and 320 bins. With bins that fine (7–30 µm) a one-hot
target says nothing about which wrong bins are nearly right, and a network trained on a few thousand
frames collapses onto the most common bin (constant predictions after two epochs). So
the target may be a Gaussian over the bins (``sigma_mm``, label smoothing by distance), still trained
with the paper's summed cross-entropy; ``sigma_mm = 0`` is the paper's one-hot. Decoding takes the
softmax-weighted mean of the bin centres in a window around the most likely bin, which lands between
bins (finer than a bin) without being dragged by far-away modes; the spread reported is the standard
deviation of the whole distribution, so a prediction torn between two answers says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch


@dataclass(frozen=True)
class AxisBins:
    lo: float
    hi: float
    n: int

    def __post_init__(self) -> None:
        if not (self.hi > self.lo and self.n >= 2):
            raise ValueError(f"bad bins: {self}")

    @property
    def width(self) -> float:
        return (self.hi - self.lo) / self.n

    def centers(self, device: torch.device | None = None) -> torch.Tensor:
        return self.lo + (torch.arange(self.n, device=device, dtype=torch.float32) + 0.5) * self.width

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Values (B,) → bin indices (B,), clamped into range."""
        return torch.clamp(((x - self.lo) / self.width).floor().long(), 0, self.n - 1)


@dataclass(frozen=True)
class BinSpec:
    axes: tuple[AxisBins, AxisBins, AxisBins]
    sigma_mm: float = 0.0  # width of the Gaussian target; 0: one-hot (the paper)
    # a Gaussian target for a goal d away is max(sigma_mm, sigma_frac · ‖d‖) wide: far goals told roughly
    sigma_frac: float = 0.0

    def __post_init__(self) -> None:
        if self.sigma_mm < 0 or self.sigma_frac < 0:
            raise ValueError("sigma_mm and sigma_frac must be ≥ 0")

    @classmethod
    def from_ranges(
        cls,
        lo: list[float],
        hi: list[float],
        n: tuple[int, int, int] = (580, 1345, 320),
        sigma_mm: float = 0.0,
        sigma_frac: float = 0.0,
    ) -> BinSpec:
        axes = (AxisBins(lo[0], hi[0], n[0]), AxisBins(lo[1], hi[1], n[1]), AxisBins(lo[2], hi[2], n[2]))
        return cls(axes, sigma_mm, sigma_frac)

    def targets(self, d: torch.Tensor) -> list[torch.Tensor]:
        """Per-axis target distributions [(B, n_i)] for d (B, 3): one-hot, or a Gaussian of ``sigma_mm``
        (wider for a far goal with ``sigma_frac``)."""
        if self.sigma_mm <= 0:
            hot = torch.nn.functional.one_hot
            return [hot(a.encode(d[:, i]), a.n).float() for i, a in enumerate(self.axes)]
        sigma = torch.clamp(self.sigma_frac * torch.linalg.norm(d, dim=1, keepdim=True), min=self.sigma_mm)
        out = []
        for i, a in enumerate(self.axes):
            z = (a.centers(d.device)[None, :] - d[:, i : i + 1]) / sigma
            q = torch.exp(-0.5 * z * z)
            out.append(q / q.sum(1, keepdim=True))
        return out

    def covering(self, lo: list[float], hi: list[float]) -> tuple[BinSpec, list[tuple[int, int]]]:
        """These bins grown by whole bins of their own width on either side until each axis covers
        [lo, hi]; with the bins added to each axis (below, above). The old bins keep their centres, so a
        network's heads for them keep their meaning (``models.train`` extends a warm start's heads so)."""
        axes, pads = [], []
        for a, lo_i, hi_i in zip(self.axes, lo, hi, strict=True):
            below = max(0, math.ceil((a.lo - lo_i) / a.width - 1e-9))
            above = max(0, math.ceil((hi_i - a.hi) / a.width - 1e-9))
            axes.append(AxisBins(a.lo - below * a.width, a.hi + above * a.width, a.n + below + above))
            pads.append((below, above))
        return BinSpec((axes[0], axes[1], axes[2]), self.sigma_mm, self.sigma_frac), pads

    def window(self, a: AxisBins) -> int:
        """Decode window half-width in bins: covers ±2σ of the target's width."""
        return max(4, math.ceil(2 * self.sigma_mm / a.width))

    def encode(self, d: torch.Tensor) -> torch.Tensor:
        """d (B, 3) → bin indices (B, 3)."""
        return torch.stack([a.encode(d[:, i]) for i, a in enumerate(self.axes)], 1)

    def decode(self, logits: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-axis logits [(B, n_i)] → (value (B, 3), spread (B, 3))."""
        vals, spreads = [], []
        for a, lg in zip(self.axes, logits, strict=True):
            p = torch.softmax(lg.float(), 1)
            c = a.centers(lg.device)
            mean = p @ c
            spreads.append(torch.sqrt(torch.clamp(p @ (c * c) - mean * mean, min=0.0)))
            k = torch.argmax(p, 1, keepdim=True)
            idx = torch.arange(a.n, device=lg.device)[None, :]
            w = p * ((idx - k).abs() <= self.window(a))
            vals.append((w @ c) / w.sum(1).clamp_min(1e-12))
        return torch.stack(vals, 1), torch.stack(spreads, 1)

    def to_dict(self) -> dict[str, Any]:
        return {
            "lo": [a.lo for a in self.axes],
            "hi": [a.hi for a in self.axes],
            "n": [a.n for a in self.axes],
            "sigma_mm": self.sigma_mm,
            "sigma_frac": self.sigma_frac,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BinSpec:
        n = [int(x) for x in d["n"]]
        sigma = (float(d.get("sigma_mm", 0.0)), float(d.get("sigma_frac", 0.0)))
        return cls.from_ranges(list(d["lo"]), list(d["hi"]), (n[0], n[1], n[2]), *sigma)
