"""``/health`` and ``/metrics``: is the service up, and how steady its control loop runs (for the soak)."""

from __future__ import annotations

from fastapi import APIRouter

from server.deps import EngineDep
from server.schemas import HealthOut, LoopStatsOut, MetricsOut

router = APIRouter(tags=["monitor"])


@router.get("/health")
def health(engine: EngineDep) -> HealthOut:
    s = engine.state()
    return HealthOut(status="ok", perception=s["perception"], frame_id=s["frame_id"], stopped=s["stopped"])


@router.get("/metrics", response_model_exclude_unset=True)
def metrics(engine: EngineDep) -> MetricsOut:
    """Control-loop timing (wall-clock period while tasks run) and counts, for monitoring and the soak."""
    return MetricsOut(
        control_loop=LoopStatsOut.model_validate(engine.loop_stats()),
        render=engine.sim.cfg.render,  # how frames are made (as the network's training)
        tasks=len(engine.store.list(100000)),
        frame_id=engine.state()["frame_id"],
    )
