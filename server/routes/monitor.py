"""``/health`` and ``/metrics``: is the service up, and how steady its control loop runs (for the soak)."""

from __future__ import annotations

from fastapi import APIRouter, Response

from server.deps import EngineDep
from server.schemas import HealthOut, LoopStatsOut, MetricsOut

router = APIRouter(tags=["monitor"])


@router.get("/health", responses={503: {"model": HealthOut, "description": "the service is not live"}})
def health(engine: EngineDep, response: Response) -> HealthOut:
    """503 where the simulator or control loop has stopped ticking, or task records cannot be written:
    the body's ``reasons`` say which."""
    s, h = engine.state(), engine.health()
    if not h["ok"]:
        response.status_code = 503
    return HealthOut(
        status="ok" if h["ok"] else "fail",
        perception=s["perception"],
        frame_id=s["frame_id"],
        stopped=s["stopped"],
        **{k: v for k, v in h.items() if k != "ok"},
    )


@router.get("/metrics", response_model_exclude_unset=True)
def metrics(engine: EngineDep) -> MetricsOut:
    """Control-loop timing (wall-clock period while tasks run) and counts, for monitoring and the soak."""
    return MetricsOut(
        control_loop=LoopStatsOut.model_validate(engine.loop_stats()),
        budget=engine.budget.totals(),
        render=engine.sim.cfg.render,  # how frames are made (as the network's training)
        tasks=engine.store.count(),
        frame_id=engine.state()["frame_id"],
    )
