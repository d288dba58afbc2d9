"""Accuracy of GoalNet on a dataset split: per-axis error overall and by the tip's distance to the goal."""

from __future__ import annotations

import argparse
import csv
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch.utils.data import DataLoader

from models.data import LABELS, ShardDataset, data_render
from models.goalnet import GoalNet
from models.labels import spread_to_tool, to_tool

DIST_BINS_MM = (0.0, 0.5, 1.0, 2.0, 4.0, float("inf"))
COVER_SIGMAS = 2.0  # a spread tells the truth where |error| ≤ this many spreads (the bar: 90 % of frames)
PAST_CONTACT_MM = 0.01  # deeper than this inside the retina is past contact (contact frames read ±1e-13)


@torch.no_grad()
def predict_dataset(
    net: GoalNet, ds: ShardDataset, batch_size: int = 64, workers: int = 0, device: torch.device | None = None
) -> dict[str, NDArray[np.float64]]:
    """Run ``net`` over ``ds``: predictions, spreads and labels (N, 3) in the paper's tool frame (and
    ``*_label``: in the network's label frame), and the summed CE loss per sample."""
    if ds.label_frame != net.label_frame:
        raise ValueError(f"dataset labels in the {ds.label_frame} frame, network in {net.label_frame}")
    device = device or torch.device("cpu")
    net.eval()
    preds, spreads, true, losses = [], [], [], []
    for b in DataLoader(ds, batch_size=batch_size, shuffle=False, num_workers=workers):
        x = {k: v.to(device) for k, v in b.items() if k not in LABELS}
        logits = net(x)
        ce = net.sample_losses(logits, b["d"].to(device))
        p, s = net.bins.decode(logits)
        preds.append(p.cpu().numpy())
        spreads.append(s.cpu().numpy())
        true.append(b["d"].numpy())
        losses.append(ce.cpu().numpy())
    pred, spread = np.concatenate(preds).astype(np.float64), np.concatenate(spreads).astype(np.float64)
    lf = net.label_frame
    return {
        "pred": to_tool(pred, ds.tip_R, lf),
        "spread": spread_to_tool(spread, ds.tip_R, lf),
        "true": ds.d_tool.copy(),
        "pred_label": pred,
        "true_label": np.concatenate(true).astype(np.float64),
        "loss": np.concatenate(losses),
    }


def _axis_stats(err: NDArray[np.float64]) -> dict[str, dict[str, float]]:
    out = {}
    for i, ax in enumerate("xyz"):
        e = err[:, i]
        out[ax] = {"mean": float(e.mean()), "median": float(np.median(e)), "p95": float(np.percentile(e, 95))}
    return out


def _covered(err: NDArray[np.float64], spread: NDArray[np.float64]) -> dict[str, float]:
    """The share of frames whose error lies within ``COVER_SIGMAS`` spreads, per axis and on all three."""
    ok = err <= COVER_SIGMAS * spread
    return {**{ax: float(ok[:, i].mean()) for i, ax in enumerate("xyz")}, "all": float(ok.all(1).mean())}


def summarize(
    pred: NDArray[np.float64],
    true: NDArray[np.float64],
    clearance: NDArray[np.float64] | None = None,
    spread: NDArray[np.float64] | None = None,
) -> dict[str, Any]:
    """Absolute error per axis [mm] overall and binned by ‖d‖ (the tip's distance to the goal). With the
    tip's ``clearance`` [mm] per frame, frames with the tip more than ``PAST_CONTACT_MM`` inside the
    retina (a past-contact collection) get their own block: the closed loop needs the network to point
    back there, so ``points_back`` is the fraction whose prediction points the label's way (pred · true
    > 0) rather than on into the retina. With the ``spread`` per frame and axis, each block says how
    often the error lay within ``COVER_SIGMAS`` spreads (``covered``)."""
    err = np.abs(pred - true)
    dist = np.linalg.norm(true, axis=1)
    bins = []
    for lo, hi in zip(DIST_BINS_MM[:-1], DIST_BINS_MM[1:], strict=True):
        m = (dist >= lo) & (dist < hi)
        if m.any():
            bins.append(
                {
                    "from_mm": lo,
                    "to_mm": hi if np.isfinite(hi) else None,
                    "n": int(m.sum()),
                    **_axis_stats(err[m]),
                    **({"covered": _covered(err[m], spread[m])} if spread is not None else {}),
                }
            )
    near = dist < 1.0
    out: dict[str, Any] = {
        "n": int(len(err)),
        "overall": _axis_stats(err),
        "within_1mm": {"n": int(near.sum()), **_axis_stats(err[near])} if near.any() else None,
        "err3d_mm": {
            "mean": float(np.linalg.norm(pred - true, axis=1).mean()),
            "p95": float(np.percentile(np.linalg.norm(pred - true, axis=1), 95)),
        },
        "by_distance": bins,
    }
    if spread is not None:
        out["covered"] = _covered(err, spread)
    inside = np.asarray(clearance) < -PAST_CONTACT_MM if clearance is not None else None
    if inside is not None and inside.any():
        out["past_contact"] = {
            "n": int(inside.sum()),
            **_axis_stats(err[inside]),
            "points_back": float(np.mean(np.sum(pred[inside] * true[inside], axis=1) > 0)),
        }
    return out


