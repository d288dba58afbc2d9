"""The demonstration shards: writer and reader agree, labels are the paper's, collection resumes."""

import json
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch

from models.data import ShardDataset, data_render
from models.inputs import InputConfig
from sim.collect import TIP_GOAL_PX, CollectConfig, collect, episode_seeds, on_the_tools, record_episode
from sim.collect import main as collect_main
from sim.config import EYE_SPLITS, FIRST_RENDER, RenderConfig
from sim.simulator import EyeSim


def test_reader_returns_what_the_writer_wrote(tiny_data: Path) -> None:
    ds = ShardDataset(tiny_data / "train", InputConfig("foveated", (128, 96), 64))
    assert len(ds) == 8
    for i in range(len(ds)):
        si, fi = ds.index[i]
        with np.load(sorted((tiny_data / "train").glob("ep-*.npz"))[si]) as z:
            R, p, g = z["tip_R"][fi], z["tip_p"][fi], z["goal_p"]
            assert np.allclose(ds.d[i], R.T @ (g - p), atol=1e-5)  # d = R_tipᵀ (p_goal − p_tip)
            assert int(z["seeds"][0]) in EYE_SPLITS["train"]
        img = ds.frame(i)
        assert img.shape == (480, 640, 3) and img.dtype == np.uint8
        item = ds[i]
        assert item["context"].shape == (4, 96, 128) and item["fovea"].shape == (4, 64, 64)
    # the last frame of each episode is gentle contact at the goal
    assert np.all(np.abs(ds.clearance[3::4]) < 1e-9) and np.all(np.linalg.norm(ds.d[3::4], axis=1) < 1e-6)


def test_frames_decode_close_to_a_re_render(tiny_data: Path) -> None:
    """Any sample can be re-rendered exactly from its record (JPEG loses only a little)."""
    shard = sorted((tiny_data / "train").glob("ep-*.npz"))[0]
    with np.load(shard) as z:
        eye, ep, _ = (int(s) for s in z["seeds"])
        p, R = z["tip_p"][2], z["tip_R"][2]
    ds = ShardDataset(tiny_data / "train", InputConfig())
    sim = EyeSim(eye_seed=eye, episode_seed=ep)
    try:
        sim.set_tool_pose(p, R)
        diff = np.abs(sim.render().astype(int) - ds.frame(2).astype(int))
        assert diff.mean() < 2.0
    finally:
        sim.close()


def test_collection_is_deterministic_and_resumes(tmp_path: Path, tiny_data: Path) -> None:
    shard = tiny_data / "train" / "ep-000001.npz"
    mtime = shard.stat().st_mtime_ns
    card = collect("train", 2, tiny_data / "train", cfg=CollectConfig(frames_per_episode=4), progress=False)
    assert shard.stat().st_mtime_ns == mtime and card["episodes"] == 2 and card["frames"] == 8
    assert episode_seeds("train", 1) == episode_seeds("train", 1) != episode_seeds("train", 2)
    sim = EyeSim()
    try:
        again = record_episode(sim, "train", 1, CollectConfig(frames_per_episode=4))
    finally:
        sim.close()
    with np.load(shard) as z:
        assert np.array_equal(again["d"], z["d"]) and np.array_equal(again["seeds"], z["seeds"])


