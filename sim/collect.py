"""Expert demonstrations (the paper's Algorithm 1) and the sharded dataset they are written to.

Per episode: an eye drawn from the split's seed set (or from the eye seeds given), a randomization
seed, a sclera port (part of the randomization), a goal pixel on the visible retina and a start pose of
the tip above it; the tip then moves in a straight line to the goal until gentle contact (zero
clearance), the shaft pivoting through the port, and each frame is recorded with its kinematics.

Frames are spaced more densely near the goal (the robot slows as it nears the retina), so that
about half of them have the tip within 1 mm of the goal, where the depth cue matters most.
Optionally (``past_contact_frames``, off by default) the tip pushes on past contact along the same
line into the retina, labelled like any frame: there d points back out of the retina.

Dataset format (one directory per split, one shard per episode, written atomically):

    DIR/ep-000042.npz  with arrays (F = frames in the episode)
        jpeg     uint8 (B,)      the F JPEG-encoded 640×480 RGB frames, concatenated
        offsets  int64 (F+1,)    frame i is jpeg[offsets[i]:offsets[i+1]]
        d        float32 (F, 3)  label: R_tipᵀ (p_goal − p_tip) [mm], tool frame at image time
        goal_uv  float32 (F, 2)  the clicked pixel (displayed image, OpenCV convention)
        tip_p    float64 (F, 3)  tip position, world [mm]
        tip_R    float64 (F, 3, 3)
        goal_p   float64 (3,)    the retina point under goal_uv, world
        eye_center float64 (3,), semi_axes float64 (3,), port float64 (3,)
        clearance float32 (F,)   tip-to-retina distance [mm]
        tip_uv   float32 (F, 2)  ground-truth tip pixel
        seeds    int64 (3,)      (eye_seed, episode_seed, episode index)
        distractor bool ()       forceps in view (False where a shard lacks it)
        dense_uv float32 (F, K, 2)  with ``dense_goals`` K: more goal pixels of each frame, drawn over the
        dense_d  float32 (F, K, 3)  visible retina off the tools' images, and their labels as ``d``
                                 (NaN where fewer were found)
    DIR/card.json                the dataset card (counts, seeds, sizes, config)

The tool's roll about its shaft is the canonical one of ``geometry.look_rotation`` (a function of
the shaft direction only), so the label is a function of what the image shows.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from sim.config import EYE_SPLITS, EyeConfig, RenderConfig, SimConfig, split_of

SPLIT_IDS = {"train": 1, "val": 2, "test": 3}
GIVEN_EYES_ID = 0  # the episode-seed stream of a collection over eye seeds given, not a split's


@dataclass(frozen=True)
class CollectConfig:
    frames_per_episode: int = 24
    start_height_mm: tuple[float, float] = (0.8, 5.0)  # start tip height above the retina
    start_lateral_mm: tuple[float, float] = (0.0, 4.0)  # start offset from the goal along the retina
    goal_margin: float = 0.12  # goals stay this fraction of the frame away from its borders
    spacing_power: float = 2.0  # distance-to-goal of frame i ∝ (1 − i/(F−1))^power
    jpeg_quality: int = 95
    distractor_prob: float = 0.2  # fraction of episodes with the forceps in view (the paper's distractor)
    # the render quality the frames are made at; the shipped GoalNet is trained on the default. A directory
    # holds one quality (shards do not record it, the card does, and a resume at another is refused)
    render: RenderConfig = field(default_factory=RenderConfig)
    # frames after contact, the tip pushed on along its line up to ``past_contact_mm`` into the retina
    # (Algorithm 1 stops at contact). In the closed loop the network shown a tip past the retina, which no
    # training frame showed it, keeps placing the goal ahead of the shaft; these frames label the
    # overshoot (d points back out). 0: the paper's episodes.
    past_contact_frames: int = 0
    past_contact_mm: float = 0.5
    # per frame, this many more goal pixels over the visible retina, each labelled exactly from the eye's
    # geometry: a frame then teaches goals far from the tip too (0: the demonstration's goal only)
    dense_goals: int = 0
    dense_margin: float = 0.04  # dense goals stay this fraction of the frame away from its borders
    # per frame, one more goal at the pixel the tip covers (within ``TIP_GOAL_PX``), labelled from its ray:
    # what guarded transit and the survey ask of the network from over a point, which no approach shows
    tip_goals: bool = False
    eye_seeds: tuple[int, ...] = ()  # the eyes episodes are drawn from; empty: the split's seed set
    eye_diameter_mm: float | None = None  # every eye a sphere of this diameter; None: each eye's own anatomy

    def __post_init__(self) -> None:
        if self.frames_per_episode < 2 or not (0 <= self.goal_margin < 0.5) or self.spacing_power <= 0:
            raise ValueError(f"bad collect config: {self}")
        if not (0.0 <= self.distractor_prob <= 1.0):
            raise ValueError(f"bad collect config: {self}")
        if not (0 < self.start_height_mm[0] <= self.start_height_mm[1]):
            raise ValueError("start heights must be positive and ordered")
        if self.past_contact_frames < 0 or not (0 < self.past_contact_mm <= 2.0):
            raise ValueError(f"bad past-contact settings: {self}")
        if self.dense_goals < 0 or not 0 <= self.dense_margin < 0.5:
            raise ValueError(f"bad dense-goal settings: {self}")
        if self.eye_diameter_mm is not None and not 10.0 < self.eye_diameter_mm < 40.0:
            raise ValueError(f"bad eye diameter: {self.eye_diameter_mm} mm")

    def frame_making(self) -> dict[str, Any]:
        """What shapes the frames but is recorded only in the card: one directory holds one of each."""
        return {
            "render": asdict(self.render),
            "past_contact_frames": self.past_contact_frames,
            "past_contact_mm": self.past_contact_mm,
            "eye_diameter_mm": self.eye_diameter_mm,
        }

    def sim_config(self) -> SimConfig:
        """The simulator the episodes run in: each eye its own anatomy, or every eye the sphere given."""
        d = self.eye_diameter_mm
        if d is None:
            return SimConfig(render=self.render)
        return SimConfig(render=self.render, eye=EyeConfig.sphere(d), anatomy=None)


def episode_seeds(split: str | None, index: int, eye_seeds: tuple[int, ...] = ()) -> tuple[int, int]:
    """(eye_seed, episode_seed) of episode ``index`` of ``split``, its eye drawn from the split's seed set or
    from ``eye_seeds`` where given (then the split is not read): deterministic, independent of workers."""
    rng = np.random.default_rng([GIVEN_EYES_ID if eye_seeds else SPLIT_IDS[str(split)], index, 0xC011])
    seeds = eye_seeds or EYE_SPLITS[str(split)]
    return int(seeds[int(rng.integers(len(seeds)))]), int(rng.integers(2**31 - 1))


_SIM: Any = None  # one simulator (and GL context) per worker process


def _worker_sim(sim_cfg: SimConfig) -> Any:
    global _SIM
    if _SIM is None or _SIM.cfg != sim_cfg:
        os.environ.setdefault("MUJOCO_GL", "egl")
        from sim.simulator import EyeSim

        if _SIM is not None:
            _SIM.close()
        _SIM = EyeSim(sim_cfg)
    return _SIM


TIP_GOAL_PX = (
    4.0  # a tip goal lies this near the tip's pixel (a calibration's error), drawn evenly in the disc
)
TOOL_CLEAR_PX = 12.0  # a dense goal keeps this far from the needle's shaft and the forceps' image
TIP_FREE_MM = 0.5  # … the needle's counted from this far behind its tip (the tip may cover its goal)
FORCEPS_MM = 15.0  # the length of the forceps' shaft kept clear, from its jaws


def on_the_tools(sim: Any, uv: NDArray[np.float64], clear_px: float = TOOL_CLEAR_PX) -> NDArray[np.bool_]:
    """Which pixels uv (K, 2) lie on the image of the needle's shaft or of the forceps in view, where the
    retina is hidden (the simulator's pose and projection)."""
    st = sim.state
    s = np.arange(TIP_FREE_MM, max(float(np.linalg.norm(st.p - sim.port)), TIP_FREE_MM) + 0.05, 0.05)
    lines = [st.p - s[:, None] * st.axis]
    if sim.forceps is not None:
        jaw, axis = sim.forceps
        lines.append(jaw - np.arange(-0.5, FORCEPS_MM, 0.05)[:, None] * axis)
    img = sim.project(np.vstack(lines))
    d = np.min(np.linalg.norm(uv[:, None, :] - img[None, :, :], axis=2), axis=1)
    return np.asarray(d < clear_px)


def dense_goals(
    sim: Any, rng: np.random.Generator, k: int, margin: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """k goal pixels (k, 2) drawn uniformly over the frame inside ``margin`` where the retina is seen and
    no tool hides it, and their retina points (k, 3) in world; NaN rows where fewer were found."""
    w, h = sim.cfg.camera.width, sim.cfg.camera.height
    uv, g = np.full((k, 2), np.nan), np.full((k, 3), np.nan)
    n = 0
    for _ in range(5):
        c = rng.uniform([margin * w, margin * h], [(1 - margin) * w, (1 - margin) * h], (4 * k, 2))
        p = sim.pixel_to_retina(c)
        ok = np.all(np.isfinite(p), axis=1)
        ok[ok] = ~on_the_tools(sim, c[ok])
        take = np.flatnonzero(ok)[: k - n]
        uv[n : n + len(take)], g[n : n + len(take)] = c[take], p[take]
        n += len(take)
        if n == k:
            break
    return uv, g


def record_episode(sim: Any, split: str | None, index: int, cfg: CollectConfig) -> dict[str, NDArray[Any]]:
    """Run one demonstration on ``sim`` (made with ``cfg.sim_config()``) and return its shard arrays."""
    eye_seed, episode_seed = episode_seeds(split, index, cfg.eye_seeds)
    distractor = bool(np.random.default_rng([episode_seed, 0xD1]).random() < cfg.distractor_prob)
    sim.reset(eye_seed, episode_seed, distractor=distractor)
    rng = np.random.default_rng([episode_seed, 0xA1])
    w, h = sim.cfg.camera.width, sim.cfg.camera.height
    m = cfg.goal_margin
    for _ in range(100):  # draw until the start is inside the eye and the tip in view
        uv = np.array([rng.uniform(m * w, (1 - m) * w), rng.uniform(m * h, (1 - m) * h)])
        g = sim.pixel_to_retina(uv[None])[0]
        if not np.all(np.isfinite(g)):
            continue
        n = sim.inward_normal(g)
        t = np.cross(n, rng.normal(size=3))
        t /= np.linalg.norm(t)
        start = g + rng.uniform(*cfg.start_height_mm) * n + rng.uniform(*cfg.start_lateral_mm) * t
        sim.insert_tool(start)
        tip_uv = sim.tip_pixel()
        if sim.tip_clearance() > 0.5 and 0 <= tip_uv[0] < w and 0 <= tip_uv[1] < h:
            break
    else:
        raise RuntimeError(f"no valid start for {split} episode {index}")

    F = cfg.frames_per_episode
    frac = (1.0 - np.arange(F) / (F - 1)) ** cfg.spacing_power
    frac[:-1] *= rng.uniform(0.9, 1.1, size=F - 1)  # jitter the spacing; the last frame is contact
    frac = np.clip(frac, 0.0, 1.0)
    if cfg.past_contact_frames:  # on along the same line beyond the goal, evenly to past_contact_mm
        K = cfg.past_contact_frames
        past = cfg.past_contact_mm * np.arange(1, K + 1) / K / np.linalg.norm(start - g)
        frac = np.r_[frac, -past]
    blobs: list[bytes] = []
    rec: dict[str, list[Any]] = {
        k: [] for k in ("d", "tip_p", "tip_R", "clearance", "tip_uv", "dense", "tip")
    }
    dense_rng, tip_rng = _goal_rngs(episode_seed)
    for s in frac:
        sim.insert_tool(g + s * (start - g))
        frame = sim.render()
        ok, buf = cv2.imencode(
            ".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality]
        )
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        blobs.append(buf.tobytes())
        st = sim.state
        rec["d"].append(st.R.T @ (g - st.p))
        rec["tip_p"].append(st.p.copy())
        rec["tip_R"].append(st.R.copy())
        rec["clearance"].append(sim.tip_clearance())
        rec["tip_uv"].append(sim.tip_pixel())
        if cfg.dense_goals:
            rec["dense"].append(_dense_row(sim, dense_rng, cfg, st.p, st.R))
        if cfg.tip_goals:
            rec["tip"].append(_tip_row(sim, tip_rng, st.p, st.R))
    offsets = np.cumsum([0] + [len(b) for b in blobs]).astype(np.int64)
    return {
        **(_goal_arrays(rec["dense"], "dense") if cfg.dense_goals else {}),
        **(_goal_arrays(rec["tip"], "tip_goal") if cfg.tip_goals else {}),
        "jpeg": np.frombuffer(b"".join(blobs), np.uint8),
        "offsets": offsets,
        "d": np.asarray(rec["d"], np.float32),
        "goal_uv": np.repeat(uv[None].astype(np.float32), len(frac), 0),
        "tip_p": np.asarray(rec["tip_p"]),
        "tip_R": np.asarray(rec["tip_R"]),
        "goal_p": g,
        "eye_center": sim.eye_center,
        "semi_axes": sim.semi_axes,
        "port": sim.port,
        "clearance": np.asarray(rec["clearance"], np.float32),
        "tip_uv": np.asarray(rec["tip_uv"], np.float32),
        "seeds": np.array([eye_seed, episode_seed, index], np.int64),
        "distractor": np.array(distractor),
    }


def _goal_rngs(episode_seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The dense goals' and the tip goals' random streams, each its own: the episode is unchanged."""
    return np.random.default_rng([episode_seed, 0xDE]), np.random.default_rng([episode_seed, 0x71])


def _dense_row(
    sim: Any, rng: np.random.Generator, cfg: CollectConfig, p: NDArray[np.float64], R: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One frame's dense goal pixels and their labels R^T (g − p), with the tip at p turned by R."""
    uv, g = dense_goals(sim, rng, cfg.dense_goals, cfg.dense_margin)
    return uv, (g - p) @ R


def _goal_arrays(
    rows: list[tuple[NDArray[np.float64], NDArray[np.float64]]], key: str
) -> dict[str, NDArray[Any]]:
    """Frames' goal rows (pixels, labels) as a shard's ``{key}_uv`` and ``{key}_d`` arrays."""
    return {
        f"{key}_uv": np.asarray([u for u, _ in rows], np.float32),
        f"{key}_d": np.asarray([d for _, d in rows], np.float32),
    }


def _tip_row(
    sim: Any, rng: np.random.Generator, p: NDArray[np.float64], R: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One frame's tip goal (``CollectConfig.tip_goals``): a pixel within ``TIP_GOAL_PX`` of the tip's, and
    its label R^T (g − p), g the retina point its ray meets behind the tip at p turned by R (NaN: none)."""
    a, r = rng.uniform(0, 2 * np.pi), TIP_GOAL_PX * np.sqrt(rng.uniform())
    q = sim.tip_pixel() + r * np.array([np.cos(a), np.sin(a)])
    return q, (sim.pixel_to_retina(q[None])[0] - p) @ R


def add_dense_goals(sim: Any, arrays: dict[str, NDArray[Any]], cfg: CollectConfig) -> dict[str, NDArray[Any]]:
    """The dense goals and tip goals ``cfg`` asks of an episode recorded without them, from its seeds and the
    tool's pose in each frame: geometry only, nothing rendered again. The same as collecting them with the
    episode."""
    dense = bool(cfg.dense_goals) and "dense_uv" not in arrays
    tip = cfg.tip_goals and "tip_goal_uv" not in arrays
    if not (dense or tip):
        return {}
    eye_seed, episode_seed, _ = (int(v) for v in arrays["seeds"])
    sim.reset(eye_seed, episode_seed, distractor=bool(arrays.get("distractor", False)))
    dense_rng, tip_rng = _goal_rngs(episode_seed)
    dense_rows, tip_rows = [], []
    for p, R in zip(arrays["tip_p"], arrays["tip_R"], strict=True):
        sim.set_tool_pose(p, R)
        if dense:
            dense_rows.append(_dense_row(sim, dense_rng, cfg, p, R))
        if tip:
            tip_rows.append(_tip_row(sim, tip_rng, p, R))
    return (_goal_arrays(dense_rows, "dense") if dense else {}) | (
        _goal_arrays(tip_rows, "tip_goal") if tip else {}
    )


def _todo(out: Path, index: int, cfg: CollectConfig) -> bool:
    """Episode ``index`` is still to record, or to give its dense goals or tip goals."""
    path = shard_path(out, index)
    if not path.exists():
        return True
    with np.load(path) as z:
        if cfg.tip_goals and "tip_goal_uv" not in z.files:
            return True
        if not cfg.dense_goals:
            return False
        if "dense_uv" not in z.files:
            return True
        k = int(z["dense_uv"].shape[1])
    if k != cfg.dense_goals:
        raise ValueError(f"{path} holds {k} dense goals a frame, not {cfg.dense_goals}: another DIR")
    return False


def shard_path(out: Path, index: int) -> Path:
    return out / f"ep-{index:06d}.npz"


def _write_episode(job: tuple[str | None, int, str, CollectConfig]) -> int:
    split, index, out, cfg = job
    path, sim = shard_path(Path(out), index), _worker_sim(cfg.sim_config())
    if path.exists():  # recorded before: only its dense goals or tip goals are added
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        arrays.update(add_dense_goals(sim, arrays, cfg))
    else:
        arrays = record_episode(sim, split, index, cfg)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)  # atomic: a shard is either whole or absent, so a resumed run skips it
    return index


def write_card(
    out: Path, split: str | None, cfg: CollectConfig, seconds: float | None = None
) -> dict[str, Any]:
    """Summarize the shards in ``out`` into ``card.json`` and return it."""
    shards = sorted(out.glob("ep-*.npz"))
    frames, eyes, size, near = 0, set(), 0, 0
    for p in shards:
        with np.load(p) as z:
            frames += len(z["offsets"]) - 1
            eyes.add(int(z["seeds"][0]))
            d = z["d"]
            near += int(np.sum(np.linalg.norm(d, axis=1) < 1.0))
        size += p.stat().st_size
    card = {
        "split": split,
        "episodes": len(shards),
        "frames": frames,
        "frames_tip_within_1mm": near,
        "eyes": len(eyes),
        "eye_seeds": sorted(eyes),
        # the split's seed range, or the eye seeds given
        "eye_seed_set": list(cfg.eye_seeds) or [EYE_SPLITS[str(split)].start, EYE_SPLITS[str(split)].stop],
        "bytes": size,
        "config": asdict(cfg),
        "format": "see sim/collect.py",
        "image": [480, 640, 3],
        "collect_seconds": seconds,
    }
    (out / "card.json").write_text(json.dumps(card, indent=1))
    return card


def collect(
    split: str | None,
    episodes: int,
    out: Path,
    workers: int = 1,
    cfg: CollectConfig | None = None,
    progress: bool = True,
    first: int = 0,
) -> dict[str, Any]:
    """Write episodes first..episodes−1 of ``split`` into ``out`` (skipping shards already there, but for
    the dense goals and tip goals ``cfg`` asks of any that lack them: those are added). A
    directory of other episodes (e.g. past contact) starts where the main one ends, so that no episode
    of the split is in both. With ``cfg.eye_seeds`` the eyes are those, and the split (None: the one
    they all belong to, if any) only names the collection."""
    cfg = cfg or CollectConfig()
    if cfg.eye_seeds and split is None:
        splits = {split_of(s) for s in cfg.eye_seeds}
        split = splits.pop() if len(splits) == 1 else None
    elif split not in EYE_SPLITS:
        raise ValueError(f"unknown split {split!r}")
    if not 0 <= first < episodes:
        raise ValueError(f"no episodes from {first} to {episodes}")
    out.mkdir(parents=True, exist_ok=True)
    card = out / "card.json"
    if card.exists() and any(out.glob("ep-*.npz")):  # shards do not record how frames were made: keep one
        had_cfg = json.loads(card.read_text()).get("config", {})
        dflt = CollectConfig().frame_making()  # a card without a setting was made at its default
        had = {k: had_cfg.get(k, v) for k, v in dflt.items()}
        had["render"] = asdict(RenderConfig.from_dict(had_cfg.get("render", {})))
        if had != cfg.frame_making():
            raise ValueError(f"{out} holds frames made with {had}, not {cfg.frame_making()}: another DIR")
    if not card.exists():  # a card from the start: a run cut short still says how its frames were made
        write_card(out, split, cfg)
    for stale in out.glob("*.tmp.npz"):
        stale.unlink()
    todo = [(split, i, str(out), cfg) for i in range(first, episodes) if _todo(out, i, cfg)]
    t0 = time.time()
    from tqdm import tqdm

    bar = tqdm(
        total=episodes - first,
        initial=episodes - first - len(todo),
        desc=f"collect {split}",
        unit="ep",
        disable=not progress,
    )
    if workers <= 1:
        for job in todo:
            _write_episode(job)
            bar.update()
    else:
        with mp.get_context("spawn").Pool(workers) as pool:  # spawn: each worker makes its own GL context
            for _ in pool.imap_unordered(_write_episode, todo):
                bar.update()
    bar.close()
    return write_card(out, split, cfg, time.time() - t0)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="retinav collect", description="collect expert demonstrations")
    ap.add_argument("--split", choices=sorted(EYE_SPLITS), help="the split's eyes (or --eye-seeds)")
    ap.add_argument("--eye-seeds", default=None, help="comma-separated eye seeds to draw the eyes from")
    ap.add_argument(
        "--eye-diameter-mm",
        type=float,
        default=None,
        help="every eye a sphere of this diameter (default: "
        "each eye's own size and shape, drawn from its seed)",
    )
    ap.add_argument("--episodes", type=int, required=True, help="up to this episode index (exclusive)")
    ap.add_argument("--first-episode", type=int, default=0, help="from this episode index")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--frames-per-episode", type=int, default=CollectConfig.frames_per_episode)
    d = RenderConfig()
    ap.add_argument("--msaa", type=int, default=d.samples, help="render MSAA samples (%(default)s)")
    ap.add_argument("--shadow-size", type=int, default=d.shadow_size, help="shadow map side (%(default)s)")
    ap.add_argument(
        "--shell-shadows",
        action=argparse.BooleanOptionalAction,
        default=d.shell_shadows,
        help="draw the retina into the shadow map (%(default)s; with it: slower, shadow acne)",
    )
    c = CollectConfig()
    ap.add_argument(
        "--past-contact-frames", type=int, default=c.past_contact_frames, help="frames past contact (0: none)"
    )
    ap.add_argument("--past-contact-mm", type=float, default=c.past_contact_mm, help="how far past contact")
    ap.add_argument(
        "--distractor-prob",
        type=float,
        default=c.distractor_prob,
        help="fraction of episodes with the forceps in view (%(default)s)",
    )
    ap.add_argument(
        "--dense-goals",
        type=int,
        default=c.dense_goals,
        help="more goal pixels per frame, over the visible retina, each labelled exactly (%(default)s)",
    )
    ap.add_argument(
        "--tip-goals",
        action=argparse.BooleanOptionalAction,
        default=c.tip_goals,
        help="one more goal per frame at the pixel the tip covers, labelled from its ray (%(default)s)",
    )
    a = ap.parse_args(argv)
    if (a.split is None) == (a.eye_seeds is None):
        ap.error("give one of --split and --eye-seeds")
    try:
        eyes = tuple(int(s) for s in a.eye_seeds.split(",")) if a.eye_seeds else ()
        cfg = CollectConfig(
            frames_per_episode=a.frames_per_episode,
            render=RenderConfig(shadow_size=a.shadow_size, samples=a.msaa, shell_shadows=a.shell_shadows),
            past_contact_frames=a.past_contact_frames,
            past_contact_mm=a.past_contact_mm,
            distractor_prob=a.distractor_prob,
            eye_seeds=eyes,
            eye_diameter_mm=a.eye_diameter_mm,
            dense_goals=a.dense_goals,
            tip_goals=a.tip_goals,
        )
    except ValueError as e:  # a setting out of range: say so as the other bad arguments are said
        ap.error(str(e))
    card = collect(a.split, a.episodes, a.out, a.workers, cfg, first=a.first_episode)
    print(json.dumps({k: v for k, v in card.items() if k != "eye_seeds"}))
    return 0
