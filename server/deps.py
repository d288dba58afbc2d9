"""What routes depend on: the engine and settings that the app holds (``app.state``, set by
``server.app.create_app``), and the control check. Routes declare these, so a test can hand the app an
engine of its own and the routes never reach for a global."""

from __future__ import annotations

import secrets
from collections.abc import Callable, Coroutine
from typing import Annotated, Any

from fastapi import Depends, Header, HTTPException, Request, Response
from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.security.utils import get_authorization_scheme_param
from starlette.requests import HTTPConnection
from starlette.types import Receive, Scope

from server.engine import Engine
from server.limits import Clients
from server.schemas import MAX_BODY
from server.settings import Settings

BEARER = HTTPBearer(auto_error=False)
NO_TOKEN = "control needs the bearer token printed at start-up"


def get_engine(conn: HTTPConnection) -> Engine:
    engine: Engine = conn.app.state.engine
    return engine


def get_settings(conn: HTTPConnection) -> Settings:
    settings: Settings = conn.app.state.settings
    return settings


def get_clients(conn: HTTPConnection) -> Clients:
    clients: Clients = conn.app.state.clients
    return clients


EngineDep = Annotated[Engine, Depends(get_engine)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
ClientsDep = Annotated[Clients, Depends(get_clients)]


def has_token(presented: str | None, settings: Settings) -> bool:
    """Whether ``presented`` is the control token. Compared in constant time as UTF-8 bytes: any text a
    client can send (a header Starlette decodes as Latin-1, a query with ``%C3%A9``) is a plain mismatch,
    and an empty one never matches, whatever the settings hold."""
    if not presented or not presented.strip() or not settings.token.strip():
        return False
    return secrets.compare_digest(
        presented.encode("utf-8", "surrogatepass"), settings.token.encode("utf-8", "surrogatepass")
    )


def require_control(
    engine: EngineDep,
    settings: SettingsDep,
    creds: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)],
    x_client_id: Annotated[str, Header(max_length=64)] = "rest",
) -> str:
    """Commands that move the tool need the bearer token, and control: one client at a time (409 while
    another holds it). STOP needs neither. The client id that holds control."""
    if not has_token(None if creds is None else creds.credentials, settings):
        raise HTTPException(401, NO_TOKEN, {"WWW-Authenticate": "Bearer"})
    client = "rest:" + x_client_id
    engine.control.claim(client)
    return client


ControlDep = Annotated[str, Depends(require_control)]


class HeldBody(Request):
    """A request whose body was read (and capped) before the route's handler asks for it."""

    def __init__(self, scope: Scope, receive: Receive, held: bytes) -> None:
        super().__init__(scope, receive)
        self._held = held

    async def body(self) -> bytes:
        return self._held


class GuardedRoute(APIRoute):
    """A route that refuses before it reads: FastAPI reads a body whole before it resolves dependencies,
    so ``require_control`` alone would read a stranger's body first, and a body that declares no length
    (chunked) would be read to its end however long. Here a route that needs control checks the token
    first (401), and a body is read only up to ``MAX_BODY`` as it streams in (413 at the chunk past it).
    Both refusals close the connection, so the rest of the body is never read."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()
        control, has_body = _depends_on(self.dependant), self.body_field is not None

        async def guarded(request: Request) -> Response:
            if control:
                scheme, token = get_authorization_scheme_param(request.headers.get("authorization"))
                if scheme.lower() != "bearer" or not has_token(token, get_settings(request)):
                    raise HTTPException(401, NO_TOKEN, {"WWW-Authenticate": "Bearer", "Connection": "close"})
            if has_body:
                chunks, size = [], 0
                async for chunk in request.stream():
                    size += len(chunk)
                    if size > MAX_BODY:
                        raise HTTPException(413, f"body over {MAX_BODY} bytes", {"Connection": "close"})
                    chunks.append(chunk)
                request = HeldBody(request.scope, request.receive, b"".join(chunks))
            return await handler(request)

        return guarded


def _depends_on(dep: Dependant) -> bool:
    return any(d.call is require_control or _depends_on(d) for d in dep.dependencies)
