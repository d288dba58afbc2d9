"""Guarded transit: a click too far to see sharply is reached in hops over retina points seen near the tip."""

import dataclasses

import numpy as np
import pytest

from autonomy.perception import Estimate
from autonomy.tasks import TaskConfig, TransitConfig, working
from autonomy.tasks.transit import hop_pixel
from sim.simulator import EyeSim
from tests.autonomy.conftest import (
    TRANSLATING,
    Tampered,
    blunt_at,
    calibrate_exactly,
    make_runner,
    vaguer_far,
)


def test_a_hop_steps_toward_the_goal_and_turns_off_the_shaft_as_little_as_will_do(sim: EyeSim) -> None:
    run = make_runner(sim)
    run.robot.reset(3000, 31, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([320.0, 240.0]), 1.5)
    calibrate_exactly(run, sim)
    tip = run.project(sim.state.p[None])[0]
    assert np.array_equal(hop_pixel(run, np.array([500.0, 100.0]), 0.0), tip)  # a descent: beneath the tip
    far = tip + np.array([150.0, 80.0])
    q = hop_pixel(run, far, 40.0)
    assert q is not None and np.linalg.norm(q - tip) == pytest.approx(40.0)
    a, b = q - tip, far - tip
    assert a[0] * b[1] - a[1] * b[0] == pytest.approx(0.0, abs=1e-6)  # straight toward it
    near = tip + np.array([-12.0, 20.0])
    assert np.allclose(hop_pixel(run, near, 40.0), near)  # nearer than a step: the goal itself
    # straight back along the shaft's image the way is hidden: the hop turns the least of 30° steps
    p, axis, _ = run.insertion()
    behind = run.project((p - 6.0 * axis)[None])[0]
    assert run.on_the_needle(tip[None] + 40.0 * (behind - tip)[None] / np.linalg.norm(behind - tip))[0][0]
    q = hop_pixel(run, behind, 40.0)
    assert q is not None and not run.on_the_needle(q[None])[0][0]
    turn = np.degrees(np.arccos(np.dot(q - tip, behind - tip) / (40.0 * np.linalg.norm(behind - tip))))
    assert turn == pytest.approx(30.0, abs=1e-6) and np.linalg.norm(q - tip) == pytest.approx(40.0)
    # a goal within a step that the shaft hides is come to from beside the shaft's line, where it is seen
    back = (behind - tip) / np.linalg.norm(behind - tip)
    hidden = tip + 30.0 * back
    assert run.on_the_needle(hidden[None])[0][0]
    q = hop_pixel(run, hidden, 40.0)
    assert q is not None and not run.on_the_needle(q[None])[0][0]
    off = q - hidden
    assert np.dot(off, back) == pytest.approx(0.0, abs=0.5)  # square to the shaft's image (nearly straight)
    assert np.linalg.norm(off) == pytest.approx(2 * run.cfg.guards.tool_clear_px)


def test_a_click_too_far_to_see_sharply_is_reached_in_hops_and_landed_on(sim: EyeSim) -> None:
    """Spread 0.15 × |d| (the network's habit, exaggerated): from 2.5 mm up a click 200 px (8 mm) away is
    refused without transit. With it the tool hops, each hop to rest 1 mm above a point seen ahead of the
    tip, never nearer the retina than that until the landing, and lands on the goal."""
    goal_uv = np.array([[470.0, 320.0]])
    for hops in (0, TransitConfig().max_hops):
        run = make_runner(sim, cfg=TaskConfig(transit=TransitConfig(max_hops=hops)))
        run.robot.reset(3000, 32, False)  # type: ignore[attr-defined]
        sim.place_tip_above(np.array([300.0, 220.0]), 2.5)
        run.perception = Tampered(run.perception, vaguer_far)
        p0 = sim.state.p.copy()
        rec = run.navigate(*goal_uv[0])
        if hops == 0:
            assert rec.status == "refused" and "uncertainty" in rec.reason and np.array_equal(sim.state.p, p0)
            continue
        assert rec.status == "done", rec.reason
        goal = sim.pixel_to_retina(goal_uv)[0]
        assert np.linalg.norm(sim.state.p - goal) <= 0.02 and np.linalg.norm(sim.state.v) == 0.0
        tried = rec.result["transit"]["tried"]
        assert rec.result["transit"]["hops"] >= 3 and all(h["status"] == "done" for h in tried)
        clearance = np.array(rec.truth)[:, 1]
        assert clearance.min() >= 0.0
        hop_looks = [p for p in rec.predictions if "hop" in p]
        assert hop_looks and len(hop_looks) < len(rec.predictions)  # the hops' looks are marked
        # until the last hop's last look the tip kept about the hover's height over the retina (the
        # clearance is to the nearest retina point, under the sloping wall nearer than straight down)
        T = np.array(rec.path)[:, 0]
        hopping = T <= max(p["t"] for p in hop_looks)
        assert clearance[hopping].min() > 0.8
        for h in tried:  # each hop ended at rest about 1 mm above the retina beneath it
            tip = np.array(h["tip"])
            below = sim.pixel_to_retina(sim.project(tip[None]))[0]
            assert tip[2] - below[2] == pytest.approx(TransitConfig().hover_mm, abs=0.05)


