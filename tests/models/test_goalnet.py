import cv2
import numpy as np
import pytest
import torch

from models.bins import BinSpec
from models.goalnet import GoalNet
from models.inputs import InputConfig, make_inputs
from models.resnet import BasicBlock, ResNet18


def test_resnet18_structure_and_shapes() -> None:
    net = ResNet18(in_channels=4)
    blocks = [m for m in net.modules() if isinstance(m, BasicBlock)]
    assert len(blocks) == 8  # [2, 2, 2, 2]
    n_params = sum(p.numel() for p in net.parameters())
    assert 11.0e6 < n_params < 11.3e6  # torchvision's resnet18 trunk is 11.18 M with a 3-channel stem
    assert net(torch.zeros(2, 4, 120, 160)).shape == (2, 512)


def test_goalnet_heads_and_inputs() -> None:
    bins = BinSpec.from_ranges([-3.0, -6.0, -5.0], [10.0, 6.0, 2.0])
    frame = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    for cfg in (InputConfig("full", (160, 120)), InputConfig("foveated", (128, 96), 64)):
        x = make_inputs(frame, (600.5, 10.25), cfg)  # near a corner: the crop pads with black
        assert x["context"].shape == (4, cfg.context[1], cfg.context[0])
        if cfg.mode == "foveated":
            f = x["fovea"]
            assert f.shape == (4, 64, 64)
            peak = np.unravel_index(np.argmax(f[3]), f[3].shape)
            assert peak == (32, 32) or abs(peak[0] - 32) <= 1
        net = GoalNet(cfg, bins).eval()
        batch = {k: torch.from_numpy(np.stack([v, v])) for k, v in x.items()}
        logits = net(batch)
        assert [lg.shape for lg in logits] == [(2, a.n) for a in bins.axes]
        d, s = net.predict(batch)
        assert d.shape == (2, 3) and s.shape == (2, 3)


def test_mid_scale_crop_is_the_wider_area_around_the_goal_shrunk() -> None:
    rng = np.random.default_rng(1)
    frame = cv2.resize(rng.integers(0, 255, (60, 80, 3), dtype=np.uint8), (640, 480))  # smooth-ish
    cfg = InputConfig("foveated", (128, 96), 64, mid_factor=2)
    assert cfg.streams == ("context", "fovea", "mid")
    u, v = 300.4, 200.7
    x = make_inputs(frame, (u, v), cfg)
    m = x["mid"]
    assert m.shape == (4, 64, 64)
    wide = frame[201 - 64 : 201 + 64, 300 - 64 : 300 + 64]  # 128 px around the goal's pixel (300, 201)
    ref = cv2.resize(wide, (64, 64), interpolation=cv2.INTER_AREA).astype(np.float32) / 255 - 0.5
    assert np.allclose(m[:3].transpose(1, 2, 0), ref, atol=1e-6)
    ys, xs = np.mgrid[0:64, 0:64]
    b = m[3] / m[3].sum()
    # the goal at (u, v) lies (u − 236 + 0.5) / 2 − 0.5 mid pixels from the crop's corner (236, 137)
    assert abs((b * xs).sum() - ((u - 236 + 0.5) / 2 - 0.5)) < 0.01
    assert abs((b * ys).sum() - ((v - 137 + 0.5) / 2 - 0.5)) < 0.01
    net = GoalNet(cfg, BinSpec.from_ranges([-1.0] * 3, [1.0] * 3, (20, 20, 20))).eval()
    assert net.heads[0].in_features == 3 * ResNet18.feature_dim
    batch = {k: torch.from_numpy(v[None]) for k, v in x.items()}
    assert net(batch)[0].shape == (1, 20)
    with pytest.raises(ValueError):
        InputConfig("full", (128, 96), mid_factor=2)  # a mid crop belongs to the foveated layout
    old = {k: v for k, v in cfg.to_dict().items() if k != "mid_factor"}  # a checkpoint from before
    assert InputConfig.from_dict(old).mid_factor == 0


