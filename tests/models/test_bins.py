import torch

from models.bins import AxisBins, BinSpec


def test_encode_decode_round_trip_within_half_a_bin() -> None:
    spec = BinSpec.from_ranges([-3.0, -6.0, -5.0], [10.0, 6.0, 2.0])
    g = torch.Generator().manual_seed(0)
    lo = torch.tensor([a.lo for a in spec.axes])
    hi = torch.tensor([a.hi for a in spec.axes])
    d = lo + (hi - lo) * torch.rand(1000, 3, generator=g)
    k = spec.encode(d)
    logits = [
        torch.full((1000, a.n), -30.0).scatter(1, k[:, i : i + 1], 30.0) for i, a in enumerate(spec.axes)
    ]
    val, spread = spec.decode(logits)
    widths = torch.tensor([a.width for a in spec.axes])
    assert torch.all((val - d).abs() <= widths / 2 + 1e-5)
    assert torch.all(spread < widths)  # a confident one-hot is tight


def test_local_soft_argmax_lands_between_bins_and_ignores_far_modes() -> None:
    a = AxisBins(0.0, 10.0, 100)
    spec = BinSpec((a, a, a))
    lg = torch.full((1, 100), -20.0)
    lg[0, 40] = lg[0, 41] = 5.0  # equal mass on two neighbours: the answer is their boundary
    lg[0, 90] = 4.0  # a far, weaker mode must not drag the estimate
    val, spread = spec.decode([lg, lg, lg])
    assert abs(float(val[0, 0]) - 4.1) < 1e-3
    assert float(spread[0, 0]) > 1.0  # but the spread reports the ambiguity


def test_out_of_range_values_clamp_to_the_end_bins() -> None:
    a = AxisBins(-1.0, 1.0, 20)
    assert a.encode(torch.tensor([-5.0, 5.0])).tolist() == [0, 19]


def test_gaussian_targets_are_distributions_peaked_at_the_label() -> None:
    spec = BinSpec.from_ranges([-3.0, -6.0, -5.0], [10.0, 6.0, 2.0], sigma_mm=0.05)
    d = torch.tensor([[1.234, -0.5, 0.0], [9.0, 5.0, -4.0]])
    for i, (a, q) in enumerate(zip(spec.axes, spec.targets(d), strict=True)):
        assert torch.allclose(q.sum(1), torch.ones(2))
        mean = q @ a.centers()
        assert torch.allclose(mean, d[:, i], atol=1e-3)  # symmetric about the label, away from the ends
        std = torch.sqrt(q @ a.centers() ** 2 - mean**2)
        assert torch.allclose(std, torch.full((2,), 0.05), rtol=0.05)
    # decoding the target itself returns the label: the window is wide enough for the Gaussian
    val, _ = spec.decode([torch.log(q) for q in spec.targets(d)])
    assert torch.allclose(val, d, atol=2e-3)


def test_a_far_goal_s_target_widens_with_its_distance_and_a_near_one_s_does_not() -> None:
    spec = BinSpec.from_ranges([-12.0, -12.0, -12.0], [12.0, 12.0, 12.0], (2400, 2400, 2400), 0.05, 0.05)
    d = torch.tensor([[0.3, -0.4, 0.0], [6.0, 0.0, -8.0]])  # 0.5 mm and 10 mm away
    for a, q in zip(spec.axes, spec.targets(d), strict=True):
        mean = q @ a.centers()
        std = torch.sqrt(q @ a.centers() ** 2 - mean**2)
        assert torch.allclose(std, torch.tensor([0.05, 0.5]), rtol=0.02)  # max(0.05, 0.05 · ‖d‖)
    assert BinSpec.from_dict(spec.to_dict()) == spec
    assert spec.covering([-13.0] * 3, [12.0] * 3)[0].sigma_frac == 0.05


def test_covering_grows_by_whole_bins_and_keeps_the_old_centres() -> None:
    spec = BinSpec.from_ranges([-1.0, -2.0, 0.0], [1.0, 2.0, 3.0], (20, 40, 30), sigma_mm=0.05)
    grown, pads = spec.covering([-1.55, -2.0, -0.01], [1.0, 7.3, 3.0])
    assert pads == [(6, 0), (0, 53), (1, 0)]
    assert grown.sigma_mm == spec.sigma_mm
    for a, g, (below, _) in zip(spec.axes, grown.axes, pads, strict=True):
        assert abs(g.width - a.width) < 1e-12
        assert torch.allclose(g.centers()[below : below + a.n], a.centers(), atol=1e-5)
    assert grown.axes[0].lo <= -1.55 and grown.axes[1].hi >= 7.3 and grown.axes[2].lo <= -0.01
    same, none = spec.covering([-0.5, -1.0, 1.0], [0.5, 1.0, 2.0])  # already covered: unchanged
    assert same == spec and none == [(0, 0)] * 3
