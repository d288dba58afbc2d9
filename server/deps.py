"""What routes depend on: the engine and settings that the app holds (``app.state``, set by
``server.app.create_app``), and the control check. Routes declare these, so a test can hand the app an
engine of its own and the routes never reach for a global."""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, Header, HTTPException
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.requests import HTTPConnection

from server.engine import Engine
from server.settings import Settings

BEARER = HTTPBearer(auto_error=False)


def get_engine(conn: HTTPConnection) -> Engine:
    engine: Engine = conn.app.state.engine
    return engine


def get_settings(conn: HTTPConnection) -> Settings:
    settings: Settings = conn.app.state.settings
    return settings


EngineDep = Annotated[Engine, Depends(get_engine)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


def require_control(
    engine: EngineDep,
    settings: SettingsDep,
    creds: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)],
    x_client_id: Annotated[str, Header(max_length=64)] = "rest",
) -> None:
    """Commands that move the tool need the bearer token, and control: one client at a time (409 while
    another holds it). STOP needs neither."""
    if creds is None or not secrets.compare_digest(creds.credentials, settings.token):
        raise HTTPException(
            401, "control needs the bearer token printed at start-up", {"WWW-Authenticate": "Bearer"}
        )
    engine.claim("rest:" + x_client_id)
