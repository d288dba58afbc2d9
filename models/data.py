"""Reading the demonstration shards of ``sim/collect.py`` for training and evaluation."""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from numpy.typing import NDArray
from torch.utils.data import Dataset

from models.inputs import InputConfig, augment, crop_views, finish_inputs, make_inputs
from models.labels import from_tool
from sim.config import RenderConfig

LABELS = ("d", "dense")  # a sample's keys that label it; the others are the network's inputs


def data_render(roots: Sequence[Path | str]) -> dict[str, Any]:
    """The render settings the frames in ``roots`` were made with (their cards); one for all of them,
    since a network learns the look of its frames and must be shown frames made the same way."""
    seen = {}
    for r in roots:
        card = Path(r) / "card.json"
        if not card.exists():
            raise FileNotFoundError(f"{r} has no card.json: how its frames were rendered is unknown")
        cfg = json.loads(card.read_text()).get("config", {})
        seen[str(r)] = asdict(RenderConfig.from_dict(cfg.get("render", {})))
    first = next(iter(seen.values()))
    if any(v != first for v in seen.values()):
        raise ValueError(f"these directories hold frames rendered differently: {seen}")
    return first


def decode_frame(blob: NDArray[np.uint8], offsets: NDArray[np.int64], i: int) -> NDArray[np.uint8]:
    """Frame i (RGB) of a shard's concatenated JPEG bytes."""
    bgr = cv2.imdecode(blob[offsets[i] : offsets[i + 1]], cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"corrupt JPEG: frame {i}")
    return np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), np.uint8)


