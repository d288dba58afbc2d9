"""Training works end to end: a tiny dataset is overfit, the CLI trains and resumes, DDP runs on gloo."""

import csv
import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from models.bins import BinSpec
from models.data import ShardDataset, data_render
from models.goalnet import GoalNet
from models.inputs import InputConfig, make_inputs
from server.cli import main
from sim.config import RenderConfig

SMALL = ["--input", "foveated", "--context", "64", "48", "--fovea", "32", "--bins", "40", "40", "40"]


def test_network_overfits_a_tiny_dataset(tiny_data: Path) -> None:
    torch.manual_seed(0)
    cfg = InputConfig("foveated", (64, 48), 32)
    ds = ShardDataset(tiny_data / "train", cfg)
    lo, hi = ds.label_ranges()
    bins = BinSpec.from_ranges(lo, hi, (40, 40, 40))
    net = GoalNet(cfg, bins)
    items = [ds[i] for i in range(len(ds))]
    batch = {k: torch.stack([it[k] for it in items]) for k in ("context", "fovea")}
    d = torch.stack([it["d"] for it in items])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    losses = []
    for _ in range(60):
        loss = net.loss(net(batch), d)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.1 * losses[0]
    net.eval()
    pred, _ = net.predict(batch)
    widths = torch.tensor([a.width for a in bins.axes])
    assert torch.all((pred - d).abs() <= 1.5 * widths)


def _args(data: Path, out: Path) -> list[str]:
    """Arguments of `retinav train` / `python -m models.train` for a tiny, quick run."""
    return ["--train", str(data / "train"), "--val", str(data / "val"), "--out", str(out),
            "--batch-size", "4", "--workers", "0", "--quiet", *SMALL]  # fmt: skip


def test_train_cli_end_to_end_and_resume(tiny_data: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["train", *_args(tiny_data, out)]
    assert main([*args, "--epochs", "1"]) == 0
    for f in ("last.pt", "best.pt", "metrics.csv", "curves.png"):
        assert (out / f).exists(), f
    assert main([*args, "--epochs", "2"]) == 0  # resumes from last.pt for one more epoch
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["epoch"]) for r in rows] == [1, 2] and int(rows[1]["step"]) == 4
    assert np.isfinite(float(rows[1]["val_x_mm"]))
    # the checkpoint records how its frames were rendered, and whoever runs it renders the same way
    from autonomy.perception import NetPerception

    render = data_render([tiny_data / "train"])
    for f in ("best.pt", "last.pt"):
        assert torch.load(out / f, map_location="cpu", weights_only=False)["render"] == render
    assert NetPerception(out / "best.pt").render == RenderConfig.from_dict(render)
    assert NetPerception(out / "best.pt").look_bias_mm == (0.0, 0.0)  # the shipped file's bias is not its
    lean = tmp_path / "shells"  # the same shards, carded as rendered with the retina's shadow: not a resume
    for split in ("train", "val"):
        shutil.copytree(tiny_data / split, lean / split)
        card = json.loads((lean / split / "card.json").read_text())
        card["config"]["render"]["shell_shadows"] = not card["config"]["render"]["shell_shadows"]
        (lean / split / "card.json").write_text(json.dumps(card))
    with pytest.raises(ValueError, match="another --out"):
        main(["train", *_args(lean, out), "--epochs", "3"])
    ev = tmp_path / "eval"  # `retinav eval` on the run: the summary, its figure, and every frame agreeing
    ev_args = ["--checkpoint", str(out / "best.pt"), "--data", str(tiny_data / "val"), "--out", str(ev)]
    assert main(["eval", *ev_args, "--frames"]) == 0
    summary = json.loads((ev / "eval.json").read_text())
    frames = list(csv.DictReader(open(ev / "frames.csv")))
    assert (ev / "eval.png").stat().st_size > 0 and len(frames) == summary["n"] == 4
    assert summary["render"] == {"data": render, "checkpoint": render}
    assert [int(f["frame"]) for f in frames] == [0, 1, 2, 3]
    assert [f["dense"] for f in frames] == ["0"] * 4  # each the demonstration's goal: no dense goals here
    for a in "xyz":
        err = [abs(float(f[f"pred_{a}"]) - float(f[f"true_{a}"])) for f in frames]
        assert np.isclose(np.mean(err), summary["overall"][a]["mean"])


def test_a_fine_tune_with_frozen_batchnorm_statistics_keeps_the_init_s_and_trains_the_rest_heads_faster(
    tiny_data: Path, tmp_path: Path
) -> None:
    base, tuned = tmp_path / "base", tmp_path / "tuned"
    assert main(["train", *_args(tiny_data, base), "--epochs", "1"]) == 0
    init = str(base / "last.pt")
    tune = ["--epochs", "1", "--init", init, "--freeze-bn-stats", "--head-lr-factor", "4"]
    assert main(["train", *_args(tiny_data, tuned), *tune]) == 0
    before = torch.load(init, map_location="cpu", weights_only=False)["model"]
    state = torch.load(tuned / "last.pt", map_location="cpu", weights_only=False)
    after, groups = state["model"], state["optimizer"]["param_groups"]
    assert len(groups[1]["params"]) == 6  # the heads' weights and biases learn at 4× the trunk's rate
    assert groups[1]["lr"] == pytest.approx(4 * groups[0]["lr"])
    stats = [k for k in before if k.endswith(("running_mean", "running_var"))]
    affine = [k[: -len("running_mean")] + "weight" for k in stats if k.endswith("running_mean")]
    assert stats and all(torch.equal(before[k], after[k]) for k in stats)
    assert any(not torch.equal(before[k], after[k]) for k in affine)  # their scales still learn
    assert not torch.equal(before["trunk.conv1.weight"], after["trunk.conv1.weight"])


