"""Every endpoint through httpx against the app, bad input included: a clear 4xx and no motion."""

from __future__ import annotations

import dataclasses
import json
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.engine import Engine
from sim.config import RenderConfig
from tests.server.conftest import AUTH, make_settings, next_message


def _wait(client: TestClient, task_id: str, timeout: float = 60.0) -> dict[str, Any]:
    t0 = time.time()
    while time.time() - t0 < timeout:
        t = client.get(f"/api/v1/tasks/{task_id}").json()
        if t["status"] not in ("pending", "running"):
            return dict(t)
        time.sleep(0.05)
    raise TimeoutError(task_id)


def _frame(client: TestClient) -> int:
    return int(client.get("/api/v1/state").json()["frame_id"])


def test_health_state_frame_and_schema(client: TestClient) -> None:
    h = client.get("/api/v1/health").json()
    assert h["status"] == "ok" and h["perception"] == "oracle"
    s = client.post("/api/v1/reset", json={}, headers=AUTH).json()
    assert abs(s["tip_to_retina_mm"] - 2.0) < 1e-6  # Settings.start_height_mm: where the network can act
    s = client.get("/api/v1/state").json()
    for k in (
        "tool",
        "tip_to_retina_mm",
        "sclera_error_mm",
        "active_task",
        "eye_estimate",
        "frame_id",
        "stopped",
    ):
        assert k in s
    r = client.get("/api/v1/frame.jpg")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg" and r.content[:2] == b"\xff\xd8"
    assert int(r.headers["x-frame-id"]) >= 1
    m = client.get("/api/v1/metrics").json()  # the oracle's frames: the default render
    assert m["render"] == dataclasses.asdict(RenderConfig())
    paths = client.get("/openapi.json").json()["paths"]
    assert {
        "/api/v1/tasks",
        "/api/v1/tasks/{task_id}",
        "/api/v1/stop",
        "/api/v1/reset",
        "/api/v1/state",
    } <= set(paths)
    assert client.get("/").status_code == 200 and "RetiNav" in client.get("/").text


def test_navigate_task_lifecycle(client: TestClient, engine: Engine) -> None:
    r = client.post(
        "/api/v1/tasks",
        json={"type": "navigate", "u": 350, "v": 260, "frame_id": _frame(client)},
        headers=AUTH,
    )
    assert r.status_code == 201, r.text
    body = r.json()
    assert r.headers["location"] == body["url"] == f"/api/v1/tasks/{body['id']}"
    # at once, before the simulator thread has taken it up: a client polling the state sees it active
    assert client.get("/api/v1/state").json()["active_task"]["id"] == body["id"]
    t = _wait(client, body["id"])
    assert t["status"] == "done" and t["progress"] == 1.0, t["reason"]
    assert t["record"]["plans"] and t["record"]["path"]
    goal = engine.sim.pixel_to_retina(np.array([[350.0, 260.0]]))[0]
    # the honest robot's trocar readings advance with every idle step before the task (wall-time dependent),
    # so the same click lands 0.004-0.024 mm from the goal from run to run
    assert np.linalg.norm(np.array(t["result"]["tip"]) - goal) < 0.03
    # the state shows the landed tip on the clicked pixel (within the 0.02 mm landing, < 1 px)
    state = client.get("/api/v1/state").json()
    assert np.linalg.norm(np.array(state["tool"]["tip_uv"]) - [350.0, 260.0]) < 1.0
    # the landed tip is a known retina point
    known = state["known_retina"]
    assert known["sources"].get("landing", 0) >= 1 and known["points"] == sum(known["sources"].values())
    assert any(x["id"] == body["id"] for x in client.get("/api/v1/tasks").json())
    assert client.get("/api/v1/tasks/nope").status_code == 404
    # from the landing, back out along the shaft: the tip leaves the retina, the port stays put
    r = client.post("/api/v1/tasks", json={"type": "retract", "mm": 1.5}, headers=AUTH)
    assert r.status_code == 201, r.text
    t = _wait(client, r.json()["id"])
    assert t["status"] == "done", t["reason"]
    assert abs(t["result"]["retracted_mm"] - 1.5) < 0.02
    s = client.get("/api/v1/state").json()
    assert s["tip_to_retina_mm"] > 0.5 and s["sclera_error_mm"] < 0.05


