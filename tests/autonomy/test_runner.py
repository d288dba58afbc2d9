"""The runner's own tasks and checks: retract along the shaft, a click on the needle, a plan made again over
longer to keep within a rate limit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autonomy.tasks.config import TaskConfig
from sim.simulator import EyeSim
from tests.autonomy.conftest import Tampered, make_runner


def test_retract_backs_out_along_the_shaft_without_perception(sim: EyeSim) -> None:
    run = make_runner(sim)
    run.robot.reset(3002, 11, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([300.0, 260.0]), 0.0)  # on the retina, as after a landing
    p0, axis = sim.state.p.copy(), sim.state.axis
    run.perception = Tampered(run.perception, lambda e: pytest.fail("retract must not need perception"))
    rec = run.retract(2.0)
    assert rec.status == "done", rec.reason
    assert np.linalg.norm(sim.state.p - (p0 - 2.0 * axis)) <= 0.02  # 2 mm back along the shaft
    assert abs(rec.result["retracted_mm"] - 2.0) <= 0.02
    tr = np.array(rec.truth)
    # it only ever rises off the retina (the shaft is inclined: 2 mm back along it is ~0.8 mm up)
    assert np.all(np.diff(tr[:, 1]) >= -1e-6) and tr[-1, 1] > 0.5
    assert tr[:, 2].max() <= 0.05  # the port held
    assert np.linalg.norm(sim.state.v) == 0.0
    assert all(p["validation"]["ok"] for p in rec.plans)


@pytest.mark.parametrize("mm", [0.0, -1.0, 6.0, float("nan")])
def test_retract_out_of_range_is_refused_and_nothing_moves(sim: EyeSim, mm: float) -> None:
    run = make_runner(sim)
    run.robot.reset(3002, 12, False)  # type: ignore[attr-defined]
    p0 = sim.state.p.copy()
    rec = run.retract(mm)
    assert rec.status == "refused" and "must be above 0" in (rec.reason or "")
    assert np.array_equal(sim.state.p, p0)


def test_retract_never_backs_the_tip_out_of_the_port(sim: EyeSim) -> None:
    run = make_runner(sim)
    run.robot.reset(3002, 13, False)  # type: ignore[attr-defined]
    sim.insert_tool(sim.port + 4.0 * (sim.eye_center - sim.port) / np.linalg.norm(sim.eye_center - sim.port))
    p0 = sim.state.p.copy()
    rec = run.retract(2.0)  # would leave 2 mm past the port: less than min_insertion_mm (3 mm)
    assert rec.status == "refused" and "past the port" in (rec.reason or "")
    assert np.array_equal(sim.state.p, p0)


def test_a_click_on_the_needle_is_refused_and_nothing_moves(sim: EyeSim) -> None:
    """The retina under the shaft's image is hidden: navigate and vessel refuse such pixels before moving,
    and a click beside the shaft (or at the tip, which every landing covers) still flies."""
    run = make_runner(sim)
    run.robot.reset(3003, 14, False)  # type: ignore[attr-defined]
    sim.place_tip_above(np.array([320.0, 240.0]), 2.0)
    p, axis = sim.state.p.copy(), sim.state.axis
    on, further = sim.project(np.array([p - 2.0 * axis, p - 3.0 * axis]))  # the shaft's image
    along = (further - on) / np.linalg.norm(further - on)
    beside = on + 20.0 * np.array([-along[1], along[0]])  # 20 px off the shaft, square to it
    for rec in (run.navigate(*on), run.follow_vessel(np.array([beside, on]))):
        assert rec.status == "refused" and "on the needle" in (rec.reason or ""), rec.reason
        assert np.array_equal(sim.state.p, p) and not rec.path
    rec = run.navigate(*beside)
    assert rec.status == "done", rec.reason
    sim.place_tip_above(np.array([300.0, 250.0]), 1.0)
    rec = run.navigate(*sim.tip_pixel())  # on the tip itself: the point the tip covers, allowed
    assert rec.status == "done", rec.reason


def test_a_short_move_too_fast_for_a_rate_limit_is_made_again_over_longer(sim: EyeSim) -> None:
    # the shortest blind move backs 0.5 mm out in 0.15 s, near 130 mm/s² at its peak: over a 30 mm/s² limit
    cfg = TaskConfig()
    limits = dataclasses.replace(cfg.flight.limits, max_accel_mm_s2=30.0)
    run = make_runner(
        sim, cfg=dataclasses.replace(cfg, flight=dataclasses.replace(cfg.flight, limits=limits))
    )
    run.robot.reset(3002, 14, False)  # type: ignore[attr-defined]
    rec = run.retract(0.5)
    assert rec.status == "done", rec.reason
    first, again = rec.plans
    assert first["N"] == cfg.flight.min_blind_nodes and not first["validation"]["ok"]
    assert first["validation"]["reasons"][0].startswith("tip acceleration")
    assert again["validation"]["ok"] and again["N"] > first["N"]
    assert again["validation"]["max_accel_mm_s2"] <= 30.0
    P = np.array(rec.path)  # as flown: the tip's acceleration kept within the limit
    v = np.diff(P[:, 1:4], axis=0) / np.diff(P[:, 0])[:, None]
    assert np.linalg.norm(np.diff(v, axis=0), axis=1).max() / run.robot.config.dt <= 30.0 * 1.05
