"""Localize: fit the retina's sphere to predictions across it, from one frame or from a survey.

From one frame the grid's predictions that are certain enough are fitted. Where too few are, the tool
surveys the retina, as the paper's localization takes "multiple surgical images": it hovers over each
station in turn (nearest next, flown as navigate is), drops to look at the station and a patch of pixels
round it from nearer, where the network is sharp, hops on from there, and at the end flies back to where it
began. The sphere's fit is anchored at the sclera port as the robot registered it, on the wall's outer
surface a wall's thickness (unknown per eye: the adult mean, with its spread) outside the retina: seen only
over the fundus, the points fix the retina's depth there but hardly its curvature. An ellipsoid is fitted
beside it and recorded.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from autonomy.calibration import fit_correction
from autonomy.tasks import working
from autonomy.tasks.known import KnownRetina
from autonomy.tasks.navigate import Navigation
from autonomy.tasks.records import TaskRecord, TaskRefused
from planning.fitting import fit_ellipsoid, fit_sphere_ransac
from planning.lie import Array

if TYPE_CHECKING:
    from autonomy.tasks.runner import TaskRunner


def image_grid(run: TaskRunner, counts: tuple[int, int], margin: float) -> Array:
    """(K, 2) pixels of a (columns, rows) grid inside ``margin`` of the camera's frame, row by row."""
    h, w = run.robot.camera().image.shape[:2]
    us = np.linspace(margin * w, (1 - margin) * w, counts[0])
    vs = np.linspace(margin * h, (1 - margin) * h, counts[1])
    return np.array([(u, v) for v in vs for u in us]).reshape(-1, 2)


