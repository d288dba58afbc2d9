"""Faults injected at the service (docs/SAFETY.md, properties 29–33). For each: the tool ends held (velocity
zero), the task's record says what happened, no record is lost, and the service serves the next task.
Each fault is placed by a hook at a known point (not by sleeps that usually land in time)."""

from __future__ import annotations

import dataclasses
import json
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

import autonomy.tasks.runner as runner_module
from server.app import create_app
from server.engine import Engine
from sim.simulator import SimFault
from tests.server.conftest import AUTH, TOKEN, make_settings, next_message

FINAL = ("done", "refused", "stopped", "failed")


def _until(cond: Callable[[], Any], timeout: float = 30.0, what: str = "") -> None:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what or cond}")
        time.sleep(0.01)


def _task(client: TestClient, task_id: str) -> dict[str, Any]:
    return dict(client.get(f"/api/v1/tasks/{task_id}").json())


def _wait(client: TestClient, task_id: str, timeout: float = 60.0) -> dict[str, Any]:
    _until(lambda: _task(client, task_id)["status"] in FINAL, timeout, f"task {task_id} to end")
    return _task(client, task_id)


def _health(client: TestClient) -> tuple[int, dict[str, Any]]:
    r = client.get("/api/v1/health")
    return r.status_code, dict(r.json())


def _held(engine: Engine) -> None:
    """The tool is at rest: zero velocity, linear and angular (read on the simulator thread)."""
    v, w = engine.call(lambda: (engine.sim.state.v.copy(), engine.sim.state.w.copy()))
    assert not np.any(v) and not np.any(w), (v, w)


def _retract(client: TestClient, mm: float = 0.5) -> str:
    r = client.post("/api/v1/tasks", json={"type": "retract", "mm": mm}, headers=AUTH)
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def _next_task_runs(client: TestClient, engine: Engine) -> None:
    """The service serves the next task: a small retract runs to done (after a reset where STOP latched)."""
    if engine.stopped:
        assert client.post("/api/v1/reset", json={}, headers=AUTH).status_code == 200
    t = _wait(client, _retract(client))
    assert t["status"] == "done", t["reason"]
    _held(engine)
    assert _health(client)[0] == 200


def _db_status(db: Path, task_id: str) -> str:
    """The task's status as the database file holds it (not what the store shows while a write waits)."""
    c = sqlite3.connect(db, timeout=5.0)
    try:
        return str(c.execute("SELECT status FROM tasks WHERE id = ?", (task_id,)).fetchone()[0])
    finally:
        c.close()


@pytest.fixture
def quick_guards(engine: Engine, monkeypatch: pytest.MonkeyPatch) -> float:
    """A compute limit of 0.5 s in flight (``guards.max_compute_s``), so a slow call need take only 1 s."""
    cfg = engine.runner.cfg
    monkeypatch.setattr(
        engine.runner,
        "cfg",
        dataclasses.replace(cfg, guards=dataclasses.replace(cfg.guards, max_compute_s=0.5)),
    )
    return 1.0


# ---------------------------------------------------------------------------------------------- STOP
def test_a_stop_acknowledged_while_a_reset_is_under_way_stays_latched(
    client: TestClient, engine: Engine, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The reset is held inside the simulator's reset (a hook on the simulator thread), so the STOP lands
    at a known point: after the reset was received, before it ends. It stays latched, and only a reset
    received after it clears it. A STOP before a reset is cleared by that reset."""
    assert client.post("/api/v1/stop").json() == {"stopped": True}
    assert client.post("/api/v1/reset", json={}, headers=AUTH).json()["stopped"] is False
    entered, release = threading.Event(), threading.Event()
    real = engine.robot.reset

    def held_reset(*args: Any) -> None:
        entered.set()
        assert release.wait(30)
        real(*args)

    monkeypatch.setattr(engine.robot, "reset", held_reset)
    done: list[bool] = []
    resetting = threading.Thread(target=lambda: done.append(engine.reset(None, None, None) is None))
    resetting.start()
    try:
        assert entered.wait(30)
        assert client.post("/api/v1/stop").json() == {"stopped": True}  # acknowledged mid-reset
    finally:
        release.set()
        resetting.join(30)
    assert done == [True]
    assert client.get("/api/v1/state").json()["stopped"] is True
    r = client.post("/api/v1/tasks", json={"type": "retract", "mm": 0.5}, headers=AUTH)
    assert r.status_code == 409 and "reset" in r.json()["detail"]
    monkeypatch.undo()
    assert client.post("/api/v1/reset", json={}, headers=AUTH).json()["stopped"] is False
    _next_task_runs(client, engine)


# ------------------------------------------------------------------------------- the engine's own faults
def test_an_exception_in_a_tasks_set_up_fails_it_and_the_next_task_runs(
    client: TestClient, engine: Engine
) -> None:
    """The engine reads a task's request before the runner takes it: a retract with no length (past the
    schema, straight to the engine) raises there. The task fails with the reason; the loop lives on."""
    t = _wait(client, engine.submit("retract", {}))
    assert t["status"] == "failed" and t["fault"] == "internal", t
    assert "set-up" in t["reason"] and "KeyError" in t["reason"], t["reason"]
    _held(engine)
    assert _health(client)[0] == 200
    _next_task_runs(client, engine)


def test_an_exception_in_a_tasks_clean_up_fails_it_and_the_next_task_runs(
    client: TestClient, engine: Engine, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The state snapshot the engine takes as it cleans up, once the task has ended, raises: the task
    fails with the reason (and what it had ended as); the loop lives on."""
    fired: list[str] = []
    real = engine._update_snapshot

    def snapshot() -> None:
        active = engine.active
        if active is not None and active[1].status in FINAL and not fired:
            fired.append(active[0])
            raise RuntimeError("injected clean-up fault")
        real()

    monkeypatch.setattr(engine, "_update_snapshot", snapshot)
    task_id = _retract(client)
    t = _wait(client, task_id)
    monkeypatch.undo()
    assert fired == [task_id]
    assert t["status"] == "failed" and t["fault"] == "internal", t
    assert "clean-up" in t["reason"] and "injected" in t["reason"] and "ended done" in t["reason"], t[
        "reason"
    ]
    _held(engine)
    _next_task_runs(client, engine)


