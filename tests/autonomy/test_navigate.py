"""Navigate with ground-truth perception: landings, standoffs, freezing, braking, fusion, refusals."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autonomy.perception import Estimate
from autonomy.tasks import FlightConfig, FusionConfig, LandingConfig, TaskConfig, TaskRunner, TransitConfig
from autonomy.tasks.fusion import fuse
from planning.lie import Array
from planning.validation import PlanLimits
from sim.simulator import EyeSim
from tests.autonomy.conftest import (
    TRANSLATING,
    Tampered,
    calibrate_exactly,
    localized,
    make_runner,
    path_speeds,
)


@pytest.mark.parametrize("uv", [(200.0, 150.0), (460.0, 330.0), (330.0, 260.0)])
def test_navigate_lands_on_the_clicked_retina_point(sim: EyeSim, uv: tuple[float, float]) -> None:
    run = make_runner(sim)
    run.robot.reset(3000, int(uv[0]), False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array(uv) + np.array([50.0, -40.0]), 2.5)
    goal = sim.pixel_to_retina(np.array([uv]))[0]
    rec = run.navigate(*uv)
    assert rec.status == "done", rec.reason
    assert np.linalg.norm(sim.state.p - goal) <= 0.02
    clear = np.array(rec.truth)[:, 1]
    assert clear.min() >= 0.0  # zero penetration along the whole flight
    # landed at rest: it slowed to a stop by itself (the last step's speed), before the brake held it
    speed = path_speeds(rec)
    assert speed[-1] <= 1e-3 and np.all(np.diff(speed[-5:]) < 0)  # [mm/s]
    assert np.linalg.norm(sim.state.v) == 0.0
    dist = np.linalg.norm(np.array(rec.path)[:, 1:4] - goal, axis=1)
    near = dist[int(np.argmax(dist < 0.5)) :]
    assert np.all(np.diff(near) <= 1e-6)  # closes in without ever passing the goal (receding replans)
    assert len(rec.plans) >= 2  # it replanned as new frames arrived
    assert all(p["validation"]["ok"] for p in rec.plans)


NO_TRANSIT = TransitConfig(max_hops=0)  # staging as it is, not reached by transit's hops


def test_on_a_localized_eye_a_click_too_uncertain_to_land_on_is_flown_on_the_sphere(sim: EyeSim) -> None:
    """Estimates whose spread grows with distance (0.25 × |d|: refused from 2.5 mm up on an eye not
    localized) are left out until they are sharp; meanwhile the tool closes in on the sphere's point of
    the pixel, aiming ``eye_standoff_mm`` short of it on the line from the start, and lands once they vouch
    for it."""
    run = localized(sim, 21)
    goal = sim.pixel_to_retina(np.array([[320.0, 260.0]]))[0]
    run.perception = Tampered(
        run.perception,
        lambda e: dataclasses.replace(e, spread=0.25 * np.linalg.norm(e.d, axis=1) * np.ones((1, 3))),
    )
    start = sim.state.p.copy()
    rec = run.navigate(320.0, 260.0)
    assert rec.status == "done", rec.reason
    assert rec.result["eye_prior"] and rec.result["skipped"] >= 1
    assert np.linalg.norm(sim.state.p - goal) <= 0.02 and np.linalg.norm(sim.state.v) == 0.0
    assert np.array(rec.truth)[:, 1].min() >= 0.0
    first_aim = np.array(rec.plans[0]["tip"][-1])
    back = (start - goal) / np.linalg.norm(start - goal)
    assert np.linalg.norm(first_aim - (goal + run.cfg.landing.eye_standoff_mm * back)) < 0.02
    # without an eye and without transit's hops the same click is refused before moving
    unlocalized = make_runner(sim, cfg=TaskConfig(transit=NO_TRANSIT))
    unlocalized.perception = run.perception
    sim.place_tip_above(np.array([370.0, 220.0]), 2.5)
    p0 = sim.state.p.copy()
    assert unlocalized.navigate(320.0, 260.0).status == "refused" and np.array_equal(sim.state.p, p0)


def test_on_a_localized_eye_estimates_off_it_are_left_out_and_it_stops_above_the_sphere(sim: EyeSim) -> None:
    """Estimates certain but 0.3 mm too deep, further off the sphere than ``eye_outlier_mm`` (and nearer
    than ``max_goal_off_retina_mm``, which would refuse before moving): none is fused, the tool comes to rest
    ``eye_standoff_mm`` short of the sphere's point and the task is refused there, off the retina."""
    run = localized(sim, 22)
    goal = sim.pixel_to_retina(np.array([[320.0, 260.0]]))[0]
    deeper = np.array([0.0, 0.0, -0.3])
    run.perception = Tampered(run.perception, lambda e: dataclasses.replace(e, world=e.world + deeper))
    rec = run.navigate(320.0, 260.0)
    assert rec.status == "refused" and "of the localized retina's point" in rec.reason, rec.reason
    assert np.array(rec.truth)[:, 1].min() > 0.05
    assert np.linalg.norm(sim.state.p - goal) == pytest.approx(run.cfg.landing.eye_standoff_mm, abs=0.02)
    assert np.linalg.norm(sim.state.v) == 0.0


