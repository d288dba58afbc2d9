"""The service's edge against hostile or careless clients, on the wire where the wire matters: tokens (empty,
non-ASCII), socket messages the parser cannot take, bodies refused before they are read, caps on sockets
and streams, and a REST caller's control while its task runs (docs/SAFETY.md, properties 24–28)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import pytest
import websockets
from fastapi.testclient import TestClient
from websockets.exceptions import ConnectionClosed, InvalidStatus

from server.engine import Engine
from server.launch import free_port, start_server
from tests.server.conftest import AUTH, TOKEN, next_message

MAX_SOCKETS, MAX_STREAMS = 4, 2  # the wire server's caps: 2 sockets for viewers, 2 more for the token's


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    env = {
        "RETINAV_VISER_PORT": "0",
        "RETINAV_DB": str(tmp_path_factory.mktemp("wire") / "tasks.db"),
        "RETINAV_TOKEN": TOKEN,
        "RETINAV_MAX_SOCKETS": str(MAX_SOCKETS),
        "RETINAV_MAX_STREAMS": str(MAX_STREAMS),
    }
    proc, base = start_server(free_port(), ["--perception", "oracle"], env)
    yield base
    proc.terminate()
    proc.wait(20)


def _ws(base: str, query: str = "") -> str:
    return base.replace("http://", "ws://") + "/api/v1/ws" + query


async def _reply(ws: Any, timeout: float = 10.0) -> dict[str, Any]:
    """The next message that is not a frame or a state: a command's reply."""
    async with asyncio.timeout(timeout):
        while True:
            m = await ws.recv()
            if isinstance(m, str) and json.loads(m)["type"] != "state":
                return dict(json.loads(m))


async def _refusal(url: str) -> int:
    """The HTTP status of a refused handshake."""
    try:
        async with websockets.connect(url, open_timeout=10):
            return 101
    except InvalidStatus as e:
        return int(e.response.status_code)


# ------------------------------------------------------------------------------------ 1. empty tokens
def test_an_explicitly_empty_token_refuses_to_start(tmp_path: Path) -> None:
    """``RETINAV_TOKEN=`` (a template whose secret was never filled in) would match an empty ``?token=``:
    the service says so and does not start."""
    env = dict(
        os.environ,
        MUJOCO_GL="egl",
        RETINAV_TOKEN="",
        RETINAV_VISER_PORT="0",
        RETINAV_DB=str(tmp_path / "t.db"),
    )
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(free_port()), "--perception", "oracle"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError("the service ran with an empty token") from None
    assert proc.returncode == 2 and b"RETINAV_TOKEN" in err and b"empty token" in err, err


def test_an_empty_token_never_grants_control(client: TestClient) -> None:
    from pydantic import ValidationError

    from server.deps import has_token
    from server.settings import Settings

    for bad in ("", " ", "\t\n"):
        with pytest.raises(ValidationError, match="empty token"):
            Settings(token=bad)
    with pytest.raises(ValidationError, match="printable ASCII"):
        Settings(token="é")
    unchecked = Settings.model_construct(token="")  # even settings that skipped validation
    assert not has_token("", unchecked) and not has_token(" ", unchecked) and not has_token(None, unchecked)
    assert (
        client.post(
            "/api/v1/tasks", json={"type": "retract"}, headers={"Authorization": "Bearer "}
        ).status_code
        == 401
    )
    from starlette.websockets import WebSocketDisconnect

    with pytest.raises(WebSocketDisconnect) as e:
        with client.websocket_connect("/api/v1/ws?token=") as ws:
            ws.receive()
    assert e.value.code == 1008


