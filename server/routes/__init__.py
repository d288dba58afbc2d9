"""The API's routers, one module per resource, gathered under ``/api/v1``."""

from __future__ import annotations

from fastapi import APIRouter

from server.routes import control, frames, monitor, socket, state, tasks
from server.schemas import API_PREFIX

api_router = APIRouter(prefix=API_PREFIX)
for _module in (monitor, state, frames, tasks, control, socket):
    api_router.include_router(_module.router)