def test_on_a_localized_eye_an_estimate_agreeing_only_at_the_standoff_is_landed_on(sim: EyeSim) -> None:
    """Estimates off the sphere (0.3 mm too deep) until the tip has all but reached the standoff, exact from
    there: the first to agree comes as the plan to the standoff runs out, and the tool flies on to land
    (replanned once to the newest aim, not left at the standoff 0.3 mm short)."""
    run = localized(sim, 22)
    goal = sim.pixel_to_retina(np.array([[320.0, 260.0]]))[0]
    deeper = np.array([0.0, 0.0, -0.3])
    near = run.cfg.landing.eye_standoff_mm + 0.05
    run.perception = Tampered(
        run.perception,
        lambda e: e if np.linalg.norm(e.d[0]) < near else dataclasses.replace(e, world=e.world + deeper),
    )
    rec = run.navigate(320.0, 260.0)
    assert rec.status == "done", rec.reason
    assert rec.result["skipped"] >= 3  # the approach was flown on the sphere alone
    assert np.linalg.norm(sim.state.p - goal) <= 0.02 and np.array(rec.truth)[:, 1].min() > -0.01


GLIDE_GOAL_UV = (340.0, 250.0)


def _start_glide(run: TaskRunner, sim: EyeSim) -> Array:
    """The tip 0.06 mm above the retina 40 px beside ``GLIDE_GOAL_UV``, on eye 3000: within
    ``freeze_depth_mm`` of that goal in depth from the first frame, ~1.6 mm off sideways. Returns the goal."""
    run.robot.reset(3000, 30, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([300.0, 250.0]), 0.06)
    return sim.pixel_to_retina(np.array([GLIDE_GOAL_UV]))[0]


def test_a_frozen_approach_on_a_moving_eye_keeps_the_shaft_in_the_port(sim: EyeSim) -> None:
    """A glide 40 px sideways at 0.06 mm above the retina is within ``freeze_depth_mm`` of its goal in depth
    from the first frame, so the goal freezes once it is within ``freeze_reach_mm`` in 3-D; the eye still
    carries the port along (0.3 mm at 0.2 Hz), and the frozen flight is replanned about the port where it
    is (it kept to the port of its first plans, and the sclera error grew to 0.14 mm)."""
    run = make_runner(sim, TRANSLATING)
    _start_glide(run, sim)
    rec = run.navigate(*GLIDE_GOAL_UV)
    assert rec.status == "done", rec.reason
    assert any(p["label"] == "port" for p in rec.plans)
    assert np.array(rec.truth)[:, 2].max() <= 0.05


def test_a_landing_coming_in_level_keeps_looking_until_it_is_near_in_3d(sim: EyeSim) -> None:
    """A glide 40 px sideways at 0.06 mm above the retina is within ``freeze_depth_mm`` of its goal in depth
    from the first frame. Estimates made from further than 1 mm are 0.3 mm off sideways, nearer ones
    exact: the landing keeps looking until it is within ``freeze_reach_mm`` (0.5 mm) of the goal in 3-D,
    so the near ones correct it. Frozen on depth alone (``freeze_reach_mm`` inf) it flies the whole glide
    blind and lands on the first estimate, 0.3 mm off."""
    off = np.array([0.0, 0.3, 0.0])
    miss = {}
    for reach in (TaskConfig().landing.freeze_reach_mm, math.inf):
        run = make_runner(sim, cfg=TaskConfig(landing=LandingConfig(freeze_reach_mm=reach)))
        goal = _start_glide(run, sim)
        run.perception = Tampered(
            run.perception,
            lambda e: e if np.linalg.norm(e.d[0]) < 1.0 else dataclasses.replace(e, world=e.world + off),
        )
        rec = run.navigate(*GLIDE_GOAL_UV)
        assert rec.status == "done", rec.reason
        assert np.array(rec.truth)[:, 1].min() > -0.01
        miss[reach] = float(np.linalg.norm(sim.state.p - goal))
    assert miss[TaskConfig().landing.freeze_reach_mm] <= 0.02 and miss[math.inf] > 0.25


