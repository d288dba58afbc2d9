"""The microscope: a pinhole camera looking down −z, seen through an image-space lens distortion.

The lens is defined as the analytic map from a *displayed* pixel to the pinhole (undistorted) pixel
it shows. Rendering uses that map directly (``cv2.remap`` samples the pinhole render there), and
the ground-truth ray cast of a clicked pixel uses the same map, so clicks and frames agree exactly.
Its inverse (3-D point → displayed pixel) is solved by Newton's method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.config import CameraConfig, LensConfig

Array = NDArray[np.float64]

# World → camera axes (OpenCV: x right, y down, z forward = −z world); a rotation, its own inverse.
CAMERA_FROM_WORLD: Array = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Pinhole:
    """Intrinsics and pose of the undistorted camera. OpenCV axes: x right, y down, z forward (= −z world)."""

    width: int
    height: int
    f: float  # [px]
    position: tuple[float, float, float]  # world [mm]

    @classmethod
    def from_config(cls, cam: CameraConfig, fovy_deg: float) -> Pinhole:
        f = 0.5 * cam.height / math.tan(math.radians(fovy_deg) / 2)
        return cls(cam.width, cam.height, f, (0.0, 0.0, cam.distance_mm))

    @property
    def center(self) -> tuple[float, float]:
        # Integer pixel coordinates are pixel centres, so the optical axis falls between pixels.
        return (self.width - 1) / 2.0, (self.height - 1) / 2.0

    def project(self, pts: Array) -> Array:
        """World points (N, 3) → pinhole pixels (N, 2)."""
        d = (np.asarray(pts, float) - np.asarray(self.position)) @ CAMERA_FROM_WORLD.T
        x, y, z = d[:, 0], d[:, 1], d[:, 2]
        cx, cy = self.center
        return np.stack([cx + self.f * x / z, cy + self.f * y / z], -1)

    def rays(self, uv: Array) -> Array:
        """Pinhole pixels (N, 2) → unit ray directions in world (N, 3), from ``position``."""
        cx, cy = self.center
        x = (uv[:, 0] - cx) / self.f
        y = (uv[:, 1] - cy) / self.f
        d = np.stack([x, y, np.ones_like(x)], -1) @ CAMERA_FROM_WORLD  # camera → world
        return d / np.linalg.norm(d, axis=1, keepdims=True)


def distort(x: Array, y: Array, k1: float, k2: float, p1: float, p2: float) -> Array:
    """A lens's radial (k1, k2) and tangential (p1, p2) terms on normalized coordinates x, y (N,) → (N, 2)."""
    r2 = x * x + y * y
    rad = 1.0 + k1 * r2 + k2 * r2 * r2
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], -1)


@dataclass(frozen=True)
class Lens:
    """Displayed pixel ↔ pinhole pixel. Normalized coordinates: (uv − centre) / (width / 2)."""

    cfg: LensConfig
    width: int
    height: int

    @property
    def _c(self) -> Array:
        return np.array([(self.width - 1) / 2.0, (self.height - 1) / 2.0])

    @property
    def _s(self) -> float:
        return self.width / 2.0

    def to_pinhole(self, uv: Array) -> Array:
        """Displayed pixels (N, 2) → pinhole pixels (N, 2); analytic."""
        L = self.cfg
        q = (np.asarray(uv, float) - self._c) / self._s - np.asarray(L.shift)
        c, s = math.cos(-L.rotation), math.sin(-L.rotation)
        x = (c * q[:, 0] - s * q[:, 1]) / L.scale
        y = (s * q[:, 0] + c * q[:, 1]) / L.scale
        return distort(x, y, L.k1, L.k2, L.p1, L.p2) * self._s + self._c

    def to_display(self, uv_pinhole: Array, iters: int = 30, tol: float = 1e-9) -> Array:
        """Inverse of ``to_pinhole`` by Newton's method with a finite-difference Jacobian (N, 2)."""
        target = np.asarray(uv_pinhole, float)
        uv = target.copy()  # the distortion is mild: the identity is a good start
        h = 1e-4
        for _ in range(iters):
            f0 = self.to_pinhole(uv) - target
            if np.max(np.abs(f0)) < tol:
                break
            ju = (self.to_pinhole(uv + [h, 0.0]) - self.to_pinhole(uv - [h, 0.0])) / (2 * h)
            jv = (self.to_pinhole(uv + [0.0, h]) - self.to_pinhole(uv - [0.0, h])) / (2 * h)
            det = ju[:, 0] * jv[:, 1] - jv[:, 0] * ju[:, 1]
            du = (jv[:, 1] * f0[:, 0] - jv[:, 0] * f0[:, 1]) / det
            dv = (-ju[:, 1] * f0[:, 0] + ju[:, 0] * f0[:, 1]) / det
            uv = uv - np.stack([du, dv], -1)
        return uv

    def remap_grids(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """``cv2.remap`` maps: for each displayed pixel, where to sample the pinhole render."""
        vv, uu = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        src = self.to_pinhole(np.stack([uu.ravel(), vv.ravel()], -1))
        return (
            src[:, 0].reshape(self.height, self.width).astype(np.float32),
            src[:, 1].reshape(self.height, self.width).astype(np.float32),
        )
