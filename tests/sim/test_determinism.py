"""Same seeds give byte-identical frames; different eye seeds give different retinas; splits are disjoint."""

import numpy as np

from sim.config import EYE_SPLITS, split_of
from sim.fundus import make_fundus
from sim.simulator import EyeSim


def _frame(eye: int, ep: int) -> np.ndarray:
    sim = EyeSim(eye_seed=eye, episode_seed=ep)
    try:
        sim.place_tip_above(np.array([300.0, 250.0]), 0.8)
        return sim.render()
    finally:
        sim.close()


def test_same_seeds_give_identical_frames_across_instances() -> None:
    a = _frame(3005, 11)
    b = _frame(3005, 11)
    assert a.tobytes() == b.tobytes()


def test_reset_reproduces_an_episode_and_eye_swap_changes_the_retina(random_sim: EyeSim) -> None:
    sim = random_sim
    sim.reset(3003, 7)
    sim.place_tip_above(np.array([300.0, 250.0]), 0.8)
    a = sim.render()
    sim.reset(3004, 7)  # another eye: texture swapped in place
    sim.place_tip_above(np.array([300.0, 250.0]), 0.8)
    b = sim.render()
    sim.reset(3003, 7)
    sim.place_tip_above(np.array([300.0, 250.0]), 0.8)
    c = sim.render()
    assert a.tobytes() == c.tobytes()
    assert np.mean(np.abs(a.astype(int) - b.astype(int))) > 5


def test_different_eye_seeds_give_different_retinas() -> None:
    t = [make_fundus(s, 256)[0].astype(np.int16) for s in (1000, 1001, 3000)]
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.mean(np.abs(t[i] - t[j])) > 8


def test_episode_seeds_randomize_within_the_appendix_ranges(random_sim: EyeSim) -> None:
    from sim.simulator import sample_episode

    cfg = random_sim.cfg
    rc = cfg.randomization
    eps = [sample_episode(cfg, 3000, s) for s in range(200)]
    off = np.array([e.eye_offset for e in eps])  # uniform over ±eye_xyz_mm: 200 draws nearly span it
    assert np.all(np.abs(off) <= rc.eye_xyz_mm) and np.ptp(off, axis=0).min() > 1.6 * rc.eye_xyz_mm
    rot = np.array([e.lens.rotation for e in eps]) - cfg.lens.rotation
    lim = np.radians(rc.lens_rot_deg)
    assert np.all(np.abs(rot) <= lim + 1e-12) and np.ptp(rot) > 4 / 3 * lim
    assert len({e.port_azimuth for e in eps}) == 200


def test_splits_are_disjoint() -> None:
    names = list(EYE_SPLITS)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not set(EYE_SPLITS[a]) & set(EYE_SPLITS[b])
    assert split_of(3000) == "test" and split_of(1500) == "train" and split_of(7) is None
