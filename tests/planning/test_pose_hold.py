"""planning/control.py's PoseHold: the PD law that keeps the tool at rest on a moving eye between plans,
checked on the simulator's own dynamics against the critically damped response it is designed to have."""

from __future__ import annotations

import numpy as np

from planning.control import PoseHold
from planning.lie import so3_exp, so3_log
from sim.tool import RobotConfig, RobotState
from sim.tool import step as sim_step

RC = RobotConfig()
HOLD = PoseHold(RC.mass, RC.inertia)


def _x(s: RobotState) -> np.ndarray:
    return np.concatenate([s.p, s.R.ravel(), s.v, s.w])


def test_at_rest_on_a_reference_at_rest_the_wrench_is_zero() -> None:
    R = so3_exp(np.array([0.3, -0.2, 0.1]))
    s = RobotState(np.array([1.0, 2.0, -3.0]), R, np.zeros(3), np.zeros(3))
    assert np.array_equal(HOLD.control(_x(s), s.p, np.zeros(3), R), np.zeros(6))


def test_an_offset_decays_as_a_critically_damped_system_does() -> None:
    """From 0.05 mm and 0.02 rad off a reference at rest, the error follows the critically damped law
    ë = −ωn² e − 2ωn ė as the simulator's semi-implicit Euler steps it (v += dt·a, then e += dt·v), without
    overshoot, and within 0.1 e0 of its continuous solution e0 (1 + ωn t) exp(−ωn t) (dt ωn = 0.3)."""
    R_ref = so3_exp(np.array([0.1, 0.4, -0.2]))
    p_ref = np.array([0.5, -0.5, 1.0])
    e0, r0 = np.array([0.03, -0.04, 0.0]), np.array([0.0, 0.02, 0.0])
    s = RobotState(p_ref + e0, R_ref @ so3_exp(r0), np.zeros(3), np.zeros(3))
    wn, dt = HOLD.omega_n, RC.dt
    e, de = 1.0, 0.0  # the discrete law's error, as a fraction of the start
    for k in range(1, 61):
        s = sim_step(RC, s, HOLD.control(_x(s), p_ref, np.zeros(3), R_ref))
        de += dt * (-(wn**2) * e - 2 * wn * de)
        e += dt * de
        t = k * dt
        pos = float((s.p - p_ref) @ e0 / (e0 @ e0))  # the error left along its start, a fraction
        rot = float(so3_log(R_ref.T @ s.R) @ r0 / (r0 @ r0))
        assert pos > -1e-3 and rot > -1e-3  # no overshoot
        assert abs(pos - e) < 1e-6 and abs(rot - e) < 1e-3, (t, pos, rot, e)
        assert abs(e - (1 + wn * t) * np.exp(-wn * t)) < 0.1
    assert np.linalg.norm(s.p - p_ref) < 1e-4 and np.linalg.norm(s.v) < 1e-3


def test_it_follows_a_translating_reference_with_its_velocity_fed_forward() -> None:
    """The benchmark's moving eye (0.3 mm at 0.2 Hz): fed the reference's velocity, the tool stays within
    a few microns of it; without the feed-forward it lags by kd·v / kp = 2 v / ωn, about 0.025 mm."""
    d = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    w = 2 * np.pi * 0.2

    def ref(t: float) -> tuple[np.ndarray, np.ndarray]:
        return 0.3 * np.sin(w * t) * d, 0.3 * w * np.cos(w * t) * d

    for feed, bound in ((True, 0.003), (False, None)):
        s = RobotState(np.zeros(3), np.eye(3), ref(0.0)[1], np.zeros(3))
        worst = 0.0
        for k in range(500):
            p_ref, v_ref = ref(k * RC.dt)
            s = sim_step(RC, s, HOLD.control(_x(s), p_ref, v_ref if feed else np.zeros(3), np.eye(3)))
            worst = max(worst, float(np.linalg.norm(s.p - ref((k + 1) * RC.dt)[0])))
        if bound is not None:
            assert worst < bound, worst
        else:
            assert worst > 0.02, worst
