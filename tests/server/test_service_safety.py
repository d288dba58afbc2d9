"""Safety properties at the service boundary (docs/SAFETY.md lists property → test)."""

from __future__ import annotations

import contextlib
import json
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.engine import Engine
from server.launch import free_port, get_json, post_json, start_server
from tests.server.conftest import AUTH, TOKEN, close_code, next_message


@pytest.fixture
def realtime(engine: Engine) -> Iterator[None]:
    engine.settings.realtime = 1.0  # flights take wall time, so there is a "mid-task"
    yield
    engine.settings.realtime = 0.0


def _state(client: TestClient) -> dict[str, Any]:
    return dict(client.get("/api/v1/state").json())


def _far_click(client: TestClient) -> dict[str, Any]:
    return {"type": "click", "u": 120.0, "v": 100.0, "frame_id": _state(client)["frame_id"]}


def _until(cond: Any, timeout: float = 10.0) -> float:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if cond():
            return time.time() - t0
        time.sleep(0.01)
    raise TimeoutError


def _last_task(client: TestClient) -> dict[str, Any]:
    return dict(client.get("/api/v1/tasks?limit=1").json()[0])


@contextlib.contextmanager
def _beating(ws: Any) -> Iterator[None]:
    """A controller's heartbeat on ``ws`` every 0.2 s, from a thread, while the block runs."""
    done = threading.Event()

    def beat() -> None:
        while not done.wait(0.2):
            ws.send_text(json.dumps({"type": "heartbeat"}))

    thread = threading.Thread(target=beat)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


def test_p5_watchdog_stops_motion_when_the_controller_goes_quiet(
    client: TestClient, engine: Engine, realtime: None
) -> None:
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        ws.send_text(json.dumps(_far_click(client)))
        t_sent = time.time()
        _until(lambda: _state(client)["active_task"] is not None)
        _until(lambda: _last_task(client)["status"] == "stopped", 5.0)
        elapsed = time.time() - t_sent
        timeout = engine.settings.heartbeat_timeout_s
        assert elapsed <= timeout + 0.4, elapsed  # silence → stop within the timeout (+ start-up, a step)
    assert _state(client)["stopped"] is True
    assert (
        _last_task(client)["reason"]
        == f"stopped by the watchdog: the controlling socket was quiet for {timeout} s"
    )


