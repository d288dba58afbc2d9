"""Tracking a clicked retina point as the eye moves: against known image shifts and the simulator's truth."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from autonomy.perception import Estimate
from autonomy.pixel_tracker import PixelTracker, TrackerConfig, retina_features
from autonomy.robot import SimRobot
from autonomy.tasks import EyeMotionConfig, FlightConfig, TaskConfig, TaskRecord, TaskRunner
from sim.simulator import EyeSim
from tests.autonomy.conftest import TRANSLATING, Tampered, make_runner


def _shift(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    M = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]])
    return cv2.warpAffine(img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_CUBIC)


def test_features_ignore_shadow_and_fill_the_needle(sim: EyeSim) -> None:
    sim.reset(3000, 1, False)
    sim.place_tip_above(np.array([320.0, 240.0]), 3.0)  # needle far above: little of its shadow here
    img = sim.render()
    cfg = TrackerConfig()
    shaded = img.copy()
    shaded[200:280, 280:360] = (shaded[200:280, 280:360] * 0.5).astype(np.uint8)  # a shadow: r, g, b halved
    a, b = retina_features(img, cfg), retina_features(shaded, cfg)
    inner = (slice(210, 270), slice(290, 350))
    assert np.median(np.abs(a[inner] - b[inner])) < 0.01 * np.median(a[inner])
    grey = img.copy()
    grey[100:110, 100:400] = 180  # a grey bar (like the needle's shaft) is masked and filled in smoothly
    g = retina_features(grey, cfg)
    bar, around = g[100:110, 120:380], a[90:120, 120:380]
    assert np.median(np.abs(bar - a[100:110, 120:380])) < 0.01  # close to the hidden fundus …
    assert around.min() <= bar.min() and bar.max() <= around.max()  # … and no trace of the grey (0.33)


@pytest.mark.parametrize("d", [(0.0, 0.0), (3.3, -2.6), (-7.75, 5.25)])
def test_tracker_recovers_a_known_subpixel_shift(sim: EyeSim, d: tuple[float, float]) -> None:
    sim.reset(3001, 2, False)
    sim.place_tip_above(np.array([200.0, 150.0]), 2.0)
    img = sim.render()
    uv = np.array([[330.0, 250.0], [420.0, 300.0]])
    tr = PixelTracker(img, uv)
    got, found = tr.update(_shift(img, *d))
    assert found.all()
    assert np.max(np.abs(got - (uv + d))) < 0.1


def test_tracker_follows_the_moving_eye_past_the_moving_needle(sim: EyeSim) -> None:
    rng = np.random.default_rng(4)
    errs = []
    for trial in range(6):
        sim.reset(3000 + trial, trial, False)
        stage0 = sim.eye_center.copy()
        uv = np.array([rng.uniform(180, 460), rng.uniform(140, 340)])
        g = sim.pixel_to_retina(uv[None])[0]
        sim.place_tip_above(uv + rng.normal(0, 40, 2), 2.0)
        tr = PixelTracker(sim.render(), uv)
        off = np.r_[rng.uniform(-0.3, 0.3, 2), 0.0]
        sim.set_stage(stage0 + off)
        sim.place_tip_above(uv + rng.normal(0, 8, 2), float(rng.uniform(0.05, 0.6)))  # now near the point
        got, found = tr.update(sim.render())
        assert found.all()
        errs.append(np.linalg.norm(got[0] - sim.project((g + off)[None])[0]))
    assert max(errs) < 0.3, errs  # pixels (~0.01 mm); the eye moved up to 8 px


def test_a_still_eye_keeps_the_click_pixel_exactly_while_the_needle_passes(sim: EyeSim) -> None:
    """The needle moving through the patch jitters the raw match by tenths of a pixel; the dead band
    keeps a still eye's point exact, and once a point has moved it is tracked finely (hysteresis)."""
    rng = np.random.default_rng(7)
    raw_jitter = []
    for trial in range(4):
        sim.reset(3010 + trial, trial, False)
        uv = np.array([rng.uniform(200, 440), rng.uniform(160, 320)])
        sim.place_tip_above(uv + rng.normal(0, 40, 2), 2.0)
        img = sim.render()
        still, raw = PixelTracker(img, uv), PixelTracker(img, uv, TrackerConfig(still_px=0.0))
        for h in (1.0, 0.4, 0.1):
            sim.place_tip_above(uv + rng.normal(0, 6, 2), h)
            frame = sim.render()
            got, found = still.update(frame)
            assert found.all() and np.array_equal(got[0], uv)
            raw_jitter.append(float(np.linalg.norm(raw.update(frame)[0][0] - uv)))
    assert 0.0 < max(raw_jitter) < TrackerConfig().still_px, raw_jitter  # the band covers the jitter
    sim.reset(3010, 0, False)
    img = sim.render()
    uv = np.array([[320.0, 240.0]])
    tr = PixelTracker(img, uv)
    band = TrackerConfig().still_px
    assert np.array_equal(tr.update(_shift(img, 0.6 * band, 0.0))[0], uv)  # within the band: the click pixel
    assert abs(tr.update(_shift(img, 1.5 * band, 0.0))[0][0, 0] - (320 + 1.5 * band)) < 0.1  # left it …
    assert abs(tr.update(_shift(img, 0.6 * band, 0.0))[0][0, 0] - (320 + 0.6 * band)) < 0.1  # … tracked since


