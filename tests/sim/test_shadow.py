"""The depth cue is real: measured in rendered images, tip and shadow converge as the tip descends."""

import mujoco
import numpy as np
import pytest

from sim.config import FIRST_RENDER, EyeConfig, RenderConfig, SimConfig
from sim.measure import measure_tip_shadow
from sim.scene import scene_option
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


@pytest.mark.parametrize("distractor", [False, True])
def test_leaving_the_shells_out_of_the_shadow_map_only_removes_acne(distractor: bool) -> None:
    """The chandelier sits inside the eye, whose inside is convex: the shells cannot shadow it.

    So drawing them into the shadow map (as FIRST_RENDER does) can only darken
    pixels wrongly (acne); the tools' shadows must come out the same without them.
    """
    sims = [
        EyeSim(
            SimConfig(render=RenderConfig(shell_shadows=s)),
            eye_seed=3003,
            episode_seed=7,
            distractor=distractor,
        )
        for s in (True, False)
    ]
    try:
        frames, shadows = [], []
        for s in sims:
            s.place_tip_above(np.array([300.0, 250.0]), 0.5)
            img = s.render().astype(int)
            tools = s.segmentation() != mujoco.mj_name2id(s.model, mujoco.mjtObj.mjOBJ_GEOM, "retina")
            shadow = ((s.render_without_tool().astype(int) - img).max(-1) > 30) & ~tools
            frames.append(img)
            shadows.append(shadow)
        full, lean = frames
        assert (full - lean).max() <= 2  # the shells only ever took light away
        changed = np.abs(full - lean).max(-1) > 2
        assert 0 < changed.mean() < 0.02  # a speckle where the light grazes the wall, not more
        assert shadows[1].sum() > 200  # the needle's shadow on the retina, tool pixels excluded
        assert (shadows[0] ^ shadows[1]).sum() <= 0.01 * shadows[1].sum()
    finally:
        for s in sims:
            s.close()


@pytest.mark.parametrize(("diameter", "distractor"), [(None, False), (22.0, True), (27.0, False)])
def test_the_microscope_renders_without_the_sclera_and_no_pixel_changes(
    diameter: float | None, distractor: bool
) -> None:
    """The microscope never sees the sclera, and seen from the chandelier it lies wholly behind the retina:
    the frame without it must equal MuJoCo's render of every geom, each drawn and in the shadow map."""
    eye = EyeConfig() if diameter is None else EyeConfig.sphere(diameter)
    # FIRST_RENDER: the retina in the shadow map, in front of the sclera from the light
    sim = EyeSim(
        SimConfig(eye=eye, render=FIRST_RENDER), eye_seed=3001, episode_seed=11, distractor=distractor
    )
    rng = np.random.default_rng(5)
    sclera = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "sclera")
    every = scene_option(every_geom=True)
    try:
        for h in (0.0, 0.3, 2.0, 5.0):
            sim.place_tip_above(rng.uniform([80.0, 60.0], [560.0, 420.0]), h)
            ours = sim.render_pinhole()
            scn = sim.renderer.scene
            assert sclera not in {scn.geoms[i].objid for i in range(scn.ngeom)}  # made without it
            sim.renderer.update_scene(sim.data, camera="microscope", scene_option=every)
            assert sclera in {scn.geoms[i].objid for i in range(scn.ngeom)}
            assert np.array_equal(ours, sim.renderer.render())
    finally:
        sim.close()