def test_localize_and_vessel_tasks(client: TestClient, engine: Engine) -> None:
    r = client.post("/api/v1/tasks", json={"type": "localize"}, headers=AUTH)
    t = _wait(client, r.json()["id"])
    assert t["status"] == "done", t["reason"]
    # the eye seed's own size: a sphere through an ellipsoid's back, within half a millimetre of its axes
    ax = engine.sim.semi_axes
    assert min(ax) - 0.5 < t["result"]["radius"] < max(ax) + 0.5
    assert client.get("/api/v1/state").json()["eye_estimate"] is not None
    wp = [[260, 280], [300, 300], [340, 310]]  # below the tip: the shaft trails up, toward the port
    r = client.post(
        "/api/v1/tasks",
        json={"type": "vessel", "waypoints": wp, "hover_mm": 0.2, "frame_id": _frame(client)},
        headers=AUTH,
    )
    assert r.status_code == 201, r.text
    t = _wait(client, r.json()["id"])
    assert t["status"] == "done", t["reason"]


BAD = [
    ({"type": "navigate", "u": 700, "v": 100, "frame_id": 1}, 422),  # off the image
    ({"type": "navigate", "u": -1, "v": 100, "frame_id": 1}, 422),
    ({"type": "navigate", "u": 100, "v": 100}, 422),  # no frame id
    ({"type": "navigate", "u": 100, "v": 100, "frame_id": 1, "speed": 3}, 422),  # unknown field
    ({"type": "navigate", "u": "a", "v": 100, "frame_id": 1}, 422),  # wrong type
    ({"type": "teleport"}, 422),
    ({"type": "vessel", "waypoints": [], "frame_id": 1}, 422),  # empty
    ({"type": "vessel", "waypoints": [[100, 100]] * 33, "frame_id": 1}, 422),  # over-long
    ({"type": "vessel", "waypoints": [[100, 100, 3]], "frame_id": 1}, 422),
    ({"type": "vessel", "waypoints": [[100, 100]], "hover_mm": 5, "frame_id": 1}, 422),
    ({"type": "navigate", "u": 100, "v": 100, "frame_id": 10**9}, 404),  # unknown frame id
    ({"type": "navigate", "u": 100, "v": 100, "frame_id": "1"}, 422),  # a string is not a frame id
    ({"type": "navigate", "u": True, "v": 100, "frame_id": 1}, 422),
    ({"type": "retract", "mm": 0}, 422),  # no motion asked for
    ({"type": "retract", "mm": 6.0}, 422),  # over the 5 mm a task may back out
    ({"type": "retract", "mm": -1.0}, 422),
]


@pytest.mark.parametrize(("body", "code"), BAD)
def test_bad_task_requests_are_refused_without_motion(
    client: TestClient, engine: Engine, body: Any, code: int
) -> None:
    p0 = engine.sim.state.p.copy()
    n0 = len(client.get("/api/v1/tasks").json())
    r = client.post("/api/v1/tasks", json=body, headers=AUTH)
    assert r.status_code == code, r.text
    assert "detail" in r.json()
    assert np.array_equal(engine.sim.state.p, p0) and len(client.get("/api/v1/tasks").json()) == n0


@pytest.mark.parametrize("raw", ['{"type": "navigate", "u": NaN, "v": 1, "frame_id": 1}',
                                 '{"type": "navigate", "u": Infinity, "v": 1, "frame_id": 1}',
                                 '{"type": "navigate", "u": 1,', "\x00\x01binary"])  # fmt: skip
def test_non_finite_and_malformed_json_is_refused(client: TestClient, raw: str) -> None:
    r = client.post("/api/v1/tasks", content=raw, headers={**AUTH, "Content-Type": "application/json"})
    assert r.status_code == 422, r.text


def test_control_needs_the_token_and_huge_bodies_are_refused(client: TestClient) -> None:
    body = {"type": "localize"}
    assert client.post("/api/v1/tasks", json=body).status_code == 401
    assert (
        client.post("/api/v1/tasks", json=body, headers={"Authorization": "Bearer wrong"}).status_code == 401
    )
    assert client.post("/api/v1/reset", json={}).status_code == 401
    big = json.dumps({"type": "vessel", "waypoints": [[1, 1]] * 20000, "frame_id": 1})
    r = client.post("/api/v1/tasks", content=big, headers={**AUTH, "Content-Type": "application/json"})
    assert r.status_code == 413


