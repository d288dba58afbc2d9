"""The API's routers, one module per resource, gathered under ``/api/v1``."""

from __future__ import annotations

from fastapi import APIRouter

from server.routes import control, frames, monitor, socket, state, tasks
from server.schemas import API_PREFIX

api_router = APIRouter(prefix=API_PREFIX)
api_router.include_router(monitor.router)
api_router.include_router(state.router)
api_router.include_router(frames.router)
api_router.include_router(tasks.router)
api_router.include_router(control.router)
api_router.include_router(socket.router)