# -------------------------------------------------------------------------------- 2. non-ASCII tokens
def test_a_non_ascii_token_is_refused_like_any_wrong_token(server: str) -> None:
    async def run() -> tuple[int, int, int]:
        return (
            await _refusal(_ws(server, "?token=wrong")),
            await _refusal(_ws(server, "?token=%C3%A9")),
            await _refusal(_ws(server, "?token=%FF%00")),
        )

    wrong, accented, odd = asyncio.run(run())
    assert wrong == accented == odd and 400 <= wrong < 500, (wrong, accented, odd)
    with httpx.Client(base_url=server, timeout=10) as c:
        for raw in (
            b"Bearer wrong",
            b"Bearer \xc3\xa9",
            b"Bearer \xff\xfe",
            b"Bearer " + TOKEN.encode() + b"\xe9",
        ):
            r = c.post("/api/v1/tasks", json={"type": "retract"}, headers=[(b"Authorization", raw)])
            assert r.status_code == 401, (raw, r.status_code, r.text)
        assert c.get("/api/v1/state").json()["active_task"] is None


# ---------------------------------------------------------------------- 3. messages the parser chokes on
def test_a_huge_number_or_deep_nesting_gets_an_error_and_the_socket_lives(server: str) -> None:
    hostile = [
        '{"type": "click", "u": ' + "1" * 5000 + ', "v": 1, "frame_id": 1}',  # over Python's int limit
        "[" * 5000 + "]" * 5000,  # deeper than json's recursion
        '{"type": "ack", "frame_id": ' + "[" * 5000 + "]" * 5000 + "}",  # the ack path parses too
        '{"type": "stop", "x": ' + "{" * 3000,
    ]

    async def run() -> None:
        async with websockets.connect(_ws(server, f"?token={TOKEN}"), max_size=None) as ws:
            for msg in hostile:
                await ws.send(msg)
                reply = await _reply(ws)
                assert reply["type"] == "error" and reply["status"] == 400, (msg[:40], reply)
                await ws.send(json.dumps({"type": "ping"}))
                assert (await _reply(ws))["type"] == "pong"

    asyncio.run(run())


# ---------------------------------------------------------------- 4. bodies refused before they are read
def _chunked_post(base: str, path: str, auth: bool, chunks: int, size: int = 8192) -> bytes:
    """POST a chunked body of ``chunks`` chunks, never finished, and read what the server answers: it
    must answer before the body ends (a server that reads on first never does)."""
    url = urlsplit(base)
    with socket.create_connection((url.hostname, url.port), timeout=10) as s:
        head = f"POST {path} HTTP/1.1\r\nHost: {url.netloc}\r\nContent-Type: application/json\r\n"
        head += f"Authorization: Bearer {TOKEN}\r\n" if auth else ""
        s.sendall((head + "Transfer-Encoding: chunked\r\n\r\n").encode())
        try:
            for _ in range(chunks):
                s.sendall(f"{size:x}\r\n".encode() + b" " * size + b"\r\n")
        except OSError:  # refused and closed while we sent: the answer is waiting
            pass
        try:
            return s.recv(4096)
        except TimeoutError:
            raise AssertionError("no answer while the body was still coming") from None


def test_an_unauthenticated_or_oversized_chunked_body_is_refused_before_it_is_read(server: str) -> None:
    answer = _chunked_post(server, "/api/v1/tasks", auth=False, chunks=1)
    assert answer.startswith(b"HTTP/1.1 401"), answer[:200]
    answer = _chunked_post(server, "/api/v1/reset", auth=False, chunks=1)
    assert answer.startswith(b"HTTP/1.1 401"), answer[:200]
    answer = _chunked_post(server, "/api/v1/tasks", auth=True, chunks=10)  # 80 KiB, over the 64 KiB cap
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    with httpx.Client(
        base_url=server, timeout=10
    ) as c:  # a chunked body within the cap still reaches the route
        body = iter([b'{"type": ', b'"fly"}'])
        r = c.post("/api/v1/tasks", content=body, headers={**AUTH, "Content-Type": "application/json"})
        assert r.status_code == 422 and r.request.headers.get("transfer-encoding") == "chunked", r.text
        assert c.get("/api/v1/state").json()["active_task"] is None


# -------------------------------------------------------------------------- 5. caps on sockets, streams
async def _admitted(url: str) -> tuple[Any, int | None]:
    """Open a socket: it and None when it streams, or its close code when the server turns it away."""
    ws = await websockets.connect(url, max_size=None, open_timeout=10)
    try:
        async with asyncio.timeout(10):
            await ws.recv()
        return ws, None
    except ConnectionClosed as e:
        return ws, None if e.rcvd is None else e.rcvd.code