def test_p5_a_slow_command_does_not_silence_the_heartbeat(
    client: TestClient, engine: Engine, realtime: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The socket is read while a command is handled: the heartbeats sent while a task's record takes
    twice the heartbeat's timeout to write are heard as they come, and the watchdog does not stop it."""
    timeout = engine.settings.heartbeat_timeout_s
    create, touch = engine.store.create, engine.control.touch
    writing: list[float] = []  # when the slow write began and ended
    heard: list[float] = []  # when each message was received (the receiver touches the claim)

    def slow_create(*args: Any, **kwargs: Any) -> None:
        create(*args, **kwargs)
        writing.append(time.monotonic())
        time.sleep(2 * timeout)
        writing.append(time.monotonic())

    def heard_touch(client_id: str) -> None:
        heard.append(time.monotonic())
        touch(client_id)

    monkeypatch.setattr(engine.store, "create", slow_create)
    monkeypatch.setattr(engine.control, "touch", heard_touch)
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        with _beating(ws):
            ws.send_text(json.dumps(_far_click(client)))
            assert next_message(ws, "task")["type"] == "task"  # handled: its record took 2 timeouts
            time.sleep(timeout)
            assert not _state(client)["stopped"], _last_task(client)
    during = [t for t in heard if writing[0] < t < writing[1]]
    assert len(during) >= 4, (writing, heard)  # beats every 0.2 s over the 1.5 s write


def test_p5_a_held_event_loop_does_not_count_as_the_controller_s_silence(
    client: TestClient, engine: Engine, realtime: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A busy machine can hold the service's event loop longer than the heartbeat's timeout while the
    controller beats on: what arrived meanwhile is read before the watchdog judges, and the task runs on."""
    timeout = engine.settings.heartbeat_timeout_s
    touch, hold = engine.control.touch, threading.Event()

    def held_touch(client_id: str) -> None:  # called on the event loop for each message received
        if hold.is_set():
            hold.clear()
            time.sleep(2 * timeout)
        touch(client_id)

    monkeypatch.setattr(engine.control, "touch", held_touch)
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        with _beating(ws):
            ws.send_text(json.dumps(_far_click(client)))
            _until(lambda: _state(client)["active_task"] is not None)
            hold.set()
            _until(lambda: not hold.is_set())
            time.sleep(2 * timeout + 0.5)  # the hold, then the heartbeats that waited behind it
            assert not _state(client)["stopped"], _last_task(client)


def test_p5_a_stop_is_not_queued_behind_a_slow_command(
    client: TestClient, engine: Engine, monkeypatch: pytest.MonkeyPatch
) -> None:
    """STOP on the socket is acted on at once, while a reset sent before it is still being handled."""
    reset, started = engine.reset, threading.Event()

    def slow_reset(*args: Any, **kwargs: Any) -> None:
        started.set()
        time.sleep(1.0)
        reset(*args, **kwargs)

    monkeypatch.setattr(engine, "reset", slow_reset)
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        ws.send_text(json.dumps({"type": "reset"}))
        assert started.wait(5.0)
        t0 = time.time()
        ws.send_text(json.dumps({"type": "stop"}))
        next_message(ws, "stopped")
        waited = time.time() - t0
        next_message(ws, "reset")
    assert waited < 0.5  # the reset still had most of its second to go
    assert _state(client)["stopped"]  # sent after the reset was received, the STOP stays latched


def test_p5_closing_the_controlling_socket_mid_task_stops_motion(client: TestClient, realtime: None) -> None:
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        ws.send_text(json.dumps(_far_click(client)))
        _until(lambda: _state(client)["active_task"] is not None)
    t0 = time.time()
    _until(lambda: _last_task(client)["status"] == "stopped", 5.0)
    assert time.time() - t0 <= 0.5
    assert _last_task(client)["reason"] == "stopped as the controlling socket closed"


def test_p10_one_controller_at_a_time(client: TestClient) -> None:
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        ws.send_text(json.dumps({"type": "localize"}))
        _until(lambda: _last_task(client)["kind"] == "localize" and _last_task(client)["status"] == "done")
        ws.send_text(json.dumps({"type": "heartbeat"}))
        r = client.post("/api/v1/tasks", json={"type": "localize"}, headers=AUTH)
        assert r.status_code == 409 and "another client" in r.json()["detail"]
        # read-only access stays open to everyone
        assert client.get("/api/v1/state").status_code == 200
        assert client.get("/api/v1/frame.jpg").status_code == 200
    # the controller left: control is free again
    assert client.post("/api/v1/tasks", json={"type": "localize"}, headers=AUTH).status_code == 201


def test_p11_cors_lists_explicit_origins(client: TestClient) -> None:
    pre = {"Access-Control-Request-Method": "POST", "Access-Control-Request-Headers": "authorization"}
    ok = client.options("/api/v1/tasks", headers={"Origin": "http://127.0.0.1:8000", **pre})
    assert ok.headers.get("access-control-allow-origin") == "http://127.0.0.1:8000"
    bad = client.options("/api/v1/tasks", headers={"Origin": "http://evil.example", **pre})
    assert "access-control-allow-origin" not in bad.headers


def test_ws_bad_messages_get_errors_or_a_policy_close(client: TestClient) -> None:
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        for msg, status in [("[1, 2]", 400), ('{"type": 3}', 400), ('{"type": "fly"}', 400),
                            ('{"type": "click", "u": 1e9, "v": 1, "frame_id": 1}', 422),
                            ('{"type": "click", "u": NaN, "v": 1, "frame_id": 1}', 422),
                            ('{"type": "click", "u": 1, "v": 1, "frame_id": 1, "x": 1}', 422)]:  # fmt: skip
            ws.send_text(msg)
            reply = next_message(ws, "error")
            assert reply["status"] == status, (msg, reply)
        ws.send_text('{"type": "heartbeat", "pad": "' + "x" * 70000 + '"}')  # over 64 KiB: close 1009
        assert close_code(ws) == 1009
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        ws.send_bytes(b"\x00\x01")  # binary where text is expected: an error, and the socket stays open
        assert next_message(ws, "error")["status"] == 400
        ws.send_text(json.dumps({"type": "ping", "id": 1}))
        assert next_message(ws, "pong") == {"type": "pong", "id": 1}
    assert _state(client)["active_task"] is None


@pytest.mark.slow
def test_p12_a_task_killed_mid_flight_is_failed_with_its_path_after_restart(tmp_path: Path) -> None:
    db = tmp_path / "tasks.db"
    env = {"RETINAV_VISER_PORT": "0", "RETINAV_DB": str(db), "RETINAV_TOKEN": "t"}
    port = free_port()
    proc, base = start_server(port, ["--perception", "oracle"], env)
    try:
        fid = get_json(base + "/api/v1/state")["frame_id"]
        body = {"type": "navigate", "u": 120.0, "v": 100.0, "frame_id": fid}
        task_id = post_json(base + "/api/v1/tasks", body, "t")["id"]
        _until(lambda: len(get_json(base + f"/api/v1/tasks/{task_id}")["record"]["path"] or []) >= 25, 20.0)
        proc.send_signal(signal.SIGKILL)  # a crash: no shutdown handler runs
        proc.wait(10)
        proc, base = start_server(port, ["--perception", "oracle"], env)
        t = get_json(base + f"/api/v1/tasks/{task_id}")
        assert t["status"] == "failed" and "interrupted" in t["reason"]
        assert len(t["record"]["path"]) >= 25  # the path flown so far survived
    finally:
        proc.terminate()
        proc.wait(20)


def test_conflicting_goals_one_runs_the_other_is_refused(client: TestClient, realtime: None) -> None:
    fid = _state(client)["frame_id"]
    a = client.post(
        "/api/v1/tasks", json={"type": "navigate", "u": 150, "v": 120, "frame_id": fid}, headers=AUTH
    )
    b = client.post(
        "/api/v1/tasks", json={"type": "navigate", "u": 500, "v": 380, "frame_id": fid}, headers=AUTH
    )
    assert a.status_code == 201 and b.status_code == 409 and "running" in b.json()["detail"]
    client.post("/api/v1/stop")


def test_the_controller_resets_over_its_socket(client: TestClient) -> None:
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        ws.send_text(json.dumps({"type": "stop"}))
        assert next_message(ws, "stopped")
        ep = _state(client)["episode"]
        ws.send_text(json.dumps({"type": "reset", "eye_seed": 3007}))
        assert next_message(ws, "reset")["episode"] == ep + 1
        s = _state(client)
        assert s["eye_seed"] == 3007 and s["stopped"] is False
    with client.websocket_connect("/api/v1/ws") as viewer:
        viewer.send_text(json.dumps({"type": "reset"}))
        assert next_message(viewer, "error")["status"] == 401


def test_p16_the_simulator_renders_as_the_networks_checkpoint_records(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A network whose checkpoint records another render than the default (``FIRST_RENDER``) gets
    frames made that way."""
    import server.engine as engine
    from sim.config import FIRST_RENDER, RenderConfig
    from tests.server.conftest import make_settings

    class Trained:  # a network that says how its frames are to be rendered
        name = "net"
        render = FIRST_RENDER
        look_bias_mm = (0.0, 0.0)

        def __init__(self, checkpoint: object) -> None:
            pass

    monkeypatch.setattr(engine, "NetPerception", Trained)
    settings = make_settings(tmp_path / "tasks.db").model_copy(update={"perception": "net"})
    e = Engine(settings)
    try:
        assert isinstance(e.perception, Trained) and e.sim.cfg.render == Trained.render
    finally:
        e.close()
    e = Engine(make_settings(tmp_path / "tasks2.db"))  # the oracle: the default render
    try:
        assert e.sim.cfg.render == RenderConfig() != FIRST_RENDER
    finally:
        e.close()


def test_p13_on_a_moving_eye_the_idle_tool_rides_with_it(tmp_path: Path) -> None:
    """The service's idle ticks on a moving eye keep the tool at rest in the eye's frame: the port rides on
    the eye and the tool with it, to the sensed port's lag and noise and the rest's dead band (under 0.07 mm;
    held still in the world, the sclera error would grow to 0.3 mm within 5 s,
    ``benchmarks.idle_ride``, and a landed tip would stay where the retina had been). A latched STOP keeps
    it riding, so the eye does not slide under it. A fault while idle brakes the tool: it does not coast
    on."""
    from tests.server.conftest import make_settings

    e = Engine(make_settings(tmp_path / "tasks.db").model_copy(update={"moving_eye": True}))
    try:
        e.reset(3003, 11, False)
        t0, wall0, worst = e.sim.time, time.time(), 0.0
        # idle ticks, 20 a second, each 0.05 s of simulator time (however slow the machine: 60 s at most)
        while e.sim.time - t0 < 3.0 and time.time() - wall0 < 60.0:
            worst = max(worst, float(e.state()["sclera_error_mm"]))
            time.sleep(0.02)
        # the trocar's sensing (late, noisy) and the rest's dead band leave a few hundredths of a millimetre
        assert e.sim.time - t0 >= 3.0 and worst < 0.07, (e.sim.time - t0, worst)
        e.stop()
        t0, wall0, worst, speeds = e.sim.time, time.time(), 0.0, []
        while e.sim.time - t0 < 3.0 and time.time() - wall0 < 60.0:
            s = e.state()
            worst, speeds = max(worst, float(s["sclera_error_mm"])), [*speeds, s["tool"]["speed_mm_s"]]
            time.sleep(0.02)
        assert e.stopped and e.sim.time - t0 >= 3.0 and worst < 0.07, (e.sim.time - t0, worst)
        assert max(speeds) > 0.1  # it moved, with the eye

        def fault(_: object) -> None:  # a fault while idle (here in a frame's listener) latches STOP …
            e.stream.remove_listener(fault)
            raise RuntimeError("injected idle fault")

        e.stream.add_listener(fault)
        _until(lambda: "fault" in e.state(), 30.0)
        t1 = e.sim.time
        _until(lambda: e.sim.time - t1 > 0.2, 60.0)  # a tick's snapshot since
        s1, t1 = e.state(), e.sim.time
        _until(lambda: e.sim.time - t1 > 1.0, 60.0)
        s2 = e.state()  # … and brakes the tool: it does not coast on at the speed it rode with
        assert "injected" in s2["fault"] and s2["tool"]["speed_mm_s"] == 0.0
        assert s1["tool"]["tip"] == s2["tool"]["tip"]
    finally:
        e.close()
