"""What the robot knows of this eye's retina as it works: its sharp points, and the sphere they fit.

Each task that sees the retina sharply leaves its points here: a landing its tip at rest on the retina (the
robot knows its own tip exactly), a hop of guarded transit the point it hovered over (its estimates fused
from 1 mm up, where the network is sharp), a survey its looks from 0.5 mm up. Each point is kept in the
eye's frame (less where the sclera port was when it was seen: the port rides on the eye), with the pixel it
was seen at and where it was then, so that a moving eye's points move with it and the pairs still refine the
camera's calibration. It keeps the rests too from where a point was seen sharply (a hop's, a survey
station's: the tip at rest 1 mm over it), in the same frame: from one of them the network has been seen
to be sharp, so a task stuck elsewhere sets out again from there. Once enough points spread across the
retina, a running sphere is fitted to them,
anchored at the port as Localize's is; Localize reuses the points, and surveys only where none is known.
Pure numerics: no I/O.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from autonomy.tasks.config import KnownConfig
from planning.fitting import RansacConfig, SphereFit, SurfaceAnchor, fit_sphere_ransac
from planning.lie import Array


@dataclass
class KnownRetina:
    """The known retina points of one episode, in the eye's frame (the port's position removed)."""

    episode: int = -1
    points: Array = field(default_factory=lambda: np.zeros((0, 3)))  # each as seen, less the port then
    pixels: Array = field(default_factory=lambda: np.zeros((0, 2)))  # the pixel each was seen at
    ports: Array = field(default_factory=lambda: np.zeros((0, 3)))  # where the port was then
    sources: list[str] = field(default_factory=list)  # "landing", "hop" or "survey"
    rests: Array = field(default_factory=lambda: np.zeros((0, 3)))  # tips at rest seeing sharply, less port
    rest_pixels: Array = field(default_factory=lambda: np.zeros((0, 2)))  # the pixel each rest looked at
    fit: SphereFit | None = None  # the running sphere, as fitted with the port at ``fit_port``
    fit_port: Array = field(default_factory=lambda: np.zeros(3))

    def __len__(self) -> int:
        return len(self.points)

    def add(self, points: Array, pixels: Array, port: Array, source: str) -> None:
        """Points (K, 3) seen at pixels (K, 2) with the port at ``port`` (3,) then."""
        P, uv = np.atleast_2d(np.asarray(points, float)), np.atleast_2d(np.asarray(pixels, float))
        if len(P) != len(uv) or P.shape[1] != 3 or uv.shape[1] != 2:
            raise ValueError(f"points {P.shape} and pixels {uv.shape} do not pair")
        keep = np.all(np.isfinite(P), 1) & np.all(np.isfinite(uv), 1)
        P, uv = P[keep], uv[keep]
        self.points = np.vstack([self.points, P - port])
        self.pixels = np.vstack([self.pixels, uv])
        self.ports = np.vstack([self.ports, np.tile(port, (len(P), 1))])
        self.sources += [source] * len(P)

    def add_rest(self, rest: Array, pixel: Array, port: Array) -> None:
        """The tip at rest at ``rest`` (3,), from where it saw the retina at ``pixel`` (2,) sharply."""
        self.rests = np.vstack([self.rests, np.asarray(rest, float) - port])
        self.rest_pixels = np.vstack([self.rest_pixels, np.asarray(pixel, float)])

    def rests_now(self, port: Array) -> Array:
        """(R, 3) the rests where the eye has them with the port at ``port``."""
        return self.rests + port

    def now(self, port: Array) -> Array:
        """(K, 3) the points where the eye has them with the port at ``port``."""
        return self.points + port

    def seen(self) -> Array:
        """(K, 5) each point's pixel and the point, both as they were when it was seen (calibration pairs)."""
        return np.hstack([self.pixels, self.points + self.ports])

    def sphere(self, port: Array) -> SphereFit | None:
        """The running sphere where the eye has it with the port at ``port`` (None: none fitted)."""
        if self.fit is None:
            return None
        return dataclasses.replace(self.fit, centre=self.fit.centre + np.asarray(port, float) - self.fit_port)

    def counts(self) -> dict[str, int]:
        return {s: self.sources.count(s) for s in sorted(set(self.sources))}

    def span_mm(self) -> float:
        """How far the points spread across the retina in their narrower direction: twice the standard
        deviation along the lesser of their two main directions across the microscope's view (x, y)."""
        if len(self) < 3:
            return 0.0
        xy = self.points[:, 0:2] - self.points[:, 0:2].mean(0)
        return float(2.0 * np.sqrt(max(float(np.linalg.eigvalsh(np.cov(xy.T))[0]), 0.0)))

    def refit(
        self,
        port: Array,
        ransac: RansacConfig,
        anchor: SurfaceAnchor | None,
        radius_range_mm: tuple[float, float],
        cfg: KnownConfig,
    ) -> SphereFit | None:
        """Fit the running sphere to the points where they are now (``port``), anchored at ``anchor``; None
        (and no running sphere) while there are too few, they spread too little, or no sphere of an adult
        eye's radius fits them."""
        self.fit = None
        if len(self) < ransac.min_inliers or self.span_mm() < cfg.min_span_mm:
            return None
        try:
            fit = fit_sphere_ransac(self.now(port), ransac, anchor)
        except ValueError:
            return None
        if not radius_range_mm[0] <= fit.radius <= radius_range_mm[1]:
            return None
        self.fit, self.fit_port = fit, np.asarray(port, float).copy()
        return fit