def test_a_plan_that_breaks_a_limit_is_refused_and_nothing_moves(sim: EyeSim) -> None:
    slow = TaskConfig(flight=FlightConfig(limits=PlanLimits(max_speed_mm_s=0.5)))
    run = make_runner(sim, cfg=slow)
    run.robot.reset(3000, 11, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([300.0, 250.0]), 2.0)
    p0 = sim.state.p.copy()
    t0 = sim.time
    rec = run.navigate(350.0, 280.0)
    assert rec.status == "refused" and "tip speed" in rec.reason
    assert rec.path == [] and sim.time == t0 and np.array_equal(sim.state.p, p0)


def test_stop_halts_within_one_step_and_does_not_resume(sim: EyeSim) -> None:
    steps = {"n": 0}

    def on_step() -> None:
        steps["n"] += 1

    run: TaskRunner = make_runner(sim, stop=lambda: steps["n"] >= 15, on_step=on_step)
    run.robot.reset(3000, 12, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([300.0, 250.0]), 2.5)
    rec = run.navigate(380.0, 300.0)
    assert rec.status == "stopped"
    assert len(rec.path) == 15  # the step after the flag was raised never ran
    assert np.linalg.norm(sim.state.v) == 0.0


def test_uncertain_perception_is_not_acted_on(sim: EyeSim) -> None:
    run = make_runner(sim)
    run.robot.reset(3000, 13, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([300.0, 250.0]), 2.0)
    run.perception = Tampered(run.perception, lambda e: dataclasses.replace(e, spread=np.full_like(e.d, 2.0)))
    p0 = sim.state.p.copy()
    rec = run.navigate(320.0, 260.0)
    assert rec.status == "refused" and "uncertainty" in rec.reason
    assert np.array_equal(sim.state.p, p0)


def test_an_uncertain_prediction_in_flight_stops_the_tool_at_once(sim: EyeSim) -> None:
    run = make_runner(sim)
    run.robot.reset(3000, 14, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([300.0, 250.0]), 2.5)
    calls = {"n": 0}

    def goes_vague(e: Estimate) -> Estimate:  # certain for two frames, then not
        calls["n"] += 1
        return e if calls["n"] < 3 else dataclasses.replace(e, spread=np.full_like(e.d, 2.0))

    run.perception = Tampered(run.perception, goes_vague)
    rec = run.navigate(320.0, 260.0)
    assert rec.status == "refused" and "in flight: stopped" in rec.reason, rec.reason
    assert np.linalg.norm(sim.state.v) == 0.0  # braked where it was, not flown on along the old plan
    t_vague = rec.predictions[2]["t"]
    assert rec.path[-1][0] <= t_vague + 1e-9  # no step executed after the uncertain frame


def test_an_uncertain_first_estimate_closes_in_then_lands(sim: EyeSim) -> None:
    """Opt-in staging: a first estimate too vague to land on (spread ∝ distance, as the network's) is
    flown towards in a stage that stops at rest short of it; the sharper estimate from there is landed on."""
    run = make_runner(sim, cfg=TaskConfig(landing=LandingConfig(approach_stages=2), transit=NO_TRANSIT))
    run.robot.reset(3000, 15, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([300.0, 250.0]), 2.5)
    goal = sim.pixel_to_retina(np.array([[320.0, 260.0]]))[0]

    def vaguer_far(e: Estimate) -> Estimate:
        return dataclasses.replace(e, spread=np.full_like(e.d, 0.25 * float(np.linalg.norm(e.d))))

    run.perception = Tampered(run.perception, vaguer_far)
    L0 = float(np.linalg.norm(goal - sim.state.p))
    rec = run.navigate(320.0, 260.0)
    assert rec.status == "done", rec.reason
    assert rec.result["approach_stages"] == 1 and rec.plans[0]["label"] == "stage"
    assert np.linalg.norm(sim.state.p - goal) <= 0.02
    assert np.array(rec.truth)[:, 1].min() >= 0.0
    # the stage ended at rest where the second estimate was made: a third of the way, on the line
    path = np.array(rec.path)
    p1 = path[np.searchsorted(path[:, 0], rec.predictions[1]["t"], side="right") - 1, 1:4]
    assert np.linalg.norm(p1 - goal) == pytest.approx(2.0 / 3.0 * L0, abs=0.02)