def test_tracker_keeps_the_last_pixel_when_it_cannot_find_the_point(sim: EyeSim) -> None:
    sim.reset(3002, 3, False)
    img = sim.render()
    tr = PixelTracker(img, np.array([[320.0, 240.0]]))
    got, found = tr.update(np.zeros_like(img))  # the view is lost (black)
    assert not found.any()
    assert np.allclose(got, [[320.0, 240.0]])


def _moving_landing(sim: EyeSim, cfg: TaskConfig) -> tuple[TaskRecord, np.ndarray, float, SimRobot]:
    """A landing on a moving eye (0.3 mm at 0.2 Hz), exact perception: the record, the clicked point in the
    eye's frame, how far from where the eye has taken it the tip lands, and the robot."""
    run = make_runner(sim, TRANSLATING, cfg=cfg)
    robot = run.robot
    assert isinstance(robot, SimRobot)
    robot.reset(3003, 11, False)
    uv = np.array([300.0, 220.0])
    sim.place_tip_above(uv + np.array([45.0, 35.0]), 2.5)
    g_eye = sim.pixel_to_retina(uv[None])[0] - sim.eye_center  # the clicked point, in the eye
    rec = run.navigate(*uv)
    assert rec.status == "done", rec.reason
    return rec, g_eye, float(np.linalg.norm(sim.state.p - (g_eye + sim.eye_center))), robot


