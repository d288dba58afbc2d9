"""Procedural fundus textures: one integer eye seed gives one retina.

The texture is an orthographic top view of the eye's xy extent (row 0 at +y, column 0 at −x), so the
microscope sees it undistorted near the pole. It carries what surgeons steer by and what makes eyes
differ: an optic disc with its cup, branching arteries (lighter, thinner) and veins (darker, wider),
a macula with the foveal pit, choroidal mottling and vignetting toward the periphery.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class FundusLayout:
    """Where the landmarks of one eye lie, in eye-frame mm (for figures and tests)."""

    disc_xy: tuple[float, float]
    disc_radius: float
    macula_xy: tuple[float, float]


def _noise(rng: np.random.Generator, n: int, sigma_px: float) -> NDArray[np.float32]:
    """Band-limited noise with unit standard deviation at scale sigma_px."""
    small = max(8, int(n / max(sigma_px, 1.0) * 2))
    base = rng.standard_normal((small, small)).astype(np.float32)
    up = cv2.resize(base, (n, n), interpolation=cv2.INTER_CUBIC)
    up = cv2.GaussianBlur(up, (0, 0), sigmaX=max(sigma_px / 2.0, 0.5))
    return (up - up.mean()) / (up.std() + 1e-6)


def _grow_vessel(
    rng: np.random.Generator,
    mask: NDArray[np.float32],
    px_per_mm: float,
    start: NDArray[np.float64],
    angle: float,
    width_mm: float,
    bias_to: NDArray[np.float64] | None,
    depth: int,
) -> None:
    """A vessel as a random walk that tapers and branches; draws anti-aliased segments into ``mask``."""
    n = mask.shape[0]
    p = start.copy()
    curvature = rng.normal(0.0, 0.01)
    step_mm = 0.25
    while width_mm > 0.03:
        curvature = 0.9 * curvature + rng.normal(0.0, 0.012)
        angle += curvature
        if bias_to is not None:  # arcades bend around the macula
            to = bias_to - p
            target = np.arctan2(to[1], to[0])
            diff = (target - angle + np.pi) % (2 * np.pi) - np.pi
            angle += 0.04 * np.sign(diff) * min(1.0, abs(diff))
            if np.linalg.norm(to) < 1.5:  # past the macula the arcade runs on freely
                bias_to = None
        q = p + step_mm * np.array([np.cos(angle), np.sin(angle)])
        a = ((p[0] * px_per_mm + n / 2) * 16, (n / 2 - p[1] * px_per_mm) * 16)
        b = ((q[0] * px_per_mm + n / 2) * 16, (n / 2 - q[1] * px_per_mm) * 16)
        thick = max(1, int(round(width_mm * px_per_mm)))
        cv2.line(mask, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 1.0, thick, cv2.LINE_AA, shift=4)
        p = q
        if np.hypot(*p) > n / (2 * px_per_mm):
            return
        width_mm *= 0.994
        if depth < 4 and rng.random() < 0.045:
            side = rng.choice([-1.0, 1.0])
            child = width_mm * rng.uniform(0.55, 0.75)
            _grow_vessel(
                rng, mask, px_per_mm, p, angle + side * rng.uniform(0.5, 1.1), child, None, depth + 1
            )
            width_mm *= rng.uniform(0.8, 0.92)


def make_fundus(
    eye_seed: int, size_px: int = 2048, extent_mm: float = 25.4
) -> tuple[NDArray[np.uint8], FundusLayout]:
    """RGB uint8 texture (size_px, size_px, 3) of eye ``eye_seed`` spanning extent_mm on each side."""
    rng = np.random.default_rng([eye_seed, 0xF0D05])
    n = size_px
    px_per_mm = n / extent_mm
    ys, xs = np.mgrid[0:n, 0:n].astype(np.float32)
    x_mm = (xs - n / 2) / px_per_mm
    y_mm = (n / 2 - ys) / px_per_mm

    # Landmarks: the disc a few mm from the pole, the macula ~4.5 mm from the disc on the other side.
    d_ang = rng.uniform(0, 2 * np.pi)
    disc = np.array([np.cos(d_ang), np.sin(d_ang)]) * rng.uniform(1.5, 3.5)
    m_ang = d_ang + np.pi + rng.normal(0, 0.25)
    macula = disc + np.array([np.cos(m_ang), np.sin(m_ang)]) * rng.uniform(4.0, 5.0)
    disc_r = rng.uniform(0.75, 1.0)

    # Background: orange-red, varying by pigmentation, with choroidal mottling at several scales.
    base = np.array([rng.uniform(0.72, 0.88), rng.uniform(0.28, 0.42), rng.uniform(0.12, 0.22)], np.float32)
    mottle = 0.07 * _noise(rng, n, 6.0) + 0.06 * _noise(rng, n, 25.0) + 0.05 * _noise(rng, n, 120.0)
    img = base[None, None, :] * (1.0 + mottle[..., None])
    # Choroidal vessels show through as faint dark-orange streaks.
    streak = np.clip(_noise(rng, n, 14.0), 0.9, None) - 0.9
    img *= 1.0 - 0.5 * streak[..., None] * np.array([0.3, 0.6, 0.6], np.float32)

    # Macula: darker, with a small bright foveal reflex.
    r2m = (x_mm - macula[0]) ** 2 + (y_mm - macula[1]) ** 2
    img *= (1.0 - 0.35 * np.exp(-r2m / (2 * 1.1**2)))[..., None]
    img += (0.12 * np.exp(-r2m / (2 * 0.06**2)))[..., None]

    # Vessels: veins and arteries leave the disc as arcades bending around the macula.
    veins = np.zeros((n, n), np.float32)
    arteries = np.zeros((n, n), np.float32)
    axis = macula - disc
    toward_m = np.arctan2(axis[1], axis[0])
    perp = np.array([-axis[1], axis[0]]) / np.linalg.norm(axis)
    for k, spread in enumerate([1.2, -1.2, 2.5, -2.5, np.pi]):
        for kind, mask, w in ((0, veins, rng.uniform(0.13, 0.17)), (1, arteries, rng.uniform(0.09, 0.12))):
            ang = toward_m + spread + rng.normal(0, 0.15) + (0.12 if kind else -0.12)
            start = disc + disc_r * 0.6 * np.array([np.cos(ang), np.sin(ang)])
            bias = macula + 1.1 * axis + np.sign(spread) * rng.uniform(3.0, 4.0) * perp if k < 2 else None
            _grow_vessel(
                rng, mask, px_per_mm, start, float(ang), float(w) * (0.8 if k >= 2 else 1.0), bias, 0
            )
    for mask in (veins, arteries):
        mask[:] = np.clip(cv2.GaussianBlur(mask, (0, 0), 0.8), 0, 1)
    vein_c = np.array([rng.uniform(0.38, 0.5), 0.06, 0.06], np.float32)
    art_c = np.array([rng.uniform(0.62, 0.72), rng.uniform(0.12, 0.18), 0.09], np.float32)
    img = img * (1 - veins[..., None]) + vein_c * veins[..., None]
    img = img * (1 - arteries[..., None]) + art_c * arteries[..., None]

    # Optic disc: a pale yellow ellipse with a brighter cup, vessels emerging over it.
    r2d = ((x_mm - disc[0]) / disc_r) ** 2 + ((y_mm - disc[1]) / (disc_r * rng.uniform(0.85, 1.15))) ** 2
    disc_w = np.clip((1.0 - r2d) * 8.0, 0, 1)
    cup_w = np.clip((0.3 - r2d) * 10.0, 0, 1)
    disc_c = np.array([0.95, rng.uniform(0.72, 0.82), rng.uniform(0.45, 0.6)], np.float32)
    img = img * (1 - 0.85 * disc_w[..., None]) + disc_c * 0.85 * disc_w[..., None]
    img = img * (1 - cup_w[..., None]) + np.array([1.0, 0.93, 0.8], np.float32) * cup_w[..., None]
    vessels_on_disc = np.clip(veins + arteries, 0, 1) * disc_w
    img *= (1 - 0.4 * vessels_on_disc)[..., None]

    # Vignetting toward the periphery.
    rr = np.sqrt(x_mm**2 + y_mm**2) / (extent_mm / 2)
    img *= (1.0 - 0.45 * np.clip(rr - 0.45, 0, None) ** 1.5)[..., None]
    out = np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return out, FundusLayout(
        (float(disc[0]), float(disc[1])), float(disc_r), (float(macula[0]), float(macula[1]))
    )
