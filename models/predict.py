"""Inference with a trained GoalNet: one frame, one or many goal pixels."""

from __future__ import annotations

import collections
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from models.checkpoint import checkpoint_render, load_goalnet
from models.inputs import make_inputs
from models.labels import spread_to_tool, to_tool
from models.resnet import fused_for_inference

DEFAULT_THREADS = torch.get_num_threads()  # torch's own choice (the physical cores), before any tuning


@dataclass(frozen=True)
class Prediction:
    d: NDArray[np.float64]  # (N, 3) tip → goal in the tool frame [mm]
    spread: NDArray[np.float64]  # (N, 3) per-axis standard deviation of the binned distribution [mm]


class ThreadTuner:
    """Chooses torch's intra-op thread count by measuring, and keeps measuring, because the best count
    depends on what else the machine runs: on 2 cores, two threads are faster while both cores are free,
    but with another process busy on one core OpenMP's workers wait on the stolen core and two threads are
    several times slower than one, with single calls over 1 s that brake the tool in flight
    (``retinav bench-predict``, docs/BENCHMARKS.md). Each count's time is the median of its
    last ``window`` calls; every ``explore_every``-th call tries another count (a count twice as slow as
    the best only every ``4 × explore_every``-th); see ``record`` for how a change is taken up at once."""

    def __init__(
        self, options: tuple[int, ...], explore_every: int = 25, window: int = 9, spike: float = 3.0
    ) -> None:
        if not options or min(options) < 1 or explore_every < 2 or window < 1 or spike <= 1:
            raise ValueError(f"bad thread tuning: {options}, {explore_every}, {window}, {spike}")
        self.options = options
        self.explore_every = explore_every
        self.spike = spike
        self.times: dict[int, collections.deque[float]] = {
            n: collections.deque(maxlen=window) for n in options
        }
        self.calls = 0

    def _median(self, n: int) -> float:
        return float(np.median(self.times[n])) if self.times[n] else 0.0  # untried: first

    def best(self) -> int:
        """The count with the lowest median time (untried counts first)."""
        return min(self.options, key=self._median)

    def choose(self) -> int:
        """The count for the next measured call: the best, or now and then another."""
        self.calls += 1
        best = self.best()
        for n in self.options:
            slow = self._median(n) > 2.0 * self._median(best)
            if n != best and self.calls % (self.explore_every * (4 if slow else 1)) == 0:
                return n
        return best

    def record(self, n: int, seconds: float) -> None:
        """One call's time. The machine changed if it is ``spike`` times slower than the best other count
        (the count is condemned at once) or if a count that was slower now beats it (it is best at once)."""
        times = self.times[n]
        others = [self._median(m) for m in self.options if m != n and self.times[m]]
        if others and seconds > self.spike * min(others):
            times.extend([seconds] * (times.maxlen or 1))
            return
        if others and times and seconds < min(others) < self._median(n):
            times.clear()
        times.append(seconds)


class GoalPredictor:
    """Loads a checkpoint once; ``predict`` maps (frame, goal pixels) to vectors-to-goal."""

    def __init__(
        self, checkpoint: Path | str | None = None, threads: int | None = None, fold_bn: bool = True
    ) -> None:
        # threads None: tuned as the machine's load changes (ThreadTuner), between all cores and one
        options = (threads,) if threads is not None else tuple(sorted({DEFAULT_THREADS, 1}, reverse=True))
        self.tuner = ThreadTuner(options)
        self.net, self.meta = load_goalnet(checkpoint)
        # the network is most of the loop's time; fold_bn False: the module as trained (a reference)
        self.memory_format = torch.channels_last if fold_bn else torch.contiguous_format
        if fold_bn:
            self.net.trunk = fused_for_inference(self.net.trunk)
        self.render = checkpoint_render(self.meta)  # show it frames made as its checkpoint records
        blank = np.zeros((480, 640, 3), np.uint8)
        before = torch.get_num_threads()
        for n in options:  # each count's first call pays one-off costs: not counted in the tuning
            torch.set_num_threads(n)
            self._run(blank, np.array([[320.0, 240.0]]), 32)
        torch.set_num_threads(before)

    @torch.inference_mode()
    def predict(
        self,
        frame: NDArray[np.uint8],
        goals_uv: NDArray[np.floating],
        tip_R: NDArray[np.floating] | None = None,
        batch_size: int = 32,
    ) -> Prediction:
        """frame (H, W, 3) uint8 RGB; goals_uv (N, 2) pixels; tip_R (3, 3) the tool's rotation when the
        frame was taken (needed by a camera-frame network) → Prediction (tool frame) with (N, 3) arrays."""
        goals = np.atleast_2d(np.asarray(goals_uv, float))
        if goals.shape[1] != 2 or not np.all(np.isfinite(goals)):
            raise ValueError("goal pixels must be finite (N, 2)")
        # the loop's calls (one goal) are timed to tune the thread count; others use the best so far
        timed = len(goals) == 1
        n = self.tuner.choose() if timed else self.tuner.best()
        before = torch.get_num_threads()
        if n != before:
            torch.set_num_threads(n)
        try:
            t0 = time.perf_counter()
            d, s = self._run(frame, goals, batch_size)
            if timed:
                self.tuner.record(n, time.perf_counter() - t0)
        finally:
            if n != before:
                torch.set_num_threads(before)  # the count is the process's: leave it as found
        lf = self.net.label_frame
        R = None if tip_R is None else np.asarray(tip_R, np.float64)
        return Prediction(to_tool(d, R, lf), spread_to_tool(s, R, lf))

    def _run(
        self, frame: NDArray[np.uint8], goals: NDArray[np.float64], batch_size: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The network's label-frame vectors and spreads (N, 3) for the goal pixels, in batches."""
        ds, ss = [], []
        for i in range(0, len(goals), batch_size):
            xs = [make_inputs(frame, g, self.net.inputs) for g in goals[i : i + batch_size]]
            batch = {
                k: torch.from_numpy(np.stack([x[k] for x in xs])).contiguous(memory_format=self.memory_format)
                for k in xs[0]
            }
            d, s = self.net.predict(batch)
            ds.append(d.double().numpy())
            ss.append(s.double().numpy())
        return np.concatenate(ds), np.concatenate(ss)