def test_collection_at_another_render_quality_keeps_the_labels(tmp_path: Path, tiny_data: Path) -> None:
    """`--msaa/--shadow-size/--no-shell-shadows` change the frames only, and the card says which quality a
    directory holds; training data must all be of one."""
    out = tmp_path / "first"  # FIRST_RENDER's quality, against the default (tiny_data)
    args = ["--split", "train", "--episodes", "1", "--out", str(out), "--frames-per-episode", "4"]
    assert collect_main([*args, "--msaa", "2", "--shadow-size", "2048", "--shell-shadows"]) == 0
    with np.load(out / "ep-000000.npz") as a, np.load(tiny_data / "train" / "ep-000000.npz") as b:
        assert np.array_equal(a["d"], b["d"]) and np.array_equal(a["tip_uv"], b["tip_uv"])
        assert not np.array_equal(a["jpeg"], b["jpeg"])
    card = json.loads((out / "card.json").read_text())
    assert (
        card["config"]["render"]
        == {"shadow_size": 2048, "samples": 2, "shell_shadows": True}
        != asdict(RenderConfig())
    )
    assert data_render([out]) == card["config"]["render"]
    with pytest.raises(ValueError, match="rendered differently"):  # one network, one look of frames
        data_render([out, tiny_data / "train"])
    legacy = tmp_path / "legacy"  # a card without shell_shadows: its frames drew the shells
    legacy.mkdir()
    (legacy / "card.json").write_text(json.dumps({"config": {"render": {"shadow_size": 2048, "samples": 2}}}))
    assert data_render([legacy])["shell_shadows"] is True
    shutil.copy(tiny_data / "train" / "ep-000000.npz", legacy)  # resuming it: the shells, as its frames
    first = CollectConfig(frames_per_episode=4, render=FIRST_RENDER)
    assert collect("train", 1, legacy, cfg=first, progress=False)["episodes"] == 1
    with pytest.raises(ValueError, match="another DIR"):  # only the retina's shadow differs
        collect_main(
            [
                "--split",
                "train",
                "--episodes",
                "1",
                "--out",
                str(legacy),
                "--msaa",
                "2",
                "--shadow-size",
                "2048",
            ]
        )
    with pytest.raises(ValueError, match="another DIR"):  # a resume at the default quality would mix them
        collect("train", 2, out, cfg=CollectConfig(frames_per_episode=4), progress=False)


def test_frames_past_contact_go_on_and_label_the_way_back(tmp_path: Path, tiny_data: Path) -> None:
    """`past_contact_frames`: the same episode, then the tip on into the retina to `past_contact_mm`."""
    out = tmp_path / "past"
    args = ["--split", "train", "--episodes", "1", "--out", str(out), "--frames-per-episode", "4"]
    assert collect_main([*args, "--past-contact-frames", "2", "--past-contact-mm", "0.4"]) == 0
    with np.load(out / "ep-000000.npz") as a, np.load(tiny_data / "train" / "ep-000000.npz") as b:
        assert len(a["offsets"]) == 7 and a["goal_uv"].shape == (6, 2)
        assert np.array_equal(a["d"][:4], b["d"]) and np.array_equal(a["tip_p"][:4], b["tip_p"])
        g, p = a["goal_p"], a["tip_p"]
        line = (p[0] - g) / np.linalg.norm(p[0] - g)  # start → goal, continued past the goal
        past = p[4:] - g
        assert np.allclose(past, -np.linalg.norm(past, axis=1)[:, None] * line, atol=1e-9)
        assert np.allclose(np.linalg.norm(past, axis=1), [0.2, 0.4], atol=1e-9)
        assert np.all(a["clearance"][4:] < 0) and a["clearance"][5] < a["clearance"][4]  # inside, deeper
        for R, pi, d in zip(a["tip_R"][4:], p[4:], a["d"][4:], strict=True):
            assert np.allclose(d, R.T @ (g - pi), atol=1e-5)  # the label points back to the goal
    card = json.loads((out / "card.json").read_text())
    assert card["frames"] == 6 and card["config"]["past_contact_frames"] == 2
    both = ShardDataset([tiny_data / "train", out], InputConfig())  # trained on beside the paper's episodes
    assert len(both) == 8 + 6 and both.episodes == 3 and np.all(both.clearance[-2:] < 0)
    assert np.array_equal(both.d[8:], ShardDataset(out, InputConfig()).d)
    with pytest.raises(ValueError, match="another DIR"):  # one kind of episode per directory
        collect("train", 2, out, cfg=CollectConfig(frames_per_episode=4), progress=False)
    with pytest.raises(ValueError, match="past-contact"):
        CollectConfig(past_contact_frames=-1)


