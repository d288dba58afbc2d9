"""``/stop`` and ``/reset``: STOP is open to anyone (an emergency stop needs no token) and latches until a
reset, which needs control."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from server.deps import EngineDep, GuardedRoute, require_control
from server.schemas import ResetRequest, StateOut, Stopped, errors

router = APIRouter(tags=["control"], route_class=GuardedRoute)


@router.post("/stop", responses=errors(400, 413))
def stop(engine: EngineDep) -> Stopped:
    engine.stop()
    return Stopped(stopped=True)


@router.post(
    "/reset",
    dependencies=[Depends(require_control)],
    responses=errors(400, 401, 409, 413, 422),
    response_model_exclude_unset=True,
)
def reset(engine: EngineDep, body: ResetRequest | None = None) -> StateOut:
    """A new episode (the same eye and episode unless named); a running task stops first."""
    b = body or ResetRequest()
    engine.reset(b.eye_seed, b.episode_seed, b.distractor)
    return StateOut.model_validate(engine.state())
