"""The shipped checkpoint loads and predicts: finite vectors and spreads, and near contact it is closer
to the truth than predicting zero (on a test eye it never trained on)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from models.checkpoint import SHIPPED

pytestmark = pytest.mark.skipif(not SHIPPED.exists(), reason="no checkpoint ships")


def test_shipped_checkpoint_loads_and_predicts() -> None:
    from models.predict import GoalPredictor
    from sim.config import SimConfig
    from sim.simulator import EyeSim

    pred = GoalPredictor()
    sim = EyeSim(SimConfig(render=pred.render), eye_seed=3010, episode_seed=3)  # frames as it learnt from
    try:
        errs, zero = [], []
        for uv in [(260.0, 200.0), (380.0, 260.0), (320.0, 300.0)]:
            g = sim.place_tip_above(np.array(uv), 0.3)  # 0.3 mm above the clicked point
            d_true = sim.state.R.T @ (g - sim.state.p)
            out = pred.predict(sim.render(), np.array([uv]), sim.state.R)
            assert out.d.shape == (1, 3) and out.spread.shape == (1, 3)
            assert np.all(np.isfinite(out.d)) and np.all(out.spread > 0)
            errs.append(np.linalg.norm(out.d[0] - d_true))
            zero.append(np.linalg.norm(d_true))
        assert np.mean(errs) < np.mean(zero)
    finally:
        sim.close()


def test_the_folded_trunk_predicts_as_the_module() -> None:
    """GoalPredictor runs the trunk with its batch norms folded (speed): its answers equal the network's."""
    import torch

    from models.checkpoint import load_goalnet
    from models.inputs import make_inputs
    from models.labels import spread_to_tool, to_tool
    from models.predict import GoalPredictor
    from sim.config import SimConfig
    from sim.simulator import EyeSim

    pred = GoalPredictor()
    net, _ = load_goalnet()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in pred.net.trunk.modules())
    sim = EyeSim(SimConfig(render=pred.render), eye_seed=3011, episode_seed=5)
    try:
        sim.place_tip_above(np.array([300.0, 220.0]), 1.0)
        frame, R = sim.render(), sim.state.R
    finally:
        sim.close()
    goals = np.array([[300.0, 220.0], [120.0, 90.0], [500.0, 400.0]])
    xs = [make_inputs(frame, g, net.inputs) for g in goals]
    with torch.inference_mode():
        d, s = net.predict({k: torch.from_numpy(np.stack([x[k] for x in xs])) for k in xs[0]})
    out = pred.predict(frame, goals, R)
    lf = net.label_frame
    np.testing.assert_allclose(out.d, to_tool(d.double().numpy(), R, lf), atol=1e-4)  # mm
    np.testing.assert_allclose(out.spread, spread_to_tool(s.double().numpy(), R, lf), atol=1e-4)


def test_a_checkpoint_s_look_bias_is_its_own_record(tmp_path: Path) -> None:
    """The survey's look bias measured on validation eyes is recorded in the shipped file; a checkpoint
    that records none gets none."""
    import torch

    from autonomy.perception import NetPerception
    from models.bins import BinSpec
    from models.goalnet import GoalNet
    from models.inputs import InputConfig

    shipped = torch.load(SHIPPED, map_location="cpu", weights_only=False)["look_bias_mm"]
    assert NetPerception().look_bias_mm == tuple(shipped) == NetPerception(SHIPPED).look_bias_mm
    assert 0.0 < min(shipped) and max(shipped) < 0.1  # too shallow, by hundredths of a millimetre
    cfg = InputConfig("foveated", (64, 48), 32)
    bins = BinSpec.from_ranges([-1, -1, -1], [1, 1, 1], (20, 20, 20))
    meta = {"inputs": cfg.to_dict(), "bins": bins.to_dict(), "model": GoalNet(cfg, bins).state_dict()}
    torch.save(meta, other := tmp_path / "other.pt")
    torch.save({**meta, "look_bias_mm": [0.02, 0.03]}, own := tmp_path / "own.pt")
    assert NetPerception(other).look_bias_mm == (0.0, 0.0)
    assert NetPerception(own).look_bias_mm == (0.02, 0.03)
