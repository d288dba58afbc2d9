"""Following clicked retina points in the image while the eye moves.

A surgeon clicks a point of the retina; a patient's eye then drifts. Predicting the vector to "what the
clicked pixel shows now" lands on the wrong spot by as much as the eye moved, so the tasks track the
clicked point from frame to frame and predict at its current pixel.

The tracker matches a patch of the click frame around each point against the new frame, in a
shadow-free image: the green chromaticity g / (r + g + b) is unchanged by the needle's shadow and the
illumination's fall-off (both scale r, g, b alike) but keeps the vessels and the pigment. The needle and
the optic disc are grey (low saturation); they are masked and filled in smoothly from their
surroundings, so the moving needle does not drag the match. Normalized cross-correlation finds the
shift to a pixel; ECC (Evangelidis & Psarakis 2008) refines it, translation only, to a few hundredths
of a pixel. The reference stays the click frame, so errors do not accumulate. A match that scores
poorly keeps the last position and says so. Until a point has once moved farther than a dead band from
its click pixel it is reported at the click pixel: the needle passing through the patch moves the match
by a few tenths of a pixel, which on a still eye would only add error.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TrackerConfig:
    template_px: int = 160  # patch side; smaller patches can hold one straight vessel only (aperture problem)
    search_margin_px: int = 40  # how far a point may move between two updates [px]
    min_score: float = 0.7  # normalized correlation below this: not found (keep the last position)
    max_refine_px: float = 2.0  # ECC may move the correlation's answer at most this far
    grey_saturation: int = 90  # HSV saturation (0–255) below which a pixel is the needle or the disc
    dark_value: int = 12  # below this brightness: outside the fundus (the microscope's black border)
    fill_sigma_px: float = 6.0  # smoothness of the fill over masked pixels
    still_px: float = 2.0  # dead band: above the needle's jitter on a still eye, below a 0.3 mm drift (~8 px)

    def __post_init__(self) -> None:
        if self.template_px < 16 or self.search_margin_px < 1 or not (0 < self.min_score < 1):
            raise ValueError(f"bad tracker config: {self}")
        if self.still_px < 0:
            raise ValueError(f"bad tracker config: {self}")


def retina_features(rgb: NDArray[np.uint8], cfg: TrackerConfig) -> NDArray[np.float32]:
    """(H, W, 3) uint8 RGB → (H, W) float32 green chromaticity with grey and dark pixels filled in."""
    f = rgb.astype(np.float32)
    chroma = f[..., 1] / (f.sum(2) + 1.0)
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
    masked = (hsv[..., 1] < cfg.grey_saturation) | (hsv[..., 2] < cfg.dark_value)
    masked = cv2.dilate(masked.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0  # the needle's soft rim
    valid = (~masked).astype(np.float32)
    num = cv2.GaussianBlur(chroma * valid, (0, 0), cfg.fill_sigma_px)
    den = cv2.GaussianBlur(valid, (0, 0), cfg.fill_sigma_px)
    return np.where(masked, num / np.maximum(den, 1e-3), chroma).astype(np.float32)


def _patch(img: NDArray[np.float32], centre: Array, side: int) -> NDArray[np.float32]:
    return np.asarray(cv2.getRectSubPix(img, (side, side), (float(centre[0]), float(centre[1]))), np.float32)


def _parabola(a: float, b: float, c: float) -> float:
    """Sub-sample offset of the extremum of a parabola through (−1, a), (0, b), (1, c)."""
    den = a - 2.0 * b + c
    return 0.0 if den == 0 else 0.5 * (a - c) / den


def match(
    template: NDArray[np.float32], image: NDArray[np.float32], guess: Array, cfg: TrackerConfig
) -> tuple[Array, float]:
    """Where the centre of ``template`` lies in ``image`` (features), searching around ``guess``:
    (pixel (2,), correlation score)."""
    T = template.shape[0]
    S = T + 2 * cfg.search_margin_px
    centre = np.round(np.asarray(guess, float))
    region = _patch(image, centre, S)
    r = cv2.matchTemplate(region, template, cv2.TM_CCOEFF_NORMED)
    _, score, _, (x, y) = cv2.minMaxLoc(r)
    dx = _parabola(r[y, x - 1], r[y, x], r[y, x + 1]) if 0 < x < r.shape[1] - 1 else 0.0
    dy = _parabola(r[y - 1, x], r[y, x], r[y + 1, x]) if 0 < y < r.shape[0] - 1 else 0.0
    found = centre + np.array([x + dx, y + dy]) - cfg.search_margin_px
    warp = np.eye(2, 3, dtype=np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    try:
        _, warp = cv2.findTransformECC(
            template,
            _patch(image, found, T),
            warp,
            cv2.MOTION_TRANSLATION,
            criteria,
            None,
            5,  # type: ignore[call-overload]
        )
        step = warp[:, 2].astype(float)
        if np.all(np.isfinite(step)) and np.linalg.norm(step) <= cfg.max_refine_px:
            found = found + step
    except cv2.error:  # ECC did not converge: the correlation's answer stands
        pass
    return found, float(score)


def features_around(
    frame: NDArray[np.uint8], points: Array, side: int, cfg: TrackerConfig
) -> tuple[NDArray[np.float32], Array]:
    """``retina_features`` of the part of ``frame`` that patches of ``side`` around ``points`` can reach
    (a quarter of the frame for one point: the features cost more than the matching) and its origin."""
    pad = side // 2 + int(3 * cfg.fill_sigma_px) + 2
    h, w = frame.shape[:2]
    x0, y0 = (np.floor(points.min(0)).astype(int) - pad).clip(0)
    x1, y1 = np.ceil(points.max(0)).astype(int) + pad + 1
    x1, y1 = min(x1, w), min(y1, h)
    return retina_features(frame[y0:y1, x0:x1], cfg), np.array([x0, y0], float)


class PixelTracker:
    """Tracks pixels (K, 2) of a reference frame through later frames of the same eye."""

    def __init__(self, frame: NDArray[np.uint8], uv: Array, cfg: TrackerConfig | None = None) -> None:
        self.cfg = cfg or TrackerConfig()
        self.uv = np.atleast_2d(np.asarray(uv, float)).copy()
        self.clicked = self.uv.copy()
        self.moved = np.zeros(len(self.uv), bool)  # has left the dead band (hysteresis: for good)
        feats, o = features_around(frame, self.uv, self.cfg.template_px, self.cfg)
        self.templates = [_patch(feats, p - o, self.cfg.template_px) for p in self.uv]
        self.scores = np.ones(len(self.uv))

    def update(
        self, frame: NDArray[np.uint8], which: NDArray[np.bool_] | None = None
    ) -> tuple[Array, NDArray[np.bool_]]:
        """The points' pixels in ``frame`` and which were found (the others keep their last pixel);
        ``which`` (K,) limits the search to some points (the rest are left as they were)."""
        todo = np.ones(len(self.uv), bool) if which is None else np.asarray(which, bool)
        found = np.zeros(len(self.uv), bool)
        if not todo.any():
            return self.uv.copy(), found
        side = self.cfg.template_px + 2 * self.cfg.search_margin_px
        feats, o = features_around(frame, self.uv[todo], side, self.cfg)
        for i in np.flatnonzero(todo):
            p, score = match(self.templates[i], feats, self.uv[i] - o, self.cfg)
            p = p + o
            self.scores[i] = score
            if score >= self.cfg.min_score:
                self.moved[i] |= bool(np.linalg.norm(p - self.clicked[i]) > self.cfg.still_px)
                self.uv[i], found[i] = (p if self.moved[i] else self.clicked[i]), True
        return self.uv.copy(), found
