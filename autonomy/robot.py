"""The robot the tasks drive, as a protocol, and the simulator's implementation of it.

A task sees only what a real robot would give it: camera frames (with an id and a time), the tool state
in the robot's own base frame, the camera's nominal calibration, the sclera port as registered at insertion
and its motion as the trocar senses it, and a way to apply one control step. ``SimRobot`` gives each of
these with an error drawn per episode (``RobotGiven``); ground truth (the true lens, port, eye motion,
retina, penetration) stays on the simulator, for the benchmark's measures and the oracle.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from planning.lie import Array, pack_state, so3_exp
from sim.camera import Lens
from sim.simulator import EyeSim
from sim.tool import RobotConfig


@dataclass(frozen=True)
class Frame:
    """One microscope image (H, W, 3) uint8 RGB, its id (increasing per robot) and its time [s]."""

    image: NDArray[np.uint8]
    frame_id: int
    time: float
    episode: int  # increments at each reset: a frame from an earlier episode is stale


class Robot(Protocol):
    """What the tasks need from a robot (the simulator here; a hardware driver could implement it).

    A plan is executed and tracked above this protocol, by ``TaskRunner.execute``: its feedback gains, the
    limits' clamp, STOP and the tracking watch run between every two ``apply`` steps, the same for any
    robot, so of the motion a driver gives only the servo step and the brake (``hold``)."""

    @property
    def config(self) -> RobotConfig: ...

    @property
    def time(self) -> float: ...

    @property
    def episode(self) -> int: ...

    def camera(self) -> Frame: ...

    def state(self) -> Array:
        """x (18,) = (p, R, v, ω), body-frame twist, world (robot base) frame."""
        ...

    def sclera_point(self) -> Array: ...

    def sclera_velocity(self) -> Array:
        """The sclera port's mean velocity (3,) [mm/s] over the robot's last steps: it rides on the eye.
        Zero until the port's track has enough readings to fit one (a real arm reads it off its trocar's
        force sensor, as ``SimRobot`` models)."""
        ...

    def project(self, points: Array) -> Array:
        """World points (K, 3) → displayed pixels (K, 2): the camera's calibration."""
        ...

    def apply(self, u: Array) -> Array:
        """One control step with body wrench u (6,); returns the new state x (18,)."""
        ...

    def hold(self) -> None:
        """Stop at once: zero velocity where the tool is (the brake of a real arm)."""
        ...


@dataclass(frozen=True)
class EyeMotion:
    """A patient's eye drifting under the microscope: the stage oscillates along ``direction`` with
    ``amplitude_mm`` at ``frequency_hz`` about where the episode put it, and the eye turns about its centre
    by up to ``rotation_deg`` about ``rotation_axis`` at ``rotation_hz``."""

    amplitude_mm: float = 0.3
    frequency_hz: float = 0.2
    direction: tuple[float, float, float] = (1.0, 1.0, 0.0)
    rotation_deg: float = 0.5  # at the pole of a 25 mm eye: 0.11 mm
    rotation_hz: float = 0.13
    rotation_axis: tuple[float, float, float] = (1.0, -0.5, 0.3)

    def __post_init__(self) -> None:
        ok = self.amplitude_mm >= 0 and self.frequency_hz >= 0 and np.linalg.norm(self.direction) > 0
        ok = (
            ok and self.rotation_deg >= 0 and self.rotation_hz >= 0 and np.linalg.norm(self.rotation_axis) > 0
        )
        if not ok:
            raise ValueError(f"bad eye motion: {self}")

    def offset(self, t: float) -> Array:
        d = np.asarray(self.direction, float)
        return self.amplitude_mm * math.sin(2 * math.pi * self.frequency_hz * t) * d / np.linalg.norm(d)

    def rotation(self, t: float) -> Array:
        """The eye's orientation (3, 3) at time t, about its centre."""
        a = np.asarray(self.rotation_axis, float)
        angle = math.radians(self.rotation_deg) * math.sin(2 * math.pi * self.rotation_hz * t)
        return so3_exp(angle * a / np.linalg.norm(a))


