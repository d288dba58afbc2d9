"""Navigate from anywhere: a click whose first estimate is too uncertain to fly on is reached by guarded
transit, then landed on as navigate lands.

The network is sharp near the tip (beneath it, where its shadow falls, and a short way ahead) and blunt far
off. So the tool hops: each hop looks ``step_px`` ahead of the tip's image toward the clicked pixel, flies
to ``hover_mm`` above the retina point it sees there (a hover navigation: its estimates fused, its plan
validated) and rests. The last hop rests over the clicked point itself, and the landing descends from
there, beneath the tip. The hops join rests inside the eye, whose ball is convex: no hop passes nearer the
retina than the rests at its ends. A hop whose point is too uncertain is tried at half the step, and at
the last as a descent onto the point beneath the tip, and where that too is refused, once more from the
known rest (a hop's or a survey station's, ``KnownRetina.rests``) that looked nearest the click, where
the network was sharp; no hop closes in on an uncertain estimate (an estimate confidently too deep, the
forceps in view, staged the tool 0.49 mm into the retina); a way the shaft hides is turned off it. A
localized eye needs no transit (the sphere carries the flight).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from autonomy.perception import Estimate
from autonomy.tasks import working
from autonomy.tasks.navigate import Navigation, RidingPixels
from autonomy.tasks.records import TaskRecord, TaskRefused
from planning.lie import Array

if TYPE_CHECKING:
    from autonomy.tasks.runner import PointTracker, TaskRunner

TURNS_DEG = (0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0)  # ways tried, off the straight one to the goal
EDGE_PX = 8.0  # a hop's pixel keeps this far inside the frame
BESIDE = 2.0  # a goal the shaft hides is come to from this many ``tool_clear_px`` beside the shaft's line


def hop_pixel(run: TaskRunner, uv: Array, step_px: float) -> Array | None:
    """The next hop's pixel (2,): the tip's own image for a step of 0 (a descent onto the point beneath
    it), else ``step_px`` from it toward the goal pixel uv (2,), or the goal itself when nearer; turned off
    the straight way, as little as will do, where the shaft hides it or the frame ends. A goal within a
    step that the shaft hides is come to from beside it, off the shaft's line, from where it is seen. None
    where no way is open."""
    h, w = run.robot.camera().image.shape[:2]
    tip = run.project(run.robot.state()[None, 0:3])[0]
    if step_px == 0:
        return tip
    d = uv - tip
    dist = float(np.linalg.norm(d))
    d = min(step_px, dist) * d / max(dist, 1e-9)
    turns = np.radians(TURNS_DEG)
    c, s = np.cos(turns)[:, None], np.sin(turns)[:, None]
    Q = tip + np.hstack([c * d[0] - s * d[1], s * d[0] + c * d[1]])
    if dist <= step_px:
        Q[0] = uv  # the goal itself, exactly
        p, axis, _ = run.insertion()
        shaft = run.project((p - axis)[None])[0] - tip  # the shaft's image, from the tip toward the port
        side = np.array([-shaft[1], shaft[0]]) / max(float(np.linalg.norm(shaft)), 1e-9)
        aside = uv + BESIDE * run.cfg.guards.tool_clear_px * np.array([side, -side])
        Q = np.vstack([Q[:1], aside[np.argsort(np.linalg.norm(aside - tip, axis=1))], Q[1:]])
    inside = np.all((Q >= EDGE_PX) & (Q <= np.array([w - 1, h - 1]) - EDGE_PX), axis=1)
    open_ = inside & ~run.on_the_needle(Q)[0]
    return Q[int(np.argmax(open_))].copy() if np.any(open_) else None


def transit(
    run: TaskRunner, rec: TaskRecord, uv: Array, tracker: PointTracker | None
) -> tuple[Array, list[dict[str, Any]], Estimate | None]:
    """Hop toward the goal pixel uv (1, 2) unless it is certain enough to fly on at once, the last hop to
    rest over the goal itself, from where the landing descends onto it (beneath the tip, where the network
    is sharpest). A refused hop is tried again at half the step, and below ``min_step_px`` as a descent
    onto the point beneath the tip, and where that is refused too, once more from the known rest that
    looked nearest the goal; the goal is not looked at while the shaft hides it. Returns where the
    goal pixel is now (the tracker follows a moving eye), the hops tried, and the first look where it is
    certain enough at once (else None: the tool rests over the goal)."""
    cfg, robot = run.cfg.transit, run.robot
    hops: list[dict[str, Any]] = []
    step, flown, restarted = cfg.step_px, 0, False
    run.check_off_the_needle(uv)
    while True:
        run.check_stop()
        if not run.on_the_needle(uv)[0][0]:
            est = run.perceive(rec, uv)
            run.check_fresh(est)
            if isinstance(tracker, RidingPixels):
                tracker.see(est.world)
            if not np.all(np.isfinite(est.world)):
                raise TaskRefused("the clicked pixel does not see the retina")
            if run.good(est) and not hops:
                return uv, hops, est
            what = (
                "the tool is not over it yet"
                if run.good(est)
                else f"its prediction uncertainty is still {float(np.max(est.spread)):.3f} mm, above "
                f"{run.cfg.guards.max_spread_mm} mm"
            )
        else:
            what = "the shaft still hides it"
        if len(hops) >= cfg.max_hops:
            raise TaskRefused(
                f"after {len(hops)} hops tried ({flown} flown) toward the clicked pixel {what}: stopped; "
                "localize the eye or click again"
            )
        q = hop_pixel(run, uv[0], step)
        if q is None:
            raise TaskRefused(
                "no way toward the clicked pixel is open from here (the shaft hides it and the frame "
                "ends): stopped; click elsewhere or retract the tool"
            )
        hop: dict[str, Any] = {"uv": q.tolist(), "step_px": step}
        hops.append(hop)
        seen = len(rec.predictions)
        try:
            out = Navigation(run, rec, q[None], cfg.hover_mm, 0).run()  # never staged: sharp looks only
        except TaskRefused as e:
            robot.hold()
            hop.update(status="refused", reason=str(e))
            if step == 0 and not restarted and working.to_known_rest(run, rec, uv[0]):
                restarted, step = True, cfg.step_px  # nothing sharp from here: again from where it was
                hop["then"] = "to a known rest"
                continue
            if step == 0:
                raise TaskRefused(
                    f"guarded transit stopped after {flown} hops (the retina ahead of the tip is not seen "
                    f"sharply): {e}"
                ) from e
            step = step / 2 if step / 2 >= cfg.min_step_px else 0.0
        else:
            hop.update(status="done", tip=out["tip"], goal=out["goal"])
            # seen sharply from over it, at rest there
            working.learn(run, np.array(out["goal"]), np.array(out["goal_uv"]), "hop", np.array(out["tip"]))
            flown, step = flown + 1, cfg.step_px
        finally:
            for p in rec.predictions[seen:]:  # the hop's own looks, not the goal's
                p["hop"] = len(hops) - 1
        over_goal = hop["status"] == "done" and bool(np.array_equal(q, uv[0]))
        if tracker is not None:  # the clicked point where the moving eye has taken it
            uv, _ = tracker.update(robot.camera().image)
        if over_goal:  # at rest over it: its hover saw it sharply enough to fly there
            return uv, hops, None


def navigate(run: TaskRunner, rec: TaskRecord, uv: Array) -> dict[str, Any]:
    """Land on the retina point at pixel uv (1, 2): on an eye not yet localized after guarded transit
    toward it (none where its first estimate is certain enough), then as navigate lands. The tip at rest on
    the retina is a known retina point (``working.learn``); from there the next begins by backing it out
    (``working.lift_off``)."""
    working.lift_off(run, rec)
    if run.current_eye() is not None or run.cfg.transit.max_hops == 0:
        out = Navigation(run, rec, uv).run()
    else:
        motion = run.cfg.eye_motion
        riding = motion.navigate_port_motion and motion.tracker is not None
        tracker = RidingPixels(run.robot, uv, run.project) if riding else run.make_tracker(uv)
        uv, hops, looked = transit(run, rec, uv, tracker)
        out = Navigation(run, rec, uv, under_tip=looked is None, looked=looked).run()
        out["transit"] = {"hops": sum(h["status"] == "done" for h in hops), "tried": hops}
    working.learn(run, np.array(out["tip"]), np.array(out["goal_uv"]), "landing")
    return out
