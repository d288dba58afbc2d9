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