def test_closing_in_on_an_estimate_too_deep_stays_off_the_retina(sim: EyeSim) -> None:
    """Estimates 1 mm too deep that never become certain: the stages keep their standoff, the tool never
    touches the retina, and the task is refused with the tool at rest."""
    run = make_runner(sim, cfg=TaskConfig(landing=LandingConfig(approach_stages=2), transit=NO_TRANSIT))
    run.robot.reset(3000, 16, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([300.0, 250.0]), 2.5)
    deeper = np.array([0.0, 0.0, -1.0])  # world z is up, towards the microscope

    def deep_and_vague(e: Estimate) -> Estimate:
        return dataclasses.replace(e, world=e.world + deeper, spread=np.full_like(e.d, 0.6))

    run.perception = Tampered(run.perception, deep_and_vague)
    rec = run.navigate(320.0, 260.0)
    assert rec.status == "refused" and "after closing in 2×" in rec.reason, rec.reason
    assert np.array(rec.truth)[:, 1].min() > 0.05
    assert np.linalg.norm(sim.state.v) == 0.0
    assert [p["label"] for p in rec.plans] == ["stage", "stage"]


def test_a_landing_too_uncertain_near_the_goal_stops_short_of_it_and_is_refused(sim: EyeSim) -> None:
    """Estimates 0.1 mm too deep with a spread of 0.2 mm to the end, certain enough to fly on but not to
    land on: the tool comes to rest ``standoff_spreads`` spreads short of the estimate, on the line from
    the start, never touching the retina, and the task is refused. Without the landing
    bound the same estimates take the tip into the retina; from a tip nearer than the standoff nothing
    moves."""
    deeper = np.array([0.0, 0.0, -0.1])  # world z is up, towards the microscope

    def deep_and_vague(e: Estimate) -> Estimate:
        return dataclasses.replace(e, world=e.world + deeper, spread=np.full_like(e.d, 0.2))

    landed = {}
    for bound in (TaskConfig().landing.land_spread_mm, 0.0):
        run = make_runner(sim, cfg=TaskConfig(landing=LandingConfig(land_spread_mm=bound)))
        run.robot.reset(3000, 13, False)  # type: ignore[attr-defined]
        sim.place_tip_above(np.array([300.0, 250.0]), 2.0)
        start = sim.state.p.copy()
        aim = sim.pixel_to_retina(np.array([[320.0, 260.0]]))[0] + deeper
        run.perception = Tampered(run.perception, deep_and_vague)
        rec = run.navigate(320.0, 260.0)
        landed[bound] = rec
        if bound == 0.0:
            continue
        assert 0.2 > bound and rec.status == "refused" and "for a landing" in rec.reason, rec.reason
        assert np.linalg.norm(sim.state.v) == 0.0
        assert np.array(rec.truth)[:, 1].min() > 0.2  # 0.4 mm short of an estimate 0.1 mm too deep
        back = (start - aim) / np.linalg.norm(start - aim)
        want = aim + run.cfg.landing.standoff_spreads * 0.2 * back
        assert np.linalg.norm(sim.state.p - want) < run.cfg.landing.freeze_depth_mm
    assert landed[0.0].status == "done" and np.array(landed[0.0].truth)[:, 1].min() < -0.05
    # a tip already nearer than that standoff has nowhere nearer to look from: refused before it moves
    run = make_runner(sim)
    run.robot.reset(3000, 13, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([320.0, 260.0]), 0.2)  # 0.3 mm from the estimate, within its 0.4
    run.perception = Tampered(run.perception, deep_and_vague)
    p0 = sim.state.p.copy()
    calibrate_exactly(run, sim)  # else the nominal calibration puts the tip ~7 px off: the click on the shaft
    rec = run.navigate(320.0, 260.0)
    assert rec.status == "refused" and "not moved" in rec.reason, rec.reason
    assert np.array_equal(sim.state.p, p0)


