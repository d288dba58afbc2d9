"""The benchmark's output: bench.json (the figures and the run's config), rows.json (every target's and
eye's row, for figures and later analysis) and BENCH.md, the paper's Table 1 beside ours. Only
``write_outputs`` touches the disk; the rest are pure, so that a report can be checked against a known
bench dict."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from autonomy.robot import EyeMotion, RobotGiven
from autonomy.tasks import TaskConfig
from benchmarks.table1.config import BenchConfig
from benchmarks.table1.targets import FAR_PX, NEAR_PX, NEAR_START_MM
from sim.config import SimConfig

# as BENCH.md lists them
TASK_ORDER = (
    "navigate",
    "distractor",
    "near",
    "far",
    "localized",
    "localize",
    "worked",
    "frame_localize",
    "vessel",
)
PAPER: dict[str, dict[str, Any]] = {  # Table 1 of the paper (phantom experiments), mm and pixels
    "navigate": {"x": (0.072, 1.8), "y": (0.130, 3.26), "sclera": 0.704},
    "distractor": {"x": (0.089, 2.24), "y": (0.118, 2.94), "sclera": 0.613},
    "localize": {"x": 0.53, "y": 0.084, "z": 0.292, "radius": 0.152},
    "vessel": {"x": 0.002, "y": 0.003, "z": 0.006, "sclera": 0.059},
}


def config_record(
    cfg: BenchConfig, sim: SimConfig, given: RobotGiven, threads: int | None, tasks: TaskConfig
) -> dict[str, Any]:
    """bench.json's ``config``: what the run was asked, and what it resolved (the render the perception
    needs, the eyes, what the robot was given, the network's threads, the tasks' whole config), so that a
    run can be repeated from it."""
    motion = dataclasses.asdict(EyeMotion()) if cfg.moving_eye else None
    return {
        "perception": cfg.perception,
        "checkpoint": str(cfg.checkpoint) if cfg.perception == "net" else None,
        "threads": threads,
        "render": dataclasses.asdict(sim.render),
        "eye_seeds": list(cfg.eye_seeds),
        "eye_diameter_mm": cfg.eye_diameter_mm,
        # each eye's size, shape and wall, drawn from its seed (None: every eye the sphere of eye_diameter_mm)
        "anatomy": None if sim.anatomy is None else dataclasses.asdict(sim.anatomy),
        "robot": {
            "calibration": "nominal",  # the lens's design values, not the episode's lens
            **dataclasses.asdict(given),
            "wall_mm": list(sim.anatomy.wall_mm) if sim.anatomy else sim.eye.wall_mm,
            "eye_motion": motion,
        },
        "points": cfg.points,
        "moving_eye": motion,
        "hover_mm": cfg.hover_mm,
        "max_spread_mm": cfg.max_spread_mm,
        "task_set": dict(cfg.task_set),
        "tasks": list(cfg.tasks),
        "task_config": _jsonable(dataclasses.asdict(tasks)),
    }


def write_outputs(out: Path, bench: dict[str, Any], rows: dict[str, Any]) -> None:
    """bench.json, rows.json and BENCH.md in ``out`` (made if missing)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(bench, indent=2, allow_nan=True))
    (out / "rows.json").write_text(json.dumps(rows))
    (out / "BENCH.md").write_text(bench_markdown(bench))


