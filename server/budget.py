"""Where the simulator thread's time goes while tasks run: the live view's frame budget.

One thread runs the control loop, the network, the planner and the render of the network's frames (MuJoCo's
GL context is bound to it); the frames between them are the painter's (``server.painter``), on a thread of
its own. ``Budget`` adds up, over the spans tasks run, the wall time of each part of the simulator thread's
work, its own CPU time in each part, and the process's CPU time (every thread: Mesa's and torch's workers,
the painter, the server's sockets), and counts the frames published. Totals are cumulative since the start:
a client takes the difference of two reads (``retinav bench-stream`` does, round by round). Bookkeeping and
the rule for spending the simulator thread's time on a frame: no I/O.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from autonomy.perception import Estimate, Perception
from autonomy.robot import Frame
from planning.lie import Array

# the parts the simulator thread's wall time is split into while a task runs; what is left is "control"
# (the control steps themselves, the runner's logic, and any wait for the GIL or a core)
PARTS = ("render", "publish", "perception", "planning", "view3d", "snapshot", "wait")


class Budget:
    def __init__(self) -> None:
        self.wall = dict.fromkeys(PARTS, 0.0)  # [s] per part
        self.thread_cpu = dict.fromkeys(PARTS, 0.0)  # [s] the simulator thread's own CPU per part
        self.process_cpu = dict.fromkeys(PARTS, 0.0)  # [s] every thread's CPU during each part
        self.calls = dict.fromkeys(PARTS, 0)
        self.span = {"wall_s": 0.0, "thread_cpu_s": 0.0, "process_cpu_s": 0.0, "sim_s": 0.0}
        # live-view frames published, those of them the painter drew, and those left out for want of time
        self.counts = {"frames": 0, "painted": 0, "skipped": 0}
        self._open: tuple[float, float, float, float] | None = None

    def begin(self, sim_time: float) -> None:
        """A task starts (simulator thread)."""
        self._open = (time.perf_counter(), time.thread_time(), time.process_time(), sim_time)

    def end(self, sim_time: float) -> None:
        """The task ended: its span is added."""
        if self._open is None:
            return
        w, t, p, s = self._open
        self._open = None
        self.span["wall_s"] += time.perf_counter() - w
        self.span["thread_cpu_s"] += time.thread_time() - t
        self.span["process_cpu_s"] += time.process_time() - p
        self.span["sim_s"] += max(0.0, sim_time - s)

    def count(self, what: str) -> None:
        """One more of ``what`` (``counts``) if a task runs."""
        if self._open is not None:
            self.counts[what] += 1

    @contextmanager
    def part(self, name: str) -> Iterator[None]:
        """Time ``name`` (on the simulator thread) when a task runs; outside a span it is not counted."""
        if self._open is None:
            yield
            return
        w, t, p = time.perf_counter(), time.thread_time(), time.process_time()
        try:
            yield
        finally:
            self.wall[name] += time.perf_counter() - w
            self.thread_cpu[name] += time.thread_time() - t
            self.process_cpu[name] += time.process_time() - p
            self.calls[name] += 1

    def add(self, name: str, wall_s: float) -> None:
        """A part timed by its caller (the runner times its own planning): wall only, counted as the
        simulator thread's CPU too (the planner is single-threaded numpy on that thread)."""
        if self._open is None:
            return
        self.wall[name] += wall_s
        self.thread_cpu[name] += wall_s
        self.process_cpu[name] += wall_s
        self.calls[name] += 1

    def totals(self) -> dict[str, Any]:
        """Cumulative totals, the span so far included (a task running now counts up to this moment)."""
        span = dict(self.span)
        if self._open is not None:
            w, t, p, _ = self._open
            span["wall_s"] += time.perf_counter() - w
            span["thread_cpu_s"] += time.thread_time() - t
            span["process_cpu_s"] += time.process_time() - p
        return {
            **span,
            **self.counts,
            "parts": {
                k: {
                    "wall_s": self.wall[k],
                    "thread_cpu_s": self.thread_cpu[k],
                    "process_cpu_s": self.process_cpu[k],
                    "calls": self.calls[k],
                }
                for k in PARTS
            },
        }


def breakdown(before: dict[str, Any], after: dict[str, Any]) -> dict[str, Any]:
    """The budget between two reads of ``Budget.totals``: each part's share of the simulator thread's wall
    time, its milliseconds per call, and what the span averaged (frames and perception calls per second,
    sim seconds per wall second, cores busy). ``control`` is the rest of the thread's wall time, and
    ``waiting`` the part of it the thread did not run (for the GIL or a core)."""
    wall = after["wall_s"] - before["wall_s"]
    if wall <= 0:
        return {"wall_s": 0.0}
    parts: dict[str, Any] = {}
    for k in PARTS:
        a, b = after["parts"][k], before["parts"][k]
        w, n = a["wall_s"] - b["wall_s"], a["calls"] - b["calls"]
        parts[k] = {
            "share": w / wall,
            "ms_per_call": 1e3 * w / n if n else None,
            "per_s": n / wall,
            "process_cpu_ms_per_call": 1e3 * (a["process_cpu_s"] - b["process_cpu_s"]) / n if n else None,
        }
    timed = sum(after["parts"][k]["wall_s"] - before["parts"][k]["wall_s"] for k in PARTS)
    timed_cpu = sum(after["parts"][k]["thread_cpu_s"] - before["parts"][k]["thread_cpu_s"] for k in PARTS)
    control_wall = wall - timed
    control_cpu = (after["thread_cpu_s"] - before["thread_cpu_s"]) - timed_cpu
    waiting = max(0.0, control_wall - control_cpu)
    parts["control"] = {"share": control_wall / wall, "waiting_share": waiting / wall}
    return {
        "wall_s": wall,
        "sim_per_wall": (after["sim_s"] - before["sim_s"]) / wall,  # 1: the loop kept real time
        "frames_per_s": (after["frames"] - before["frames"]) / wall,
        "painted_per_s": (after["painted"] - before["painted"]) / wall,  # of them, drawn by the painter
        "skipped_per_s": (after["skipped"] - before["skipped"]) / wall,  # due, left out: no time to draw
        # the process's CPU (all its threads) over the wall time: how many of the cores it kept busy
        "cores_busy": (after["process_cpu_s"] - before["process_cpu_s"]) / wall,
        "parts": parts,
    }


def frame_fits(ahead: float | None, cost: float, age: float, camera_fps: float, idle_fps: float) -> bool:
    """Whether the live view's due frame is drawn: if drawing it (``cost`` [s]) leaves the loop at most one
    frame period behind its real-time pace (``ahead`` [s], negative: behind), which the loop makes up in the
    time it would have waited, so the view never slows the control loop's pace; or if the view's last
    frame is ``age`` ≥ an idle frame's period old; always when the loop is not paced (``ahead`` None)."""
    if ahead is None or age >= 1.0 / idle_fps - 1e-9:
        return True
    return ahead - cost >= -1.0 / camera_fps


class TimedPerception:
    """The perception the runner is given: each call timed into the budget ("perception"). The call is
    looked up on the wrapped perception at each call, so whatever replaces its ``predict`` is what runs."""

    def __init__(self, inner: Perception, budget: Budget) -> None:
        self.inner, self.budget = inner, budget
        self.name = inner.name
        self.look_bias_mm = inner.look_bias_mm

    def predict(self, frame: Frame, goals_uv: Array, x: Array) -> Estimate:
        with self.budget.part("perception"):
            return self.inner.predict(frame, goals_uv, x)
