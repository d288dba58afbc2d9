"""Schema fuzzing with schemathesis against the app's OpenAPI: no server errors, and every response
(status, content type, body) conforms to the schema. Control requests carry the token, so tasks really
start (and refuse, stop, conflict) while the fuzzer runs."""

from __future__ import annotations

from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, settings

from server.app import create_app
from server.engine import Engine
from server.settings import Settings
from tests.server.conftest import AUTH, make_settings

_engine: dict[str, Engine] = {}


def _app() -> Any:
    import tempfile
    from pathlib import Path

    s: Settings = make_settings(Path(tempfile.mkdtemp()) / "fuzz.db")
    _engine["e"] = Engine(s)
    return create_app(s, _engine["e"])


schema = schemathesis.openapi.from_asgi("/openapi.json", _app()).exclude(path="/api/v1/stream.mjpg")


@pytest.fixture(scope="module", autouse=True)
def _close_engine() -> Any:
    yield
    _engine["e"].close()


@pytest.mark.slow
@schema.parametrize()
@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case: Any) -> None:
    case.call_and_validate(headers=AUTH)
