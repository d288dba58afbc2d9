"""Each eye its own anatomy: size and shape drawn from its seed in adult ranges, a wall with the port on its
outer surface, and an eye that turns about its centre as the frames show."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sim import geometry
from sim.config import EYE_SPLITS, AnatomyConfig, SimConfig
from sim.simulator import EyeSim, _rot, sample_eye


def test_every_split_draws_adult_eyes_of_many_sizes() -> None:
    cfg, an = SimConfig(), AnatomyConfig()
    for split in EYE_SPLITS.values():
        eyes = [sample_eye(cfg, s) for s in list(split)[:40]]
        axial = np.array([2 * e.semi_axes[2] for e in eyes])
        ratio = np.array([np.array(e.semi_axes[:2]) / e.semi_axes[2] for e in eyes])
        wall = np.array([e.wall_mm for e in eyes])
        assert an.axial_length_mm[0] <= axial.min() and axial.max() <= an.axial_length_mm[1]
        assert np.ptp(axial) > 3.0  # not one size
        assert an.equatorial_ratio[0] <= ratio.min() and ratio.max() <= an.equatorial_ratio[1]
        assert np.ptp(ratio) > 0.04  # mildly ellipsoidal, not all spheres
        assert an.wall_mm[0] <= wall.min() and wall.max() <= an.wall_mm[1]
    assert sample_eye(cfg, 3007) == sample_eye(cfg, 3007)  # an eye is its seed's
    assert sample_eye(SimConfig(anatomy=None), 3007) == cfg.eye  # no anatomy: the nominal eye


def test_the_port_is_on_the_outer_wall_and_the_eye_its_seed_s() -> None:
    sim = EyeSim(eye_seed=3003, episode_seed=4)
    try:
        for seed in (3003, 3011, 1005):
            sim.reset(seed, 4)
            eye = sample_eye(sim.cfg, seed)
            assert np.allclose(sim.semi_axes, eye.semi_axes)
            depth = -geometry.retina_clearance(sim.to_eye(sim.port), np.zeros(3), sim.semi_axes)
            assert abs(depth - eye.wall_mm) < 0.02 * eye.wall_mm  # the wall's thickness outside the retina
            # the compiled scene's retina is this eye's: a ray through the image's centre meets its mesh
            # where the ground truth's ray cast meets this eye's ellipsoid (within the mesh's facets)
            g = sim.pixel_to_retina(np.array([[320.0, 240.0]]))[0]
            o = np.asarray(sim.pinhole.position, float)
            ray = (g - o) / np.linalg.norm(g - o)
            rid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "retina")
            hit = mujoco.mj_rayMesh(sim.model, sim.data, rid, o, ray)
            assert abs(hit - np.linalg.norm(g - o)) < 0.05
            assert abs(sim.tip_clearance() - sim.cfg.tool.start_height_mm) < 1e-9
    finally:
        sim.close()


def test_a_turned_eye_shows_its_retina_where_the_ground_truth_says() -> None:
    sim = EyeSim(eye_seed=3002, episode_seed=1)
    try:
        sim.place_tip_at_start(6.0)
        before = sim.render_without_tool().astype(float).mean(2)
        uv = np.array([[250.0, 200.0], [400.0, 300.0]])
        q = sim.to_eye(sim.pixel_to_retina(uv))
        sim.set_stage(sim.eye_center, _rot(0, math.radians(2.0)) @ _rot(1, math.radians(1.5)))
        after = sim.render_without_tool().astype(float).mean(2)
        moved = sim.project(sim.from_eye(q))
        assert np.all(np.linalg.norm(moved - uv, axis=1) > 5.0)  # px: the turn moved the retina

        def patch(img: np.ndarray, at: np.ndarray, r: int = 12) -> np.ndarray:
            u, v = np.round(at).astype(int)
            return img[v - r : v + r + 1, u - r : u + r + 1]

        for a, b in zip(uv, moved, strict=True):
            there = np.mean((patch(after, b) - patch(before, a)) ** 2)
            unmoved = np.mean((patch(after, a) - patch(before, a)) ** 2)
            assert there < 0.1 * unmoved  # the same patch of fundus, where the truth put it
    finally:
        sim.close()
