"""The typed responses: /state, /health, /metrics (and /reset) parse with their schemas, carry exactly the
engine's keys (the page reads them), and the OpenAPI schema names those models."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient
from pydantic import BaseModel

from server.engine import Engine
from server.schemas import HealthOut, MetricsOut, StateOut
from tests.server.conftest import AUTH


def _round_trip(model: type[BaseModel], body: dict[str, Any]) -> None:
    """``body`` validates, and the model dumps it back unchanged: no key dropped, added or retyped."""
    parsed = model.model_validate(body)
    assert parsed.model_dump(mode="json", exclude_unset=True) == body


def test_state_health_metrics_validate_and_keep_the_engines_keys(client: TestClient, engine: Engine) -> None:
    state = client.get("/api/v1/state").json()
    _round_trip(StateOut, state)
    assert set(state) == set(engine.state())
    assert "fault" not in state and "scene_fault" not in state  # present only while there is one
    _round_trip(StateOut, client.post("/api/v1/reset", json={}, headers=AUTH).json())
    health = client.get("/api/v1/health").json()
    _round_trip(HealthOut, health)
    assert health["perception"] == "oracle" and health["stopped"] is False and health["frame_id"] >= 1
    metrics = client.get("/api/v1/metrics").json()
    _round_trip(MetricsOut, metrics)
    assert set(metrics) == {"control_loop", "budget", "render", "tasks", "frame_id"}


def test_optional_state_and_loop_fields_appear_only_when_the_engine_has_them(
    client: TestClient, engine: Engine, monkeypatch: pytest.MonkeyPatch
) -> None:
    faulted = {**engine.state(), "fault": "RuntimeError: x", "scene_fault": "OSError: y"}
    monkeypatch.setattr(engine, "state", lambda: faulted)
    state = client.get("/api/v1/state").json()
    assert state["fault"] == "RuntimeError: x" and state["scene_fault"] == "OSError: y"
    _round_trip(StateOut, state)
    assert client.get("/api/v1/metrics").json()["control_loop"] == engine.loop_stats()  # {"n": 0} or all
    stats = {"n": 3, "p50_ms": 10.0, "p95_ms": 12.5, "max_ms": 20.0, "render_p50_ms": None}
    monkeypatch.setattr(engine, "loop_stats", lambda: stats)
    assert client.get("/api/v1/metrics").json()["control_loop"] == stats


def test_openapi_names_the_response_models(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()

    def ref(path: str, method: str = "get") -> str:
        content = spec["paths"][path][method]["responses"]["200"]["content"]["application/json"]
        return str(content["schema"]["$ref"]).rsplit("/", 1)[-1]

    assert ref("/api/v1/state") == ref("/api/v1/reset", "post") == "StateOut"
    assert ref("/api/v1/health") == "HealthOut" and ref("/api/v1/metrics") == "MetricsOut"
    required = set(spec["components"]["schemas"]["StateOut"]["required"])
    assert {"tool", "frame_id", "stopped", "active_task"} <= required and "fault" not in required
