"""Safety properties of the tasks (docs/SAFETY.md lists property → test). Oracle perception, test eyes."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np
import pytest

import autonomy.tasks.runner as tasks_mod
from autonomy.perception import Estimate
from autonomy.tasks import FlightConfig, GuardConfig, TaskConfig, TaskRunner
from planning.ddp import DDPConfig
from planning.validation import PlanLimits
from sim.simulator import EyeSim, SimFault
from tests.autonomy.conftest import Tampered, make_runner

UV = (330.0, 250.0)


def _start(run: TaskRunner, sim: EyeSim, seed: int) -> None:
    """The tip 2.5 mm up, 45 px short of UV: the shaft trails away from the goal, which it would otherwise
    hide (a click on the needle is refused)."""
    run.robot.reset(3000, seed, False)  # type: ignore[attr-defined]
    sim.place_tip_short_of(np.array(UV), 45.0, 2.5)


def test_p1_a_stale_estimate_is_never_acted_on(sim: EyeSim) -> None:
    old = (lambda e: dataclasses.replace(e, time=e.time - 1.0), "old")
    before_reset = (lambda e: dataclasses.replace(e, episode=e.episode - 1), "before a reset")
    for edit, why in [old, before_reset]:
        run = make_runner(sim)
        _start(run, sim, 21)
        run.perception = Tampered(run.perception, edit)
        p0 = sim.state.p.copy()
        rec = run.navigate(*UV)
        assert rec.status == "refused" and why in rec.reason
        assert np.array_equal(sim.state.p, p0) and rec.path == []


def test_p2_a_plan_breaking_the_sclera_limit_is_refused(sim: EyeSim) -> None:
    cfg = TaskConfig(flight=FlightConfig(limits=PlanLimits(max_sclera_mm=1e-9)))
    run = make_runner(sim, cfg=cfg)
    _start(run, sim, 22)
    rec = run.navigate(*UV)
    assert rec.status == "refused" and "sclera error" in rec.reason and rec.path == []
    assert rec.plans[-1]["validation"]["ok"] is False


def test_p3_commands_are_clamped_and_no_executed_state_leaves_the_limits(sim: EyeSim) -> None:
    run = make_runner(sim)
    _start(run, sim, 23)
    x = run.robot.state()
    lim = run.cfg.flight.limits
    u = run.clamp(np.array([1e6, -1e6, 1e6, 1e3, 0.0, 0.0]), x)
    v_next = x[12:15] + u[0:3] * run.robot.config.dt
    assert (
        np.linalg.norm(u[0:3]) <= lim.max_accel_mm_s2 + 1e-9
        and np.linalg.norm(u[3:6]) <= run.cfg.flight.max_torque
    )
    assert np.linalg.norm(v_next) <= lim.max_speed_mm_s + 1e-9
    rec = run.navigate(*UV)
    assert rec.status == "done", rec.reason
    P = np.array(rec.path)[:, 1:4]
    v = np.diff(P, axis=0) / run.robot.config.dt
    assert np.linalg.norm(v, axis=1).max() <= lim.max_speed_mm_s
    assert (np.linalg.norm(np.diff(v, axis=0), axis=1) / run.robot.config.dt).max() <= lim.max_accel_mm_s2


def test_p6_an_external_push_off_the_plan_is_a_tracking_fault(sim: EyeSim) -> None:
    run = make_runner(sim)
    _start(run, sim, 24)
    t0 = sim.time
    run.robot.push = lambda t: np.array([250.0, 0.0, 0.0]) if t > t0 + 0.1 else np.zeros(3)  # type: ignore[attr-defined]
    try:
        rec = run.navigate(*UV)
    finally:
        run.robot.push = None  # type: ignore[attr-defined]
    assert rec.status == "failed" and rec.fault == "tracking", rec.reason
    assert np.linalg.norm(sim.state.v) == 0.0  # held where the fault was found


def test_p7_a_simulator_fault_fails_the_task_and_the_tool_does_not_teleport(
    sim: EyeSim, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = make_runner(sim)
    _start(run, sim, 25)
    real_step, calls = sim.step, {"n": 0}

    def faulty(u: Any, push_world: Any = None) -> Any:
        calls["n"] += 1
        if calls["n"] == 20:
            raise SimFault("MuJoCo warning(s): mjWARN_BADQACC")
        return real_step(u, push_world)

    monkeypatch.setattr(sim, "step", faulty)
    rec = run.navigate(*UV)
    assert rec.status == "failed" and rec.fault == "simulator" and "BADQACC" in rec.reason
    assert len(rec.path) == 19 and np.allclose(sim.state.p, rec.path[-1][1:4])  # stays at the last good state


def test_p8_planner_failure_is_a_refused_task(sim: EyeSim, monkeypatch: pytest.MonkeyPatch) -> None:
    run = make_runner(sim, cfg=TaskConfig(flight=FlightConfig(ddp=DDPConfig(max_iterations=1))))
    _start(run, sim, 26)
    rec = run.navigate(*UV)
    assert rec.status == "refused" and "solver status is max_iterations" in rec.reason and rec.path == []

    real = tasks_mod.solve

    def nan_solve(*a: Any, **k: Any) -> Any:
        res = real(*a, **k)
        X = res.X.copy()
        X[5, 0] = np.nan
        return dataclasses.replace(res, X=X)

    run = make_runner(sim)
    monkeypatch.setattr(tasks_mod, "solve", nan_solve)
    rec = run.navigate(*UV)
    assert rec.status == "refused" and "non-finite" in rec.reason and rec.path == []


def test_p9_a_predicted_goal_off_the_fitted_retina_pauses(sim: EyeSim) -> None:
    run = make_runner(sim)
    _start(run, sim, 27)
    assert run.localize().status == "done"

    def deeper(e: Estimate) -> Estimate:  # 2 mm beyond the retina along the view ray
        w = e.world + np.array([0.0, 0.0, -2.0])
        return dataclasses.replace(e, world=w)

    run.perception = Tampered(run.perception, deeper)
    p0 = sim.state.p.copy()
    rec = run.navigate(*UV)
    assert rec.status == "refused" and "off the localized retina" in rec.reason
    assert np.array_equal(sim.state.p, p0)


def _braked_then_flew_on(rec: Any, what: str) -> None:
    """One hold, of ``what``, in the record: the tool braked there (the step after it moved far less than
    the step before) and the task flew on from rest to land."""
    assert rec.status == "done", rec.reason
    assert [h["what"] for h in rec.holds] == [what] and rec.holds[0]["s"] > 0.2, rec.holds
    t = np.array([p[0] for p in rec.path])
    xyz = np.array([p[1:] for p in rec.path])
    i = int(np.searchsorted(t, rec.holds[0]["t"], side="right"))  # the first step flown after the brake
    assert 1 <= i < len(t) - 1
    before, after = (float(np.linalg.norm(xyz[j] - xyz[j - 1])) for j in (i - 1, i))
    assert before > 0 and after < 0.5 * before, (before, after)


def test_a_slow_perception_call_in_flight_brakes_the_tool_and_the_task_goes_on(sim: EyeSim) -> None:
    run = make_runner(sim, cfg=TaskConfig(guards=GuardConfig(max_compute_s=0.2)))
    _start(run, sim, 28)
    calls = {"n": 0}

    def slow(e: Estimate) -> Estimate:
        calls["n"] += 1
        if calls["n"] == 3:
            time.sleep(0.3)  # a blocking call inside the loop
        return e

    run.perception = Tampered(run.perception, slow)
    goal = sim.pixel_to_retina(np.array([UV]))[0]
    rec = run.navigate(*UV)
    _braked_then_flew_on(rec, "perception")
    assert np.linalg.norm(sim.state.p - goal) < 0.05  # landed all the same
    assert np.array(rec.truth)[:, 1].min() >= 0.0
    assert np.linalg.norm(sim.state.v) == 0.0


def test_a_slow_plan_in_flight_brakes_the_tool_and_is_solved_again_from_rest(
    sim: EyeSim, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first replan is slow: the tool brakes, the plan is solved again from where it stopped (never
    flown from the moving state it was made for), and the landing goes on."""
    run = make_runner(sim, cfg=TaskConfig(guards=GuardConfig(max_compute_s=0.2)))
    _start(run, sim, 28)
    real, starts = tasks_mod.solve, []

    def solve(problem: Any, x0: Any, *a: Any, **kw: Any) -> Any:
        starts.append(np.array(x0))
        if len(starts) == 2:
            time.sleep(0.3)
        return real(problem, x0, *a, **kw)

    monkeypatch.setattr(tasks_mod, "solve", solve)
    rec = run.navigate(*UV)
    _braked_then_flew_on(rec, "planning")
    assert np.any(starts[1][12:18] != 0.0) and not np.any(starts[2][12:18])  # solved again from rest
    assert np.array_equal(starts[2][0:3], starts[1][0:3])  # where the brake held it
    assert len(rec.timings["plan_ms"]) == len(rec.plans) + 1  # the slow solve's time is kept too


