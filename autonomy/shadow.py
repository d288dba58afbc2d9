"""The needle's shadow meeting its tip: a depth cue independent of the network, for a landing's last stretch.

The chandelier casts the needle's shadow on the retina. The shadow of the tip lies ``k · h`` pixels from
the tip's image, h the tip's height over the retina and k set by where the light is (15–30 px/mm across the
field straight down; along an oblique approach the gap also closes as the tip moves across, up to ~50 per mm
of descent); at contact the two meet. A landing descends by heights the robot knows exactly, so the
shadow's gap against the tip's height is a line whose zero is the retina's height beneath the tip: k and
that height are fitted together, and no light position is needed.

The gap is measured in a patch round the goal's pixel. A pixel is in shadow where it is darker than
``darken`` of the brightest the landing has seen it (its reference, built frame by frame: the retina,
its vessels and pigment, lit), and not the needle (grey: low saturation, as ``autonomy.pixel_tracker``
masks it). The shadow of a descending tip sweeps toward it over retina seen lit before, so its front is
always new shadow. The gap is the distance from the needle's tip as the image shows it (the calibration's
is several pixels off before a localization refines it) to the nearest shadow pixel (on a 4× finer grid).
Below ``gap_range_px`` the shadow's tip goes under the needle's rim and the gap no longer falls as the
height does (it stalls 4–5 px out, or drops): those frames are not fitted, the line is extended to them
(fitted, they bend its zero deep: docs/BENCHMARKS.md, "The shadow meeting the tip").
Pure numerics: no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ShadowConfig:
    """How the shadow's gap is measured and fitted."""

    patch_px: int = 40  # half the side of the patch round the goal's pixel that is watched
    darken: float = 0.6  # darker than this fraction of a pixel's reference (its brightest seen): shadow
    grey_saturation: int = 90  # HSV saturation (0–255) below which a pixel is the needle
    min_area_px: float = 15.0  # a shadow component smaller than this is noise, not the needle's shadow
    upsample: int = 4  # the mask is measured on a grid this much finer than the image's
    gap_range_px: tuple[float, float] = (5.0, 20.0)  # gaps fitted; nearer, the shadow goes under the needle
    # the check against the network's depth also fits gaps down to this: a fast approach gives few frames
    # above 5 px, and a depth confidently wrong by 0.4 mm is caught from them (one off by 0.05 mm is not)
    check_gap_px: float = 3.5
    offset_px: float = 0.5  # the gap measured at contact (the needle's masked rim)
    min_samples: int = 4  # frames fitted, at least
    min_span_mm: float = 0.15  # the fitted frames' tip heights span at least this
    k_range: tuple[float, float] = (10.0, 60.0)  # px per mm of descent a fit may find
    stall_px: float = 1.5  # a gap this far over the least before it: the front is hidden from there
    max_rms_px: float = 1.0  # a fit further off its frames than this is not trusted
    max_reach_mm: float = 0.25  # the contact lies at most this far below the lowest frame fitted
    floor_mm: float = 0.03  # a fitted contact height is no surer than this (its spread)

    def __post_init__(self) -> None:
        bad = self.patch_px < 8 or not 0 < self.darken < 1 or self.upsample < 1 or self.min_samples < 3
        if bad or not 0 <= self.check_gap_px <= self.gap_range_px[0]:  # the check fits the fused fit's frames
            raise ValueError(f"bad shadow config: {self}")


def needle_mask(patch: NDArray[np.uint8], cfg: ShadowConfig) -> NDArray[np.bool_]:
    """(h, w) the needle's pixels in an RGB patch (grey: low saturation)."""
    hsv = cv2.cvtColor(np.ascontiguousarray(patch), cv2.COLOR_RGB2HSV)
    return np.asarray(hsv[..., 1] < cfg.grey_saturation)


def needle_tip(needle: NDArray[np.bool_], origin: Array, near_uv: Array, along: Array) -> Array | None:
    """The needle's tip as the image shows it (2,) [px]: of the needle's component in the mask (h, w)
    (top-left pixel ``origin``) nearest ``near_uv`` (the calibration's tip), the mean of its pixels within a
    pixel of the furthest along ``along`` (the shaft's image direction, toward the tip). None: no needle."""
    n, labels = cv2.connectedComponents(needle.astype(np.uint8), connectivity=8)
    if n < 2:
        return None
    vs, us = np.nonzero(labels)
    pts = np.stack([us, vs], -1).astype(float) + origin
    which = labels[vs, us][np.argmin(np.linalg.norm(pts - near_uv, axis=1))]
    own = pts[labels[vs, us] == which]
    proj = own @ along
    return np.asarray(own[proj >= proj.max() - 1.0].mean(0), float)