def survey(run: TaskRunner, rec: TaskRecord, stations: Array) -> dict[str, Any]:
    """Hover over each station pixel in turn, the nearest to the tip's image next, drop to look at it
    and a patch round it from nearer, and hop on from there; then fly back to where the survey began. The
    hops join rests and looks inside the eye, whose ball is convex: none passes nearer the retina than the
    points at its ends. A station refused (its estimate too uncertain even close in, the goal drifting, a
    plan over a limit) is skipped with the tool at rest, and retried once, after the others, from another
    rest; a fault ends the task.
    Its rests include those the work before it left known (``KnownRetina.rests``): after work the tool
    may be near the retina, where the network is not sharp, and it sets out from the rest nearest.
    Its certain points are kept with the known retina (``run.known_retina``), each with its pixel as it was
    seen. Returns each station's retina estimate (None where refused) and the visits."""
    cfg, robot = run.cfg, run.robot
    start = robot.state()[0:3].copy()
    port0 = robot.sclera_point().copy()
    # a survey begun on a fresh eye may close in on its first station from where the tool was brought;
    # one begun after work starts near the retina, where stages toward vague estimates went 0.14–2.9 mm in
    first_stages = 0 if len(run.known_retina()) else cfg.localize.survey_first_stages

    def moved() -> Array:  # how far the eye has moved since the survey began: the port rides on it
        return robot.sclera_point() - port0

    h, w = robot.camera().image.shape[:2]
    turns = 2 * np.pi * np.arange(cfg.localize.survey_patch_dirs) / max(cfg.localize.survey_patch_dirs, 1)
    ring = cfg.localize.survey_patch_px * np.stack([np.cos(turns), np.sin(turns)], 1)
    patch = np.vstack([np.zeros((1, 2)), np.round(ring, 9)])  # (1 + dirs, 2): the station first
    retina: list[list[float] | None] = [None] * len(stations)
    visits: list[dict[str, Any]] = []
    todo, again = list(range(len(stations))), list[int]()  # this pass's stations; the refused, to retry
    retry = False  # the second pass: the refused, each once more
    # (pixel, tip in the eye's frame at the start) of each rest: those the work before left known first
    known = run.known_retina()
    been = [(uv, r) for uv, r in zip(known.rest_pixels, known.rests_now(port0), strict=True)]
    at, tried = -1, dict[int, int]()  # the rest the tool is at (-1: none); each station's first rest
    while todo or again:
        if not todo:
            todo, again, retry = again, [], True
        here = run.project(robot.state()[None, 0:3])[0]
        i = min(todo, key=lambda j: float(np.linalg.norm(stations[j] - here)))
        todo.remove(i)
        run.check_stop()
        # set out from the station's rest nearest this one (a hop from far off would be too uncertain
        # to fly), flying there between rests already made, inside the eye; a retry, from another
        # rest (the shaft lies elsewhere, the view differs)
        rests = [k for k in range(len(been)) if not (retry and k == tried[i])]
        if retry and not rests:
            continue
        if rests:
            k = min(rests, key=lambda k: float(np.linalg.norm(stations[i] - been[k][0])))
            nearer = np.linalg.norm(stations[i] - been[k][0]) < np.linalg.norm(stations[i] - here) - 1.0
            if k != at and (retry or nearer):
                run.fly_to(rec, been[k][1] + moved())
                at = k
        tried.setdefault(i, at)
        visit: dict[str, Any] = {"station": i, "uv": stations[i].tolist(), "retry": retry}
        visits.append(visit)
        try:
            # from the start: a descent, to the first station only (staged on one station after another
            # while none was flown, the tool walked 20 mm through the retina)
            stages = first_stages if len(visits) == 1 else 0
            out = Navigation(run, rec, stations[i][None], cfg.localize.survey_hover_mm, stages).run()
        except TaskRefused as e:
            robot.hold()
            visit.update(status="refused", reason=str(e))
            if at >= 0 and np.linalg.norm(robot.state()[0:3] - moved() - been[at][1]) > 1e-6:
                at = -1  # stopped in flight, between rests
            if not retry:
                again.append(i)
            continue
        at, rest = len(been), robot.state()[0:3].copy()
        been.append((stations[i], rest - moved()))
        known.add_rest(rest, stations[i], robot.sclera_point().copy())
        # look from nearer: straight down to ``survey_look_mm`` above the estimate made from the hover
        # (near the goal the network errs ~0.1 mm, well inside the drop); the next hop leaves from there, the
        # tool counted at this rest (``at``) above it
        look = np.asarray(out["goal"]) + np.array([0.0, 0.0, cfg.localize.survey_look_mm])
        if look[2] < rest[2]:
            run.fly_to(rec, look)
        uv = np.asarray(out["goal_uv"]) + patch
        keep = (uv >= 0).all(1) & (uv[:, 0] < w) & (uv[:, 1] < h) & ~run.on_the_needle(uv)[0]
        # the station stays first, whatever the mask says: the tip hovers over it, so it is not hidden,
        # and a calibration not yet refined may put the shaft's image a few pixels onto it
        keep[0] = True
        uv = uv[keep]
        est = run.perceive(rec, uv)
        run.check_fresh(est)
        # the perception's look is biased in depth (the network's: too shallow), the station under the
        # tip otherwise than the pixels beside it
        beside = np.any(uv != np.asarray(out["goal_uv"]), axis=1)
        world = est.world - np.outer(np.asarray(run.perception.look_bias_mm)[beside.astype(int)], [0, 0, 1])
        ok, back = run.certain(est), moved()  # on a moving eye: all in the eye's frame at the start
        known.add(world[ok], uv[ok], robot.sclera_point().copy(), "survey")
        seen = (world[0] if ok[0] else np.asarray(out["goal"])) - back  # the station, from nearest
        retina[i] = seen.tolist()
        # looked_uv: the station's pixel as the look saw it (the click follows the port the robot senses)
        visit.update(
            status="done", points=int(ok.sum()), tip=out["tip"], retina=retina[i], looked_uv=uv[0].tolist()
        )
    run.fly_to(rec, start + moved())
    now = moved()  # … and back to where the eye is now
    retina = [None if q is None else (np.asarray(q) + now).tolist() for q in retina]
    return {"retina": retina, "visits": visits}