def test_stale_frame_after_reset_is_refused(client: TestClient) -> None:
    old = _frame(client)
    assert (
        client.post("/api/v1/reset", json={"eye_seed": 3001, "episode_seed": 4}, headers=AUTH).status_code
        == 200
    )
    r = client.post(
        "/api/v1/tasks", json={"type": "navigate", "u": 300, "v": 200, "frame_id": old}, headers=AUTH
    )
    assert r.status_code == 409 and "stale" in r.json()["detail"]
    assert client.post("/api/v1/reset", json={"eye_seed": -1}, headers=AUTH).status_code == 422
    assert client.post("/api/v1/reset", json={"colour": 1}, headers=AUTH).status_code == 422


def test_stop_latches_until_reset(client: TestClient, engine: Engine) -> None:
    engine.call(lambda: engine.sim.place_tip_above(np.array([500.0, 400.0]), 3.0))  # on its thread: at rest
    r = client.post(
        "/api/v1/tasks",
        json={"type": "navigate", "u": 120, "v": 100, "frame_id": _frame(client)},
        headers=AUTH,
    )
    assert r.status_code == 201
    while client.get("/api/v1/state").json()["active_task"] is None and _wait_started(client, r.json()["id"]):
        pass
    t0 = time.time()  # where the task looks for the clicked point (the page's goal marker)
    while (a := client.get("/api/v1/state").json()["active_task"]) and a["targets_uv"] is None:
        assert time.time() - t0 < 10
    if a is not None:
        assert a["kind"] == "navigate" and np.allclose(a["targets_uv"], [[120, 100]], atol=1.0)
    assert client.post("/api/v1/stop").json() == {"stopped": True}
    t = _wait(client, r.json()["id"])
    assert t["status"] == "stopped" and t["reason"] == "stopped by request", t["reason"]
    p = engine.sim.state.p.copy()
    time.sleep(0.3)
    assert np.array_equal(engine.sim.state.p, p) and np.linalg.norm(engine.sim.state.v) == 0.0
    r2 = client.post("/api/v1/tasks", json={"type": "localize"}, headers=AUTH)
    assert r2.status_code == 409 and "reset" in r2.json()["detail"]
    assert client.post("/api/v1/reset", json={}, headers=AUTH).status_code == 200
    assert client.post("/api/v1/tasks", json={"type": "localize"}, headers=AUTH).status_code == 201


def _wait_started(client: TestClient, task_id: str) -> bool:
    return client.get(f"/api/v1/tasks/{task_id}").json()["status"] == "pending"


def test_websocket_frames_carry_ids_and_state(client: TestClient) -> None:
    with client.websocket_connect("/api/v1/ws") as ws:
        ids: list[int] = []
        states = 0
        while len(ids) < 3 or states < 1:
            m = ws.receive()
            if m.get("bytes") is not None:
                fid, t, wall = struct.unpack("<Qdd", m["bytes"][:24])
                assert m["bytes"][24:26] == b"\xff\xd8" and abs(wall - time.time()) < 60
                ids.append(fid)
            elif m.get("text") is not None:
                states += json.loads(m["text"])["type"] == "state"
        assert ids == sorted(ids) and len(set(ids)) == len(ids)
        ws.send_text(json.dumps({"type": "click", "u": 100, "v": 100, "frame_id": ids[-1]}))
        reply = next_message(ws, "error")
        assert reply["status"] == 401  # a viewer (no token) is read-only
        ws.send_text("{not json")
        assert next_message(ws, "error")["status"] == 400


