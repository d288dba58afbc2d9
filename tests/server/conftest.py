import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient  # an httpx client over the app's ASGI interface

from server.app import create_app
from server.engine import Engine
from server.settings import Settings

TOKEN = "test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def make_settings(db: Path) -> Settings:
    # realtime 0: tasks fly as fast as the CPU allows; idle frames often enough for the tests
    return Settings(perception="oracle", db=db, token=TOKEN, viser_port=0, realtime=0.0, idle_fps=20.0)


@pytest.fixture(scope="module")
def engine(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Engine]:
    e = Engine(make_settings(tmp_path_factory.mktemp("srv") / "tasks.db"))
    yield e
    e.close()


@pytest.fixture
def client(engine: Engine) -> Iterator[TestClient]:
    with TestClient(create_app(engine.settings, engine), base_url="http://127.0.0.1:8000") as c:
        yield c
    engine.stop()
    engine.wait_idle(30)
    engine.reset(None, None, None)  # each test starts unlatched, idle, with no one in control
    engine.control.release_all()


def next_message(ws: Any, kind: str, limit: int = 1000) -> dict[str, Any]:
    """The next JSON message of ``kind`` on a test socket (frames and other messages skipped)."""
    for _ in range(limit):
        m = ws.receive()
        if m.get("text") is not None and json.loads(m["text"])["type"] == kind:
            return dict(json.loads(m["text"]))
    raise AssertionError(f"no {kind} message")


def close_code(ws: Any, limit: int = 1000) -> int:
    """Read on until the server closes the socket; its close code."""
    for _ in range(limit):
        m = ws.receive()
        if m["type"] == "websocket.close":
            return int(m["code"])
    raise AssertionError("the socket stayed open")
