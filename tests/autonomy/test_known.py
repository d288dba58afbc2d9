"""The known retina: points kept in the eye's frame, the running sphere fitted to them, Localize reusing
them."""

import dataclasses

import numpy as np
import pytest

from autonomy.perception import Estimate
from autonomy.tasks import working
from autonomy.tasks.config import KnownConfig
from autonomy.tasks.known import KnownRetina
from planning.fitting import RansacConfig, SurfaceAnchor
from sim.simulator import EyeSim
from tests.autonomy.conftest import SURVEY, Tampered, blunt_at, make_runner, vaguer_far

CENTRE, RADIUS = np.array([0.5, -0.3, 12.0]), 12.2


def cap(n: int, rng: np.random.Generator, noise_mm: float, across: float = 0.35) -> np.ndarray:
    """n points of the sphere's bottom cap within ``across`` rad of its pole, with noise."""
    th, ph = rng.uniform(0, across, n), rng.uniform(0, 2 * np.pi, n)
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), -np.cos(th)], 1)
    return CENTRE + RADIUS * d + rng.normal(0, noise_mm, (n, 3))


def test_known_points_ride_on_the_port_and_keep_the_pairs_they_were_seen_with() -> None:
    k = KnownRetina(episode=3)
    k.add(np.array([[1.0, 2.0, 3.0]]), np.array([[10.0, 20.0]]), np.array([0.0, 0.0, 0.0]), "landing")
    k.add(np.array([[4.0, 5.0, 6.0], [np.nan, 0, 0]]), np.array([[30.0, 40.0], [1, 1]]), np.ones(3), "hop")
    assert len(k) == 2 and k.counts() == {"hop": 1, "landing": 1}  # a point not finite is not kept
    # the eye (and its port) moved 0.5 mm in x since: both points with it
    assert np.allclose(k.now(np.array([0.5, 0.0, 0.0])), [[1.5, 2.0, 3.0], [3.5, 4.0, 5.0]])
    assert np.allclose(k.seen(), [[10, 20, 1, 2, 3], [30, 40, 4, 5, 6]])  # each as it was seen
    with pytest.raises(ValueError):
        k.add(np.zeros((2, 3)), np.zeros((1, 2)), np.zeros(3), "hop")


def test_the_running_sphere_is_fitted_only_to_points_spread_across_the_retina() -> None:
    rng = np.random.default_rng(4)
    port = CENTRE + (RADIUS + 0.75) * np.array([np.sin(1.2), 0.0, -np.cos(1.2)])
    anchor, cfg = SurfaceAnchor(port[None], 0.75, 0.15, 0.1), KnownConfig()
    args = (np.zeros(3), RansacConfig(), anchor, (8.0, 16.0), cfg)
    k = KnownRetina()
    k.add(cap(9, rng, 0.02), np.zeros((9, 2)), np.zeros(3), "hop")
    assert k.refit(*args) is None and k.fit is None  # fewer than RANSAC's inliers
    line = KnownRetina()  # a transit's hops along one line: the curvature across it is not seen
    t = np.linspace(-0.3, 0.3, 30)
    pts = CENTRE + RADIUS * np.stack([np.sin(t), 0.02 * np.sin(t), -np.cos(t)], 1)
    line.add(pts, np.zeros((30, 2)), np.zeros(3), "hop")
    assert line.span_mm() < cfg.min_span_mm and line.refit(*args) is None
    k.add(cap(60, rng, 0.02), np.zeros((60, 2)), np.zeros(3), "landing")
    assert k.span_mm() > cfg.min_span_mm
    fit = k.refit(*args)
    assert fit is not None and fit is k.fit
    assert abs(fit.radius - RADIUS) < 0.1 and np.linalg.norm(fit.centre - CENTRE) < 0.15
    assert k.refit(*args[:3], (8.0, 12.0), cfg) is None and k.fit is None  # no adult eye of that radius


def test_localize_again_reuses_the_survey_and_flies_nowhere(sim: EyeSim) -> None:
    """A survey's looks are known: a second Localize finds every station known, flies nowhere and fits
    the same sphere; a reset forgets them."""
    run = make_runner(sim, cfg=SURVEY)
    run.robot.reset(3001, 8, False)  # type: ignore[attr-defined]
    run.perception = Tampered(run.perception, vaguer_far)
    first = run.localize()
    assert first.status == "done", first.reason
    assert first.result["known"] == {"reused": {}, "stations_known": 0}
    n = len(run.known_retina())
    assert run.known_retina().counts() == {"survey": n} and n == len(first.result["points"])
    assert run.known_retina().fit is not None  # the running sphere
    p0 = sim.state.p.copy()
    again = run.localize()
    assert again.status == "done", again.reason
    assert "survey" not in again.result and not again.path and np.array_equal(sim.state.p, p0)
    assert again.result["known"] == {"reused": {"survey": n}, "stations_known": 12}
    assert np.linalg.norm(np.array(again.result["centre"]) - sim.eye_center) <= 0.02
    assert abs(again.result["radius"] - sim.radius) <= 0.02
    run.robot.reset()  # type: ignore[attr-defined]
    assert len(run.known_retina()) == 0 and run.known_retina().fit is None