def test_goal_blob_encodes_sub_pixel_position() -> None:
    frame = np.zeros((480, 640, 3), np.uint8)
    cfg = InputConfig("full", (160, 120))
    a = make_inputs(frame, (320.0, 240.0), cfg)["context"][3]
    b = make_inputs(frame, (321.0, 240.0), cfg)["context"][3]  # a quarter of a context pixel
    ys, xs = np.mgrid[0:120, 0:160]
    ca, cb = (a * xs).sum() / a.sum(), (b * xs).sum() / b.sum()
    assert abs((cb - ca) - 0.25) < 0.01


def test_folding_the_batch_norms_keeps_the_features() -> None:
    """fused_for_inference (GoalPredictor's trunk): the same function as the eval-mode trunk, with trained
    (non-trivial) batch-norm statistics, on both input sizes GoalNet feeds it."""
    from models.resnet import fused_for_inference

    torch.manual_seed(0)
    net = ResNet18(4)
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):  # statistics and affine terms as training leaves them
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)
    net.eval()
    fused = fused_for_inference(net)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())  # the original is untouched
    with torch.no_grad():
        for shape in [(2, 4, 96, 128), (3, 4, 96, 96)]:
            x = torch.randn(shape)
            ref = net(x)
            out = fused(x.contiguous(memory_format=torch.channels_last))
            torch.testing.assert_close(out, ref, rtol=1e-4, atol=1e-4 * float(ref.abs().max()))


def test_streams_of_one_shape_pass_the_trunk_together_with_the_same_features() -> None:
    """Out of training the fovea and the mid crop go through the trunk as one batch: each stream's
    features are what the trunk gives it alone (trained batch-norm statistics, so batching matters if
    anything does)."""
    torch.manual_seed(0)
    cfg = InputConfig("foveated", (64, 48), 32, mid_factor=2)
    net = GoalNet(cfg, BinSpec.from_ranges([-1.0] * 3, [1.0] * 3, (20, 20, 20)))
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
    net.eval()
    frame = np.random.default_rng(1).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    xs = [make_inputs(frame, g, cfg) for g in [(100.0, 80.0), (250.5, 60.0), (30.0, 200.0)]]
    batch = {k: torch.from_numpy(np.stack([x[k] for x in xs])) for k in cfg.streams}
    assert batch["fovea"].shape == batch["mid"].shape != batch["context"].shape
    with torch.no_grad():
        alone = torch.cat([net.trunk(batch[k]) for k in cfg.streams], 1)
        torch.testing.assert_close(net.features(batch), alone, rtol=1e-5, atol=1e-5)


def test_the_loss_is_the_weighted_mean_of_each_sample_s_cross_entropy() -> None:
    bins = BinSpec.from_ranges([-3.0, -6.0, -5.0], [10.0, 6.0, 2.0], (30, 40, 20))
    net = GoalNet(InputConfig("foveated", (64, 48), 32), bins)
    g = torch.Generator().manual_seed(0)
    logits = [torch.randn(3, a.n, generator=g) for a in bins.axes]
    d = torch.tensor([[1.0, 0.5, -1.0], [8.0, -4.0, -4.0], [0.0, 0.0, 0.0]])
    each = [float(net.loss([lg[i : i + 1] for lg in logits], d[i : i + 1])) for i in range(3)]
    assert float(net.loss(logits, d)) == pytest.approx(np.mean(each), rel=1e-5)
    assert float(net.loss(logits, d, torch.ones(3))) == pytest.approx(np.mean(each), rel=1e-5)
    w = torch.tensor([3.0, 1.0, 0.0])  # a demonstration's goal at 3, a dense one at 1, none at 0
    assert float(net.loss(logits, d, w)) == pytest.approx((3 * each[0] + each[1]) / 4, rel=1e-5)