@pytest.mark.slow
def test_distributed_training_on_two_cpu_processes_with_gloo(tiny_data: Path, tmp_path: Path) -> None:
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29533",
           "-m", "models.train", *_args(tiny_data, out), "--epochs", "1", "--device", "cpu"]  # fmt: skip
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert int(rows[0]["step"]) == 2  # 8 frames, 2 processes × 2 frames per step: each process saw half


def test_warm_start_takes_the_trunk_and_leaves_new_heads_fresh() -> None:
    from models.train import _warm_start

    cfg = InputConfig("foveated", (64, 48), 32)
    torch.manual_seed(0)
    src = GoalNet(cfg, BinSpec.from_ranges([-1, -1, -1], [1, 1, 1], (40, 40, 40)), "tool")
    dst = GoalNet(cfg, BinSpec.from_ranges([-2, -2, 0], [2, 2, 3], (40, 40, 40)), "camera")
    fresh = {k: v.clone() for k, v in dst.state_dict().items()}
    _warm_start(dst, src.state_dict(), heads=False)  # another label frame: its heads mean other things
    for k, v in dst.state_dict().items():
        ref = src.state_dict()[k] if k.startswith("trunk.") else fresh[k]
        assert torch.equal(v, ref), k
    other = GoalNet(cfg, BinSpec.from_ranges([-1, -1, -1], [1, 1, 1], (30, 40, 40)), "tool")
    with pytest.raises(ValueError):
        _warm_start(other, src.state_dict(), heads=True)  # heads of another shape cannot be taken


def test_warm_start_onto_an_added_stream_computes_what_the_source_did() -> None:
    from models.train import _warm_start

    torch.manual_seed(0)
    bins = BinSpec.from_ranges([-1, -1, -1], [1, 1, 1], (40, 40, 40))
    two = InputConfig("foveated", (64, 48), 32)
    src = GoalNet(two, bins, "camera").eval()
    dst = GoalNet(dataclasses.replace(two, mid_factor=2), bins, "camera").eval()
    _warm_start(dst, src.state_dict(), heads=True)
    frame = np.random.default_rng(2).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    x = {k: torch.from_numpy(v[None]) for k, v in make_inputs(frame, (150.0, 100.0), dst.inputs).items()}
    with torch.no_grad():
        for a, b in zip(src(x), dst(x), strict=True):
            assert torch.allclose(a, b, atol=1e-5)
    assert dst.heads[0].weight[:, 2 * 512 :].abs().max() == 0  # the new stream starts with no say


def test_warm_start_onto_grown_bins_keeps_the_answers_and_shares_each_edge_bin_s_mass() -> None:
    """Dense goals far off need bins beyond the source's. An added bin starts as a copy of the edge bin it
    lies beyond, the copies sharing that edge's probability, so that a fine-tune can move them: the
    source's bins keep their odds, the answers stay the same and the spreads only widen."""
    from models.train import _warm_start

    torch.manual_seed(0)
    cfg = InputConfig("foveated", (64, 48), 32)
    bins = BinSpec.from_ranges([-1, -1, -1], [1, 1, 1], (40, 40, 40), 0.05)
    src = GoalNet(cfg, bins, "camera").eval()
    for h in src.heads:  # a source with confident answers, as a trained network has
        torch.nn.init.normal_(h.weight, std=0.2)
    grown, pads = bins.covering([-3.0, -1.0, -1.5], [1.0, 4.0, 6.0])
    dst = GoalNet(cfg, grown, "camera").eval()
    _warm_start(dst, src.state_dict(), heads=True, pads=pads)
    frame = np.random.default_rng(3).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    x = {k: torch.from_numpy(v[None]) for k, v in make_inputs(frame, (150.0, 100.0), cfg).items()}
    with torch.no_grad():
        for la, lb, (below, above) in zip(src(x), dst(x), pads, strict=True):
            pa, pb = torch.softmax(la, 1), torch.softmax(lb, 1)
            kept = pb[:, below : below + pa.shape[1]]
            ratio = kept / pa
            assert torch.allclose(ratio, ratio[:, :1], rtol=1e-4)  # the source's bins keep their odds
            assert torch.allclose(pb[:, :below].sum(1), kept[:, 0] * (below > 0), rtol=1e-4)
            assert torch.allclose(pb[:, below + pa.shape[1] :].sum(1), kept[:, -1] * (above > 0), rtol=1e-4)
    assert pads == [(40, 0), (0, 60), (10, 100)]  # whole bins of 0.05 mm
    (va, sa), (vb, sb) = src.predict(x), dst.predict(x)
    assert torch.allclose(va, vb, atol=1e-5) and bool((sb >= sa - 1e-6).all())
    assert [h.out_features for h in dst.heads] == [a.n for a in grown.axes] != [40, 40, 40]


def test_training_on_validation_or_test_eyes_is_refused(tiny_data: Path, tmp_path: Path) -> None:
    """Accuracy is measured on eyes never trained on: data holding a validation eye are not trained on."""
    val = str(tiny_data / "val")
    args = ["train", "--train", val, "--val", val, "--out", str(tmp_path / "run"), "--batch-size", "4",
            "--workers", "0", "--quiet", *SMALL]  # fmt: skip
    with pytest.raises(ValueError, match="validation or test eyes"):
        main([*args, "--epochs", "1"])