@dataclass(frozen=True)
class RobotGiven:
    """What the simulated robot is given besides its frames and its own kinematics (exact, as a robot's
    encoders are), each error drawn per episode: the camera's nominal calibration (the lens's design values,
    ``SimConfig.lens``: not the episode's shifted, turned and distorted lens); the port as registered at
    insertion; the port's motion as the trocar's force sensing reads it, late and noisy."""

    port_rms_mm: float = 0.05  # 3-D RMS error of the port as registered at insertion (per axis: / √3)
    port_delay_s: float = 0.05  # the trocar's reading of where the port is comes this late
    port_noise_mm: float = 0.005  # … with this white noise per axis on each control step's reading
    port_window: int = 20  # readings the port's position and velocity are fitted over (a line in time)

    def __post_init__(self) -> None:
        if min(self.port_rms_mm, self.port_delay_s, self.port_noise_mm) < 0 or self.port_window < 2:
            raise ValueError(f"bad robot inputs: {self}")


class SimRobot:
    """``Robot`` over ``sim.EyeSim``, given only what ``RobotGiven`` says; frames are rendered on demand and
    cached per control step."""

    def __init__(
        self,
        sim: EyeSim,
        motion: EyeMotion | None = None,
        on_frame: Callable[[Frame], None] | None = None,
        given: RobotGiven | None = None,
        timed: Callable[[str], AbstractContextManager[None]] = lambda _part: nullcontext(),
    ) -> None:
        self.sim = sim
        self.timed = timed  # wraps each render ("render"): the service times where its thread's time goes
        self.motion = motion
        self.given = given or RobotGiven()
        self.on_frame = on_frame  # told of every new frame (the service streams them)
        self.push: Callable[[float], Array] | None = None  # external world force at time t (fault tests)
        self._frame_id = 0
        self._episode = 0
        self._frame: Frame | None = None
        self.render_s: collections.deque[float] = collections.deque(maxlen=500)  # wall time of recent renders
        cam = sim.cfg.camera
        self.lens = Lens(
            sim.cfg.lens, cam.width, cam.height
        )  # the nominal calibration the robot projects with
        self._start_episode()

    def _start_episode(self) -> None:
        """The episode's draws: the port's registration error and the trocar's noise stream."""
        sim, g = self.sim, self.given
        self._stage0 = sim.eye_center
        rng = np.random.default_rng([sim.episode.eye_seed, sim.episode.episode_seed, 0x9057])
        self.port_error = rng.normal(0.0, g.port_rms_mm / math.sqrt(3), 3)  # registered − true, at insertion
        self._noise = np.random.default_rng([sim.episode.eye_seed, sim.episode.episode_seed, 0x7E05])
        # the trocar's readings (time, port), true ports kept as long as the delay needs (the sensor's side)
        lag = max(0, round(g.port_delay_s / self.config.dt))
        self._true_ports: collections.deque[tuple[float, Array]] = collections.deque(maxlen=lag + 1)
        self._readings: collections.deque[tuple[float, Array]] = collections.deque(maxlen=g.port_window)
        self._port_fit: tuple[Array, Array] | None = None
        self._sense()

    def reset(
        self, eye_seed: int | None = None, episode_seed: int | None = None, distractor: bool | None = None
    ) -> None:
        self.sim.reset(eye_seed, episode_seed, distractor)
        self._episode += 1
        self._frame = None
        self._start_episode()

    @property
    def config(self) -> RobotConfig:
        return self.sim.cfg.robot

    @property
    def time(self) -> float:
        return self.sim.time

    @property
    def episode(self) -> int:
        return self._episode

    @property
    def frames(self) -> int:
        """Frame ids given out so far (the last frame's id)."""
        return self._frame_id

    def next_frame_id(self) -> int:
        """A frame id for a frame drawn elsewhere (the service's view), in the order of this robot's own."""
        self._frame_id += 1
        return self._frame_id

    def camera(self) -> Frame:
        if self._frame is None or self._frame.time != self.sim.time:
            self._frame_id += 1
            t0 = time.perf_counter()
            with self.timed("render"):
                image = self.sim.render()
            self.render_s.append(time.perf_counter() - t0)
            self._frame = Frame(image, self._frame_id, self.sim.time, self._episode)
            if self.on_frame is not None:
                self.on_frame(self._frame)
        return self._frame

    def state(self) -> Array:
        s = self.sim.state
        return pack_state(s.p, s.R, s.v, s.w)

    def _sense(self) -> None:
        """One trocar reading: the true port ``port_delay_s`` ago, with noise, offset by the registration
        error; the port's position now and its velocity are the line fitted through the last readings."""
        g, t = self.given, self.sim.time
        if self._true_ports and self._true_ports[-1][0] >= t:  # the sim was reset or moved under the robot
            self._true_ports.clear()
            self._readings.clear()
        self._true_ports.append((t, self.sim.port.copy()))
        late = self._true_ports[0][1]
        self._readings.append((t, late + self.port_error + self._noise.normal(0.0, g.port_noise_mm, 3)))
        ts = np.array([r[0] for r in self._readings]) - t
        P = np.array([r[1] for r in self._readings])
        D = P - P[-1]  # about the latest reading: readings that agree give it exactly, and no velocity
        # a velocity from fewer readings than the window would be the noise's (two readings 0.01 s apart: up
        # to 0.7 mm/s): until then the latest reading, at rest; a noiseless sensor's first two suffice
        enough = 2 if g.port_noise_mm == 0 else g.port_window
        if len(ts) < enough or not np.any(D):
            self._port_fit = (P[-1], np.zeros(3))
            return
        tc = ts - ts.mean()
        v = tc @ (D - D.mean(axis=0)) / float(tc @ tc)
        p = P[-1] + D.mean(axis=0) - v * ts.mean()  # the line at the latest reading's time
        lag = (len(self._true_ports) - 1) * self.config.dt  # what the readings trail by: led on by it
        self._port_fit = (p + v * lag, v)

    def sclera_point(self) -> Array:
        assert self._port_fit is not None
        return self._port_fit[0].copy()

    def sclera_velocity(self) -> Array:
        assert self._port_fit is not None
        return self._port_fit[1].copy()

    def project(self, points: Array) -> Array:
        """World points (K, 3) → pixels through the nominal calibration (not the episode's true lens)."""
        return self.lens.to_display(self.sim.pinhole.project(np.atleast_2d(np.asarray(points, float))))

    def eye_centre_at(self, t: float) -> Array:
        """The true eye centre at time t, moving or not (ground truth, for the benchmark)."""
        return self._stage0 + (0.0 if self.motion is None else self.motion.offset(t))

    def eye_rotation_at(self, t: float) -> Array:
        """The eye's true orientation (3, 3) at time t (ground truth, for the benchmark)."""
        return np.eye(3) if self.motion is None else self.motion.rotation(t)

    def eye_point_at(self, q: Array, t: float) -> Array:
        """Eye-frame points (…, 3) in world at time t (ground truth, for the benchmark)."""
        return np.asarray(self.eye_centre_at(t) + np.asarray(q, float) @ self.eye_rotation_at(t).T, float)

    def apply(self, u: Array, push_world: Array | None = None) -> Array:
        if self.motion is not None:
            # the eye moves first, then the tool: the port (and the tool's pivot) move with the eye
            t = self.sim.time + self.config.dt
            self.sim.set_stage(self._stage0 + self.motion.offset(t), self.motion.rotation(t))
        if push_world is None and self.push is not None:
            push_world = self.push(self.sim.time)
        self.sim.step(np.asarray(u, float), push_world)
        self._sense()
        return self.state()

    def hold(self) -> None:
        s = self.sim.state
        self.sim.set_tool_pose(s.p, s.R)
