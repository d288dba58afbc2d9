"""Fuzzing the socket protocol (``server.ws``) on a real server on loopback: every message type with wrong
types, missing and extra fields, huge and deeply nested values, non-objects, malformed and empty text,
binary frames and floods, from a viewer and from the controller. Each hostile message gets at most one
reply and never a 5xx; after each, the same socket still answers a ping; the server logs no error; a viewer
moves nothing. Seeded, so every run sends the same messages."""

from __future__ import annotations

import asyncio
import json
import random
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import websockets

from server.launch import free_port, get_json, start_server
from server.schemas import MAX_BODY
from tests.server.conftest import TOKEN

SEED = 20240
PER_ROLE = 160  # field mutations sampled per role, on top of the fixed hostile set
FLOOD = 300  # messages sent back to back, unread

# each message type the protocol reads, with well-formed fields (JSON text)
TYPES: dict[str, dict[str, str]] = {
    "heartbeat": {},
    "ping": {},
    "ack": {"frame_id": "1"},
    "stop": {},
    "click": {"u": "120.0", "v": "100.0", "frame_id": "1"},
    "navigate": {"u": "320", "v": "240", "frame_id": "1"},
    "vessel": {"waypoints": "[[200, 200], [260, 220]]", "hover_mm": "0.2", "frame_id": "1"},
    "localize": {},
    "retract": {"mm": "0.5"},
    "reset": {"eye_seed": "3001", "episode_seed": "2", "distractor": "false"},
}
# values no field expects (JSON text): wrong types, non-finite, huge, deep, odd text
HOSTILE = [
    '"x"', '""', "true", "null", "[]", "{}", "-1", "0", "1.5", "1e308", "-1e400", "NaN", "Infinity",
    "-Infinity", "1" * 4000, "1" * 5000, "0." + "1" * 5000, '"' + "é" * 2000 + '"', '"\\ud800\\u0000"',
    "[" * 5000 + "]" * 5000, '{"a": ' * 3000 + "1" + "}" * 3000, "[" + ", ".join(["[1, 2]"] * 40) + "]",
    '"' + "x" * 60000 + '"',
]  # fmt: skip
# messages that are not objects with a type, or not JSON at all
STRUCTURAL = [
    "", " ", "null", "1", '"ping"', "[]", "[1, 2]", "{}", '{"type": null}', '{"type": 3}', '{"type": ""}',
    '{"type": "fly"}', '{"type": "PING"}', '{"type": "ping"', '{"type": "ping",}', "{'type': 'ping'}",
    "[" * 5000, "[" * 5000 + "]" * 5000, "{" * 5000, '{"type": "ping", "x": ' + "[" * 5000 + "]" * 5000 + "}",
    '{"type": "stop", "n": ' + "9" * 5000 + "}", "\x00", "\ufeff{}", '{"type": "\\ud800"}',
    '{"type": "ack", "frame_id": ' + "9" * 1000 + "}", '{"type": "ack", "frame_id": ' + "9" * 5000 + "}",
    '{"type": "heartbeat"}' * 100, '{"type": "ping", "x": "' + "y" * 65000 + '"}',
]  # fmt: skip
BINARY = [b"", b"\x00", b"\xff" * 100, b'{"type": "ping"}', bytes(range(256)) * 100]


def _message(kind: str, fields: dict[str, str]) -> str:
    return "{" + ", ".join([f'"type": "{kind}"'] + [f'"{k}": {v}' for k, v in fields.items()]) + "}"


def mutations(rng: random.Random, n: int) -> list[str]:
    """``n`` field mutations, drawn from every type's missing fields, hostile values and extra fields."""
    out: list[str] = []
    for kind, fields in TYPES.items():
        out.append(_message(kind, fields))
        for k in fields:
            out.append(_message(kind, {f: v for f, v in fields.items() if f != k}))  # one field missing
            out += [_message(kind, {**fields, k: h}) for h in HOSTILE]  # one field hostile
        out += [_message(kind, {**fields, "extra": h}) for h in HOSTILE[:6]]  # an unknown field
    return [*(_message(k, f) for k, f in TYPES.items()), *rng.sample(out, n)]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    tmp = tmp_path_factory.mktemp("fuzz")
    env = {"RETINAV_VISER_PORT": "0", "RETINAV_DB": str(tmp / "tasks.db"), "RETINAV_TOKEN": TOKEN}
    log = tmp / "stderr.txt"
    with open(log, "wb") as f:
        proc, base = start_server(free_port(), ["--perception", "oracle"], env, log=f)
        yield base, log
        proc.terminate()
        proc.wait(20)


