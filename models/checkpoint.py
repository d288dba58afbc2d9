"""Saving and loading GoalNet checkpoints (training ones with optimizer state; shipped ones in fp16)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from models.bins import BinSpec
from models.goalnet import GoalNet
from models.inputs import InputConfig
from sim.config import RenderConfig

SHIPPED = Path(__file__).resolve().parent / "goalnet.pt"


def build(meta: dict[str, Any]) -> GoalNet:
    """The network a checkpoint's metadata describes (no ``label_frame``: the tool frame)."""
    return GoalNet(
        InputConfig.from_dict(meta["inputs"]),
        BinSpec.from_dict(meta["bins"]),
        meta.get("label_frame", "tool"),
    )


def checkpoint_render(meta: dict[str, Any]) -> RenderConfig:
    """The render a checkpoint is to be shown: its record (``render``), which training writes as its
    data's, or which a test of the checkpoint on other frames changed (``render_validated`` says how);
    without a record, sim.config.FIRST_RENDER, as such a checkpoint's data was made."""
    return RenderConfig.from_dict(meta.get("render", {}))


def load_goalnet(path: Path | str | None = None, device: str = "cpu") -> tuple[GoalNet, dict[str, Any]]:
    """A GoalNet in eval mode (fp32) and the checkpoint's metadata; default: the shipped checkpoint."""
    p = Path(path) if path is not None else SHIPPED
    if not p.exists():
        raise FileNotFoundError(f"no GoalNet checkpoint at {p}")
    ck = torch.load(p, map_location=device, weights_only=False)
    net = build(ck)
    net.load_state_dict({k: v.float() for k, v in ck["model"].items()})
    net.eval()
    return net.to(device), {k: v for k, v in ck.items() if k not in ("model", "optimizer")}


def export_half(src: Path | str, dst: Path | str, extra: dict[str, Any] | None = None) -> None:
    """Write a training checkpoint's weights in half precision, without optimizer state, for shipping."""
    ck = torch.load(src, map_location="cpu", weights_only=False)
    out = {k: v for k, v in ck.items() if k not in ("optimizer", "model")}
    out["model"] = {k: (v.half() if v.is_floating_point() else v) for k, v in ck["model"].items()}
    out.update(extra or {})
    torch.save(out, dst)
