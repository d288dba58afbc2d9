"""Binned regression: each axis of d is a classification over bins, decoded by a local soft-argmax.

The paper discretizes x, y, z into 580, 1345 and 320 bins. Decoding takes the softmax-weighted mean of
the bin centres in a window around the most likely bin, which lands between bins (finer than a
bin) without being dragged by far-away modes; the spread reported is the standard deviation of the
whole distribution, so a prediction torn between two answers says so.
"""

from __future__ import annotations

from dataclasses import dataclass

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

    @classmethod
    def from_ranges(
        cls, lo: list[float], hi: list[float], n: tuple[int, int, int] = (580, 1345, 320)
    ) -> BinSpec:
        return cls((AxisBins(lo[0], hi[0], n[0]), AxisBins(lo[1], hi[1], n[1]), AxisBins(lo[2], hi[2], n[2])))

    def encode(self, d: torch.Tensor) -> torch.Tensor:
        """d (B, 3) → bin indices (B, 3)."""
        return torch.stack([a.encode(d[:, i]) for i, a in enumerate(self.axes)], 1)

    def decode(self, logits: list[torch.Tensor], window: int = 4) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-axis logits [(B, n_i)] → (value (B, 3), spread (B, 3))."""
        vals, spreads = [], []
        for a, lg in zip(self.axes, logits, strict=True):
            p = torch.softmax(lg.float(), 1)
            c = a.centers(lg.device)
            mean = p @ c
            spreads.append(torch.sqrt(torch.clamp(p @ (c * c) - mean * mean, min=0.0)))
            k = torch.argmax(p, 1, keepdim=True)
            idx = torch.arange(a.n, device=lg.device)[None, :]
            w = p * ((idx - k).abs() <= window)
            vals.append((w @ c) / w.sum(1).clamp_min(1e-12))
        return torch.stack(vals, 1), torch.stack(spreads, 1)

    def to_dict(self) -> dict[str, list[float]]:
        return {
            "lo": [a.lo for a in self.axes],
            "hi": [a.hi for a in self.axes],
            "n": [a.n for a in self.axes],
        }

    @classmethod
    def from_dict(cls, d: dict[str, list[float]]) -> BinSpec:
        n = tuple(int(x) for x in d["n"])
        return cls.from_ranges(list(d["lo"]), list(d["hi"]), (n[0], n[1], n[2]))