def test_at_rest_on_a_moving_eye_the_tool_rides_with_it(sim: EyeSim) -> None:
    """Between tasks (the service's idle ticks) the tool keeps its pose in the eye's frame: riding for 3 s,
    the sclera error stays under 0.01 mm and the tip within 0.01 mm of its point in the eye (it starts at
    rest as the eye moves at 0.38 mm/s: a lag of 0.007 mm for 0.1 s, then 0.001). Held still
    in the world, the eye slides the port off the shaft by over 0.1 mm. On a still eye riding moves
    nothing. A latched stop does not end the ride: braked in the world, the tool would slide as above."""

    def ride_3s(run: TaskRunner) -> tuple[float, float, float]:
        """Ride 3 s from 1 mm above a point: the worst sclera error and drift from the point in the eye, and
        the drift's median."""
        run.robot.reset(3003, 11, False)  # type: ignore[attr-defined]
        sim.place_tip_above(np.array([300.0, 220.0]), 1.0)
        tip_eye, t0 = sim.state.p - sim.eye_center, run.robot.time
        sclera, off = [], []
        for _ in range(60):
            run.ride(5)
            sclera.append(sim.sclera_error())
            off.append(float(np.linalg.norm(sim.state.p - sim.eye_center - tip_eye)))
        assert run.robot.time - t0 == pytest.approx(300 * sim.cfg.robot.dt)  # the eye moved on meanwhile
        return max(sclera), max(off), float(np.median(off))

    exact = TaskConfig(flight=FlightConfig(ride_deadband_mm=0.0))  # no sensor noise to ride out: no dead band
    run = make_runner(sim, TRANSLATING, cfg=exact)
    robot = run.robot
    sclera_max, off_max, _ = ride_3s(run)
    assert sclera_max < 0.01 and off_max < 0.01, (sclera_max, off_max)
    # the robot kept the port's track while idle: a task's first plan leads the port at its speed
    v = robot.sclera_velocity()
    lead = run.port_path(20)[-1] - robot.sclera_point()
    assert np.linalg.norm(v) > 0.1 and np.linalg.norm(lead - v * float(run.lead_s(0.2))) < 1e-9, (v, lead)
    # moved within the episode by another (here the test itself), it rides on from there, not back
    sim.place_tip_above(np.array([250.0, 250.0]), 1.5)
    moved = sim.state.p - sim.eye_center
    run.ride(50)
    assert np.linalg.norm(sim.state.p - sim.eye_center - moved) < 0.01
    robot.reset(3003, 11, False)
    sim.place_tip_above(np.array([300.0, 220.0]), 1.0)
    for _ in range(300):
        robot.apply(np.zeros(6))
    assert sim.sclera_error() > 0.1

    still = make_runner(sim)
    still.robot.reset(3003, 11, False)
    sim.place_tip_above(np.array([300.0, 220.0]), 1.0)
    x0 = still.robot.state()
    still.ride(50)
    assert np.array_equal(still.robot.state(), x0)  # exactly: a resting tool on a still eye never creeps
    sclera_max, off_max, _ = ride_3s(make_runner(sim, TRANSLATING, cfg=exact, stop=lambda: True))
    assert sclera_max < 0.01 and off_max < 0.01, (sclera_max, off_max)
    # the dead band that rides out a trocar's noise (0.03 mm) holds the tool only near its rest: once the
    # port has moved twice as far the tool follows it in full, not trailing it by the band
    assert ride_3s(make_runner(sim, TRANSLATING))[2] < 0.005


def test_navigate_lands_on_the_clicked_point_of_a_moving_eye(sim: EyeSim) -> None:
    """The eye drifts 0.3 mm at 0.2 Hz; the tip must land where the clicked point is now, not on what the
    clicked pixel shows now."""
    errors = {}
    for tracker in (TrackerConfig(), None):
        rec, _, errors[tracker is not None], _ = _moving_landing(
            sim, TaskConfig(eye_motion=EyeMotionConfig(tracker=tracker))
        )
        if tracker is not None:
            assert np.array(rec.truth)[:, 1].min() >= -0.05
    assert errors[True] <= 0.05, errors
    assert errors[True] < 0.5 * errors[False], errors  # tracking is what makes the difference


def test_navigate_on_a_moving_eye_rides_the_port_to_the_clicked_point(sim: EyeSim) -> None:
    """Riding on the port (``navigate_port_motion``), the clicked point's pixel is where the eye has taken
    it in every frame, and the goal, frozen for the last 0.1 mm of depth or not, moves on with the eye and
    is led to the landing: the tip lands on the point (0.005 mm off). Tracked through the image instead,
    the last plans aim where the point was when they were made, and the landing lags it (0.044 mm)."""
    errors = {}
    for riding in (True, False):
        rec, g_eye, errors[riding], robot = _moving_landing(
            sim, TaskConfig(eye_motion=EyeMotionConfig(navigate_port_motion=riding))
        )
        assert np.array(rec.truth)[:, 1].min() >= -0.01
        if riding:
            for e in rec.predictions:  # each frame's pixel: the clicked point's, where the eye had it
                seen = sim.project((g_eye + robot.eye_centre_at(e["t"]))[None])[0]
                # to 0.2 px: the pixel moves through the nominal calibration, whose scale is ~1 % off
                assert np.linalg.norm(np.array(e["uv"][0]) - seen) <= 0.2, (e["t"], e["uv"], seen)
    assert errors[True] <= 0.01 and errors[False] > 0.02, errors


