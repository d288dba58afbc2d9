"""The depth cue is real: measured in rendered images, tip and shadow converge as the tip descends."""

import numpy as np
import pytest

from sim.config import RenderConfig, SimConfig
from sim.measure import measure_tip_shadow
from sim.simulator import EyeSim

HEIGHTS = [3.0, 2.5, 2.0, 1.5, 1.0, 0.5, 0.25, 0.1, 0.0]


@pytest.mark.parametrize("uv", [(320.0, 240.0), (250.0, 200.0), (400.0, 300.0)])
def test_tip_shadow_distance_falls_monotonically_to_contact(
    nominal_sim: EyeSim, uv: tuple[float, float]
) -> None:
    sim = nominal_sim  # light fixed: no randomization
    dist = []
    for h in HEIGHTS:
        sim.place_tip_above(np.array(uv), h)
        m = measure_tip_shadow(sim)
        assert m.shadow_px is not None
        dist.append(m.distance_px)
    assert all(a > b for a, b in zip(dist, dist[1:], strict=False)), dist
    assert dist[-1] < 3.0, dist
    assert dist[0] > 40.0, dist  # at 3 mm the shadow is far from the tip: a strong cue


def test_shadow_cue_holds_in_a_randomized_episode(random_sim: EyeSim) -> None:
    sim = random_sim
    sim.reset(3003, 7)
    far, near = [], []
    for h, out in ((2.0, far), (0.0, near)):
        sim.place_tip_above(np.array([300.0, 250.0]), h)
        out.append(measure_tip_shadow(sim).distance_px)
    assert far[0] > 25.0 and near[0] < 3.0


def test_leaving_the_shells_out_of_the_shadow_map_only_removes_acne() -> None:
    """The chandelier sits inside the eye, whose inside is convex: the shells cannot shadow it.

    So drawing them into the shadow map (the default, as every dataset so far) can only darken
    pixels wrongly (acne); the needle's shadow must come out the same without them.
    """
    with_shells = EyeSim(SimConfig(render=RenderConfig(shell_shadows=True)), eye_seed=3003, episode_seed=7)
    sim = EyeSim(SimConfig(render=RenderConfig(shell_shadows=False)), eye_seed=3003, episode_seed=7)
    try:
        for s in (sim, with_shells):
            s.place_tip_above(np.array([300.0, 250.0]), 0.5)
        lean, full = sim.render().astype(int), with_shells.render().astype(int)
        assert (full - lean).max() <= 2  # the shells only ever took light away
        changed = np.abs(full - lean).max(-1) > 2
        assert 0 < changed.mean() < 0.02  # a speckle where the light grazes the wall, not more
        needle_shadow = (sim.render_without_tool().astype(int) - lean).max(-1) > 30
        assert needle_shadow.sum() > 200
        assert changed[needle_shadow].mean() < 0.01
    finally:
        with_shells.close()
        sim.close()
