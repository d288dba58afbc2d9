"""What GoalNet sees: the microscope frame and the clicked pixel, as network inputs.

Two layouts, chosen by measurement (see the model card):
- ``full``: the whole frame resized to ``context`` plus a goal channel (the paper's layout).
- ``foveated``: that small whole frame for context, plus a full-resolution crop centred on the goal
  pixel. Near contact the tip and its shadow are within a millimetre of the goal, so the crop keeps
  the one-pixel depth cue that a shrunken frame loses, at a fraction of the cost of a full frame.
  Centring on the goal (which the surgeon gave) needs no tip detection.

A third, ``mid``-scale stream (``mid_factor`` m > 0) is a crop m times wider around the goal, shrunk by m
to the fovea's size: far above the retina the needle's shadow falls outside the fovea (at 0.04 mm a pixel
it spans ±1.9 mm) and is coarse in the context (0.2 mm a pixel); the mid crop keeps it at 0.08 mm a pixel
for m = 2.

The goal channel is a Gaussian blob centred on the goal's sub-pixel position, so the position is
encoded finer than a pixel of the (downsampled) input.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class InputConfig:
    mode: str = "foveated"
    context: tuple[int, int] = (128, 96)  # (width, height) of the resized whole frame
    fovea_px: int = 96  # side of the full-resolution crop around the goal
    goal_sigma_px: float = 1.0  # width of the goal blob in each input's own pixels
    mid_factor: int = 0  # > 0: a crop mid_factor × fovea_px wide around the goal, shrunk to fovea_px

    def __post_init__(self) -> None:
        if self.mode not in ("full", "foveated"):
            raise ValueError(f"unknown input mode {self.mode!r}")
        if min(self.context) < 32 or self.fovea_px < 32 or self.goal_sigma_px <= 0:
            raise ValueError(f"input too small: {self}")
        if self.mid_factor < 0 or (self.mid_factor > 0 and self.mode != "foveated"):
            raise ValueError(f"a mid-scale crop needs the foveated layout and a factor ≥ 1: {self}")

    @property
    def streams(self) -> tuple[str, ...]:
        """The network inputs, in the order their features are concatenated."""
        fovea = ("fovea",) if self.mode == "foveated" else ()
        return ("context", *fovea) + (("mid",) if self.mid_factor else ())

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> InputConfig:
        return cls(
            mode=d["mode"],
            context=(int(d["context"][0]), int(d["context"][1])),
            fovea_px=int(d["fovea_px"]),
            goal_sigma_px=float(d["goal_sigma_px"]),
            mid_factor=int(d.get("mid_factor", 0)),  # a checkpoint without a mid stream records none
        )


def _blob(h: int, w: int, u: float, v: float, sigma: float) -> NDArray[np.float32]:
    xs = np.arange(w, dtype=np.float32) - u
    ys = np.arange(h, dtype=np.float32) - v
    return np.exp(-(ys[:, None] ** 2 + xs[None, :] ** 2) / (2 * sigma * sigma)).astype(np.float32)


def _normalize(rgb: NDArray[Any]) -> NDArray[np.float32]:
    return (rgb.astype(np.float32) / 255.0 - 0.5).transpose(2, 0, 1)  # (3, H, W)


def _crop_origin(u: float, v: float, side: int) -> tuple[int, int]:
    """Top-left pixel of the ``side``-wide crop centred on the goal pixel (u, v)."""
    return int(round(u)) - side // 2, int(round(v)) - side // 2


def _crop(frame: NDArray[np.uint8], u: float, v: float, side: int) -> NDArray[np.uint8]:
    H, W = frame.shape[:2]
    x0, y0 = _crop_origin(u, v, side)
    crop = np.zeros((side, side, 3), np.uint8)  # outside the frame: black, like the microscope's border
    xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + side, W), min(y0 + side, H)
    if xb > xa and yb > ya:
        crop[ya - y0 : yb - y0, xa - x0 : xb - x0] = frame[ya:yb, xa:xb]
    return crop


def crop_views(
    frame: NDArray[np.uint8], goal_uv: NDArray[np.floating[Any]] | tuple[float, float], cfg: InputConfig
) -> dict[str, NDArray[np.uint8]]:
    """The image part of the inputs, still uint8 RGB: {"context": (h, w, 3)[, "fovea": (f, f, 3)[, "mid":
    (f, f, 3)]]} (small enough to keep in memory for a training set; ``finish_inputs`` completes them)."""
    u, v = float(goal_uv[0]), float(goal_uv[1])
    out = {"context": np.asarray(cv2.resize(frame, cfg.context, interpolation=cv2.INTER_AREA), np.uint8)}
    f = cfg.fovea_px
    if cfg.mode == "foveated":
        out["fovea"] = _crop(frame, u, v, f)
    if cfg.mid_factor:
        wide = _crop(frame, u, v, f * cfg.mid_factor)
        out["mid"] = np.asarray(cv2.resize(wide, (f, f), interpolation=cv2.INTER_AREA), np.uint8)
    return out


def finish_inputs(
    views: dict[str, NDArray[np.uint8]],
    goal_uv: NDArray[np.floating[Any]] | tuple[float, float],
    frame_size: tuple[int, int],
    cfg: InputConfig,
) -> dict[str, NDArray[np.float32]]:
    """``crop_views`` of a (W, H) = ``frame_size`` frame → network inputs with the goal channel."""
    W, H = frame_size
    u, v = float(goal_uv[0]), float(goal_uv[1])
    cw, ch = cfg.context
    sx, sy = cw / W, ch / H
    blob = _blob(ch, cw, (u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5, cfg.goal_sigma_px)
    out = {"context": np.concatenate([_normalize(views["context"]), blob[None]], 0)}
    f = cfg.fovea_px
    if cfg.mode == "foveated":
        x0, y0 = _crop_origin(u, v, f)
        blob = _blob(f, f, u - x0, v - y0, cfg.goal_sigma_px)
        out["fovea"] = np.concatenate([_normalize(views["fovea"]), blob[None]], 0)
    if cfg.mid_factor:
        m = cfg.mid_factor
        x0, y0 = _crop_origin(u, v, f * m)
        blob = _blob(f, f, (u - x0 + 0.5) / m - 0.5, (v - y0 + 0.5) / m - 0.5, cfg.goal_sigma_px)
        out["mid"] = np.concatenate([_normalize(views["mid"]), blob[None]], 0)
    return out


def make_inputs(
    frame: NDArray[np.uint8], goal_uv: NDArray[np.floating[Any]] | tuple[float, float], cfg: InputConfig
) -> dict[str, NDArray[np.float32]]:
    """frame (H, W, 3) uint8 RGB and the goal pixel → {"context": (4, h, w)[, "fovea": (4, f, f)]}."""
    H, W = frame.shape[:2]
    return finish_inputs(crop_views(frame, goal_uv, cfg), goal_uv, (W, H), cfg)


def augment(x: dict[str, NDArray[np.float32]], rng: np.random.Generator) -> dict[str, NDArray[np.float32]]:
    """Photometric changes that keep geometry (and so the label) exact: exposure, white balance,
    contrast, gamma and sensor noise, drawn once and applied alike to every stream of one sample.
    Applied to the small network inputs (not the full frame), so it costs little."""
    gain = rng.uniform(0.75, 1.25) * rng.uniform(0.9, 1.1, size=3).astype(np.float32)
    contrast, gamma, noise = rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.25), rng.uniform(0.0, 0.02)
    out = {}
    for k, v in x.items():
        rgb = v[:3] + 0.5  # back to [0, 1]
        rgb = rgb * gain[:, None, None]
        m = rgb.mean()
        rgb = np.clip((rgb - m) * contrast + m, 0.0, 1.0) ** gamma
        rgb = rgb + rng.normal(0.0, noise, size=rgb.shape).astype(np.float32)
        out[k] = np.concatenate([np.clip(rgb, 0.0, 1.0) - 0.5, v[3:]], 0).astype(np.float32)
    return out
