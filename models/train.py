"""``retinav train``: the paper's recipe (summed cross-entropy, Adam 3e-4, batch 128) with checkpoints,
resume, validation each epoch, metrics CSV and curves. CPU by default, CUDA when present, and several
processes through torch.distributed when started by ``torchrun`` (gloo on CPU, nccl on GPUs).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, DistributedSampler

from models.bins import BinSpec
from models.checkpoint import build
from models.data import LABELS, ShardDataset, data_render
from models.evaluate import predict_dataset, summarize
from models.goalnet import GoalNet
from models.inputs import InputConfig
from models.labels import LABEL_FRAMES
from sim.config import split_of


@dataclass(frozen=True)
class TrainConfig:
    train_dir: str = "data/train"
    # more shard directories trained on with it, e.g. episodes made with other collect settings (which
    # live in a directory of their own); max_train_episodes counts train_dir's shards first
    extra_train_dirs: tuple[str, ...] = ()
    val_dir: str = "data/val"
    out: str = "runs/goalnet"
    epochs: int = 8
    batch_size: int = 128  # global, split across processes
    lr: float = 3e-4
    lr_final_frac: float = 0.05  # cosine decay to this fraction of lr over the planned steps
    bins: tuple[int, int, int] = (580, 1345, 320)
    label_sigma_mm: float = 0.05  # Gaussian targets over the bins (see models/bins.py); 0: one-hot
    label_sigma_frac: float = 0.05  # ...widened to this fraction of the goal's distance where wider
    head_lr_factor: float = 1.0  # the heads' rate as a multiple of lr (grown bins learn far goals only so)
    demo_goal_weight: float = 1.0  # a demonstration's goal in the loss, against a dense goal's 1
    init: str | None = None  # start from these weights (same layout or one more stream), fresh optimizer
    label_frame: str = "camera"  # what the heads predict (models/labels.py); "tool" is the paper's label
    inputs: InputConfig = field(default_factory=lambda: InputConfig(mid_factor=2))  # the shipped layout
    workers: int = 1
    seed: int = 0
    max_steps: int | None = None  # stop early (tests, quick comparisons)
    time_budget_min: float | None = None  # stop after this wall time, checkpointing first
    max_train_episodes: int | None = None
    max_val_episodes: int | None = None
    device: str = "auto"
    # bf16 autocast for the trunk (heads stay fp32) and channels-last tensors, ~1.9× faster on a CPU with
    # AMX; "auto": on where the CPU or GPU supports bf16
    bf16: str = "auto"
    cache_inputs: bool = True  # decode the frames once into memory (~92 kB each) instead of every epoch
    # fine-tuning: keep the batch norms' running statistics as the init checkpoint learnt them (their
    # scales and shifts still learn), so that new eyes alone do not pull them toward their own frames
    freeze_bn_stats: bool = False

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0 or not (0 < self.lr_final_frac <= 1):
            raise ValueError(f"bad training config: {self}")
        if self.bf16 not in ("auto", "on", "off"):
            raise ValueError(f"bf16 must be auto, on or off: {self.bf16!r}")
        if self.label_frame not in LABEL_FRAMES:
            raise ValueError(f"unknown label frame {self.label_frame!r}")


def _use_bf16(setting: str, device: torch.device) -> bool:
    if setting != "auto":
        return setting == "on"
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    return "amx_bf16" in flags or "avx512_bf16" in flags


def _device(name: str, local_rank: int) -> torch.device:
    if name == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    return torch.device(name)


def _plot(rows: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [r["epoch"] for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    a.plot(ep, [r["train_loss"] for r in rows], "o-", label="train")
    a.plot(ep, [r["val_loss"] for r in rows], "o-", label="val")
    a.set_xlabel("epoch")
    a.set_ylabel("summed cross-entropy")
    a.legend()
    for k in ("x", "y", "z"):
        b.plot(ep, [r[f"val_{k}_mm"] for r in rows], "o-", label=f"{k} (all)")
        b.plot(ep, [r[f"val_near_{k}_mm"] for r in rows], "s--", label=f"{k} (≤1 mm)")
    b.axhline(0.1, color="k", lw=0.7, ls=":")
    b.set_xlabel("epoch")
    b.set_ylabel("val mean abs error [mm]")
    b.set_yscale("log")
    b.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train(cfg: TrainConfig, progress: bool = True) -> dict[str, Any]:
    """Train (or resume) into ``cfg.out``; returns the last epoch's metrics row."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = _device(cfg.device, local_rank)
    if world > 1:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if device.type == "cpu":
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // world))
    torch.manual_seed(cfg.seed)
    out = Path(cfg.out)
    main = rank == 0
    if main:
        out.mkdir(parents=True, exist_ok=True)

    last = out / "last.pt"
    ck: dict[str, Any] | None = (
        torch.load(last, map_location="cpu", weights_only=False) if last.exists() else None
    )
    label_frame = ck.get("label_frame", "tool") if ck is not None else cfg.label_frame
    render = data_render([cfg.train_dir, *cfg.extra_train_dirs, cfg.val_dir])  # before the slow decode
    if ck is not None and ck.get("render", render) != render:
        raise ValueError(
            f"{last} learnt from frames rendered {ck['render']}, these are {render}: another --out"
        )
    train_ds = ShardDataset(
        [cfg.train_dir, *cfg.extra_train_dirs],
        cfg.inputs,
        train=True,
        seed=cfg.seed,
        max_episodes=cfg.max_train_episodes,
        label_frame=label_frame,
        cache=cfg.cache_inputs,
    )
    eyes = {int(e) for e in np.unique(train_ds.seeds[:, 0])}
    held_out = sorted(e for e in eyes if split_of(e) in ("val", "test"))
    if held_out:  # accuracy is measured on eyes never trained on
        raise ValueError(f"the training data hold validation or test eyes ({held_out[:5]}): train on others")
    val_ds = ShardDataset(
        cfg.val_dir,
        cfg.inputs,
        train=False,
        max_episodes=cfg.max_val_episodes,
        label_frame=label_frame,
        cache=cfg.cache_inputs,
    )
    src: dict[str, Any] | None = None
    pads: list[tuple[int, int]] | None = None  # bins added to each axis of the warm start's heads
    if ck is not None:
        meta = {"inputs": ck["inputs"], "bins": ck["bins"], "label_frame": label_frame}
    else:
        lo, hi = train_ds.label_ranges()
        bins = BinSpec.from_ranges(lo, hi, cfg.bins, cfg.label_sigma_mm, cfg.label_sigma_frac)
        if cfg.init is not None:
            src = torch.load(cfg.init, map_location="cpu", weights_only=False)
            if src.get("label_frame", "tool") == label_frame:  # keep its bins so its heads stay meaningful,
                # grown at their width where these labels reach beyond them (dense goals far off)
                kept = BinSpec.from_dict(
                    {**src["bins"], "sigma_mm": cfg.label_sigma_mm, "sigma_frac": cfg.label_sigma_frac}
                )
                bins, pads = kept.covering(lo, hi)
        meta = {"inputs": cfg.inputs.to_dict(), "bins": bins.to_dict(), "label_frame": label_frame}
    meta["render"] = render  # the frames it learnt from: whoever runs it must render the same way
    bf16 = _use_bf16(cfg.bf16, device)
    net: GoalNet = build(meta).to(device).to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    if src is not None:
        _warm_start(net, src["model"], heads=src.get("label_frame", "tool") == label_frame, pads=pads)
    head = [p for n, p in net.named_parameters() if n.startswith("heads.")]
    rest = [p for n, p in net.named_parameters() if not n.startswith("heads.")]
    opt = torch.optim.Adam(
        [{"params": rest, "scale": 1.0}, {"params": head, "scale": cfg.head_lr_factor}], lr=cfg.lr
    )
    start_epoch, step, history, best = 0, 0, [], math.inf
    if ck is not None:
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        start_epoch, step, history, best = ck["epoch"], ck["step"], ck["history"], ck["best"]
    model: torch.nn.Module = net
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(
            net, device_ids=[local_rank] if device.type == "cuda" else None
        )

    per_proc = max(1, cfg.batch_size // world)
    sampler: DistributedSampler[Any] | None = (
        DistributedSampler(train_ds, world, rank, shuffle=True, seed=cfg.seed) if world > 1 else None
    )
    gen = torch.Generator().manual_seed(cfg.seed)
    steps_per_epoch = math.ceil(len(train_ds) / (per_proc * world))
    total = (
        steps_per_epoch * cfg.epochs
        if cfg.max_steps is None
        else min(cfg.max_steps, steps_per_epoch * cfg.epochs)
    )

    def lr_at(s: int) -> float:
        t = min(1.0, s / max(1, total))
        return cfg.lr * (cfg.lr_final_frac + (1 - cfg.lr_final_frac) * 0.5 * (1 + math.cos(math.pi * t)))

    t_start = time.time()
    stop = False
    row: dict[str, Any] = history[-1] if history else {}
    for epoch in range(start_epoch, cfg.epochs):
        train_ds.epoch = epoch
        if sampler is not None:
            sampler.set_epoch(epoch)
        loader = DataLoader(
            train_ds,
            batch_size=per_proc,
            shuffle=sampler is None,
            sampler=sampler,
            num_workers=cfg.workers,
            generator=gen,
            drop_last=False,
            persistent_workers=False,
        )
        model.train()
        if cfg.freeze_bn_stats:
            freeze_batchnorm_stats(net)
        from tqdm import tqdm

        bar = tqdm(
            loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not (main and progress), unit="batch"
        )
        losses = []
        t_ep = time.time()
        for b in bar:
            for g in opt.param_groups:
                g["lr"] = lr_at(step) * g["scale"]
            x = {
                k: v.to(device, non_blocking=True, memory_format=torch.channels_last)
                for k, v in b.items()
                if k not in LABELS
            }
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                logits = model(x)
            weight = torch.where(b["dense"], 1.0, cfg.demo_goal_weight).to(device)
            loss = net.loss(logits, b["d"].to(device), weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            losses.append(float(loss.detach()))
            bar.set_postfix(loss=f"{np.mean(losses[-20:]):.3f}", lr=f"{lr_at(step):.1e}")
            over_time = cfg.time_budget_min is not None and time.time() - t_start > 60 * cfg.time_budget_min
            if (cfg.max_steps is not None and step >= cfg.max_steps) or over_time:
                stop = True
                break
        bar.close()
        if world > 1:
            dist.barrier()
        if main:
            res = predict_dataset(net, val_ds, batch_size=64, device=device)
            s = summarize(res["pred"], res["true"])
            near = s["within_1mm"] or {
                "x": {"mean": math.nan},
                "y": {"mean": math.nan},
                "z": {"mean": math.nan},
            }
            row = {
                "epoch": epoch + 1,
                "step": step,
                "train_loss": float(np.mean(losses)),
                "val_loss": float(res["loss"].mean()),
                **{f"val_{k}_mm": s["overall"][k]["mean"] for k in "xyz"},
                **{f"val_near_{k}_mm": near[k]["mean"] for k in "xyz"},
                "lr": lr_at(step),
                "epoch_seconds": time.time() - t_ep,
                "partial_epoch": stop,
            }
            history.append(row)
            metric = float(np.mean([row[f"val_{k}_mm"] for k in "xyz"]))
            state = {
                **meta,
                "model": net.state_dict(),
                "optimizer": opt.state_dict(),
                "epoch": epoch + 1,
                "step": step,
                "history": history,
                "best": min(best, metric),
                "train_config": _cfg_dict(cfg),
                "train_episodes": train_ds.episodes,
                "train_frames": len(train_ds),
            }
            tmp = out / "last.tmp.pt"
            torch.save(state, tmp)
            tmp.replace(last)
            if metric < best:
                best = metric
                torch.save(state, out / "best.pt")
            with open(out / "metrics.csv", "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(history[0]))
                w.writeheader()
                w.writerows(history)
            _plot(history, out / "curves.png")
            if progress:
                print(json.dumps(row), flush=True)
        if world > 1:
            dist.barrier()
        if stop:
            break
    if world > 1:
        dist.destroy_process_group()
    return row


def freeze_batchnorm_stats(net: torch.nn.Module) -> None:
    """Batch norms normalize with their running statistics and stop updating them (eval mode); their
    affine parameters still train. Call after ``net.train()``, which sets them back."""
    for m in net.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.eval()


def _warm_start(
    net: GoalNet,
    weights: dict[str, torch.Tensor],
    heads: bool,
    pads: list[tuple[int, int]] | None = None,
) -> None:
    """Load the trunk of ``weights`` (and the heads when ``heads``: same label frame, so the same bins,
    perhaps grown); otherwise the heads keep their fresh initialization. The network starts out computing
    what the source did:
    - Heads over more input streams than the source's (a mid-scale crop added) take the source's weights
      for its streams and zeros for the new ones.
    - Heads over more bins (``pads``: bins added below and above on each axis, ``BinSpec.covering``) take
      the source's rows for its bins; an added bin starts as a copy of the edge bin it lies beyond (which
      the source trained on every label past it), the n copies on a side sharing that edge's probability
      (its bias less log n). The source's bins keep their odds and the answers (decoded around the
      likeliest bin) stay the same; the spreads, which weigh every bin, widen by the edge's mass moved
      out. Added bins that start far below every logit (zero weights, a low bias) stay there: a fine-tune
      at a small rate moves a logit by too little to reach them, and far goals stay clamped at the edge."""
    own = net.state_dict()
    keep = {k: v.float() for k, v in weights.items() if heads or k.startswith("trunk.")}
    for k, v in keep.items():
        w = own.get(k)
        if not (heads and k.startswith("heads.") and w is not None):
            continue
        if w.dim() == 2 and v.dim() == 2 and w.shape[1] > v.shape[1]:
            v = torch.cat([v, torch.zeros(v.shape[0], w.shape[1] - v.shape[1])], 1)
        if pads is not None:
            below, above = pads[int(k.split(".")[1])]
            if below or above:
                grown = torch.cat([v[:1].expand(below, *v.shape[1:]), v, v[-1:].expand(above, *v.shape[1:])])
                if v.dim() == 1:  # an added bin starts as its edge's copy, the copies sharing the edge's mass
                    grown[:below] -= math.log(max(below, 1))
                    grown[below + v.shape[0] :] -= math.log(max(above, 1))
                v = grown
        keep[k] = v
    bad = [k for k, v in keep.items() if k not in own or own[k].shape != v.shape]
    if bad:
        raise ValueError(f"the initial checkpoint does not fit this network: {bad[:3]}")
    net.load_state_dict({**own, **keep})


def _cfg_dict(cfg: TrainConfig) -> dict[str, Any]:
    d = asdict(cfg)
    d["inputs"] = cfg.inputs.to_dict()
    return d


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="retinav train", description=__doc__)
    d = TrainConfig()
    ap.add_argument("--train", default=d.train_dir)
    ap.add_argument(
        "--train-extra", action="append", default=[], metavar="DIR", help="another shard directory (repeat)"
    )
    ap.add_argument("--val", default=d.val_dir)
    ap.add_argument("--out", default=d.out)
    ap.add_argument("--epochs", type=int, default=d.epochs)
    ap.add_argument("--batch-size", type=int, default=d.batch_size)
    ap.add_argument("--lr", type=float, default=d.lr)
    ap.add_argument("--input", choices=["full", "foveated"], default=d.inputs.mode)
    ap.add_argument("--context", type=int, nargs=2, default=list(d.inputs.context), metavar=("W", "H"))
    ap.add_argument("--fovea", type=int, default=d.inputs.fovea_px)
    ap.add_argument(
        "--mid-factor", type=int, default=d.inputs.mid_factor, help="mid-scale crop (foveated only); 0: none"
    )
    ap.add_argument("--bins", type=int, nargs=3, default=list(d.bins))
    ap.add_argument("--label-sigma-mm", type=float, default=d.label_sigma_mm)
    ap.add_argument("--label-sigma-frac", type=float, default=d.label_sigma_frac)
    ap.add_argument("--head-lr-factor", type=float, default=d.head_lr_factor)
    ap.add_argument("--demo-goal-weight", type=float, default=d.demo_goal_weight)
    ap.add_argument("--init", default=None, help="start from this checkpoint's weights")
    ap.add_argument("--label-frame", choices=LABEL_FRAMES, default=d.label_frame)
    ap.add_argument("--workers", type=int, default=d.workers)
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--time-budget-min", type=float, default=None)
    ap.add_argument("--max-train-episodes", type=int, default=None)
    ap.add_argument("--max-val-episodes", type=int, default=None)
    ap.add_argument("--device", default=d.device)
    ap.add_argument("--bf16", choices=["auto", "on", "off"], default=d.bf16)
    ap.add_argument(
        "--freeze-bn-stats", action="store_true", help="keep the init's batch-norm running statistics"
    )
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    cfg = TrainConfig(
        train_dir=a.train,
        extra_train_dirs=tuple(a.train_extra),
        val_dir=a.val,
        out=a.out,
        epochs=a.epochs,
        batch_size=a.batch_size,
        lr=a.lr,
        bins=(a.bins[0], a.bins[1], a.bins[2]),
        label_sigma_mm=a.label_sigma_mm,
        label_sigma_frac=a.label_sigma_frac,
        head_lr_factor=a.head_lr_factor,
        demo_goal_weight=a.demo_goal_weight,
        init=a.init,
        label_frame=a.label_frame,
        inputs=InputConfig(
            mode=a.input,
            context=(a.context[0], a.context[1]),
            fovea_px=a.fovea,
            mid_factor=a.mid_factor if a.input == "foveated" else 0,
        ),
        workers=a.workers,
        seed=a.seed,
        max_steps=a.max_steps,
        time_budget_min=a.time_budget_min,
        max_train_episodes=a.max_train_episodes,
        max_val_episodes=a.max_val_episodes,
        device=a.device,
        bf16=a.bf16,
        freeze_bn_stats=a.freeze_bn_stats,
    )
    train(cfg, progress=not a.quiet)
    return 0


if __name__ == "__main__":  # torchrun --nproc_per_node N -m models.train ARGS
    import sys

    raise SystemExit(main(sys.argv[1:]))