def test_the_simulator_raising_mid_task_fails_it_and_holds_the_tool(
    client: TestClient, engine: Engine, monkeypatch: pytest.MonkeyPatch
) -> None:
    real, steps = engine.sim.step, []

    def step(*args: Any) -> Any:
        if engine.active is not None:
            steps.append(1)
            if len(steps) == 10:
                raise SimFault("injected: a NaN in the state")
        return real(*args)

    monkeypatch.setattr(engine.sim, "step", step)
    t = _wait(client, _retract(client, 1.0))
    monkeypatch.undo()
    assert t["status"] == "failed" and t["fault"] == "simulator" and "injected" in t["reason"], t
    assert len(t["record"]["path"]) == 9  # the steps before the fault, kept
    _held(engine)
    _next_task_runs(client, engine)


# ------------------------------------------------------------------------------------------ the database
def _store_fault(
    client: TestClient, engine: Engine, inject: Callable[[], None], clear: Callable[[], None], error: str
) -> None:
    """With ``inject`` in force from the task's start (on the simulator thread: before its first update),
    a retract runs: no control step waits on the database, the task's outcome shows while its final record
    waits, ``/health`` says why (503) and new tasks are refused; once ``clear``, the record is written."""
    db = engine.settings.db
    real = engine.runner.retract

    def faulty_retract(mm: float, rec: Any) -> Any:
        engine.runner.retract = real  # type: ignore[method-assign]
        inject()
        return real(mm, rec)

    engine.runner.retract = faulty_retract  # type: ignore[method-assign]
    try:
        engine._step_wall.clear()
        task_id = _retract(client, 1.0)
        _until(lambda: engine.state()["active_task"] is None, 60.0, "the task to end")
        assert engine.loop_stats()["max_ms"] < 1000  # SQLite's busy timeout held a step 5 s
        _held(engine)
        t = _task(client, task_id)
        assert t["status"] == "done" and t["record"]["path"], t  # its outcome, while the record waits
        _until(lambda: _health(client)[0] == 503, 10.0, "/health to fail")
        h = _health(client)[1]
        assert h["status"] == "fail" and error in h["store_failure"] and h["records_waiting"] >= 1, h
        assert any("records" in r for r in h["reasons"]), h
        assert _db_status(db, task_id) != "done"
        r = client.post("/api/v1/tasks", json={"type": "retract", "mm": 0.5}, headers=AUTH)
        assert r.status_code == 409 and "records" in r.json()["detail"]
    finally:
        engine.runner.retract = real  # type: ignore[method-assign]
        clear()
    _until(lambda: _db_status(db, task_id) == "done", 10.0, "the final record to be written")
    assert engine.store.flush(5.0)
    _until(lambda: _health(client)[0] == 200, 10.0, "/health to recover")
    _next_task_runs(client, engine)


def test_a_locked_database_holds_no_control_step_and_loses_no_record(
    client: TestClient, engine: Engine
) -> None:
    """Another connection's open write transaction locks the database for the whole task."""
    lock = sqlite3.connect(engine.settings.db, isolation_level=None, check_same_thread=False)
    try:
        _store_fault(
            client,
            engine,
            lambda: lock.execute("BEGIN IMMEDIATE"),
            lambda: lock.execute("ROLLBACK"),
            "locked",
        )
    finally:
        lock.close()


