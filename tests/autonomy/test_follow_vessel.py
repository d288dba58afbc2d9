"""Following a vessel with ground-truth perception: hover height, the clicked pixels, a moving eye."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autonomy.perception import Estimate
from sim.simulator import EyeSim
from tests.autonomy.conftest import SURVEY, TRANSLATING, Tampered, make_runner, path_speeds, vaguer_far


def test_a_vessel_flight_unlocalized_surveys_the_retina_and_its_waypoints_then_keeps_its_height(
    sim: EyeSim,
) -> None:
    """With the retina not localized and the waypoints too far to see sharply, the vessel task surveys the
    grid's stations and then its waypoints (their retina points are those seen from above each), fits the
    sphere and flies at hover height."""
    run = make_runner(sim, cfg=SURVEY)
    run.robot.reset(3002, 9, False)  # type: ignore[attr-defined]
    W = np.array([[250.0, 200.0], [290.0, 220.0], [330.0, 230.0], [370.0, 225.0], [410.0, 240.0]])
    sim.place_tip_short_of(W[0], 36.0, 2.0)
    run.perception = Tampered(run.perception, vaguer_far)
    rec = run.follow_vessel(W, 0.2)
    assert rec.status == "done", rec.reason
    flight = np.array(rec.truth)[rec.result["path_start"] :]
    assert np.max(np.abs(flight[:, 1] - 0.2)) <= 0.01
    assert np.array(rec.truth)[:, 1].min() > 0.1
    assert sum(p["label"] == "replan" for p in rec.plans) > 0  # the survey flew (replanned hops)


@pytest.mark.slow
@pytest.mark.parametrize("localized", [False, True])
def test_a_vessel_flight_after_a_survey_on_a_moving_eye_hovers_where_the_clicked_points_went(
    sim: EyeSim, localized: bool
) -> None:
    """The eye oscillates while the survey flies (~10 s), and the clicked points move on with it. The
    waypoints are seen on the clicked pixels' rays where the eye was at the click, moved on as the port has
    since (it rides on the eye), and passed where the points are then, to a replan's lag. Aimed at the
    clicked pixels as the frame shows them after the survey, the flight missed them by the eye's travel.
    An eye not localized is surveyed whole; one localized at rest first has only its waypoints surveyed
    (the tip 4 mm up sees none sharply), and its sphere moves on with the port meanwhile."""
    run = make_runner(sim, TRANSLATING, cfg=SURVEY)
    robot = run.robot
    robot.reset(3002, 9, False)  # type: ignore[attr-defined]
    W = np.array([[250.0, 200.0], [290.0, 220.0], [330.0, 230.0], [370.0, 225.0], [410.0, 240.0]])
    if localized:
        assert run.localize().status == "done"  # exact, from one frame, with the tool at rest
    sim.place_tip_short_of(W[0], 36.0, 4.0 if localized else 2.0)
    g = sim.pixel_to_retina(W)
    hover_in_eye = g + 0.2 * np.array([sim.inward_normal(p) for p in g]) - sim.eye_center
    run.perception = Tampered(run.perception, vaguer_far)
    rec = run.follow_vessel(W, 0.2)
    assert rec.status == "done", rec.reason
    res = rec.result
    passes = np.r_[res["path_start"] - 1, res["path_start"] + np.array(res["nodes"], int) - 1]
    at_eye = [robot.eye_centre_at(t) for t in np.array(rec.path)[passes, 0]]  # type: ignore[attr-defined]
    off = np.linalg.norm(np.array(res["tip_at_waypoints"]) - (hover_in_eye + at_eye), axis=1)
    assert np.linalg.norm(at_eye[0] - robot.eye_centre_at(0.0)) > 0.1  # type: ignore[attr-defined]
    assert off.max() <= 0.03, off


def test_vessel_flight_keeps_its_hover_height(sim: EyeSim) -> None:
    run = make_runner(sim)
    run.robot.reset(3002, 9, False)  # type: ignore[attr-defined]
    W = np.array([[250.0, 200.0], [290.0, 220.0], [330.0, 230.0], [370.0, 225.0], [410.0, 240.0]])
    sim.place_tip_short_of(W[0], 36.0, 2.0)  # the shaft trails away from the waypoints
    rec = run.follow_vessel(W, 0.2)
    assert rec.status == "done", rec.reason
    res = rec.result
    flight = np.array(rec.truth)[res["path_start"] :]
    assert np.max(np.abs(flight[:, 1] - 0.2)) <= 0.01  # hover height vs the true retina, all the way
    assert np.array(rec.truth)[:, 1].min() > 0.1  # never touches the retina
    at, Wp = np.array(res["tip_at_waypoints"]), np.array(res["waypoints"])
    assert np.max(np.linalg.norm(at - Wp, axis=1)) <= 0.005
    assert np.array_equal(res["planned_waypoints"], res["waypoints"])  # a still eye: never replanned
    speeds = path_speeds(rec)
    mid = np.array(res["nodes"][:-1]) + res["path_start"] - 1
    assert np.all(speeds[mid] > 0.5)  # flies through the waypoints without stopping


def test_a_vessel_flight_hovers_over_the_clicked_pixels_whatever_the_networks_sideways_error(
    sim: EyeSim,
) -> None:
    """On a localized eye the waypoints hover where the clicked pixels' rays meet the sphere, lifted along
    its normal. Waypoint estimates 0.06 mm off sideways (the network's are 0.01 mm on the test eyes) still
    carry the tip within 0.005 mm of the true hover points, though the estimates themselves are 0.06 mm
    off them."""
    W = np.array([[250.0, 200.0], [290.0, 220.0], [330.0, 230.0], [370.0, 225.0], [410.0, 240.0]])

    def sideways(e: Estimate) -> Estimate:
        return dataclasses.replace(e, world=e.world + np.array([0.05, -0.03, 0.0]))

    run = make_runner(sim)
    run.robot.reset(3002, 9, False)  # type: ignore[attr-defined]
    assert run.localize().status == "done"  # exact: the sphere is the eye's
    sim.place_tip_short_of(W[0], 36.0, 2.0)
    run.perception = Tampered(run.perception, sideways)
    rec = run.follow_vessel(W, 0.2)
    assert rec.status == "done", rec.reason
    g = sim.pixel_to_retina(W)
    true_hover = g + 0.2 * np.array([sim.inward_normal(p) for p in g])
    off = np.linalg.norm(np.array(rec.result["tip_at_waypoints"]) - true_hover, axis=1)
    assert np.array(rec.truth)[:, 1].min() > 0.1
    assert off.max() <= 0.005
    seen = np.array([p["world"] for p in rec.predictions if len(p["uv"]) == len(W)][-1])
    assert np.all(np.linalg.norm(seen - g, axis=1) > 0.05)  # the estimates were that far off
