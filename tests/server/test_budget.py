"""The live view's frame budget (server.budget) and the engine's rule for drawing a task's view frames."""

import time

import pytest
from fastapi.testclient import TestClient

from server.budget import PARTS, Budget, breakdown
from server.engine import Engine
from tests.server.conftest import AUTH


def test_the_budget_counts_parts_only_while_a_task_runs_and_splits_the_span() -> None:
    b = Budget()
    with b.part("render"):  # no task: not counted
        time.sleep(0.01)
    b.count("frames")
    before = b.totals()
    assert before["wall_s"] == 0 and before["parts"]["render"]["calls"] == 0 and before["frames"] == 0
    b.begin(sim_time=1.0)
    with b.part("render"):
        time.sleep(0.03)
    b.add("planning", 0.02)
    b.count("frames")
    b.count("skipped")
    time.sleep(0.05)  # the control loop's own time
    b.end(sim_time=1.1)
    out = breakdown(before, b.totals())
    p = out["parts"]
    assert out["wall_s"] == pytest.approx(0.10, abs=0.03)
    assert out["sim_per_wall"] == pytest.approx(0.1 / out["wall_s"])
    assert p["render"]["ms_per_call"] == pytest.approx(30, abs=10) and p["render"]["per_s"] > 0
    assert p["planning"]["ms_per_call"] == pytest.approx(20)
    assert out["frames_per_s"] == out["skipped_per_s"] == pytest.approx(1 / out["wall_s"])
    # the parts and the control loop's rest make up the span
    assert sum(p[k]["share"] for k in (*PARTS, "control")) == pytest.approx(1.0)
    assert p["control"]["share"] > 0.3  # the 50 ms slept outside any part
    assert p["control"]["waiting_share"] > 0.3  # asleep, the thread did not run: counted as waiting
    assert breakdown(b.totals(), b.totals()) == {"wall_s": 0.0}


def test_a_frame_the_simulator_thread_draws_leaves_its_loop_at_most_a_frame_behind(engine: Engine) -> None:
    """The frames a task's view is due are drawn when a frame's recent cost leaves the loop at most one
    frame period behind its real-time pace, never left for longer than an idle frame's period, always
    when not paced."""
    period, lag = 1.0 / engine.settings.idle_fps, 1.0 / engine.settings.camera_fps

    def draws(ahead: float | None, since_last: float) -> tuple[bool, int]:
        def go() -> tuple[bool, int]:
            engine._frame_cost.clear()
            engine._frame_cost.extend([0.02] * 5)
            engine.stream.last_time = engine.sim.time - since_last
            n = engine.robot.frames
            engine.sim.time += 1e-3  # a new sim time: a frame drawn is a new render
            return engine._draw_frame(engine.sim.time, ahead), engine.robot.frames - n

        return engine.call(go)  # type: ignore[no-any-return]

    assert draws(None, 0.0) == (True, 1)  # not paced
    assert draws(0.03, 0.0) == (True, 1)  # ahead by more than a frame costs (0.02 s)
    assert draws(0.02 - lag + 0.002, 0.0) == (True, 1)  # it leaves the loop less than a period behind
    assert draws(0.02 - lag - 0.002, 0.0) == (False, 0)  # more: left out
    assert draws(-0.5, 0.0) == (False, 0)  # far behind its pace
    assert draws(-0.5, period) == (True, 1)  # but the view is never older than an idle frame's period


def test_metrics_report_the_budget_of_the_tasks_that_ran(client: TestClient, engine: Engine) -> None:
    before = client.get("/api/v1/metrics").json()["budget"]
    frame_id = client.get("/api/v1/state").json()["frame_id"]
    r = client.post(
        "/api/v1/tasks", json={"type": "navigate", "u": 330, "v": 250, "frame_id": frame_id}, headers=AUTH
    )
    assert r.status_code == 201
    assert engine.wait_idle(60)
    rec = client.get(f"/api/v1/tasks/{r.json()['id']}").json()["record"]
    after = client.get("/api/v1/metrics").json()["budget"]
    calls = {k: after["parts"][k]["calls"] - before["parts"][k]["calls"] for k in PARTS}
    assert calls["perception"] == len(rec["timings"]["predict_ms"]) > 0
    assert calls["planning"] == len(rec["timings"]["plan_ms"]) > 0
    assert calls["render"] >= calls["perception"]  # each prediction's frame at least, each published
    assert calls["publish"] == calls["render"]  # the simulator thread's frames
    assert after["frames"] - before["frames"] == calls["publish"] + after["painted"] - before["painted"]
    assert after["sim_s"] - before["sim_s"] == pytest.approx(
        len(rec["path"]) * engine.robot.config.dt, abs=0.05
    )
    out = breakdown(before, after)
    assert 0 < out["parts"]["render"]["share"] < 1 and out["cores_busy"] > 0