def test_a_landing_brakes_evenly_so_one_confident_estimate_too_deep_cannot_carry_it_in(sim: EyeSim) -> None:
    """Exact estimates but one, made 0.3–0.7 mm from the goal: 0.25 mm too deep, with a spread that passes the
    landing bound; every later one too vague to land on. Braking evenly (``land_decel_mm_s2``), the tool
    nears the retina no faster than sqrt(2 a d), so before the next frame it has covered little of the way
    to that deep goal, and it comes to rest above the retina, refused. At the nominal speed to the end the
    same estimate takes it 0.09 mm in. On exact estimates alone the braked landing is as exact."""
    uv = np.array([320.0, 260.0])
    deeper = np.array([0.0, 0.0, -0.25])  # world z is up, towards the microscope
    default = TaskConfig().landing.land_decel_mm_s2
    assert default > 0
    clear, speed = {}, {}
    for a, one_deep in ((default, True), (0.0, True), (default, False)):
        run = make_runner(sim, cfg=TaskConfig(landing=LandingConfig(land_decel_mm_s2=a)))
        run.robot.reset(3000, 13, False)  # type: ignore[attr-defined]
        sim.place_tip_above(uv + np.array([50.0, -40.0]), 2.5)
        goal = sim.pixel_to_retina(uv[None])[0]
        seen: list[bool] = []

        def edit(e: Estimate, seen: list[bool] = seen, one_deep: bool = one_deep) -> Estimate:
            if one_deep and seen:  # after the deep one: too vague to land on
                return dataclasses.replace(e, spread=np.full_like(e.d, 0.15))
            if one_deep and 0.3 < np.linalg.norm(e.d[0]) < 0.7:
                seen.append(True)
                return dataclasses.replace(e, world=e.world + deeper, spread=np.full_like(e.d, 0.05))
            return e

        run.perception = Tampered(run.perception, edit)
        rec = run.navigate(*uv)
        clear[a, one_deep] = float(np.array(rec.truth)[:, 1].min())
        path = np.array(rec.path)
        d = np.linalg.norm(path[:, 1:4] - goal, axis=1)
        v = path_speeds(rec)
        near = (d[1:] > 0.05) & (d[1:] < 1.0)
        speed[a, one_deep] = float(np.max(v[near] / np.sqrt(2.0 * default * d[1:][near])))
        if one_deep:
            assert seen and rec.status == "refused" and "for a landing" in rec.reason, rec.reason
        else:
            assert rec.status == "done", rec.reason
            assert np.linalg.norm(sim.state.p - goal) <= 0.02
        assert np.linalg.norm(sim.state.v) == 0.0
    assert clear[default, True] > 0.1 and clear[0.0, True] < -0.05
    assert clear[default, False] >= 0.0
    # v against sqrt(2 a d), 0.05–1 mm out
    assert max(speed[default, False], speed[default, True]) < 1.2 and speed[0.0, True] > 3.0