def test_collection_can_start_at_a_later_episode(tmp_path: Path, tiny_data: Path) -> None:
    """`--first-episode`: a directory of other episodes holds none of the main one's (same seeds)."""
    out = tmp_path / "later"
    card = collect("train", 2, out, cfg=CollectConfig(frames_per_episode=4), progress=False, first=1)
    assert [p.name for p in sorted(out.glob("ep-*.npz"))] == ["ep-000001.npz"] and card["episodes"] == 1
    with np.load(out / "ep-000001.npz") as a, np.load(tiny_data / "train" / "ep-000001.npz") as b:
        assert np.array_equal(a["seeds"], b["seeds"]) and np.array_equal(a["d"], b["d"])
    with pytest.raises(ValueError, match="no episodes"):
        collect("train", 1, out, progress=False, first=1)


def test_cached_views_give_the_same_samples(tiny_data: Path) -> None:
    """Decoding once into memory changes nothing a training step sees (augmentation included)."""
    cfg = InputConfig()
    a = ShardDataset(tiny_data / "train", cfg, train=True, seed=3)
    b = ShardDataset(tiny_data / "train", cfg, train=True, seed=3, cache=True)
    assert b.views is not None and len(b.views["context"]) == len(a)
    for i in range(len(a)):
        x, y = a[i], b[i]
        assert x.keys() == y.keys() and all(torch.equal(x[k], y[k]) for k in x)
    assert not b.blobs  # the JPEG bytes are freed once decoded
    with pytest.raises(RuntimeError, match="cached"):
        b.frame(0)


def test_the_share_of_episodes_with_the_forceps_is_set_on_the_command_line(
    tmp_path: Path, tiny_data: Path
) -> None:
    """`--distractor-prob`: 1 puts the forceps in every episode, 0 in none; nothing else changes."""
    for prob in (0.0, 1.0):
        out = tmp_path / f"forceps-{prob}"
        args = ["--split", "train", "--episodes", "2", "--out", str(out), "--frames-per-episode", "4"]
        assert collect_main([*args, "--distractor-prob", str(prob)]) == 0
        for i in (0, 1):
            name = f"ep-00000{i}.npz"
            with np.load(out / name) as a, np.load(tiny_data / "train" / name) as b:
                assert bool(a["distractor"]) is bool(prob)
                assert np.array_equal(a["seeds"], b["seeds"]) and np.array_equal(a["d"], b["d"])
        assert json.loads((out / "card.json").read_text())["config"]["distractor_prob"] == prob
    with pytest.raises(SystemExit):  # out of range: a usage error, nothing collected
        collect_main(
            ["--split", "train", "--episodes", "1", "--out", str(tmp_path / "bad"), "--distractor-prob", "2"]
        )
    assert not (tmp_path / "bad").exists()


