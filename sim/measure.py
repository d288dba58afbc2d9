"""Measurements taken from rendered images, not from geometry: the depth cue as the camera sees it."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from sim.simulator import EyeSim

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TipShadow:
    """Image positions of the needle tip and of its shadow's tip, and their distance [px]."""

    tip_px: tuple[float, float]
    shadow_px: tuple[float, float] | None  # None: no shadow pixels visible (hidden under the tool)
    distance_px: float


def _line(mask: NDArray[np.bool_]) -> tuple[Array, Array, Array]:
    """Pixels (N, 2), centroid and unit principal direction of a mask."""
    vs, us = np.nonzero(mask)
    pts = np.stack([us, vs], -1).astype(float)
    c = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    return pts, c, vt[0]


def _extreme(pts: Array, direction: Array) -> Array:
    """Mean of the pixels within one pixel of the furthest along ``direction``."""
    proj = pts @ direction
    return pts[proj >= proj.max() - 1.0].mean(0)


def measure_tip_shadow(sim: EyeSim, darken: float = 0.18) -> TipShadow:
    """Find the tip and the shadow's tip in rendered frames.

    The needle's pixels come from a segmentation render. Its shadow is where a frame with the
    needle drawn transparent (still casting its shadow, so nothing hides the shadow's tip) is darker
    than the frame without the needle by more than ``darken`` (relative). Each is a streak whose
    tip is its furthest pixel toward the tip end; geometry only says which end that is.
    """
    ghost = sim.render(ghost_tool=True).astype(np.float64).mean(-1)
    bare = sim.render_without_tool().astype(np.float64).mean(-1)
    needle = np.isin(sim.segmentation(), list(sim.tool_geoms))
    if needle.sum() < 10:
        raise ValueError("the needle is not in view")
    npts, nc, ndir = _line(needle)
    if (sim.tip_pixel() - nc) @ ndir < 0:  # orient the needle's line toward its tip end
        ndir = -ndir
    tip = _extreme(npts, ndir)

    shadow = (bare - ghost) > darken * np.maximum(bare, 1.0)
    n, labels = cv2.connectedComponents(shadow.astype(np.uint8), connectivity=8)
    best: Array | None = None
    best_gap = np.inf
    for k in range(1, n):  # the shadow is the streak that reaches nearest the tip
        vs, us = np.nonzero(labels == k)
        if us.size < 20:
            continue
        pts = np.stack([us, vs], -1).astype(float)
        gap = float(np.min(np.linalg.norm(pts - tip, axis=1)))
        if gap < best_gap:
            best_gap, best = gap, pts
    if best is None:
        return TipShadow((float(tip[0]), float(tip[1])), None, float("nan"))
    # The shadow curves over the bowl: follow it with a local line at its tip end.
    anchor = best[np.argmin(np.linalg.norm(best - tip, axis=1))]
    near = best[np.linalg.norm(best - anchor, axis=1) < 25.0]
    sc = near.mean(0)
    sdir = np.linalg.svd(near - sc, full_matrices=False)[2][0]
    if (anchor - sc) @ sdir < 0:
        sdir = -sdir
    end = _extreme(near, sdir)
    return TipShadow(
        (float(tip[0]), float(tip[1])), (float(end[0]), float(end[1])), float(np.linalg.norm(end - tip))
    )