def _jsonable(x: Any) -> Any:
    """Tuples as lists, through dicts and lists, as json would write them."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def bench_markdown(b: dict[str, Any]) -> str:
    """BENCH.md from a bench dict (bench.json's content): the paper's Table 1 and ours side by side, then
    what the paper's table has no row for. A task the run left out shows as dashes in the table."""

    def f(x: Any, nd: int = 4) -> str:
        return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"

    def fit_cell(loc: dict[str, Any]) -> str:  # a localization's centre and radius errors
        centre = " / ".join(f(loc["center_error_mm"][ax], 3) for ax in "xyz")
        return f"centre {centre} mm, radius {f(loc['radius_error_mm'], 3)} mm"

    d, robot = b["config"]["eye_diameter_mm"], b["config"].get("robot") or {}
    eyes = "each its own size and shape" if d is None else f"spheres of {d} mm"
    lines = [
        "# RetiNav benchmark: the paper's Table 1 and ours",
        "",
        f"Perception: **{b['config']['perception']}**; eyes {b['config']['eye_seeds']} "
        f"({eyes}); moving eye: {bool(b['config']['moving_eye'])}; "
        f"the robot given the nominal calibration, the port registered with {robot.get('port_rms_mm')} mm "
        f"RMS error, its motion sensed {robot.get('port_delay_s')} s late; sclera errors against the true "
        "port; "
        f"uncertainty bound {b['config']['max_spread_mm']} mm; task settings changed: "
        f"{b['config'].get('task_set') or 'none'}. "
        "Paper numbers are its phantom experiments (Table 1); ours are simulation on held-out eyes. "
        "Errors are mean absolute per axis (z = depth along the optical axis, which the paper does not "
        "report).",
        "",
        "| error | paper nav | ours nav | paper distractor | ours distractor | paper localize "
        "| ours localize | paper vessel | ours vessel |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    nav, dis = b.get("navigate", {}), b.get("distractor", {})
    lzd = b.get("localized", {})
    loc, ves = b.get("localize", {}), b.get("vessel", {})
    ell = loc.get("ellipsoid")

    def paired(vs: dict[str, Any]) -> str:  # the distractor against navigation, on the targets both landed
        if not vs.get("n"):
            return ""
        xyz = lambda key, nd=4: " / ".join(f(vs[key][ax], nd) for ax in "xyz")  # noqa: E731
        interval = " / ".join("–".join(f(v, 2) for v in vs["ratio_90"][ax]) for ax in "xyz")
        return (
            f"; on the {vs['n']} targets both landed, x / y / z mean {xyz('other_mm')} mm against "
            f"navigation's {xyz('base_mm')} (ratio {xyz('ratio', 2)}; 90 % bootstrap interval {interval})"
        )

    def nav_cell(s: dict[str, Any], ax: str) -> str:
        if not s:
            return "—"
        mm = s[f"{ax}_error_mm"]["mean"]
        px = s["xy_px"][ax] if ax in ("x", "y") else None
        return f"{f(mm)}" + (f", {f(px, 2)} px" if px is not None else "")

    for ax in ("x", "y", "z"):
        pn = PAPER["navigate"].get(ax)
        pdx = PAPER["distractor"].get(ax)
        lines.append(
            f"| {ax} | {f'{pn[0]}, {pn[1]} px' if pn else 'NA'} | {nav_cell(nav, ax)} | "
            f"{f'{pdx[0]}, {pdx[1]} px' if pdx else 'NA'} | {nav_cell(dis, ax)} | {PAPER['localize'][ax]} | "
            f"{f(loc.get('center_error_mm', {}).get(ax))} | {PAPER['vessel'][ax]} | "
            f"{f(ves.get('tracking_error_mm', {}).get(ax), 4)} |"
        )
    lines.append(
        f"| sclera (mean) | {PAPER['navigate']['sclera']} | "
        f"{f(nav.get('sclera_error_mm', {}).get('mean'), 4)} | "
        f"{PAPER['distractor']['sclera']} | {f(dis.get('sclera_error_mm', {}).get('mean'), 4)} | NA | NA | "
        f"{PAPER['vessel']['sclera']} | {f(ves.get('sclera_error_mm', {}).get('mean'), 4)} |"
    )
    lines.append(
        f"| radius | NA | NA | NA | NA | {PAPER['localize']['radius']} | {f(loc.get('radius_error_mm'))} "
        "| NA | NA |"
    )
    t = b["timing"]
    lines += [
        "",
        "Beyond the paper's table:",
        "",
        f"- navigation: 3-D error mean {f(nav.get('err3d_mm', {}).get('mean'))} mm, p95 "
        f"{f(nav.get('err3d_mm', {}).get('p95'))}, max {f(nav.get('err3d_mm', {}).get('max'))}; "
        f"max penetration {f(nav.get('penetration_mm', {}).get('max'), 4)} mm; success rate "
        f"{f(nav.get('success_rate'), 2)}; sclera max {f(nav.get('sclera_error_mm', {}).get('max'), 4)} mm",
        f"- distractor (navigation's episodes, the forceps added): 3-D error mean "
        f"{f(dis.get('err3d_mm', {}).get('mean'))} mm; max penetration "
        f"{f(dis.get('penetration_mm', {}).get('max'), 4)} mm; success rate {f(dis.get('success_rate'), 2)}"
        + paired(dis.get("vs_navigate", {})),
        *(
            f"- {where} ({px:g} px from it, the tip {NEAR_START_MM:g} mm up, as at the service): flown "
            f"{t.get('done', '—')} of {t.get('n', '—')}; x / y / z mean "
            + " / ".join(f(t.get(f"{ax}_error_mm", {}).get("mean")) for ax in "xyz")
            + f" mm; max penetration {f(t.get('penetration_mm', {}).get('max'), 4)} mm; success rate "
            f"{f(t.get('success_rate'), 2)}"
            for where, px, t in (
                ("near the tip", NEAR_PX, b.get("near", {})),
                ("across the image from the tip", FAR_PX, b.get("far", {})),
            )
        ),
        f"- navigation on an eye localized first (the service's flow; the grid's targets and starts): flown "
        f"{lzd.get('done', '—')} of {lzd.get('n', '—')}; x / y / z mean "
        + " / ".join(f(lzd.get(f"{ax}_error_mm", {}).get("mean")) for ax in "xyz")
        + f" mm; max penetration {f(lzd.get('penetration_mm', {}).get('max'), 4)} mm; success rate "
        f"{f(lzd.get('success_rate'), 2)}",
        "- navigate's goal estimates within the uncertainty bound, depth error by the tip's distance to the "
        "goal, mean abs / mean signed (negative: inside the retina): "
        + "; ".join(
            f"{x['from_mm']:g}–{'∞' if x['to_mm'] is None else format(x['to_mm'], 'g')} mm: "
            f"{f(x['z_abs_mm'], 3)} / {f(x['z_signed_mm'], 3)} (n {x['n']})"
            for x in nav.get("estimates_by_distance", [])
        ),
        f"- localization: {loc.get('done', 0)} of {loc.get('n', 0)} done; "
        + (
            "each from one frame (no survey)"
            if loc.get("closest_mm") is None
            else f"the surveys came within {f(loc['closest_mm'], 3)} mm of the retina, max penetration "
            f"{f(loc.get('penetration_mm', {}).get('max'), 4)} mm; their points' depth bias (station / "
            "round it) after the perception's look bias "
            + " / ".join(f(v, 3) for v in loc.get("look_bias_mm", {}).get("applied", []))
            + " mm was taken off: "
            + " / ".join(f(v, 3) for v in (loc.get("look_bias_mm", {}).get("residual") or []))
            + " mm"
        )
        + (
            "; the sphere against the true retina the camera sees: "
            f"{f(loc['surface_error_mm']['mean'], 3)} mm mean, {f(loc['surface_error_mm']['max'], 3)} max"
            if loc.get("surface_error_mm")
            else ""
        )
        + (
            "; not anchored at the sclera port"
            if not loc.get("port_anchor")
            else f"; anchored at the sclera port in {loc['port_anchor']['used']} of {loc.get('done', 0)}, "
            f"which moved the fitted retina where its points lie by at most "
            f"{f(loc['port_anchor']['bend_mm_max'], 3)} mm"
        )
        + (
            f"; the ellipsoid fitted beside the sphere to the same points ({ell['fitted']} of "
            f"{loc.get('done', 0)} fits): centre "
            + " / ".join(f(ell["center_error_mm"][ax], 3) for ax in "xyz")
            + f" mm, semi-axes {f(ell['radii_error_mm']['mean'], 3)} mm mean, "
            f"{f(ell['radii_error_mm']['max'], 3)} max (unused: the tasks fly on the sphere)"
            if ell
            else ""
        ),
        *(
            [
                f"- localize after ten clicks across the image in a row (the clicks: landed "
                f"{wk['clicks']['landed']} of {wk['clicks']['n']}, x / y / z mean "
                + " / ".join(f(wk["clicks"]["err_mm"][ax], 3) for ax in "xyz")
                + f" mm, deepest {f(wk['clicks']['deepest_mm'], 3)} mm in): {wk['done']} of {wk['n']} done, "
                f"{f(wk['stations_known'], 0)} of the survey's stations already known (median); "
                f"{fit_cell(wk)}; time {f(wk['time_s']['median'], 1)} / {f(wk['time_s']['p95'], 1)} s "
                "median / p95"
            ]
            if (wk := b.get("worked"))
            else []
        ),
        *(
            [
                f"- the paper's one-frame localization (every pixel of one frame's grid, however uncertain, "
                f"no survey): {fl['done']} of {fl['n']} done; {fit_cell(fl)}; compute "
                f"{f(fl['compute_s']['median'], 2)} s median"
            ]
            if (fl := b.get("frame_localize"))
            else []
        ),
        "- vessel: the table's tracking error is the tip's at each waypoint against the true hover point "
        "there; against the plan's waypoint (the paper's trajectory tracking) it is x / y / z "
        + " / ".join(f(ves.get("plan_tracking_error_mm", {}).get(ax), 5) for ax in "xyz")
        + f" mm; hover error vs the true retina mean "
        f"{f(ves.get('hover_error_mm', {}).get('mean'), 4)} mm, "
        "max "
        f"{f(ves.get('hover_error_mm', {}).get('max'), 4)} mm; max penetration "
        f"{f(ves.get('penetration_mm', {}).get('max'), 4)} mm",
        f"- timing (medians): predict {f(t['predict_ms'], 1)} ms, plan {f(t['plan_ms'], 2)} ms, "
        f"perceive+plan loop {f(t['loop_hz'], 1)} Hz (planner {f(t['planner_hz'], 0)} Hz, perception "
        f"{f(t['perception_hz'], 1)} Hz); "
        f"render {f(t['render_ms'], 1)} ms",
        "- time from the click to rest of the tasks that finished, median / p95 (robot time; in brackets the "
        "perception's and planner's wall time in the task): "
        + "; ".join(
            f"{task} {f(b[task]['time_s']['median'], 1)} / {f(b[task]['time_s']['p95'], 1)} s "
            f"[{f(b[task]['compute_s']['median'], 1)} / {f(b[task]['compute_s']['p95'], 1)}]"
            for task in TASK_ORDER
            if "time_s" in b.get(task, {})
        ),
        "- the needle's shadow meeting the tip (landings whose contact height it fitted; that height's error "
        "against the true goal, signed median and |error| mean / p95): "
        + (
            "; ".join(
                f"{task} {sh['fitted']} of {sh['landings']}, {f(sh['median_mm'], 3)} and "
                f"{f(sh['abs_err_mm']['mean'], 3)} / {f(sh['abs_err_mm']['p95'], 3)} mm"
                for task in TASK_ORDER
                if (sh := b.get(task, {}).get("shadow"))
            )
            or "none"
        ),
        "- refused or failed, by reason (the commonest three of each task): "
        + (
            "; ".join(
                f"{task}: " + ", ".join(f"{n}× {why}" for why, n in list(b[task]["refusals"].items())[:3])
                for task in TASK_ORDER
                if b.get(task, {}).get("refusals")
            )
            or "none"
        ),
        "",
    ]
    return "\n".join(lines)