def test_a_collection_over_eye_seeds_given_draws_those_eyes_at_the_size_given(tmp_path: Path) -> None:
    """`--eye-seeds S,… --eye-diameter-mm D`: every episode on one of those eyes, each a sphere of D (the
    split the seeds belong to names it); a resume at another size is refused; without a size each eye
    has its own anatomy."""
    out = tmp_path / "given"
    args = ["--eye-seeds", "2001,2003", "--eye-diameter-mm", "22", "--episodes", "3", "--out", str(out)]
    assert collect_main([*args, "--frames-per-episode", "4"]) == 0
    eyes, axes = set(), []
    for p in sorted(out.glob("ep-*.npz")):
        with np.load(p) as z:
            eyes.add(int(z["seeds"][0]))
            axes.append(z["semi_axes"])
            assert np.allclose(np.linalg.norm(z["goal_p"] - z["eye_center"]), 11.0, atol=1e-6)
    assert eyes <= {2001, 2003} and np.allclose(axes, 11.0)
    card = json.loads((out / "card.json").read_text())
    assert card["split"] == "val" and card["eye_seed_set"] == [2001, 2003] and card["episodes"] == 3
    with pytest.raises(ValueError, match="another DIR"):
        cfg = CollectConfig(frames_per_episode=4, eye_seeds=(2001, 2003), eye_diameter_mm=24.0)
        collect(None, 4, out, cfg=cfg, progress=False)
    own = collect(None, 1, tmp_path / "own", cfg=CollectConfig(frames_per_episode=4, eye_seeds=(2001,)),
                  progress=False)  # fmt: skip
    with np.load(tmp_path / "own" / "ep-000000.npz") as z:
        assert own["split"] == "val" and not np.allclose(z["semi_axes"], z["semi_axes"][0])  # an ellipsoid
    with pytest.raises(SystemExit):  # neither the split nor eye seeds given
        collect_main(["--episodes", "1", "--out", str(tmp_path / "none")])


def test_dense_goals_are_labelled_from_the_eye_and_kept_off_the_tools(
    tmp_path: Path, tiny_data: Path
) -> None:
    """`--dense-goals K`: the same episode (frames and labels unchanged), and per frame K more goal pixels
    spread over the image, none on the needle's or the forceps' image, each labelled R^T (g − p) with g the
    retina point the pixel sees; the reader makes a sample of each, cached or not."""
    out = tmp_path / "dense"
    collect("train", 1, out, cfg=CollectConfig(frames_per_episode=4, dense_goals=6), progress=False)
    with np.load(out / "ep-000000.npz") as a, np.load(tiny_data / "train" / "ep-000000.npz") as b:
        assert np.array_equal(a["d"], b["d"]) and np.array_equal(a["jpeg"], b["jpeg"])
        uv, dd, tip_p, tip_R = a["dense_uv"].astype(float), a["dense_d"], a["tip_p"], a["tip_R"]
        eye, ep, _ = (int(s) for s in a["seeds"])
    assert uv.shape == (4, 6, 2) and np.all(np.isfinite(dd))
    assert np.ptp(uv[..., 0]) > 200 and np.ptp(uv[..., 1]) > 150  # across the frame, not round the goal
    sim = EyeSim(eye_seed=eye, episode_seed=ep)
    try:
        for f in range(4):
            sim.set_tool_pose(tip_p[f], tip_R[f])
            assert np.allclose(tip_p[f] + dd[f] @ tip_R[f].T, sim.pixel_to_retina(uv[f]), atol=1e-4)
            assert not on_the_tools(sim, uv[f]).any()
            shaft = sim.project(tip_p[f] - np.linspace(1.0, 5.0, 5)[:, None] * tip_R[f][:, 0])
            assert on_the_tools(sim, shaft).all()
    finally:
        sim.close()
    ds, cached = ShardDataset(out, InputConfig()), ShardDataset(out, InputConfig(), cache=True)
    assert len(ds) == len(cached) == 4 * 7 and ds.dense.sum() == 24 and not ds.dense[::7].any()
    i = 7 + 3  # frame 1's third dense goal
    assert np.allclose(ds.goal_uv[i], uv[1, 2]) and np.allclose(ds.d_tool[i], dd[1, 2])
    assert ds.index[i] == (0, 1) and ds.clearance[i] == ds.clearance[7]
    x, y = ds[i], cached[i]
    assert all(torch.equal(x[k], y[k]) for k in x)
    assert x["dense"] and not ds[7]["dense"]  # each sample says whose goal it is (the loss weighs them)