def test_an_approach_that_never_closes_in_is_a_timeout_fault(sim: EyeSim) -> None:
    run = make_runner(sim, cfg=TaskConfig(flight=FlightConfig(max_navigate_s=0.5)))
    _start(run, sim, 29)

    def receding(e: Estimate) -> Estimate:  # a goal that keeps 0.3 mm above and 0.2 mm beside the tip
        return dataclasses.replace(e, world=(sim.state.p + np.array([0.2, 0.0, 0.3]))[None])

    run.perception = Tampered(run.perception, receding)
    rec = run.navigate(*UV)
    assert rec.status == "failed" and rec.fault == "timeout", rec.reason
    assert rec.path[-1][0] - rec.path[0][0] <= 0.5 + 0.1 + 1e-9  # stopped within one replan of the limit
    assert np.linalg.norm(sim.state.v) == 0.0


def test_a_goal_that_runs_away_with_the_tool_stops_it(sim: EyeSim) -> None:
    """What GoalNet does with the tip hidden inside the retina: the goal always a step ahead of the tip."""
    run = make_runner(sim)
    _start(run, sim, 29)
    p0 = sim.state.p.copy()

    def ahead(e: Estimate) -> Estimate:  # 0.6 mm below and 0.2 mm beside the tip, wherever it is
        return dataclasses.replace(e, world=(sim.state.p + np.array([0.2, 0.0, -0.6]))[None])

    run.perception = Tampered(run.perception, ahead)
    rec = run.navigate(*UV)
    assert rec.status == "refused" and "moved" in rec.reason, rec.reason
    moved = float(np.linalg.norm(sim.state.p - p0))
    limit = run.cfg.fusion.max_goal_shift_mm
    # the fused goal trails the tip (it averages the last estimates), so the tip has moved past the limit
    # when the guard trips; it trips promptly, not at the end of a 20 s chase
    assert limit < moved < 2 * limit
    assert np.linalg.norm(sim.state.v) == 0.0


