"""``/ws``: the page's socket (frames, state, commands); the protocol is ``server.ws``'s."""

from __future__ import annotations

from fastapi import APIRouter, WebSocket

from server.deps import ClientsDep, EngineDep, SettingsDep
from server.settings import page_origins
from server.ws import serve_socket

router = APIRouter(tags=["socket"])


@router.websocket("/ws")
async def ws(sock: WebSocket, engine: EngineDep, settings: SettingsDep, clients: ClientsDep) -> None:
    await serve_socket(sock, engine, settings, page_origins(settings), clients)