def test_dense_goals_added_to_an_episode_recorded_without_them_are_the_same(
    tmp_path: Path, tiny_data: Path
) -> None:
    """A collection with ``dense_goals`` over a directory recorded without them adds them from each
    episode's seeds and poses (nothing rendered again): the same as collecting them with the episode; a
    directory of another count is refused."""
    out = tmp_path / "later"
    shutil.copytree(tiny_data / "train", out)
    jpeg = (out / "ep-000001.npz").read_bytes()
    cfg = CollectConfig(frames_per_episode=4, dense_goals=6)
    collect("train", 2, out, cfg=cfg, progress=False)
    with_them = tmp_path / "with"
    collect("train", 1, with_them, cfg=cfg, progress=False)
    with np.load(out / "ep-000000.npz") as a, np.load(with_them / "ep-000000.npz") as b:
        assert np.array_equal(a["dense_uv"], b["dense_uv"]) and np.array_equal(a["dense_d"], b["dense_d"])
        assert np.array_equal(a["jpeg"], b["jpeg"])
    with np.load(out / "ep-000001.npz") as a:
        assert a["dense_uv"].shape == (4, 6, 2) and len(jpeg) < (out / "ep-000001.npz").stat().st_size
    assert json.loads((out / "card.json").read_text())["config"]["dense_goals"] == 6
    with pytest.raises(ValueError, match="dense goals"):
        collect("train", 2, out, cfg=CollectConfig(frames_per_episode=4, dense_goals=3), progress=False)


def test_tip_goals_lie_at_the_tip_s_pixel_and_are_labelled_from_the_retina_behind_it(
    tmp_path: Path, tiny_data: Path
) -> None:
    """`--tip-goals`: per frame one more goal within ``TIP_GOAL_PX`` of the tip's pixel, labelled R^T (g − p)
    with g the retina point its ray meets behind the tip (so straight down the ray from the tip, the tip's
    height above the retina there); added by geometry to an episode recorded without them, the same as
    collected with it; the reader marks them dense and tip goals."""
    out = tmp_path / "tip"
    collect("train", 1, out, cfg=CollectConfig(frames_per_episode=4, tip_goals=True), progress=False)
    later = tmp_path / "later"
    shutil.copytree(tiny_data / "train", later)
    collect("train", 1, later, cfg=CollectConfig(frames_per_episode=4, tip_goals=True), progress=False)
    with np.load(out / "ep-000000.npz") as a, np.load(later / "ep-000000.npz") as b:
        assert np.array_equal(a["tip_goal_uv"], b["tip_goal_uv"]) and np.array_equal(a["jpeg"], b["jpeg"])
        uv, dd, tip_p, tip_R = a["tip_goal_uv"].astype(float), a["tip_goal_d"], a["tip_p"], a["tip_R"]
        tip_uv, clearance = a["tip_uv"], a["clearance"]
        eye, ep, _ = (int(s) for s in a["seeds"])
    assert uv.shape == (4, 2) and np.all(np.linalg.norm(uv - tip_uv, axis=1) <= TIP_GOAL_PX + 1e-3)
    sim = EyeSim(eye_seed=eye, episode_seed=ep)
    try:
        for f in range(4):
            sim.set_tool_pose(tip_p[f], tip_R[f])
            g = tip_p[f] + dd[f] @ tip_R[f].T
            assert np.allclose(g, sim.pixel_to_retina(uv[f][None])[0], atol=1e-4)
            assert np.allclose(sim.project(g[None])[0], uv[f], atol=0.05)  # on the pixel's ray
    finally:
        sim.close()
    # from up high the retina behind the tip lies about the clearance below it; at contact, at the tip
    assert np.linalg.norm(dd[0]) >= clearance[0] > 0.5 and np.linalg.norm(dd[-1]) < 0.2
    ds = ShardDataset(out, InputConfig())
    assert len(ds) == 4 * 2 and ds.tip.tolist() == [False, True] * 4 and ds.dense.tolist() == ds.tip.tolist()
    assert np.allclose(ds.goal_uv[3], uv[1]) and np.allclose(ds.d_tool[3], dd[1])