def test_an_implausible_eye_fit_is_refused_and_not_used(sim: EyeSim) -> None:
    run = make_runner(sim)
    _start(run, sim, 29)

    def flat(e: Estimate) -> Estimate:  # the points on a plane: the "sphere" through them is huge
        w = e.world.copy()
        w[:, 2] = w[:, 2].mean() + 1e-3 * np.arange(len(w)) % 0.01
        return dataclasses.replace(e, world=w)

    run.perception = Tampered(run.perception, flat)
    rec = run.localize()
    assert rec.status == "refused" and ("radius" in rec.reason or "no sphere" in rec.reason), rec.reason
    assert run.current_eye() is None


def test_a_slow_call_with_the_tool_at_rest_does_not_brake(sim: EyeSim) -> None:
    """A localization predicts many pixels at once with the tool still: slow is not dangerous there."""
    run = make_runner(sim, cfg=TaskConfig(guards=GuardConfig(max_compute_s=0.2)))
    _start(run, sim, 30)

    def slow(e: Estimate) -> Estimate:
        time.sleep(0.3)
        return e

    run.perception = Tampered(run.perception, slow)
    rec = run.localize()
    assert rec.status == "done", rec.reason
    assert rec.holds == [] and max(rec.timings["predict_ms"]) > 300
