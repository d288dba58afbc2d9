"""A landing's second look at contact: the needle's shadow meeting its tip (``autonomy.shadow``).

Each frame of a landing's approach feeds the shadow's watch with the goal's pixel and the tip's height as of
the click (a moving eye's travel removed, as the goal is held). Once the watch fits a contact height, a
landing that commits to contact moves its aim in depth to the two depths fused by inverse variance: the
network's newest spread against the shadow's. Off the image's middle the network is confidently wrong about
the depth under its own tip (as much as 0.14 mm short), and the shadow is not the network. Further apart
than ``shadow_sigmas`` of their spreads together, one of the two is wrong: the landing stops where it is and
is refused. That check fits the shadow's frames nearer contact too (``check_gap_px``), which a fast
approach may need to fit at all; the depth fused does not, as they bend the line deep.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from autonomy.shadow import ShadowWatch
from planning.lie import Array

if TYPE_CHECKING:
    from autonomy.tasks.runner import TaskRunner

MOVED_MM = 0.01  # a contact height that moved further than this replans the landing


class ShadowContact:
    """One landing's shadow watch and the contact height it fits (world z as of the click), if any."""

    def __init__(self, run: TaskRunner) -> None:
        self.run, self.watch = run, ShadowWatch(run.cfg.shadow)
        self.fit: tuple[float, float] | None = None  # contact height, its spread [mm]: fused
        self.check: tuple[float, float] | None = None  # the same from more frames: checked against

    def see(self, uv: Array, travel: Array) -> bool:
        """Measure the frame now, the goal at pixel uv (2,) and the eye's travel since the click (3,);
        True where the contact height is new, moved or no longer fitted."""
        run = self.run
        p, axis, _ = run.insertion()
        tip, back = run.project(np.stack([p, p - axis]))
        along = (tip - back) / max(float(np.linalg.norm(tip - back)), 1e-9)
        self.watch.see(run.robot.camera().image, uv, tip, along, float(p[2] - travel[2]))
        fit, check = self.watch.contact(), self.watch.contact(run.cfg.shadow.check_gap_px)
        moved = _moved(fit, self.fit) or _moved(check, self.check)
        self.fit, self.check = fit, check  # a fit the newest frames undo is dropped
        return moved

    def fused(self, z: float, spread: float, travel: Array) -> float:
        """The network's goal height z (world, now) with its spread, fused with the contact height."""
        if self.fit is None:
            return z
        zs, ss = self.fit[0] + travel[2], self.fit[1]
        return float(z + spread**2 / (spread**2 + ss**2) * (zs - z))

    def aim(self, aim: Array, spread: float, travel: Array) -> Array:
        """A landing's aim (3,) moved in depth to the fused height, where the eye has it now; its x and y are
        the network's, which is sharp across (0.01–0.02 mm): sliding it along the approach instead would
        carry a depth correction sideways, as far again as the approach is oblique."""
        if self.fit is None:
            return aim
        return np.array([aim[0], aim[1], self.fused(float(aim[2]), spread, travel)])

    def apart(self, z: float, spread: float) -> float:
        """How many of their spreads together the contact height checked against (``check``) lies from the
        network's goal height z (as of the click) with its spread; 0 where none is fitted, or for an exact
        depth (spread 0), which the shadow can only get wrong."""
        if self.check is None or spread == 0:
            return 0.0
        return abs(self.check[0] - z) / float(np.hypot(spread, self.check[1]))

    def report(self, travel: Array) -> dict[str, Any]:
        """The watch's record, its contact height where the eye has it now (``travel`` since the click)."""
        w = self.watch
        return {
            "contact_z": None if self.fit is None else self.fit[0] + float(travel[2]),
            "contact_spread_mm": None if self.fit is None else self.fit[1],
            "gaps_px": [None if not np.isfinite(g) else round(g, 2) for g in w.gaps],
            "heights": [round(z, 4) for z in w.heights],  # the tip's, world z as of the click [mm]
        }


def _moved(fit: tuple[float, float] | None, was: tuple[float, float] | None) -> bool:
    """A contact height new, gone, or moved further than ``MOVED_MM``."""
    if fit is None or was is None:
        return (fit is None) != (was is None)
    return abs(fit[0] - was[0]) > MOVED_MM