def test_transit_stops_at_rest_with_its_reason_where_nothing_ahead_is_seen_sharply(sim: EyeSim) -> None:
    """Sharp only within 1 mm of the tip: from 2.5 mm up neither the goal nor any hop's point is, nor the
    point beneath the tip. No hop closes in on an uncertain estimate: the task is refused with the reason
    and the tool never moved."""
    run = make_runner(sim)
    run.robot.reset(3000, 33, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([300.0, 220.0]), 2.5)

    def blunt(e: Estimate) -> Estimate:
        near = np.linalg.norm(e.d, axis=1, keepdims=True) <= 1.0
        return dataclasses.replace(e, spread=np.where(near, 0.05, 1.0) * np.ones(3))

    run.perception = Tampered(run.perception, blunt)
    p0 = sim.state.p.copy()
    rec = run.navigate(470.0, 320.0)
    assert rec.status == "refused", rec.reason
    assert rec.reason.startswith("guarded transit stopped after 0 hops"), rec.reason
    assert "after 0 hops" in rec.reason and not rec.path  # 40, 20, 10 px ahead and beneath: none sharp
    assert np.array_equal(sim.state.p, p0) and np.linalg.norm(sim.state.v) == 0.0


def test_a_transit_that_sees_nothing_sharply_from_where_the_tool_is_sets_out_from_a_known_rest(
    sim: EyeSim,
) -> None:
    """The network blunt from one spot (everything's spread 1 mm there, as near the retina after work): on a
    fresh eye a click from there is refused; after a click reached in hops, the same click from the same
    spot flies to the hops' rest that looked nearest it, never nearer the retina on the way than at its
    ends, hops on from there and lands."""
    goal_uv = np.array([420.0, 290.0])
    for worked in (False, True):
        run = make_runner(sim)
        run.robot.reset(3000, 32, False)  # type: ignore[attr-defined]
        run.perception = Tampered(run.perception, vaguer_far)
        if worked:
            sim.place_tip_above(np.array([300.0, 220.0]), 2.5)
            first = run.navigate(470.0, 320.0)
            assert first.status == "done" and first.result["transit"]["hops"] >= 3, first.reason
            assert len(run.known_retina().rests) == first.result["transit"]["hops"]
        sim.place_tip_above(np.array([250.0, 330.0]), 0.4)
        spot = sim.state.p.copy()
        run.perception = Tampered(run.perception.inner, blunt_at(sim, spot))
        rec = run.navigate(*goal_uv)
        if not worked:
            assert rec.status == "refused" and "guarded transit stopped after 0 hops" in rec.reason
            assert np.array_equal(sim.state.p, spot)
            continue
        assert rec.status == "done", rec.reason
        assert np.linalg.norm(sim.state.p - sim.pixel_to_retina(goal_uv[None])[0]) <= 0.02
        tried = rec.result["transit"]["tried"]
        restart = [k for k, h in enumerate(tried) if h.get("then") == "to a known rest"]
        assert len(restart) == 1 and tried[restart[0]]["step_px"] == 0.0
        assert all(h["status"] == "done" for h in tried[restart[0] + 1 :])
        rest = np.array([(r[1], r[2], r[3]) for r in rec.path])  # the tip along the flights
        rests = run.known_retina().rests_now(run.robot.sclera_point())
        assert np.min(np.linalg.norm(rest[:, None] - rests[None], axis=2)) < 0.01  # at a known rest
        clear = np.array(rec.truth)[:, 1]
        T = np.array(rec.path)[:, 0]
        to_rest = T <= min(p["t"] for p in rec.predictions if p.get("hop", -1) > restart[0])
        assert clear[to_rest].min() >= 0.4 - 0.01  # the chord to the rest: never nearer than its ends


def test_transit_on_a_moving_eye_follows_the_clicked_point_on_the_port(sim: EyeSim) -> None:
    """On a translating eye the clicked point rides on the port through the hops: the landing is on the
    point where the eye has taken it."""
    run = make_runner(sim, TRANSLATING)
    run.robot.reset(3000, 34, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([300.0, 220.0]), 2.5)
    run.perception = Tampered(run.perception, vaguer_far)
    goal_eye = sim.to_eye(sim.pixel_to_retina(np.array([[450.0, 300.0]]))[0])
    rec = run.navigate(450.0, 300.0)
    assert rec.status == "done", rec.reason
    assert rec.result["transit"]["hops"] >= 2
    assert np.linalg.norm(sim.state.p - sim.from_eye(goal_eye)) <= 0.03
    assert np.array(rec.truth)[:, 1].min() >= -0.01


def test_a_navigation_begun_at_its_landing_first_backs_out_along_the_shaft(sim: EyeSim) -> None:
    """From contact the network's look beneath and beside the tip is least sure of its depth (a hover over
    a point seen from there went 0.8 mm into the retina): the next click first backs the tip out 1 mm
    along the shaft, toward the port, inside the eye and away from the wall, and then flies. A tip that has
    moved since its landing is not lifted."""
    run = make_runner(sim)
    run.robot.reset(3000, 36, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([320.0, 240.0]), 1.5)
    assert run.navigate(330.0, 250.0).status == "done"
    p, axis, _ = run.insertion()
    rec = run.navigate(370.0, 230.0)
    assert rec.status == "done", rec.reason
    path = np.array(rec.path)[:, 1:4]
    lifted = p - run.cfg.guards.lift_mm * axis
    k = int(np.argmin(np.linalg.norm(path - lifted, axis=1)))
    assert np.linalg.norm(path[k] - lifted) < 0.01  # it came to the lifted point …
    off = path[: k + 1] - p
    along = off @ axis
    assert np.all(np.linalg.norm(off - np.outer(along, axis), axis=1) < 0.01)  # … back along the shaft
    assert np.all(along <= 1e-6) and np.array(rec.truth)[: k + 1, 1].min() >= -0.01
    assert np.linalg.norm(sim.state.p - sim.pixel_to_retina(np.array([[370.0, 230.0]]))[0]) <= 0.02
    assert run.retract(1.0).status == "done"
    assert not working.lift_off(run, rec)  # no longer at its landing
