"""Localize with ground-truth perception: the sphere from one frame, the survey, the port anchor, a
moving eye."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autonomy.perception import Estimate
from autonomy.tasks import TaskConfig
from autonomy.tasks.localize import image_grid
from benchmarks.table1.stats import ellipsoid_axis_errors
from sim.config import EyeConfig, SimConfig
from sim.simulator import EyeSim
from tests.autonomy.conftest import SURVEY, TRANSLATING, Tampered, localized, make_runner, vaguer_far


def test_localize_recovers_the_sphere(sim: EyeSim) -> None:
    run = make_runner(sim)
    run.robot.reset(3001, 7, False)  # type: ignore[attr-defined]
    rec = run.localize()
    assert rec.status == "done", rec.reason
    assert np.linalg.norm(np.array(rec.result["centre"]) - sim.eye_center) <= 0.02
    assert abs(rec.result["radius"] - sim.radius) <= 0.02
    assert rec.result["inliers"] == len(rec.result["points"]) >= 40
    assert run.current_eye() is not None
    run.robot.reset()  # type: ignore[attr-defined]
    assert run.current_eye() is None  # an eye fit from before a reset is never used


def test_localize_fits_the_ellipsoid_of_an_ellipsoidal_eye_beside_its_sphere() -> None:
    """The ellipsoid fitted to the same points recovers an eye that is not a sphere (12.2 × 12.9 × 11.8 mm),
    each semi-axis along its own direction, where the best sphere through the back of it lies 0.8 mm off."""
    s = EyeSim(
        SimConfig(eye=EyeConfig(semi_axes=(12.2, 12.9, 11.8)), anatomy=None), eye_seed=3001, episode_seed=7
    )
    try:
        rec = make_runner(s).localize()
        assert rec.status == "done", rec.reason
        ell = rec.result["ellipsoid"]
        assert np.linalg.norm(np.array(ell["centre"]) - s.eye_center) <= 0.02
        assert np.all(np.abs(ellipsoid_axis_errors(ell["radii"], ell["axes"], s.semi_axes)) <= 0.02)
        assert np.linalg.norm(np.array(rec.result["centre"]) - s.eye_center) > 0.5  # the sphere cannot
    finally:
        s.close()


def test_a_failed_ellipsoid_fit_is_recorded_and_the_sphere_still_used(
    sim: EyeSim, monkeypatch: pytest.MonkeyPatch
) -> None:
    def fail(*_: object) -> None:
        raise ValueError("the fitted quadric is not an ellipsoid")

    monkeypatch.setattr("autonomy.tasks.localize.fit_ellipsoid", fail)
    run = make_runner(sim)
    run.robot.reset(3001, 7, False)  # type: ignore[attr-defined]
    rec = run.localize()
    assert rec.status == "done" and run.current_eye() is not None
    assert rec.result["ellipsoid"] == {"error": "the fitted quadric is not an ellipsoid"}


def test_localize_surveys_the_retina_when_one_frame_is_too_uncertain(sim: EyeSim) -> None:
    """No grid pixel certain from where the tool is: it hovers over each station in short hops (each seen
    from about as near as a click beside the tip), drops to look from nearer, flies back and fits the
    sphere; with exact estimates the fit is exact, and the tool stays above the retina throughout."""
    run = make_runner(sim, cfg=SURVEY)
    run.robot.reset(3001, 8, False)  # type: ignore[attr-defined]
    run.perception = Tampered(run.perception, vaguer_far)
    p0 = sim.state.p.copy()
    rec = run.localize()
    assert rec.status == "done", rec.reason
    assert np.linalg.norm(np.array(rec.result["centre"]) - sim.eye_center) <= 0.02
    assert abs(rec.result["radius"] - sim.radius) <= 0.02
    visits = rec.result["survey"]["visits"]
    assert len(visits) == 12 and sum(v["status"] == "done" for v in visits) >= 10
    assert len(rec.predictions[0]["uv"]) == 48 and max(map(np.max, rec.predictions[0]["spread"])) > 0.5
    clear = np.array(rec.truth)[:, 1]
    # never nearer the retina than the look from each station (vertically above it; the normal is shorter
    # where the retina slopes) and it did look from there, below the hover
    assert 0.85 * SURVEY.localize.survey_look_mm <= clear.min() < 0.7 * SURVEY.localize.survey_hover_mm
    U, k = np.array(rec.result["pixels"]), 0
    for v in visits:  # each station's retina estimate is the retina point under its pixel
        if v["status"] == "done":
            assert np.linalg.norm(np.array(v["retina"]) - sim.pixel_to_retina(np.array([v["uv"]]))[0]) < 0.02
            # its points: the station, then the patch's pixels evenly round it (those on the needle left out)
            off = U[k : k + v["points"]] - U[k]
            turns = np.arctan2(off[1:, 1], off[1:, 0]) / (2 * np.pi / SURVEY.localize.survey_patch_dirs)
            dirs_n = SURVEY.localize.survey_patch_dirs
            assert 1 + dirs_n // 2 <= v["points"] <= 1 + dirs_n
            assert np.allclose(np.linalg.norm(off[1:], axis=1), SURVEY.localize.survey_patch_px)
            dirs = set(np.round(turns).astype(int) % SURVEY.localize.survey_patch_dirs)
            assert np.allclose(turns, np.round(turns), atol=1e-6) and len(dirs) == len(turns)
            k += v["points"]
    assert k == len(U)
    assert np.linalg.norm(sim.state.p - p0) < 0.01 and np.linalg.norm(sim.state.v) == 0.0  # back, at rest


def test_the_survey_keeps_each_station_though_the_needle_mask_covers_it(
    sim: EyeSim, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A calibration not yet refined can put the shaft's image onto the pixel under the tip. The tip hovers
    over the station, so the station is seen: each look keeps it first, and its retina estimate is the
    retina under the station, never another pixel's."""
    run = make_runner(sim, cfg=SURVEY)
    run.robot.reset(3001, 8, False)  # type: ignore[attr-defined]
    run.perception = Tampered(run.perception, vaguer_far)
    # every pixel of a look (a station and its patch) on the needle; a click's own check (one pixel) passes
    monkeypatch.setattr(run, "on_the_needle", lambda uv: (np.full(len(uv), len(uv) > 1), np.zeros(len(uv))))
    rec = run.localize()
    assert rec.status == "done", rec.reason
    done = [v for v in rec.result["survey"]["visits"] if v["status"] == "done"]
    assert len(done) >= 10 and all(v["points"] == 1 for v in done)
    for v in done:
        assert np.linalg.norm(np.array(v["retina"]) - sim.pixel_to_retina(np.array([v["uv"]]))[0]) < 0.02
    assert np.allclose(rec.result["pixels"], [v["uv"] for v in done], atol=1.0)