def test_a_viewer_that_acknowledges_frames_resumes_on_the_newest_not_on_a_backlog(client: TestClient) -> None:
    """A page that stalls must not then work through seconds of queued frames (a click on one is refused
    as stale): once it acknowledges frames, at most FRAME_WINDOW are in flight to it, and its next ack
    brings the newest frame, skipping those published meanwhile."""
    from server.ws import FRAME_WINDOW

    with client.websocket_connect("/api/v1/ws") as ws:

        def frames_while(states: int, until: Any = None) -> list[int]:
            """The frame ids received over the next ``states`` state messages (5 Hz), or, with ``until``,
            until it holds at a state message (at most 30 s of them: a slow machine publishes slowly)."""
            ids: list[int] = []
            seen = 0
            while (seen < states) if until is None else (seen < 150 and not (seen >= states and until())):
                m = ws.receive()
                if m.get("bytes") is not None:
                    ids.append(struct.unpack("<Qdd", m["bytes"][:24])[0])
                else:
                    seen += json.loads(m["text"])["type"] == "state"
            return ids

        first = frames_while(2)
        assert first, "no frames"
        ws.send_text(json.dumps({"type": "ack", "frame_id": first[-1]}))  # from here on it acknowledges
        # the page stalls: no ack for 2 s or more, until frames enough to tell have been published
        held = frames_while(10, lambda: _frame(client) - first[-1] > 4 * (FRAME_WINDOW + 1))
        published = _frame(client)
        assert published - first[-1] > 4 * (FRAME_WINDOW + 1), "frames were published meanwhile"
        assert len(held) <= FRAME_WINDOW + 1, held  # (one more may have left before the first ack arrived)
        ws.send_text(json.dumps({"type": "ack", "frame_id": published}))
        resumed = frames_while(2)
        # the newest comes next, not the ones published meanwhile (any sent before the ack come first)
        assert any(f >= published for f in resumed[: FRAME_WINDOW + 1]), (resumed, published)
        ws.send_text(json.dumps({"type": "ack", "frame_id": "x"}))
        assert next_message(ws, "error")["status"] == 422


def test_goals_refused_back_to_back_do_not_freeze_the_live_view(client: TestClient, engine: Engine) -> None:
    """The camera stays live by the clock: a client sending goal after goal that is refused at once (a
    corner pixel, where no retina is seen) keeps the simulator's queue busy, and frames must keep coming."""
    published: list[Any] = []
    engine.stream.add_listener(published.append)
    try:
        t0, started = time.time(), []
        while time.time() - t0 < 2.0:  # 409 while one is still running: post again at once
            r = client.post(
                "/api/v1/tasks",
                json={"type": "navigate", "u": 2, "v": 2, "frame_id": _frame(client)},
                headers=AUTH,
            )
            if r.status_code == 201:
                started.append(r.json()["id"])
    finally:
        engine.stream.remove_listener(published.append)
    assert len(started) >= 5 and _wait(client, started[-1])["status"] == "refused"
    # idle frames are due every 1 / idle_fps = 50 ms; rendering bounds the rate (about 15 fps on two cores,
    # 9 frames in the 2 s on one). Frozen, the view gave 1 frame in 2 s: the bar is freezing, not speed
    assert len(published) >= 0.125 * engine.settings.idle_fps * 2.0, (len(published), len(started))


def test_websocket_rejects_bad_token_and_origin(client: TestClient) -> None:
    from starlette.websockets import WebSocketDisconnect

    with pytest.raises(WebSocketDisconnect) as e:
        with client.websocket_connect("/api/v1/ws?token=wrong") as ws:
            ws.receive()
    assert e.value.code == 1008
    with pytest.raises(WebSocketDisconnect) as e:
        with client.websocket_connect("/api/v1/ws", headers={"origin": "http://evil.example"}) as ws:
            ws.receive()
    assert e.value.code == 1008


def test_task_records_survive_a_restart(tmp_path: Path) -> None:
    db = tmp_path / "tasks.db"
    e1 = Engine(make_settings(db))
    with TestClient(create_app(e1.settings, e1)) as c:
        r = c.post("/api/v1/tasks", json={"type": "localize"}, headers=AUTH)
        done = _wait(c, r.json()["id"])
    e1.close()
    # a task cut short: pending in the database as a crash would leave it
    e1.store.__init__(db)  # type: ignore[misc]
    e1.store.create("crashed00001", "navigate", {"u": 1.0, "v": 2.0, "frame_id": 1})
    e1.store.close()
    e2 = Engine(make_settings(db).model_copy(update={"approach_stages": 2}))  # settings reach the runner
    try:
        assert e2.interrupted == 1 and e2.runner.cfg.landing.approach_stages == 2
        with TestClient(create_app(e2.settings, e2)) as c:
            again = c.get(f"/api/v1/tasks/{done['id']}").json()
            assert again["status"] == "done" and again["result"]["radius"] == done["result"]["radius"]
            crashed = c.get("/api/v1/tasks/crashed00001").json()
            assert crashed["status"] == "failed" and "interrupted" in crashed["reason"]
    finally:
        e2.close()