def test_sockets_past_the_cap_are_told_to_try_again_later(server: str) -> None:
    async def run() -> None:
        viewers = [await _admitted(_ws(server)) for _ in range(MAX_SOCKETS - 2)]
        assert all(code is None for _, code in viewers)
        extra, code = await _admitted(_ws(server))
        assert code == 1013 and "try again later" in (extra.close_reason or ""), (code, extra.close_reason)
        controllers = [await _admitted(_ws(server, f"?token={TOKEN}")) for _ in range(2)]  # the reserve
        assert all(code is None for _, code in controllers)
        _, code = await _admitted(_ws(server, f"?token={TOKEN}"))
        assert code == 1013
        await viewers[0][0].close()
        t0 = time.time()
        while True:  # its slot is given back once the server has seen it go (the token's may take it)
            again, code = await _admitted(_ws(server, f"?token={TOKEN}"))
            await again.close()
            if code is None or time.time() - t0 > 5:
                break
            await asyncio.sleep(0.1)
        assert code is None
        for ws, _ in viewers[1:] + controllers:
            await ws.close()

    asyncio.run(run())


def test_mjpeg_streams_past_the_cap_get_503(server: str) -> None:
    def open_stream(held: contextlib.ExitStack) -> httpx.Response:
        c = held.enter_context(httpx.Client(base_url=server, timeout=10))  # a connection of its own
        return held.enter_context(c.stream("GET", "/api/v1/stream.mjpg"))

    with contextlib.ExitStack() as held:
        streams = [open_stream(held) for _ in range(MAX_STREAMS)]
        for s in streams:
            assert s.status_code == 200
        with httpx.stream("GET", server + "/api/v1/stream.mjpg", timeout=10) as r:  # a stream, if admitted
            assert r.status_code == 503, r.status_code
            assert "try again later" in json.loads(r.read())["detail"] and r.headers["retry-after"]
        streams[0].close()
        t0, status = time.time(), 0
        while status != 200 and time.time() - t0 < 5:  # its slot is given back once the server sees it go
            with contextlib.ExitStack() as again:
                status = open_stream(again).status_code
            time.sleep(0.1)
        assert status == 200


# ------------------------------------------------------------------- 6. a REST task keeps its caller's claim
@pytest.fixture
def short_lease(engine: Engine) -> Iterator[None]:
    s = engine.settings
    s.realtime, s.control_lease_s = 1.0, 0.3  # flights take wall time; claims lapse quickly
    yield
    s.realtime, s.control_lease_s = 0.0, 5.0


def test_a_rest_callers_claim_holds_while_its_task_runs_and_lapses_after(
    client: TestClient, engine: Engine, short_lease: None
) -> None:
    fid = client.get("/api/v1/state").json()["frame_id"]
    r = client.post(
        "/api/v1/tasks", json={"type": "navigate", "u": 120, "v": 100, "frame_id": fid}, headers=AUTH
    )
    assert r.status_code == 201
    time.sleep(3 * engine.settings.control_lease_s)  # longer than the lease, with no call from the caller
    assert client.get("/api/v1/state").json()["active_task"] is not None
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        ws.send_text(json.dumps({"type": "reset"}))  # another controller, mid-task
        reply = next_message(ws, "error")
        assert reply["status"] == 409 and "another client" in reply["detail"]
    other = client.post("/api/v1/reset", json={}, headers={**AUTH, "X-Client-Id": "other"})
    assert other.status_code == 409
    assert client.get("/api/v1/state").json()["active_task"] is not None  # the task flies on
    client.post("/api/v1/stop")
    assert engine.wait_idle(10)
    time.sleep(2 * engine.settings.control_lease_s)  # the task ended and the lease passed: control is free
    with client.websocket_connect(f"/api/v1/ws?token={TOKEN}") as ws:
        ws.send_text(json.dumps({"type": "reset"}))
        assert next_message(ws, "reset")