# a brake below zero or NaN is refused, not switched off; a freeze reach below the freeze depth would make
# the depth bound moot (the 3-D distance is never below the depth gap)
@pytest.mark.parametrize(
    "bad",
    [{"land_decel_mm_s2": a} for a in (-1.0, math.nan)]
    + [{"freeze_reach_mm": r} for r in (0.05, 0.0, -0.5, math.nan)],
)
def test_bad_landing_settings_are_refused(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        LandingConfig(**bad)  # type: ignore[arg-type]


def test_far_estimates_weigh_less_so_a_deep_bias_far_off_does_not_hold_the_landing_down(sim: EyeSim) -> None:
    """Estimates that err deep in proportion to the tip's distance (as the network's do) with a spread that
    does not show it: fused as they are, the early ones keep the goal too deep until the landing; widened by
    ``fuse_distance_spread`` × distance, the near ones, nearly exact, decide it. Fusion's weights are
    checked against the formula, and the landing against plain inverse-variance fusion."""
    deep = np.array([0.0, 0.0, -0.15])  # per mm of distance; world z is up, towards the microscope

    def deep_far(e: Estimate) -> Estimate:
        dist = np.linalg.norm(e.d, axis=1, keepdims=True)
        return dataclasses.replace(e, world=e.world + dist * deep, spread=np.full_like(e.d, 0.1))

    # fusion alone decides where a landing on a 0.1 mm spread ends; at the nominal speed to the end, which
    # makes few estimates near the goal (braked, the many made near it outweigh the far ones either way)
    cfg = TaskConfig(landing=LandingConfig(land_spread_mm=0.0, land_decel_mm_s2=0.0))
    assert cfg.fusion.fuse_distance_spread > 0
    run = make_runner(sim, cfg=cfg)
    table = ((2.0, 0.2, -0.3), (1.0, 0.1, -0.15), (0.2, 0.1, -0.03))  # distance, spread, goal depth
    ests = [
        Estimate(np.array([[0.0, 0.0, D]]), np.array([[s, s, s]]), np.array([[0.0, 0.0, z]]), 0, 0.0, 0)
        for D, s, z in table
    ]
    w = np.array([1.0 / (s**2 + (cfg.fusion.fuse_distance_spread * D) ** 2) for D, s, _ in table])
    goal, sigma = fuse(ests, cfg.fusion)
    assert goal[2] == pytest.approx(float(w @ [z for *_, z in table]) / w.sum(), abs=1e-12)
    assert sigma == pytest.approx(1.0 / np.sqrt(w.sum()), abs=1e-12)

    depth_err = {}
    for c in (0.0, cfg.fusion.fuse_distance_spread):
        run = make_runner(sim, cfg=dataclasses.replace(cfg, fusion=FusionConfig(fuse_distance_spread=c)))
        run.robot.reset(3001, 17, False)  # type: ignore[attr-defined]
        sim.place_tip_above(np.array([300.0, 250.0]), 2.5)
        goal = sim.pixel_to_retina(np.array([[320.0, 260.0]]))[0]
        run.perception = Tampered(run.perception, deep_far)
        rec = run.navigate(320.0, 260.0)
        assert rec.status == "done", rec.reason
        depth_err[c] = float(sim.state.p[2] - goal[2])
    assert depth_err[0.0] < -0.1  # plain fusion lands too deep (measured −0.136 mm) …
    widened = depth_err[cfg.fusion.fuse_distance_spread]
    assert abs(widened) < 0.6 * abs(depth_err[0.0])  # … widened less (−0.063)


@pytest.mark.parametrize("uv", [(320.0, 260.0), (200.0, 160.0)])
def test_a_landing_confidently_too_shallow_is_brought_down_by_the_shadow_meeting_the_tip(
    sim: EyeSim, uv: tuple[float, float]
) -> None:
    """Every estimate 0.1 mm too shallow with a spread that passes the landing bound, as the network's
    under its own tip off the image's middle: on them alone the landing would rest 0.1 mm above the
    retina. The needle's shadow meeting the tip fits the retina's height, and the landing ends near it."""
    shallow = np.array([0.0, 0.0, 0.1])
    run = make_runner(sim)
    run.robot.reset(3000, 14, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array(uv) + np.array([50.0, -40.0]), 2.5)
    goal = sim.pixel_to_retina(np.array([uv]))[0]
    run.perception = Tampered(
        run.perception,
        lambda e: dataclasses.replace(e, world=e.world + shallow, spread=np.full_like(e.d, 0.06)),
    )
    rec = run.navigate(*uv)
    assert rec.status == "done", rec.reason
    shadow = rec.result["shadow"]
    assert shadow["contact_z"] is not None and abs(shadow["contact_z"] - goal[2]) <= 0.06
    assert abs(sim.state.p[2] - goal[2]) <= 0.05  # not the 0.1 mm short the estimates alone leave it
    assert np.array(rec.truth)[:, 1].min() >= -0.05


def test_a_landing_whose_shadow_meets_the_tip_far_from_the_network_s_depth_stops_and_is_refused(
    sim: EyeSim,
) -> None:
    """Estimates 0.4 mm too deep, sure of it: the shadow meets the tip that far above, over three of their
    spreads together apart. The landing stops where the disagreement shows, above the retina."""
    uv = (320.0, 260.0)
    deeper = np.array([0.0, 0.0, -0.4])
    run = make_runner(sim)
    run.robot.reset(3000, 15, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array(uv) + np.array([50.0, -40.0]), 2.5)
    run.perception = Tampered(
        run.perception,
        lambda e: dataclasses.replace(e, world=e.world + deeper, spread=np.full_like(e.d, 0.05)),
    )
    rec = run.navigate(*uv)
    assert rec.status == "refused" and "shadow" in rec.reason, rec.reason
    assert np.array(rec.truth)[:, 1].min() > 0.0  # never touched
    assert np.linalg.norm(sim.state.v) == 0.0
