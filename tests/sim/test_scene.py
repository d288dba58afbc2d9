"""Every scene loads, steps for one simulated second and raises no MuJoCo warning; faults are loud."""

import mujoco
import numpy as np
import pytest

from sim.config import EyeConfig, SimConfig
from sim.simulator import EyeSim, SimFault

SCENES = {
    "anatomy": SimConfig(),  # the eye seed's own size and shape
    "sphere_25.4": SimConfig(anatomy=None),
    "sphere_22": SimConfig(eye=EyeConfig.sphere(22.0), anatomy=None),
    "ellipsoid": SimConfig(eye=EyeConfig(semi_axes=(12.2, 12.9, 11.8)), anatomy=None),
}


@pytest.mark.parametrize("name", sorted(SCENES))
@pytest.mark.parametrize("distractor", [False, True])
def test_scene_loads_and_steps_one_second_without_warnings(name: str, distractor: bool) -> None:
    sim = EyeSim(SCENES[name], eye_seed=3001, episode_seed=3, distractor=distractor)
    try:
        steps = int(round(1.0 / sim.cfg.robot.dt))
        u = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        for _ in range(steps):
            sim.step(u)
        assert sim.time == pytest.approx(1.0)
        assert all(int(w.number) == 0 for w in sim.data.warning)
        img = sim.render()
        assert img.shape == (480, 640, 3) and img.dtype == np.uint8
        assert img.mean() > 30  # lit, not a black frame
    finally:
        sim.close()


def test_non_finite_control_raises(nominal_sim: EyeSim) -> None:
    with pytest.raises(SimFault):
        nominal_sim.step(np.array([np.nan, 0, 0, 0, 0, 0]))


def test_non_finite_pose_raises(nominal_sim: EyeSim) -> None:
    with pytest.raises(SimFault):
        nominal_sim.set_tool_pose(np.array([0.0, np.inf, 0.0]), np.eye(3))
    nominal_sim.reset()


def test_a_mujoco_warning_faults_the_step(nominal_sim: EyeSim) -> None:
    nominal_sim.reset()
    nominal_sim.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 1
    with pytest.raises(SimFault, match="BADQACC"):
        nominal_sim.step(np.zeros(6))
    nominal_sim.reset()  # mj_resetData clears the warning counters
    nominal_sim.step(np.zeros(6))


def test_stage_moves_the_eye_port_and_retina_together(nominal_sim: EyeSim) -> None:
    nominal_sim.reset()
    c0, port0 = nominal_sim.eye_center, nominal_sim.port
    uv = np.array([[300.0, 260.0]])
    g0 = nominal_sim.pixel_to_retina(uv)[0]
    shift = np.array([0.3, -0.2, 0.1])
    nominal_sim.set_stage(c0 + shift)
    assert np.allclose(nominal_sim.port, port0 + shift)
    g1 = nominal_sim.pixel_to_retina(uv)[0]
    assert abs(np.linalg.norm(nominal_sim.to_eye(g1) / nominal_sim.semi_axes) - 1.0) < 1e-9  # on the retina
    assert not np.allclose(g0, g1)
    nominal_sim.reset()


def test_the_forceps_in_view_moves_with_the_eye(nominal_sim: EyeSim) -> None:
    """It passes through a port of its own in the sclera: a stage that moves the eye and left the forceps
    in the world would drag that port through the forceps' shaft."""
    forceps = nominal_sim.model.body("forceps").id
    for distractor in (True, False):
        nominal_sim.reset(distractor=distractor)
        c0, f0 = nominal_sim.eye_center, nominal_sim.data.xpos[forceps].copy()
        shift = np.array([0.3, -0.2, 0.1])
        nominal_sim.set_stage(c0 + shift)
        f1 = nominal_sim.data.xpos[forceps]
        assert np.allclose(f1, f0 + shift if distractor else f0, atol=1e-12)  # parked, out of view: still
        f = nominal_sim.forceps
        assert (f is not None) is distractor
        if f is not None:  # what the simulator says of it is where it is
            assert np.allclose(f[0], f1, atol=1e-12)
            assert np.allclose(f[0] - nominal_sim.eye_center, nominal_sim.episode.forceps_pos, atol=1e-12)
    nominal_sim.reset(distractor=False)