def test_a_read_only_database_holds_no_control_step_and_loses_no_record(
    client: TestClient, engine: Engine
) -> None:
    """The store's writer connection is swapped for one opened on the file read-only (``mode=ro``):
    SQLite refuses each write as for a read-only file (the tests may run as root, which writes through
    file permissions, so a chmod would not)."""
    store = engine.store
    ro = sqlite3.connect(
        f"file:{engine.settings.db}?mode=ro",
        uri=True,
        timeout=0.2,
        check_same_thread=False,
        isolation_level=None,
    )
    rw: list[sqlite3.Connection] = []

    def inject() -> None:
        with store._wlock:
            rw.append(store._wdb)
            store._wdb = ro

    def clear() -> None:
        with store._wlock:
            store._wdb = rw.pop() if rw else store._wdb

    try:
        _store_fault(client, engine, inject, clear, "readonly")
    finally:
        ro.close()


def test_a_full_database_holds_no_control_step_and_loses_no_record(
    client: TestClient, engine: Engine
) -> None:
    """The writer's database may not grow (``PRAGMA max_page_count`` at its size, after a VACUUM leaves no
    free page to reuse): the task's record does not fit."""
    store = engine.store

    def inject() -> None:
        with store._wlock:
            store._wdb.execute("VACUUM")
            pages = store._wdb.execute("PRAGMA page_count").fetchone()[0]
            store._wdb.execute(f"PRAGMA max_page_count = {pages}")

    def clear() -> None:
        with store._wlock:
            store._wdb.execute("PRAGMA max_page_count = 1073741823")

    _store_fault(client, engine, inject, clear, "full")


# -------------------------------------------------------------------------------- perception and planning
@pytest.mark.parametrize(
    ("what", "how"), [(w, h) for w in ("perception", "planning") for h in ("slow", "raise")]
)
def test_perception_or_planning_slow_in_flight_brakes_and_goes_on_or_raising_fails_and_holds(
    client: TestClient,
    engine: Engine,
    monkeypatch: pytest.MonkeyPatch,
    quick_guards: float,
    what: str,
    how: str,
) -> None:
    """The second call (the tool in flight, the first replan) is made slow (over the compute limit: the
    tool brakes, the record's ``holds`` says so, and the task goes on from rest to its end) or raises (a
    bug: the task fails, fault ``internal``)."""
    calls: list[int] = []

    def faulty(real: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any, **kw: Any) -> Any:
            calls.append(1)
            if len(calls) == 2:
                if how == "raise":
                    raise RuntimeError(f"injected {what} fault")
                time.sleep(quick_guards)
            return real(*args, **kw)

        return call

    if what == "perception":
        monkeypatch.setattr(engine.perception, "predict", faulty(engine.perception.predict))
    else:
        monkeypatch.setattr(runner_module, "solve", faulty(runner_module.solve))
    fid = client.get("/api/v1/state").json()["frame_id"]
    body = {"type": "navigate", "u": 350.0, "v": 260.0, "frame_id": fid}
    r = client.post("/api/v1/tasks", json=body, headers=AUTH)
    assert r.status_code == 201, r.text
    t = _wait(client, r.json()["id"])
    monkeypatch.undo()
    assert len(calls) >= 2, t
    if how == "slow":
        assert t["status"] == "done", t["reason"]
        holds = t["record"]["holds"]
        assert [h["what"] for h in holds] == [what] and holds[0]["s"] >= quick_guards, holds
    else:
        assert t["status"] == "failed", t
        assert t["fault"] == "internal" and f"injected {what}" in t["reason"], t
    _held(engine)
    _next_task_runs(client, engine)


# ------------------------------------------------------------------------------------------- the client
def test_a_controller_vanishing_mid_task_stops_the_motion(client: TestClient, engine: Engine) -> None:
    """A controlling socket closes while its task flies (realtime, so there is a mid-flight)."""
    engine.settings.realtime = 1.0
    try:
        with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
            fid = client.get("/api/v1/state").json()["frame_id"]
            ws.send_text(json.dumps({"type": "click", "u": 120.0, "v": 100.0, "frame_id": fid}))
            task_id = next_message(ws, "task")["id"]
            _until(lambda: (a := engine.active) is not None and len(a[1].path) > 5, 30.0, "the flight")
        t = _wait(client, task_id, 10.0)
    finally:
        engine.settings.realtime = 0.0
    assert t["status"] == "stopped" and t["record"]["path"], t
    _held(engine)
    _next_task_runs(client, engine)