def calibrate(run: TaskRunner, seen: Array) -> dict[str, Any]:
    """Refine the camera's calibration from the points (K, 5: pixel, point) as they were seen: the runner
    projects through the correction for the rest of the episode (``autonomy.calibration``). A fit from too
    few, too clustered or too scattered points leaves the calibration as it was."""
    h, w = run.robot.camera().image.shape[:2]
    centre = ((w - 1) / 2.0, (h - 1) / 2.0)
    fit = fit_correction(run.robot.project(seen[:, 2:5]), seen[:, 0:2], centre, w / 2.0, run.cfg.calibration)
    if fit is None:
        return {"used": False, "points": len(seen)}
    run.correction = (run.robot.episode, fit)
    at = fit.apply(np.array([centre]))[0] - np.asarray(centre)
    return {
        "used": True,
        "points": fit.points,
        "rms_px": fit.rms_px,
        "centre_shift_px": at.tolist(),  # where the nominal calibration's image centre moved
        "rotation_deg": float(np.degrees(fit.rotation)),
        "scale": fit.scale,
        "params": list(fit.params),
    }


def unknown(run: TaskRunner, stations: Array, known: KnownRetina) -> Array:
    """Which station pixels (K, 2) have no known retina point, where the eye has them now, nearer than half
    the stations' spacing in the image: the survey flies only to these."""
    if not len(known):
        return np.ones(len(stations), bool)
    h, w = run.robot.camera().image.shape[:2]
    counts, margin = np.asarray(run.cfg.localize.survey_grid, float), run.cfg.localize.survey_margin
    spacing = float(np.min((1 - 2 * margin) * np.array([w, h]) / np.maximum(counts - 1, 1)))
    seen = run.project(known.now(run.robot.sclera_point()))
    near = np.linalg.norm(stations[:, None, :] - seen[None, :, :], axis=2).min(1)
    return np.asarray(near > spacing / 2)