def test_a_transit_leaves_its_hops_and_landing_known_and_localize_skips_the_stations_they_cover(
    sim: EyeSim,
) -> None:
    """Each hop's retina point and the landing's tip are known points on the retina; Localize then surveys
    only the stations that no known point is near, and still fits the eye."""
    run = make_runner(sim, cfg=SURVEY)
    run.robot.reset(3000, 35, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([250.0, 200.0]), 2.5)
    run.perception = Tampered(run.perception, vaguer_far)
    rec = run.navigate(430.0, 290.0)
    assert rec.status == "done", rec.reason
    known, hops = run.known_retina(), rec.result["transit"]["hops"]
    assert hops >= 3 and known.counts() == {"hop": hops, "landing": 1}
    assert np.allclose(known.now(run.robot.sclera_point())[-1], sim.state.p)  # the tip at rest
    truth = sim.pixel_to_retina(known.pixels)
    assert np.abs(known.now(run.robot.sclera_point()) - truth).max() < 0.03  # each on the retina it saw
    rec = run.localize()
    assert rec.status == "done", rec.reason
    skipped = rec.result["known"]["stations_known"]
    assert rec.result["known"]["reused"] == {"hop": hops, "landing": 1}
    assert 1 <= skipped < 12 and len(rec.result["survey"]["visits"]) == 12 - skipped
    assert np.linalg.norm(np.array(rec.result["centre"]) - sim.eye_center) <= 0.05
    assert abs(rec.result["radius"] - sim.radius) <= 0.05


def test_a_negative_span_is_not_a_setting() -> None:
    with pytest.raises(ValueError):
        KnownConfig(min_span_mm=-1.0)


def test_an_estimate_far_off_the_running_sphere_is_not_acted_on(sim: EyeSim) -> None:
    """On an eye not localized, with retina points known across the image, a certain estimate 1 mm too deep
    (the network's confidently wrong depth) is refused before anything moves; the true one lands."""
    run = make_runner(sim)
    run.robot.reset(3000, 37, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([320.0, 240.0]), 1.5)
    uv = np.stack(np.meshgrid(np.linspace(200, 440, 5), np.linspace(150, 330, 4)), -1).reshape(-1, 2)
    working.learn(run, sim.pixel_to_retina(uv), uv, "landing")
    sphere = run.known_retina().sphere(run.robot.sclera_point())
    assert sphere is not None and abs(sphere.radius - sim.radius) < 0.05 and run.current_eye() is None
    inner = run.perception

    def deeper(e: Estimate) -> Estimate:
        return dataclasses.replace(e, world=e.world - np.array([0.0, 0.0, 1.0]))

    run.perception = Tampered(inner, deeper)
    p0 = sim.state.p.copy()
    rec = run.navigate(340.0, 250.0)
    assert rec.status == "refused" and "off the sphere of the 20 retina points known" in rec.reason
    assert np.array_equal(sim.state.p, p0)
    run.perception = inner
    rec = run.navigate(340.0, 250.0)
    assert rec.status == "done", rec.reason


def test_localize_with_too_little_surveyed_beside_the_known_points_is_refused(sim: EyeSim) -> None:
    """Points known in one patch, and no station of the survey seen certainly: the known points alone fix
    no eye (bunched where the work went), so Localize is refused, not fitted to them; after work the survey
    closes in on no station (from near the retina stages toward vague estimates went 0.14–2.9 mm in)."""
    run = make_runner(sim, cfg=SURVEY)
    run.robot.reset(3001, 10, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([320.0, 240.0]), 2.5)
    uv = np.stack(np.meshgrid(np.linspace(300, 340, 4), np.linspace(220, 260, 3)), -1).reshape(-1, 2)
    working.learn(run, sim.pixel_to_retina(uv), uv, "hop")

    def unsure(e: Estimate) -> Estimate:
        return dataclasses.replace(e, spread=np.full_like(e.spread, 0.8))

    run.perception = Tampered(run.perception, unsure)
    rec = run.localize()
    assert rec.status == "refused" and "the survey covered" in rec.reason, rec.reason
    assert run.current_eye() is None
    assert not rec.truth or np.array(rec.truth)[:, 1].min() > 2.4  # no station closed in on


def test_a_survey_after_work_sets_out_from_the_rests_the_work_left_known(sim: EyeSim) -> None:
    """The network blunt from where the work left the tool: without the rests a transit's hops made known
    the survey reaches no station from there and Localize is refused; with them it flies to the nearest
    rest first, surveys from the rests and fits the eye."""
    for rests in (False, True):
        run = make_runner(sim, cfg=SURVEY)
        run.robot.reset(3000, 32, False)  # type: ignore[attr-defined]
        sim.place_tip_above(np.array([300.0, 220.0]), 2.5)
        run.perception = Tampered(run.perception, vaguer_far)
        first = run.navigate(470.0, 320.0)
        assert first.status == "done" and first.result["transit"]["hops"] >= 3, first.reason
        known = run.known_retina()
        if not rests:
            known.rests, known.rest_pixels = known.rests[:0], known.rest_pixels[:0]
        sim.place_tip_above(np.array([250.0, 330.0]), 0.4)
        run.perception = Tampered(run.perception.inner, blunt_at(sim, sim.state.p.copy()))
        rec = run.localize()
        if not rests:
            assert rec.status == "refused" and "surveyed 0 of 10 stations" in rec.reason, rec.reason
            continue
        assert rec.status == "done", rec.reason
        visits = rec.result["survey"]["visits"]
        assert sum(v["status"] == "done" for v in visits) >= 6
        P = np.array(rec.path)[:, 1:4]
        at = known.rests_now(run.robot.sclera_point())[: first.result["transit"]["hops"]]
        assert np.min(np.linalg.norm(P[:, None] - at[None], axis=2)) < 0.01  # it went by a known rest
        assert np.array(rec.truth)[:, 1].min() >= 0.0