# --------------------------------------------------------------------------------------- the process
def test_a_task_cut_short_by_a_kill_is_failed_as_interrupted_after_a_restart(
    client: TestClient, engine: Engine, tmp_path: Path
) -> None:
    """What a kill -9 mid-flight leaves on disk is the database as last committed: copied (SQLite's backup)
    while the task flies, once its path so far is written. A server started on that file shows the task
    failed as interrupted, with that path, the tool at rest, and runs the next task
    (``test_p12_a_task_killed_mid_flight_is_failed_with_its_path_after_restart`` kills a real one)."""
    engine.settings.realtime = 1.0
    crash = tmp_path / "crash.db"
    try:
        fid = client.get("/api/v1/state").json()["frame_id"]
        body = {"type": "navigate", "u": 120.0, "v": 100.0, "frame_id": fid}
        task_id = client.post("/api/v1/tasks", json=body, headers=AUTH).json()["id"]

        def written() -> int:
            c = sqlite3.connect(engine.settings.db, timeout=5.0)
            try:
                status, rec = c.execute(
                    "SELECT status, record FROM tasks WHERE id = ?", (task_id,)
                ).fetchone()
                if status != "running" or len(json.loads(rec).get("path", [])) < 25:
                    return 0
                copy = sqlite3.connect(crash)
                c.backup(copy)
                copy.close()
                return 1
            finally:
                c.close()

        _until(written, 30.0, "the path so far to be written")
    finally:
        engine.settings.realtime = 0.0
        engine.stop()
    restarted = Engine(make_settings(crash))
    try:
        assert restarted.interrupted == 1
        with TestClient(create_app(restarted.settings, restarted)) as c2:
            t = _task(c2, task_id)
            assert t["status"] == "failed" and t["fault"] == "interrupted" and "interrupted" in t["reason"], t
            assert len(t["record"]["path"]) >= 25
            _held(restarted)
            _next_task_runs(c2, restarted)
    finally:
        restarted.close()


def test_a_database_not_writable_at_start_up_serves_the_view_refuses_tasks_and_recovers(
    tmp_path: Path,
) -> None:
    """The database's folder cannot be made (a file is in its way): the service starts, streams frames,
    says on /health why it is not ok, refuses a task with the reason; once the way is clear, it runs the
    next task (``tests/server/test_store.py`` has the read-only file)."""
    blocker = tmp_path / "data"
    blocker.write_text("not a folder")
    e = Engine(make_settings(blocker / "tasks.db"))
    try:
        with TestClient(create_app(e.settings, e)) as c:
            status, h = _health(c)
            assert status == 503 and any("cannot be opened for writing" in r for r in h["reasons"]), h
            assert c.get("/api/v1/frame.jpg").status_code == 200
            r = c.post("/api/v1/tasks", json={"type": "retract", "mm": 0.5}, headers=AUTH)
            assert r.status_code == 409 and "cannot be opened for writing" in r.json()["detail"], r.text
            _held(e)
            blocker.unlink()
            _until(lambda: _health(c)[0] == 200, 10.0, "the store to open")
            _next_task_runs(c, e)
    finally:
        e.close()


# ------------------------------------------------------------------------------------------- liveness
def test_health_fails_when_a_loop_stops_ticking(
    client: TestClient, engine: Engine, monkeypatch: pytest.MonkeyPatch
) -> None:
    """503 with the reason while the simulator loop is stuck (a job that blocks it), and while the control
    loop is dead under a live simulator loop (every control step raises); ok again once they tick."""
    status, h = _health(client)
    assert status == 200 and h["status"] == "ok" and h["reasons"] == [] and h["store_failure"] is None, h
    assert h["simulator_loop_age_s"] < 5 and h["control_loop_age_s"] < 5
    monkeypatch.setattr(engine.settings, "health_stall_s", 0.5)
    gate = threading.Event()
    stuck = threading.Thread(target=lambda: engine.call(lambda: gate.wait(30), timeout=60))
    stuck.start()
    try:
        _until(lambda: any("simulator loop" in r for r in _health(client)[1]["reasons"]), 10.0, "it to fail")
        status, h = _health(client)
        assert status == 503 and h["status"] == "fail", h
    finally:
        gate.set()
        stuck.join(30)
    _until(lambda: _health(client)[0] == 200, 10.0, "/health to recover")

    def dead(*_: Any) -> Any:
        raise SimFault("injected: the tool does not answer")

    monkeypatch.setattr(engine.sim, "step", dead)
    _until(lambda: _health(client)[0] == 503, 10.0, "/health to fail")
    h = _health(client)[1]
    assert any("control loop" in r for r in h["reasons"]), h
    assert not any("simulator loop" in r for r in h["reasons"]), h
    monkeypatch.undo()
    assert client.post("/api/v1/reset", json={}, headers=AUTH).status_code == 200
    _until(lambda: _health(client)[0] == 200, 10.0, "/health to recover")
    _next_task_runs(client, engine)


@pytest.fixture(autouse=True)
def _no_leftover_faults(engine: Engine) -> Iterator[None]:
    """Every test leaves the store writing and nothing waiting."""
    yield
    assert engine.store.flush(10.0) and engine.store.failure is None