class Probe:
    """One socket: send a message, then a ping with a fresh id, and collect what came back before its pong
    (a hostile message that is itself a ping gets a pong too, counted as its reply)."""

    def __init__(self, ws: Any) -> None:
        self.ws = ws
        self.n = 0

    async def ping(self) -> None:
        self.n += 1
        await self.ws.send(json.dumps({"type": "ping", "id": self.n}))

    async def replies(self, timeout: float = 20.0) -> list[dict[str, Any]]:
        got: list[dict[str, Any]] = []
        async with asyncio.timeout(timeout):
            while True:
                m = await self.ws.recv()
                if isinstance(m, bytes):
                    continue
                d = json.loads(m)
                if d == {"type": "pong", "id": self.n}:
                    return got
                if d["type"] != "state":
                    got.append(d)

    async def send(self, msg: str | bytes) -> list[dict[str, Any]]:
        await self.ws.send(msg)
        await self.ping()
        return await self.replies()


def _check(msg: str | bytes, replies: list[dict[str, Any]], controller: bool) -> None:
    assert len(replies) <= 1, (msg[:80], replies)
    for r in replies:
        assert r["type"] != "error" or 400 <= r["status"] < 500, (msg[:80], r)
        if not controller:  # a viewer may STOP and ping, and is refused all else
            assert r["type"] in ("error", "stopped", "pong"), (msg[:80], r)


async def _fuzz(url: str, controller: bool, rng: random.Random) -> dict[str, int]:
    counts = {"sent": 0, "replies": 0}
    async with websockets.connect(url, max_size=None, max_queue=None) as ws:
        probe = Probe(ws)
        if controller:  # STOP latched: well-formed tasks are refused (409) after full validation
            assert await probe.send('{"type": "stop"}') == [{"type": "stopped"}]
        for msg in [*STRUCTURAL, *mutations(rng, PER_ROLE), *BINARY]:
            if len(msg) > MAX_BODY:
                continue  # the one message that closes the socket: below
            replies = await probe.send(msg)
            _check(msg, replies, controller)
            counts["sent"] += 1
            counts["replies"] += len(replies)
            if any(r["type"] == "reset" for r in replies):
                assert await probe.send('{"type": "stop"}') == [{"type": "stopped"}]
        flood = [
            rng.choice(STRUCTURAL[:20] + ['{"type": "heartbeat"}', '{"type": "fly"}']) for _ in range(FLOOD)
        ]
        for msg in flood:  # back to back, nothing read
            await ws.send(msg)
        await probe.ping()
        replies = await probe.replies(60.0)
        assert all(r["type"] != "error" or r["status"] < 500 for r in replies)
        assert len(replies) <= FLOOD
        counts["sent"] += FLOOD
    return counts


def test_the_socket_survives_every_hostile_message_and_a_viewer_moves_nothing(
    server: tuple[str, Path],
) -> None:
    base, log = server
    url = base.replace("http://", "ws://") + "/api/v1/ws"
    rng = random.Random(SEED)
    before = get_json(base + "/api/v1/state")
    tasks_before = len(get_json(base + "/api/v1/tasks?limit=500"))
    viewer = asyncio.run(_fuzz(url, False, rng))
    after = get_json(base + "/api/v1/state")
    assert len(get_json(base + "/api/v1/tasks?limit=500")) == tasks_before  # no task from a viewer
    assert after["active_task"] is None and after["tool"]["tip"] == before["tool"]["tip"]
    assert after["episode"] == before["episode"]  # nor a reset
    controller = asyncio.run(_fuzz(url + f"?token={TOKEN}", True, rng))
    assert viewer["sent"] > 400 and controller["sent"] > 400

    async def oversized() -> int | None:  # over MAX_BODY: a close 1009, and the next socket is served
        async with websockets.connect(url, max_size=None) as ws:
            await ws.send('{"type": "ping", "pad": "' + "x" * MAX_BODY + '"}')
            try:
                while True:
                    await asyncio.wait_for(ws.recv(), 10)
            except websockets.ConnectionClosed as e:
                code = None if e.rcvd is None else e.rcvd.code
        async with websockets.connect(url) as ws:
            assert await Probe(ws).send('{"type": "heartbeat"}') == []
        return code

    assert asyncio.run(oversized()) == 1009
    assert get_json(base + "/api/v1/health")["status"] == "ok"
    text = log.read_text(errors="replace")
    assert "Traceback" not in text and "ERROR" not in text and "Exception" not in text, text[-3000:]