class ShardDataset(Dataset[dict[str, Any]]):
    """All frames of the shards in ``root`` — one directory or several, in order (labels in memory; JPEG
    bytes decoded per sample).

    A sample is a frame and one goal pixel: the demonstration's, and, where a shard holds them, each of the
    frame's dense goals (``collect --dense-goals``) and its tip goal (``--tip-goals``); ``dense`` marks
    both, ``tip`` the tip goals. ``d`` is the
    label in ``label_frame`` (what the network learns); ``d_tool`` and ``tip_R`` keep the paper's
    tool-frame label and the rotation between them. ``cache`` decodes every frame once and keeps
    only the network's small uint8 views (~92 kB a frame in the shipped layout), so training does not
    decode a 640×480 JPEG per sample (a fifth of a training step on a CPU). It reads one shard's JPEG
    bytes at a time, so memory holds the views and never every shard's bytes beside them (7,200 episodes:
    18.6 GB of views, 15.7 GB of bytes)."""

    def __init__(
        self,
        root: Path | str | Sequence[Path | str],
        inputs: InputConfig,
        train: bool = False,
        seed: int = 0,
        max_episodes: int | None = None,
        label_frame: str = "tool",
        cache: bool = False,
    ) -> None:
        roots = [root] if isinstance(root, (str, Path)) else list(root)
        if not roots:
            raise ValueError("no shard directory given")
        shards = []
        for r in roots:
            found = sorted(Path(r).glob("ep-*.npz"))
            if not found:
                raise FileNotFoundError(f"no shards (ep-*.npz) in {r}")
            shards += found
        shards = shards[:max_episodes]
        self.episodes = len(shards)
        self.inputs, self.train, self.seed = inputs, train, seed
        self.blobs: list[NDArray[np.uint8]] = []
        self.offsets: list[NDArray[np.int64]] = []
        index, d, goal, seeds, clear, rot, dense, tip = [], [], [], [], [], [], [], []
        for si, p in enumerate(shards):
            with np.load(p) as z:  # an npz reads each array on access: the labels only, when caching
                if not cache:
                    self.blobs.append(z["jpeg"])
                    self.offsets.append(z["offsets"])
                uv, dd = z["goal_uv"][:, None], z["d"][:, None]  # (F, 1, ·): the demonstration's goal
                if "dense_uv" in z.files:
                    uv, dd = np.concatenate([uv, z["dense_uv"]], 1), np.concatenate([dd, z["dense_d"]], 1)
                has_tip = "tip_goal_uv" in z.files
                if has_tip:  # the last goal of each frame
                    uv = np.concatenate([uv, z["tip_goal_uv"][:, None]], 1)
                    dd = np.concatenate([dd, z["tip_goal_d"][:, None]], 1)
                ok = np.all(np.isfinite(dd), axis=2)
                fi, k = np.nonzero(ok)  # frame by frame, the demonstration's goal first
                index += [(si, int(f)) for f in fi]
                d.append(dd[ok])
                rot.append(z["tip_R"][fi])
                goal.append(uv[ok])
                clear.append(z["clearance"][fi])
                seeds.append(np.repeat(z["seeds"][None], len(fi), 0))
                dense.append(k > 0)
                tip.append((k == uv.shape[1] - 1) & has_tip)
        self.index = index  # (shard, frame) of each sample
        self.dense = np.concatenate(dense)  # (N,): the sample's goal is a dense one, not the demonstration's
        self.tip = np.concatenate(tip)  # (N,): … the pixel the tip covers (a tip goal)
        self.label_frame = label_frame
        self.d_tool = np.concatenate(d).astype(np.float64)  # (N, 3)
        self.tip_R = np.concatenate(rot).astype(np.float64)  # (N, 3, 3)
        self.d = from_tool(self.d_tool, self.tip_R, label_frame).astype(np.float32)  # (N, 3)
        self.goal_uv = np.concatenate(goal).astype(np.float32)  # (N, 2)
        self.clearance = np.concatenate(clear)
        self.seeds = np.concatenate(seeds)  # (N, 3): eye, episode, index
        self.epoch = 0
        self.views: dict[str, NDArray[np.uint8]] | None = None
        if cache:
            self.views, self.frame_size = self._decode_all(shards)
        else:
            h, w = self.frame(0).shape[:2]
            self.frame_size = (w, h)

    def _decode_all(self, shards: list[Path]) -> tuple[dict[str, NDArray[np.uint8]], tuple[int, int]]:
        """Every frame's views, shard by shard (in ``index`` order), and the frames' (width, height)."""
        from concurrent.futures import ThreadPoolExecutor

        out: dict[str, NDArray[np.uint8]] = {}
        size = (0, 0)
        of_shard = np.array([si for si, _ in self.index])
        frames = np.array([fi for _, fi in self.index])
        with ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1))) as ex:  # cv2 frees the GIL
            for si, p in enumerate(shards):
                with np.load(p) as z:
                    blob, offsets = z["jpeg"], z["offsets"]
                if si == 0:
                    h, w = decode_frame(blob, offsets, 0).shape[:2]
                    size = (w, h)
                mine = np.flatnonzero(of_shard == si)
                by_frame = [mine[frames[mine] == fi] for fi in range(len(offsets) - 1)]
                one = functools.partial(self._views, blob, offsets)
                for samples, views in zip(by_frame, ex.map(one, range(len(by_frame)), by_frame), strict=True):
                    for i, v in zip(samples, views, strict=True):
                        if not out:
                            out = {k: np.empty((len(self), *a.shape), np.uint8) for k, a in v.items()}
                        for k, a in v.items():
                            out[k][i] = a
        return out, size

    def _views(
        self, blob: NDArray[np.uint8], offsets: NDArray[np.int64], fi: int, samples: NDArray[np.int64]
    ) -> list[dict[str, NDArray[np.uint8]]]:
        """The views of frame fi of a shard for each of its samples (one per goal pixel)."""
        if not len(samples):
            return []
        frame = decode_frame(blob, offsets, fi)
        return [crop_views(frame, self.goal_uv[i], self.inputs) for i in samples]

    def __len__(self) -> int:
        return len(self.index)

    def frame(self, i: int) -> NDArray[np.uint8]:
        if self.views is not None:
            raise RuntimeError("a cached ShardDataset keeps only the network's views, not the frames")
        si, fi = self.index[i]
        return decode_frame(self.blobs[si], self.offsets[si], fi)

    def __getitem__(self, i: int) -> dict[str, Any]:
        if self.views is not None:
            views = {k: v[i] for k, v in self.views.items()}
            x = finish_inputs(views, self.goal_uv[i], self.frame_size, self.inputs)
        else:
            x = make_inputs(self.frame(i), self.goal_uv[i], self.inputs)
        if self.train:  # fresh augmentation each epoch, reproducible from (seed, epoch, i)
            x = augment(x, np.random.default_rng([self.seed, self.epoch, i]))
        out: dict[str, Any] = {k: torch.from_numpy(v) for k, v in x.items()}
        out["d"] = torch.from_numpy(self.d[i])
        out["dense"] = torch.tensor(bool(self.dense[i]))
        return out

    def label_ranges(self, margin: float = 0.05) -> tuple[list[float], list[float]]:
        """Per-axis range of the labels, widened by ``margin`` of its span: the bins' range."""
        lo, hi = self.d.min(0), self.d.max(0)
        span = hi - lo
        return (lo - margin * span).tolist(), (hi + margin * span).tolist()
