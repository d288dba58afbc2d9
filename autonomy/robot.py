"""The robot the tasks drive, as a protocol, and the simulator's implementation of it.

A task sees only what a real robot would give it: camera frames (with an id and a time), the tool state
in the robot's own base frame, the sclera port it was inserted through, and a way to apply one control
step. Ground truth (the true retina, penetration) stays on ``SimRobot`` for the benchmark and the oracle.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from planning.lie import Array, pack_state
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
        Zero before two steps of this episode (a real arm reads it off its port's track, as the sim does)."""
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
    ``amplitude_mm`` at ``frequency_hz`` about where the episode put it."""

    amplitude_mm: float = 0.3
    frequency_hz: float = 0.2
    direction: tuple[float, float, float] = (1.0, 1.0, 0.0)

    def __post_init__(self) -> None:
        if not (self.amplitude_mm >= 0 and self.frequency_hz >= 0 and np.linalg.norm(self.direction) > 0):
            raise ValueError(f"bad eye motion: {self}")

    def offset(self, t: float) -> Array:
        d = np.asarray(self.direction, float)
        return self.amplitude_mm * math.sin(2 * math.pi * self.frequency_hz * t) * d / np.linalg.norm(d)


class SimRobot:
    """``Robot`` over ``sim.EyeSim``; frames are rendered on demand and cached per control step."""

    def __init__(
        self,
        sim: EyeSim,
        motion: EyeMotion | None = None,
        on_frame: Callable[[Frame], None] | None = None,
        port_window: int = 10,  # steps the port's velocity is averaged over (0.1 s)
    ) -> None:
        self.sim = sim
        self.motion = motion
        self.on_frame = on_frame  # told of every new frame (the service streams them)
        self.push: Callable[[float], Array] | None = None  # external world force at time t (fault tests)
        self._frame_id = 0
        self._episode = 0
        self._frame: Frame | None = None
        self._stage0 = sim.eye_center
        self.render_s: collections.deque[float] = collections.deque(maxlen=500)  # wall time of recent renders
        # (time, port) at the last steps, whoever made them (a task, or the service's idle ticks while the
        # eye moved on): ``sclera_velocity``
        self._ports: collections.deque[tuple[float, Array]] = collections.deque(maxlen=port_window + 1)

    def reset(
        self, eye_seed: int | None = None, episode_seed: int | None = None, distractor: bool | None = None
    ) -> None:
        self.sim.reset(eye_seed, episode_seed, distractor)
        self._stage0 = self.sim.eye_center
        self._ports.clear()
        self._episode += 1
        self._frame = None

    @property
    def config(self) -> RobotConfig:
        return self.sim.cfg.robot

    @property
    def time(self) -> float:
        return self.sim.time

    @property
    def episode(self) -> int:
        return self._episode

    def camera(self) -> Frame:
        if self._frame is None or self._frame.time != self.sim.time:
            self._frame_id += 1
            t0 = time.perf_counter()
            image = self.sim.render()
            self.render_s.append(time.perf_counter() - t0)
            self._frame = Frame(image, self._frame_id, self.sim.time, self._episode)
            if self.on_frame is not None:
                self.on_frame(self._frame)
        return self._frame

    def state(self) -> Array:
        s = self.sim.state
        return pack_state(s.p, s.R, s.v, s.w)

    def sclera_point(self) -> Array:
        return self.sim.port

    def sclera_velocity(self) -> Array:
        if len(self._ports) < 2:
            return np.zeros(3)
        (t0, p0), (t1, p1) = self._ports[0], self._ports[-1]
        return np.asarray((p1 - p0) / max(t1 - t0, 1e-9), float)

    def project(self, points: Array) -> Array:
        return self.sim.project(points)

    def eye_centre_at(self, t: float) -> Array:
        """The true eye centre at time t, moving or not (ground truth, for the benchmark)."""
        return self._stage0 + (0.0 if self.motion is None else self.motion.offset(t))

    def apply(self, u: Array, push_world: Array | None = None) -> Array:
        if self.motion is not None:
            # the eye moves first, then the tool: the port (and the tool's pivot) move with the eye
            self.sim.set_stage(self._stage0 + self.motion.offset(self.sim.time + self.config.dt))
        if push_world is None and self.push is not None:
            push_world = self.push(self.sim.time)
        self.sim.step(np.asarray(u, float), push_world)
        if self._ports and self._ports[-1][0] >= self.sim.time:  # the sim was reset under the robot
            self._ports.clear()
        self._ports.append((self.sim.time, self.sim.port.copy()))
        return self.state()

    def hold(self) -> None:
        s = self.sim.state
        self.sim.set_tool_pose(s.p, s.R)
