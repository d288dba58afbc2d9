"""``/state``: the engine's latest snapshot (tool, eye, active task, frame id), never waiting on a task."""

from __future__ import annotations

from fastapi import APIRouter

from server.deps import EngineDep, GuardedRoute
from server.schemas import StateOut

router = APIRouter(tags=["state"], route_class=GuardedRoute)


@router.get("/state", response_model_exclude_unset=True)
def get_state(engine: EngineDep) -> StateOut:
    return StateOut.model_validate(engine.state())