def localize(run: TaskRunner, rec: TaskRecord, extra: Array | None = None) -> dict[str, Any]:
    """Fit the retina's sphere to the grid's predictions from this frame, or, too few of them certain or
    retina points already known (``known.py``), to the known points after surveying the ``survey_grid``
    stations where none is known yet. ``extra`` pixels (a vessel's waypoints) are surveyed
    too, after the grid's: their retina estimates come last in the result's ``survey.retina``."""
    cfg = run.cfg
    working.lift_off(run, rec)
    known = run.known_retina()
    reused = known.counts()
    uv = run.grid_pixels()
    est = run.perceive(rec, uv)
    run.check_fresh(est)
    # points the network is unsure of are left out of the fit (the oracle's spread is 0)
    ok = run.certain(est)
    here = run.robot.sclera_point()
    pts, pix = np.vstack([est.world[ok], known.now(here)]), np.vstack([uv[ok], known.pixels])
    seen = np.vstack([np.hstack([uv[ok], est.world[ok]]), known.seen()])
    surveyed: dict[str, Any] | None = None
    grid: Array | None = None  # the survey's stations, where one frame is not enough
    todo = 0  # the survey's stations where no point was known
    what = f"{int(ok.sum())} of {len(uv)} grid pixels predicted within a spread of "
    what += f"{cfg.guards.max_spread_mm} mm, {len(known)} retina points known"
    # with retina points known, a frame's blunter points are not mixed in: the survey fills in sharply
    # where none is known (near the retina after a landing most of a frame's grid is certain, and depth
    # errors of up to a millimetre there spoiled the fit); a frame as sharp as a landing's look still is
    sharp = bool(ok.any()) and float(np.max(est.spread[ok])) <= cfg.landing.land_spread_mm
    few = ok.sum() < cfg.localize.survey_min_points or (len(known) > 0 and not sharp)
    if few and min(cfg.localize.survey_grid) > 0:
        grid = image_grid(run, cfg.localize.survey_grid, cfg.localize.survey_margin)
        open_ = unknown(run, grid, known)
        stations, todo = grid[open_], int(open_.sum())
        if extra is not None:
            stations = np.vstack([stations, extra])
        if len(stations):
            surveyed = survey(run, rec, stations)
        flown = 0 if surveyed is None else sum(v["status"] == "done" for v in surveyed["visits"])
        pts, pix, seen = known.now(run.robot.sclera_point()), known.pixels, known.seen()
        what = f"surveyed {flown} of {len(stations)} stations ({len(grid) - todo} of {len(grid)} already "
        what += f"known): {len(pts)} points certain"
        done = {v["station"] for v in (surveyed or {}).get("visits", []) if v["status"] == "done"}
        covered = len(grid) - todo + sum(i < todo for i in done)  # the grid's stations come first
        if 2 * covered < len(grid):  # the known points alone, bunched where the work went, fix no eye
            raise TaskRefused(
                f"the survey covered {covered} of {len(grid)} stations ({what}): too little of the retina to "
                "fit; not localized (retract the tool and localize again)"
            )
    t0 = time.perf_counter()
    port = run.robot.sclera_point().copy()  # where the port is now, as are the points
    anchor = run.port_anchor(port)
    try:
        sphere = fit_sphere_ransac(pts, cfg.localize.ransac, anchor)
    except ValueError as e:
        raise TaskRefused(f"no sphere fits the predicted retina points ({what}): {e}") from e
    try:  # beside the sphere, which the tasks fly on; a failure is recorded, not a refusal
        fit = fit_ellipsoid(pts, run.cfg.localize.ransac)
        ell: dict[str, Any] = {
            "centre": fit.centre.tolist(),
            "radii": fit.radii.tolist(),
            "axes": fit.axes.tolist(),  # the radii's directions, as columns
            "rms_mm": fit.rms_mm,
        }
    except ValueError as e:
        ell = {"error": str(e)}
    rec.timings["fit_ms"] = [1e3 * (time.perf_counter() - t0)]
    lo, hi = run.cfg.localize.radius_range_mm
    if not lo <= sphere.radius <= hi:
        raise TaskRefused(f"fitted eye radius {sphere.radius:.2f} mm is outside {lo}–{hi} mm: not used")
    run.eye, run.eye_episode = sphere, run.robot.episode
    run.eye_port = port  # where the port was when the eye was fitted
    calibration = calibrate(run, seen)
    out: dict[str, Any] = {
        "centre": sphere.centre.tolist(),
        "radius": sphere.radius,
        "rms_mm": sphere.rms_mm,
        "inliers": int(sphere.inliers.sum()),
        "points": pts.tolist(),
        "pixels": pix.tolist(),
        "inlier_mask": sphere.inliers.tolist(),
        "frame_id": est.frame_id,
        "calibration": calibration,
    }
    if sphere.anchor_residual_mm is not None:  # the port, its signed distance off the retina less its
        # wall, and how far it moved the fitted retina where the points lie
        out["port_anchor"] = {
            "used": sphere.anchored,
            "point": port.tolist(),
            "residual_mm": float(sphere.anchor_residual_mm[0]),
            "bend_mm": sphere.anchor_bend_mm,
        }
    if surveyed is not None:
        out["survey"] = {"retina": surveyed["retina"], "visits": surveyed["visits"]}
    # what was known before it, by source, and how many survey stations it left unflown for that
    out["known"] = {"reused": reused, "stations_known": len(grid) - todo if grid is not None else 0}
    out["ellipsoid"] = ell
    loc = cfg.localize
    known.refit(port, loc.ransac, anchor, loc.radius_range_mm, cfg.known)  # the running sphere, as Localize
    return out
