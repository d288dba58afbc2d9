"""The shipped checkpoint loads and predicts: finite vectors and spreads, and near contact it is closer
to the truth than predicting zero (on a test eye it never trained on)."""

from __future__ import annotations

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