def test_a_station_refused_is_tried_once_more_and_then_left(
    sim: EyeSim, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two stations refused on every visit (their pixels under the shaft, as a click's check sees them): each
    is tried once more, from another rest, after the others, and then left; every other station is flown
    once."""
    run = make_runner(sim, cfg=SURVEY)
    run.robot.reset(3001, 8, False)  # type: ignore[attr-defined]
    run.perception = Tampered(run.perception, vaguer_far)
    hidden = image_grid(run, SURVEY.localize.survey_grid, SURVEY.localize.survey_margin)[[4, 7]]
    real = run.on_the_needle

    def on(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        on, d = real(uv)
        there = np.abs(uv[:, None, :] - hidden[None]).max(2).min(1) < 0.5
        return on | (there & (len(uv) == 1)), d

    monkeypatch.setattr(run, "on_the_needle", on)
    rec = run.localize()
    assert rec.status == "done", rec.reason
    visits = rec.result["survey"]["visits"]
    assert len(visits) == 12 + 2
    assert [(v["station"], v["retry"], v["status"]) for v in visits[-2:]] in (
        [(4, True, "refused"), (7, True, "refused")],
        [(7, True, "refused"), (4, True, "refused")],
    )
    assert all(v["status"] == "done" and not v["retry"] for v in visits if v["station"] not in (4, 7))


def test_the_survey_takes_the_perceptions_look_bias_off_its_points(sim: EyeSim) -> None:
    """A perception that says its looks see 0.05 mm too shallow (exact here): every point the survey keeps
    lies 0.05 mm deeper than the retina under its pixel, so the fitted sphere is the eye's moved 0.05 mm
    down (a shift along the optical axis moves the centre, not the radius). The fit is not anchored at the
    port here: the port lies on the true retina and would pull the sphere back towards it."""
    run = make_runner(sim, cfg=TaskConfig(localize=dataclasses.replace(SURVEY.localize, port_spread_mm=0.0)))
    run.robot.reset(3001, 8, False)  # type: ignore[attr-defined]
    run.perception = Tampered(run.perception, vaguer_far)
    run.perception.look_bias_mm = (0.05, 0.05)  # type: ignore[attr-defined]
    rec = run.localize()
    assert rec.status == "done", rec.reason
    P, U = np.array(rec.result["points"]), np.array(rec.result["pixels"])
    assert np.allclose(P[:, 2] - sim.pixel_to_retina(U)[:, 2], -0.05, atol=1e-3)
    assert np.allclose(np.array(rec.result["centre"]) - sim.eye_center, [0.0, 0.0, -0.05], atol=1e-3)
    assert abs(rec.result["radius"] - sim.radius) < 1e-3


def test_the_surveyed_sphere_is_anchored_at_the_port(sim: EyeSim) -> None:
    """The network's depth errors bend each eye's surveyed cap a little, and over a cap a bend is a radius
    (0.10–0.25 mm off on the test eyes without the port). Points 0.01 mm too deep 5 mm from the eye's axis,
    growing as the square of that distance, put the free fit's radius and centre depth 0.11 mm off. The
    sclera port, which the robot records and which lies on the eye's wall, pins both within 0.01 mm."""

    def bowl(e: Estimate) -> Estimate:
        w = e.world.copy()
        w[:, 2] -= 0.01 * np.sum((w[:, :2] - sim.eye_center[:2]) ** 2, axis=1) / 5.0**2
        return dataclasses.replace(vaguer_far(e), world=w)

    err = {}
    for spread in (0.0, 0.01):
        run = make_runner(
            sim, cfg=TaskConfig(localize=dataclasses.replace(SURVEY.localize, port_spread_mm=spread))
        )
        run.robot.reset(3001, 8, False)  # type: ignore[attr-defined]
        run.perception = Tampered(run.perception, bowl)
        run.perception.look_bias_mm = (0.0, 0.0)  # type: ignore[attr-defined]
        rec = run.localize()
        assert rec.status == "done", rec.reason
        err[spread] = np.r_[
            np.array(rec.result["centre"]) - sim.eye_center, rec.result["radius"] - sim.radius
        ]
        anchor = rec.result.get("port_anchor")
        assert (anchor is None) if spread == 0 else (anchor["used"] and abs(anchor["residual_mm"]) < 0.005)
    assert np.all(np.abs(err[0.0][2:]) > 0.08)
    assert np.all(np.abs(err[0.01]) < 0.01)


def test_a_survey_on_a_moving_eye_fits_the_eye_where_it_is_now(sim: EyeSim) -> None:
    """The eye oscillates 0.3 mm while the survey flies (~10 s here): each point is taken back into the eye's
    frame by the port's travel since the survey began (the port rides on the eye), so the fit is exact
    where the eye is at the end; fitted as seen, the points would smear the sphere by the eye's travel."""
    run = make_runner(sim, TRANSLATING, cfg=SURVEY)
    run.robot.reset(3001, 8, False)  # type: ignore[attr-defined]
    run.perception = Tampered(run.perception, vaguer_far)
    rec = run.localize()
    assert rec.status == "done", rec.reason
    now = run.robot.eye_centre_at(run.robot.time)  # type: ignore[attr-defined]
    travel = np.ptp([run.robot.eye_centre_at(t) for t, *_ in rec.path], axis=0)  # type: ignore[attr-defined]
    assert np.linalg.norm(travel) > 0.3  # the eye did move during the survey
    assert np.linalg.norm(np.array(rec.result["centre"]) - now) <= 0.02
    assert abs(rec.result["radius"] - sim.radius) <= 0.02
    assert np.array(rec.truth)[:, 1].min() > 0.0


def test_the_sphere_point_of_a_pixel_is_the_retina_seen_there(sim: EyeSim) -> None:
    run = localized(sim, 20)
    eye = run.current_eye()
    assert eye is not None
    for uv in ([320.0, 240.0], [120.0, 90.0], [520.0, 400.0]):
        q = run.sphere_point(eye, np.array(uv))
        assert q is not None
        assert np.linalg.norm(run.project(q[None])[0] - uv) < 1e-3
        # through the calibration the localization refined: the nominal one is ~7 px off in this episode
        assert np.linalg.norm(q - sim.pixel_to_retina(np.array([uv]))[0]) < 0.02
        assert np.linalg.norm(run.robot.project(q[None])[0] - uv) > 3.0
    assert run.sphere_point(eye, np.array([-4000.0, 240.0])) is None  # beyond the eye's rim


def test_a_localized_eye_moves_with_the_port(sim: EyeSim) -> None:
    """On a moving eye the localization is kept where the eye is now: the fit moved by the port's travel."""
    run = localized(sim, 23, TRANSLATING)
    rec = run.navigate(320.0, 260.0)
    assert rec.status == "done", rec.reason
    c0 = run.robot.eye_centre_at(0.0)  # type: ignore[attr-defined]
    for _ in range(50):  # at rest on the eye until it is well away from where it was fitted (≤ 5 s)
        now = run.robot.eye_centre_at(run.robot.time)  # type: ignore[attr-defined]
        if np.linalg.norm(now - c0) > 0.05:
            break
        run.ride(10)
    assert np.linalg.norm(now - c0) > 0.05
    eye = run.current_eye()
    assert eye is not None and np.linalg.norm(eye.centre - now) < 0.02


def test_a_survey_stages_only_toward_its_first_station(sim: EyeSim) -> None:
    """Nothing seen certainly from anywhere: the first station is closed in on in at most
    ``survey_first_stages`` stages and refused; no other station is, so the tool does not walk from one
    uncertain estimate to the next (staged on each station in turn while none was flown, it went 20 mm
    through the retina). The localization is refused with the tool at rest."""
    run = make_runner(sim, cfg=SURVEY)
    run.robot.reset(3001, 9, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([320.0, 240.0]), 2.5)

    def unsure(e: Estimate) -> Estimate:
        return dataclasses.replace(e, spread=np.full_like(e.spread, 0.8))

    run.perception = Tampered(run.perception, unsure)
    rec = run.localize()
    assert rec.status == "refused", rec.reason
    stages = [p for p in rec.plans if p["label"] == "stage"]
    assert 1 <= len(stages) <= SURVEY.localize.survey_first_stages
    assert np.array(rec.truth)[:, 1].min() > 0.5 and np.linalg.norm(sim.state.v) == 0.0
