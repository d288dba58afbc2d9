"""The robot knows only what a real one could: a task run with the network reads the frame, the robot's own
kinematics, the nominal calibration and the port as registered and sensed, and nothing of the simulator's
truth; and each of those inputs carries its error."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from autonomy.robot import EyeMotion, Robot, RobotGiven, SimRobot
from autonomy.tasks import TaskRunner
from sim.camera import Lens
from sim.config import SimConfig
from sim.simulator import EyeSim

# Everything a task may ask of a robot: the protocol's members, nothing else.
PROTOCOL = frozenset(n for n in vars(Robot) if not n.startswith("_"))
# The simulator's truth that only the benchmark's measures and the oracle may read.
TRUTH = (
    "pixel_to_retina",
    "project",
    "tip_clearance",
    "penetration",
    "sclera_error",
    "shadow_point",
    "tip_pixel",
    "tip_and_port_pixels",
    "shadow_tip_pixel",
    "inward_normal",
    "segmentation",
)


class OnlyProtocol:
    """A robot with nothing but the ``Robot`` protocol: any other attribute (``sim`` above all) is refused."""

    def __init__(self, robot: SimRobot) -> None:
        object.__setattr__(self, "_robot", robot)

    def __getattr__(self, name: str) -> Any:
        if name not in PROTOCOL:
            raise AssertionError(f"a task read robot.{name}, which is not in the Robot protocol")
        return getattr(object.__getattribute__(self, "_robot"), name)


@pytest.fixture()
def watched(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[tuple[int, str]]]:
    """(the simulator's id, the name) of each read of the simulator's truth while the fixture is live (a
    service another test left running reads its own simulator's)."""
    reads: list[tuple[int, str]] = []
    for name in TRUTH:
        real = getattr(EyeSim, name)

        def spy(self: EyeSim, *a: Any, _real: Any = real, _name: str = name, **k: Any) -> Any:
            reads.append((id(self), _name))
            return _real(self, *a, **k)

        monkeypatch.setattr(EyeSim, name, spy)
    yield reads


def test_protocol_is_what_the_docs_say() -> None:
    assert {"camera", "state", "sclera_point", "sclera_velocity", "project", "apply", "hold"} <= PROTOCOL
    assert "sim" not in PROTOCOL and "eye_centre_at" not in PROTOCOL


@pytest.mark.parametrize("motion", [None, EyeMotion()], ids=["still", "moving"])
def test_a_network_task_reads_no_truth(motion: EyeMotion | None, watched: list[tuple[int, str]]) -> None:
    from autonomy.perception import NetPerception

    net = NetPerception()
    sim = EyeSim(SimConfig(render=net.render), eye_seed=3001, episode_seed=7)
    try:
        robot = SimRobot(sim, motion)
        sim.place_tip_at_start(2.0)
        uv = sim.tip_pixel() + np.array([30.0, 25.0])  # the benchmark's own setup may read the truth
        runner = TaskRunner(OnlyProtocol(robot), net)  # type: ignore[arg-type]
        watched.clear()
        recs = [runner.navigate(float(uv[0]), float(uv[1])), runner.retract(1.0), runner.localize()]
        read = sorted({name for who, name in watched if who == id(sim)})
        assert read == [], f"a network task read the simulator's truth: {read}"
        for rec in recs:  # an AssertionError from OnlyProtocol would be recorded as an internal failure
            assert rec.fault != "internal", rec.reason
        assert recs[0].status == "done", recs[0].reason
    finally:
        sim.close()


def test_the_robot_projects_with_the_nominal_calibration() -> None:
    sim = EyeSim(eye_seed=3000, episode_seed=11)  # a randomized episode: its lens is shifted and turned
    try:
        robot = SimRobot(sim)
        p = sim.pixel_to_retina(np.array([[100.0, 80.0], [320.0, 240.0], [560.0, 420.0]]))
        nominal = Lens(sim.cfg.lens, sim.cfg.camera.width, sim.cfg.camera.height)
        assert np.allclose(robot.project(p), nominal.to_display(sim.pinhole.project(p)), atol=1e-6)
        assert np.max(np.linalg.norm(robot.project(p) - sim.project(p), axis=1)) > 2.0  # px: not the truth
    finally:
        sim.close()


def test_port_registration_error_is_drawn_per_episode_at_its_rms() -> None:
    sim = EyeSim(eye_seed=3000, episode_seed=0)
    try:
        robot = SimRobot(sim, given=RobotGiven(port_noise_mm=0.0))
        errs = []
        for ep in range(60):
            robot.reset(3000, ep)
            errs.append(robot.sclera_point() - sim.port)
            assert np.allclose(robot.sclera_point() - sim.port, robot.port_error, atol=1e-12)
        rms = float(np.sqrt(np.mean(np.sum(np.square(errs), axis=1))))
        assert 0.035 < rms < 0.065  # 0.05 mm RMS, 60 draws
        robot.reset(3000, 3)
        again = robot.sclera_point() - sim.port
        robot.reset(3000, 3)
        assert np.array_equal(again, robot.sclera_point() - sim.port)  # the episode's, repeatably
    finally:
        sim.close()


def test_sensed_port_follows_a_moving_eye_late_and_noisy_but_close() -> None:
    sim = EyeSim(eye_seed=3000, episode_seed=2)
    try:
        robot = SimRobot(sim, EyeMotion())
        errs, vel = [], []
        true_prev = sim.port.copy()
        for _ in range(300):
            robot.apply(np.zeros(6))
            errs.append(np.linalg.norm(robot.sclera_point() - robot.port_error - sim.port))
            vel.append(np.linalg.norm(robot.sclera_velocity() - (sim.port - true_prev) / robot.config.dt))
            true_prev = sim.port.copy()
        moved = np.linalg.norm(sim.port - robot.eye_point_at(sim.to_eye(sim.port), 0.0))
        assert moved > 0.1  # the port travelled …
        assert np.median(errs[30:]) < 0.01 and max(errs[30:]) < 0.03  # … and the robot kept up with it
        assert np.median(vel[30:]) < 0.1  # mm/s
    finally:
        sim.close()


def test_each_trocar_reading_is_the_port_as_it_was_late_with_noise() -> None:
    """A reading is the true port ``port_delay_s`` ago, offset by the registration error, with white noise;
    the fit through the window leads it on by the delay."""
    sim = EyeSim(eye_seed=3000, episode_seed=2)
    try:
        for noise in (0.0, 0.005):
            robot = SimRobot(sim, EyeMotion(), given=RobotGiven(port_noise_mm=noise))
            robot.reset(3000, 2)
            lag = round(robot.given.port_delay_s / robot.config.dt)
            truth, off = [], []
            for _ in range(120):
                robot.apply(np.zeros(6))
                truth.append(sim.port.copy())
                if len(truth) > lag:
                    off.append(robot._readings[-1][1] - robot.port_error - truth[-1 - lag])  # noqa: SLF001
            e = np.array(off)
            if noise == 0:
                assert np.abs(e).max() < 1e-12  # exactly the port that many steps ago
            else:
                assert abs(e.std() - noise) < 0.25 * noise and np.abs(e.mean(axis=0)).max() < 0.002
    finally:
        sim.close()


def test_the_eye_turns_about_its_centre() -> None:
    sim = EyeSim(eye_seed=3000, episode_seed=2)
    try:
        robot = SimRobot(sim, EyeMotion(amplitude_mm=0.0))
        c0, port0 = sim.eye_center.copy(), sim.port.copy()
        q = sim.to_eye(sim.pixel_to_retina(np.array([[320.0, 240.0]]))[0])
        for _ in range(150):
            robot.apply(np.zeros(6))
        assert np.allclose(sim.eye_center, c0)  # no translation: only the turn
        assert np.linalg.norm(sim.port - port0) > 0.03  # the port goes round with the eye
        assert np.isclose(np.linalg.norm(sim.port - c0), np.linalg.norm(port0 - c0))
        g = robot.eye_point_at(q, sim.time)  # a retina point, turned with it …
        g0 = sim.pixel_to_retina(np.array([[320.0, 240.0]]))[0]
        assert np.linalg.norm(g - g0) > 0.02  # … is no longer under the pixel it was seen at
        uv = sim.project(g[None])  # … and the simulator's frame shows it where it went
        assert np.linalg.norm(sim.pixel_to_retina(uv)[0] - g) < 1e-6
    finally:
        sim.close()
