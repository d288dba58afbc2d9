"""The label frames: the camera-frame label is the tool-frame one rotated, and back, exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from models.bins import BinSpec
from models.data import ShardDataset
from models.goalnet import GoalNet
from models.inputs import InputConfig, make_inputs
from models.labels import from_tool, spread_to_tool, to_tool
from planning.lie import so3_exp


def _rotations(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([so3_exp(rng.normal(size=3)) for _ in range(n)])


def test_round_trip_and_norm() -> None:
    R = _rotations(20)
    d = np.random.default_rng(1).normal(size=(20, 3))
    c = from_tool(d, R, "camera")
    assert np.allclose(to_tool(c, R, "camera"), d, atol=1e-12)
    assert np.allclose(np.linalg.norm(c, axis=1), np.linalg.norm(d, axis=1))
    assert np.array_equal(from_tool(d, R, "tool"), d)
    with pytest.raises(ValueError):
        to_tool(c, None, "camera")  # a camera-frame network cannot answer without the tip's rotation
    with pytest.raises(ValueError):
        from_tool(d, R, "world")


def test_camera_label_is_the_world_vector_in_camera_axes(tiny_data: Path) -> None:
    ds = ShardDataset(tiny_data / "train", InputConfig(), label_frame="camera")
    z = np.load(sorted((tiny_data / "train").glob("ep-*.npz"))[0])
    world = z["goal_p"][None] - z["tip_p"]  # p_goal − p_tip
    expect = world * np.array([1.0, -1.0, -1.0])  # x right, y down, z into the eye (sim/camera.py)
    assert np.allclose(ds.d[: len(world)], expect, atol=1e-5)
    assert np.all(ds.d[: len(world) - 1, 2] > 0)  # the goal lies deeper than the tip until contact


def test_spread_rotates_like_independent_axes() -> None:
    """σ_d from the formula matches the sample standard deviation of rotated independent samples."""
    R = _rotations(3, seed=2)
    s = np.array([[0.1, 0.3, 0.05]] * 3)
    got = spread_to_tool(s, R, "camera")
    rng = np.random.default_rng(3)
    for i in range(3):
        samples = rng.normal(size=(200_000, 3)) * s[i]
        d = to_tool(samples, np.broadcast_to(R[i], (len(samples), 3, 3)), "camera")
        assert np.allclose(d.std(0), got[i], rtol=0.01)


def test_predictor_answers_in_the_tool_frame(tmp_path: Path) -> None:
    from models.predict import GoalPredictor

    cfg = InputConfig("foveated", (64, 48), 32)
    bins = BinSpec.from_ranges([-1, -1, -1], [1, 1, 1], (20, 20, 20))
    torch.manual_seed(0)
    net = GoalNet(cfg, bins, label_frame="camera")
    p = tmp_path / "c.pt"
    torch.save({"inputs": cfg.to_dict(), "bins": bins.to_dict(), "label_frame": "camera",
                "model": net.state_dict()}, p)  # fmt: skip
    pred = GoalPredictor(p)
    frame = np.random.default_rng(0).integers(0, 255, (96, 128, 3), dtype=np.uint8)
    R = _rotations(1, seed=5)[0]
    out = pred.predict(frame, np.array([[60.0, 40.0]]), R)
    x = make_inputs(frame, (60.0, 40.0), cfg)
    raw, _ = net.eval().predict({k: torch.from_numpy(v[None]) for k, v in x.items()})
    assert np.allclose(out.d, to_tool(raw.double().numpy(), R, "camera"), atol=1e-5)
    with pytest.raises(ValueError):
        pred.predict(frame, np.array([[60.0, 40.0]]))
