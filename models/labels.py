"""The frame GoalNet's output is expressed in, and the change to the paper's tool-frame label.

The paper's label is d = R_tipᵀ (p_goal − p_tip), in the tool frame. A network predicting it must read
the shaft's 3-D orientation from the image as well as the goal's offset, and an orientation error of a few
degrees alone costs tenths of a millimetre at a few millimetres' distance. The robot knows R_tip exactly,
so a ``camera`` label — the same vector in the microscope's axes, c = C (p_goal − p_tip), x and y along
the image and z the depth — asks the network only what the image shows; d = R_tipᵀ Cᵀ c afterwards.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim.camera import CAMERA_FROM_WORLD

Array = NDArray[np.float64]
LABEL_FRAMES = ("tool", "camera")


def _check(frame: str) -> None:
    if frame not in LABEL_FRAMES:
        raise ValueError(f"unknown label frame {frame!r}; one of {LABEL_FRAMES}")


def _tool_from_label(tip_R: Array) -> Array:
    """(N, 3, 3) rotations M with d_tool = M c for a camera-frame c: R_tipᵀ Cᵀ."""
    return np.einsum("nji,kj->nik", np.asarray(tip_R, float), CAMERA_FROM_WORLD)


def from_tool(d: Array, tip_R: Array, frame: str) -> Array:
    """Tool-frame vectors d (N, 3) at tip rotations (N, 3, 3) → the label in ``frame``."""
    _check(frame)
    if frame == "tool":
        return np.asarray(d, float)
    M = _tool_from_label(_rotations(tip_R, len(d)))
    return np.einsum("nji,nj->ni", M, d)  # Mᵀ d


def to_tool(c: Array, tip_R: Array | None, frame: str) -> Array:
    """Labels c (N, 3) in ``frame`` → tool-frame d (N, 3); a camera label needs the tip rotations."""
    _check(frame)
    if frame == "tool":
        return np.asarray(c, float)
    if tip_R is None:
        raise ValueError("a camera-frame GoalNet needs the tip's rotation to give the tool-frame vector")
    return np.einsum("nij,nj->ni", _tool_from_label(_rotations(tip_R, len(c))), c)


def spread_to_tool(s: Array, tip_R: Array | None, frame: str) -> Array:
    """Per-axis spreads (N, 3) in ``frame`` → tool-frame per-axis spreads, treating the label's axes as
    independent (the heads are separate): σ_d,i = √Σ_j M_ij² σ_c,j²."""
    _check(frame)
    if frame == "tool":
        return np.asarray(s, float)
    if tip_R is None:
        raise ValueError("a camera-frame GoalNet needs the tip's rotation to give the tool-frame spread")
    M = _tool_from_label(_rotations(tip_R, len(s)))
    return np.sqrt(np.einsum("nij,nj->ni", M * M, np.asarray(s, float) ** 2))


def _rotations(tip_R: Array, n: int) -> Array:
    R = np.asarray(tip_R, float)
    return np.broadcast_to(R, (n, 3, 3)) if R.ndim == 2 else R
