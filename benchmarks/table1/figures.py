"""The benchmark's PNG figures (matplotlib, headless): targets and landings on the retina, the depth
error of navigate's goal estimates, the fitted sphere against the true one, the vessel path against
the retina."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from benchmarks.table1.config import BenchConfig  # noqa: E402


def bench_figures(
    cfg: BenchConfig,
    rows: dict[str, Any],
    images: dict[tuple[int, bool], NDArray[np.uint8]],
    out: Path,
) -> None:
    """The PNGs in ``out`` of the tasks ``rows`` holds (as ``runs`` collects them; near has none), over the
    frames of ``images``: (eye, forceps in view) → a frame of that eye with the needle removed."""

    def of(forceps: bool) -> dict[int, NDArray[np.uint8]]:
        return {eye: im for (eye, f), im in images.items() if f == forceps}

    for task in ("navigate", "distractor", "localized"):
        if task in rows:
            _landings(rows[task], of(task == "distractor"), out / f"{task}.png", task)
    if any(task in rows for task in ("navigate", "distractor")):
        _estimates(rows, out / "estimates.png", cfg.max_spread_mm)
    if "localize" in rows:
        _sphere(rows["localize"], out / "localize.png")
    if "vessel" in rows:
        _vessel(rows["vessel"], of(False), cfg.hover_mm, out / "vessel.png")


def _landings(
    rows: list[dict[str, Any]], images: dict[int, NDArray[np.uint8]], path: Path, title: str
) -> None:
    """One panel per eye: its targets and where the tip landed, a task that did not finish named at its
    target, so that an error's pattern over the image shows (an edge, a side, the port's direction)."""
    eyes = sorted({r["eye_seed"] for r in rows})
    fig, axs = plt.subplots(1, len(eyes), figsize=(4.2 * len(eyes), 3.6), squeeze=False)
    for ax, eye in zip(axs[0], eyes, strict=True):
        if eye in images:
            ax.imshow(images[eye])
        rs = [r for r in rows if r["eye_seed"] == eye]
        T = np.array([r["uv"] for r in rs])
        ax.scatter(T[:, 0], T[:, 1], s=30, marker="s", facecolors="none", edgecolors="white", label="target")
        L = np.array([r["landing_px"] for r in rs if r["status"] == "done"]).reshape(-1, 2)
        ax.scatter(L[:, 0], L[:, 1], s=8, marker="s", c="deepskyblue", label="landing")
        bad = [r for r in rs if r["status"] != "done"]
        for r in bad:
            ax.annotate(r["status"], r["uv"], color="red", fontsize=6)
        e = [np.linalg.norm(r["err"]) for r in rs if r["status"] == "done"]
        ax.set_title(f"eye {eye}: mean 3-D error {np.mean(e) if e else float('nan'):.3f} mm", fontsize=9)
        ax.axis("off")
    axs[0][0].legend(loc="lower left", fontsize=7)
    seen = "; forceps, lens and light as in each eye's first episode (each episode draws its own)"
    fig.suptitle(f"{title}: targets (white) and landings (blue){seen if title == 'distractor' else ''}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _estimates(rows: dict[str, Any], path: Path, max_spread_mm: float) -> None:
    """Depth error (world z) of every goal estimate of the navigations against the tip's distance to the
    goal: below zero the estimate lies inside the retina; hollow: over the uncertainty bound, not acted on."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for task, colour in (("navigate", "tab:blue"), ("distractor", "tab:orange")):
        E = np.array([e for r in rows.get(task, []) for e in r["estimates"]]).reshape(-1, 5)
        ok = E[:, 4] <= max_spread_mm
        x = np.maximum(E[:, 0], 1e-3)
        ax.scatter(x[ok], E[ok, 3], s=7, c=colour, label=f"{task} ({ok.sum()} within the bound)")
        ax.scatter(x[~ok], E[~ok, 3], s=7, facecolors="none", edgecolors=colour, alpha=0.6)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("tip to the true goal [mm] (log; below 0.001 drawn at 0.001)")
    ax.set_ylabel("estimate − truth, depth [mm]")
    ax.set_title("goal estimates of the navigations (negative: inside the retina)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _sphere(rows: list[dict[str, Any]], path: Path) -> None:
    """Each predicted retina point's distance from the true centre against its angle from the pole, with the
    true radius and the fitted sphere along the same directions: a residual plot that a 2-D projection of
    the cap would hide."""
    done = [r for r in rows if r["status"] == "done"]
    if not done:
        return
    fig, axs = plt.subplots(1, len(done), figsize=(4.2 * len(done), 3.8), squeeze=False)
    for ax, r in zip(axs[0], done, strict=True):
        res = r["result"]
        P = np.array(res["points"])
        inl = np.array(res["inlier_mask"], bool)
        c_true, r_true = np.array(r["true_centre"]), float(r["true_radius"])
        c_fit, r_fit = np.array(res["centre"]), float(res["radius"])
        d = P - c_true
        dist = np.linalg.norm(d, axis=1)
        u = d / dist[:, None]
        polar = np.degrees(np.arccos(np.clip(-u[:, 2], -1, 1)))
        delta = c_true - c_fit  # the fitted surface along u: |c_true + t u − c_fit| = r_fit
        b = -(u @ delta)
        t_fit = b + np.sqrt(np.maximum(b**2 - (delta @ delta - r_fit**2), 0.0))
        o = np.argsort(polar)
        ax.plot(polar[o], t_fit[o], "m--", lw=1.2, label="fitted sphere")
        ax.axhline(r_true, color="g", lw=2, alpha=0.6, label="true retina")
        ax.scatter(polar[inl], dist[inl], s=10, c="b", label="predicted points (inliers)")
        ax.scatter(polar[~inl], dist[~inl], s=14, c="r", marker="x", label="outliers")
        anchor = res.get("port_anchor")
        if anchor is not None:  # the sclera port, far round the wall, and the fitted surface in its direction
            a = np.asarray(anchor["point"]) - c_true
            ua = a / np.linalg.norm(a)
            ba = -(ua @ delta)
            ta = ba + np.sqrt(max(ba**2 - (delta @ delta - r_fit**2), 0.0))
            pa = float(np.degrees(np.arccos(np.clip(-ua[2], -1, 1))))
            used = "anchor" if anchor["used"] else "not used"
            ax.scatter([pa], [np.linalg.norm(a)], s=80, c="k", marker="*", label=f"sclera port ({used})")
            ax.scatter([pa], [ta], s=30, c="m", marker="o", label="fitted sphere there")
        err = np.array(r["centre_err"])
        ax.set_title(
            f"eye {r['eye_seed']}: centre err {np.abs(err).max():.3f}, radius err {r['radius_err']:+.3f} mm",
            fontsize=8,
        )
        span = max(0.25, 1.2 * float(np.abs(dist - r_true).max()))
        ax.set_ylim(r_true - span, r_true + span)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_xlabel("angle from the pole [deg]")
        ax.set_ylabel("distance from the true centre [mm]")
    axs[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _vessel(
    rows: list[dict[str, Any]], images: dict[int, NDArray[np.uint8]], hover: float, path: Path
) -> None:
    """The first finished vessel flight: its path over the frame, and the true clearance to the retina
    against the hover height over the whole task and over the flight alone."""
    done = [r for r in rows if r["status"] == "done"]
    if not done:
        return
    r = done[0]
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.2))
    if r["eye_seed"] in images:
        axs[0].imshow(images[r["eye_seed"]])
    P = np.array(r["path_px"])
    W = np.array(r["uv"])
    k = r["path_start"]  # before it: a survey (when the eye was not localized) and the approach
    if k > 1:
        axs[0].plot(P[:k, 0], P[:k, 1], "w-", lw=0.5, alpha=0.6, label="survey and approach")
    axs[0].plot(P[k - 1 :, 0], P[k - 1 :, 1], "c-", lw=1.5, label="vessel flight")
    axs[0].scatter(
        W[:, 0], W[:, 1], s=40, marker="o", facecolors="none", edgecolors="yellow", label="waypoints"
    )
    axs[0].legend(fontsize=7)
    axs[0].axis("off")
    axs[0].set_title(f"eye {r['eye_seed']}: vessel waypoints and the flown path", fontsize=9)
    c = np.array(r["clearance"])
    t = np.arange(len(c)) * 0.01
    for ax, sl, title in ((axs[1], slice(None), "the whole task"), (axs[2], slice(k, None), "the flight")):
        ax.plot(t[sl], c[sl], "b-", label="true clearance to the retina")
        ax.axhline(hover, color="g", ls="--", label=f"hover {hover} mm")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("mm")
        ax.set_title(title, fontsize=9)
    axs[1].axvline(k * 0.01, color="k", ls=":", label="flight starts")
    axs[1].set_ylim(0, max(1.0, hover * 3))
    axs[2].set_ylim(0, hover * 2)
    axs[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