def test_vessel_flight_follows_a_moving_eye(sim: EyeSim) -> None:
    """Replanned when the eye has moved, the flight keeps its hover height and its pivot at the port."""
    out = {}
    for tracker in (TrackerConfig(), None):
        run = make_runner(sim, TRANSLATING, cfg=TaskConfig(eye_motion=EyeMotionConfig(tracker=tracker)))
        robot = run.robot
        robot.reset(3002, 9, False)
        W = np.array([[250.0, 200.0], [290.0, 220.0], [330.0, 230.0], [370.0, 225.0], [410.0, 240.0]])
        sim.place_tip_short_of(W[0], 36.0, 2.0)  # the shaft trails away from the waypoints
        rec = run.follow_vessel(W, 0.2)
        assert rec.status == "done", rec.reason
        flight = np.array(rec.truth)[rec.result["path_start"] :]
        out[tracker is not None] = (np.abs(flight[:, 1] - 0.2).max(), flight[:, 2].mean())
        if tracker is not None:
            assert any(p["label"] == "vessel-replan" for p in rec.plans)
            assert np.array(rec.truth)[:, 1].min() > 0.1  # never near the retina
    hover, sclera = out[True]
    assert hover <= 0.05 and sclera <= 0.05, out
    assert sclera < 0.5 * out[False][1], out


def test_a_moving_eyes_vessel_flight_moves_its_sphere_as_the_port_did(sim: EyeSim) -> None:
    """Once the tool moves, every estimate errs 0.08 mm in depth, each frame the other way. Moved as the port
    did (it rides on the eye), the sphere and the waypoints need no frame: the flight keeps its hover height
    and passes through the planned waypoints. Moved as the network's view of the waypoints ahead did
    (``vessel_port_motion`` off), the flight takes the error in, or is refused for it."""
    hover: dict[bool, float] = {}
    for port_motion in (True, False):
        run = make_runner(
            sim, TRANSLATING, cfg=TaskConfig(eye_motion=EyeMotionConfig(vessel_port_motion=port_motion))
        )
        robot = run.robot
        robot.reset(3002, 9, False)
        calls = [0]

        def deeper_or_shallower(e: Estimate, robot: SimRobot = robot, calls: list[int] = calls) -> Estimate:
            if robot.time == 0.0:  # the localization's frame and the waypoints' first look, at rest
                return e
            calls[0] += 1
            return dataclasses.replace(e, world=e.world + [0.0, 0.0, 0.08 * (-1) ** calls[0]])

        run.perception = Tampered(run.perception, deeper_or_shallower)
        W = np.array([[250.0, 200.0], [290.0, 220.0], [330.0, 230.0], [370.0, 225.0], [410.0, 240.0]])
        sim.place_tip_short_of(W[0], 36.0, 2.0)
        rec = run.follow_vessel(W, 0.2)
        hover[port_motion] = float("inf")
        if rec.status == "done":
            flight = np.array(rec.truth)[rec.result["path_start"] :]
            hover[port_motion] = float(np.abs(flight[:, 1] - 0.2).max())
        if port_motion:
            assert rec.status == "done", rec.reason
            assert calls[0] == 0 and any(p["label"] == "vessel-replan" for p in rec.plans)
            at, planned = np.array(rec.result["tip_at_waypoints"]), np.array(rec.result["planned_waypoints"])
            assert np.max(np.linalg.norm(at - planned, axis=1)) <= 0.005
    assert hover[True] <= 0.02 and hover[False] > 0.04, hover