def plot_summary(summary: dict[str, Any], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["by_distance"]
    labels = [f"{r['from_mm']:g}–{r['to_mm']:g}" if r["to_mm"] else f"≥{r['from_mm']:g}" for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, axis in enumerate("xyz"):
        ax.bar(x + (k - 1) * 0.27, [r[axis]["mean"] for r in rows], 0.27, label=f"{axis} mean")
    ax.axhline(0.10, color="k", ls="--", lw=0.8, label="0.10 mm (bar within 1 mm)")
    ax.set_xticks(x, labels)
    ax.set_xlabel("tip-to-goal distance ‖d‖ [mm]")
    ax.set_ylabel("absolute error [mm]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_frames(path: Path, ds: ShardDataset, res: dict[str, NDArray[np.float64]]) -> None:
    """One row per sample: where it comes from, whether its goal is a dense one (``collect
    --dense-goals``) or the demonstration's, and whether a tip goal (``--tip-goals``), the tip's distance
    and clearance, the tool-frame prediction, label and spread, and the prediction and label in the
    network's label frame (for the camera frame, z is depth) [mm], for analyses the summary does not make."""
    cols = ["eye_seed", "episode_seed", "episode_index", "frame", "dense", "tip_goal", "goal_u", "goal_v"]
    cols += ["dist_mm", "clearance_mm"]
    groups = ("pred", "true", "spread", "pred_label", "true_label")
    cols += [f"{g}_{a}" for g in groups for a in "xyz"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for i in range(len(ds)):
            w.writerow(
                [*(int(v) for v in ds.seeds[i]), int(ds.index[i][1]), int(ds.dense[i]), int(ds.tip[i])]
                + ds.goal_uv[i].tolist()
                + [float(np.linalg.norm(res["true"][i])), float(ds.clearance[i])]
                + [float(v) for g in groups for v in res[g][i]]
            )


def main(argv: list[str]) -> int:
    from models.checkpoint import checkpoint_render, load_goalnet

    ap = argparse.ArgumentParser(prog="retinav eval", description=__doc__)
    ap.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped checkpoint")
    ap.add_argument("--split", default=None, help="the split's data (default: test)")
    ap.add_argument("--data", type=Path, default=None, help="a collection's directory (default data/SPLIT)")
    ap.add_argument("--out", type=Path, default=Path("out/eval"))
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--frames", action="store_true", help="also write frames.csv: every frame's error")
    a = ap.parse_args(argv)
    net, meta = load_goalnet(a.checkpoint)
    data = a.data or Path("data") / (a.split or "test")
    card = data / "card.json"  # names the collection's split, or None for eyes given outside every split
    split = a.split or (json.loads(card.read_text()).get("split") if card.exists() else None)
    # Frames rendered unlike the checkpoint's record measure it off its distribution: allowed (that is
    # how such a change is measured), recorded and said.
    shown = asdict(checkpoint_render(meta))
    render = {"data": data_render([data]), "checkpoint": shown}
    if render["data"] != shown:
        print(f"warning: {data} is rendered {render['data']}, the checkpoint is to be shown {shown}")
    ds = ShardDataset(data, net.inputs, train=False, label_frame=net.label_frame)
    res = predict_dataset(net, ds, a.batch_size)
    summary = {
        "split": split,
        "checkpoint": str(a.checkpoint or "shipped"),
        "label_frame": net.label_frame,
        "render": render,
        **summarize(res["pred"], res["true"], ds.clearance, res["spread"]),  # the paper's tool-frame d
    }
    if net.label_frame != "tool":
        summary["in_label_frame"] = summarize(res["pred_label"], res["true_label"])
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "eval.json").write_text(json.dumps(summary, indent=1))
    plot_summary(summary, a.out / "eval.png", f"GoalNet on {split or data.name} eyes ({summary['n']} frames)")
    if a.frames:
        write_frames(a.out / "frames.csv", ds, res)
    keys = ("n", "overall", "within_1mm", "err3d_mm", "covered", "past_contact")
    print(json.dumps({k: summary[k] for k in keys if k in summary}))
    return 0
