"""Where the benchmark clicks, in image pixels: pure functions of the image's size (and the tip's and the
port's pixels), so that every run of a task aims at the same targets."""

from __future__ import annotations

import math

import numpy as np

from planning.lie import Array
from sim.config import SERVICE_START_HEIGHT_MM

NEAR_PX = 40.0  # a click near the tip: this far from it (1.6 mm on the retina at 0.04 mm/px)
NEAR_START_MM = SERVICE_START_HEIGHT_MM  # … from the service's start height
FAR_PX = 240.0  # a click across the image from there (~9.6 mm; kept inside the image)


def work_clicks(width: int, height: int) -> Array:
    """Ten clicks (10, 2) across the image in a row, as a surgeon works round the fundus: two rows of five
    over the middle 50 % of its width, the second row back the other way."""
    us = np.linspace(0.25 * width, 0.75 * width, 5)
    top, bottom = [(u, 0.35 * height) for u in us], [(u, 0.65 * height) for u in us[::-1]]
    return np.array(top + bottom)


def target_grid(n: int, width: int, height: int, margin: float = 0.15) -> Array:
    """n pixels (n, 2) on a near-square grid over the image inside ``margin`` (row-major, truncated)."""
    cols = int(np.ceil(np.sqrt(n * width / height)))
    rows = int(np.ceil(n / cols))
    us = np.linspace(margin * width, (1 - margin) * width, cols)
    vs = np.linspace(margin * height, (1 - margin) * height, rows)
    return np.array([(u, v) for v in vs for u in us])[:n]


def near_target(
    k: int, tip_uv: Array, port_uv: Array, size: tuple[int, int], px: float = NEAR_PX
) -> tuple[float, float]:
    """The k-th click near the tip: ``px`` from it, away from the port's image, straight on and then to
    one side and the other (the needle hides what lies toward the port, and a click on it is refused),
    kept inside the image's middle 70 %."""
    tip, port = np.asarray(tip_uv, float), np.asarray(port_uv, float)
    away = math.atan2(*(tip - port)[::-1])  # the direction from the port's image through the tip
    a = away + (-0.5, 0.0, 0.5)[k % 3] * math.pi
    w, h = size
    u = float(np.clip(tip[0] + px * math.cos(a), 0.15 * w, 0.85 * w))
    v = float(np.clip(tip[1] + px * math.sin(a), 0.15 * h, 0.85 * h))
    return u, v


def vessel_pixels(width: int, height: int, k: int = 5, phase: float = 0.0) -> Array:
    """k waypoints (k, 2) along a gentle S-curve through the middle of the image (a vessel's course)."""
    s = np.linspace(-1.0, 1.0, k)
    u = width * (0.5 + 0.18 * s)
    v = height * (0.5 + 0.10 * np.sin(np.pi * s + phase))
    return np.stack([u, v], 1)