def nearest_shadow_px(shadow: NDArray[np.bool_], origin: Array, tip_uv: Array, cfg: ShadowConfig) -> float:
    """Distance [px] from the tip's pixel to the nearest pixel of a shadow component of at least
    ``min_area_px`` in the mask (h, w) whose top-left pixel is ``origin``; NaN where there is none."""
    up = cfg.upsample
    h, w = shadow.shape
    fine = cv2.resize(shadow.astype(np.uint8) * 255, (w * up, h * up), interpolation=cv2.INTER_LINEAR) > 127
    _, labels, stats, _ = cv2.connectedComponentsWithStats(fine.astype(np.uint8), connectivity=8)
    vs, us = np.nonzero(fine)
    if not len(us):
        return float("nan")
    big = stats[labels[vs, us], cv2.CC_STAT_AREA] >= cfg.min_area_px * up * up
    if not big.any():
        return float("nan")
    pts = (np.stack([us[big], vs[big]], -1) + 0.5) / up - 0.5 + origin
    return float(np.min(np.linalg.norm(pts - tip_uv, axis=1)))


@dataclass
class ShadowWatch:
    """One landing's watch on the shadow: frames seen, their gaps, and the retina's height they fit."""

    cfg: ShadowConfig = field(default_factory=ShadowConfig)
    reference: Array | None = None  # (2r, 2r) each pixel's brightest seen, not the needle (-1: never seen)
    heights: list[float] = field(default_factory=list)  # the tip's height (world z) at each frame [mm]
    gaps: list[float] = field(default_factory=list)  # the shadow's gap at each frame [px] (NaN: none)

    def see(
        self, image: NDArray[np.uint8], goal_uv: Array, tip_uv: Array, along: Array, tip_z: float
    ) -> float:
        """A frame (H, W, 3) with the goal at pixel ``goal_uv``, the tip near pixel ``tip_uv`` (the
        calibration's: the gap is measured from the tip the image shows, found from there along the shaft's
        image direction ``along``) and at world height ``tip_z``: its gap [px] (NaN where none is
        measured: no shadow, or the tip outside the patch), kept for the fit."""
        r = self.cfg.patch_px
        u0, v0 = int(round(goal_uv[0])) - r, int(round(goal_uv[1])) - r
        H, W = image.shape[:2]
        gap = float("nan")
        if u0 >= 0 and v0 >= 0 and u0 + 2 * r <= W and v0 + 2 * r <= H:
            patch = image[v0 : v0 + 2 * r, u0 : u0 + 2 * r]
            value = patch.astype(np.float64).sum(2)
            grey = needle_mask(patch, self.cfg)
            needle = cv2.dilate(grey.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0  # with its soft rim
            lit = np.where(needle, -1.0, value)
            self.reference = lit if self.reference is None else np.maximum(self.reference, lit)
            shadow = ~needle & (self.reference > 0) & (value < self.cfg.darken * self.reference)
            origin = np.array([u0, v0], float)
            near = np.asarray(tip_uv, float)
            inside = bool(np.all((near >= origin) & (near < origin + 2 * r)))  # else another grey's end
            tip = needle_tip(grey, origin, near, np.asarray(along, float)) if inside else None
            if tip is not None:
                gap = nearest_shadow_px(shadow, origin, tip, self.cfg)
        self.heights.append(float(tip_z))
        self.gaps.append(gap)
        return gap

    def contact(self, least_px: float | None = None) -> tuple[float, float] | None:
        """The retina's height beneath the tip [mm, world z] where the fitted line of gap against height
        meets the gap at contact, and its spread [mm]; None while too few frames fit, they span too little
        height, the line is not one a shadow makes, or it meets contact far below the frames (the shadow's
        tip was not the front seen: it stalled, hidden under the shaft). Frames from the first whose gap
        grew by ``stall_px`` over the least before it are left out: the front is hidden there. Gaps from
        ``least_px`` are fitted (default: ``gap_range_px``'s lower end)."""
        cfg = self.cfg
        z, g = np.array(self.heights), np.array(self.gaps) - cfg.offset_px
        least = np.fmin.accumulate(np.where(np.isfinite(g), g, np.inf))
        grew = np.isfinite(g) & (g > least + cfg.stall_px)
        if grew.any():  # the front went under the needle or the shaft: what it shows after is not the front
            g = np.where(np.arange(len(g)) < int(np.argmax(grew)), g, np.nan)
        lo, hi = cfg.gap_range_px[0] if least_px is None else least_px, cfg.gap_range_px[1]
        use = np.isfinite(g) & (g >= lo - cfg.offset_px) & (g <= hi - cfg.offset_px)
        n = int(use.sum())
        if n < cfg.min_samples or np.ptp(z[use]) < cfg.min_span_mm:
            return None
        A = np.stack([z[use], np.ones(n)], 1)
        (k, b), *_ = np.linalg.lstsq(A, g[use], rcond=None)
        rms = float(np.sqrt(np.mean((g[use] - A @ np.array([k, b])) ** 2)))
        if not cfg.k_range[0] <= k <= cfg.k_range[1] or rms > cfg.max_rms_px:
            return None
        height = float(-b / k)
        if float(z[use].min()) - height > cfg.max_reach_mm:
            return None
        return height, float(np.hypot(cfg.floor_mm, rms / k / np.sqrt(n)))
