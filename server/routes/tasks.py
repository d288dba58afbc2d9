"""``/tasks``: start a task (navigate, localize, vessel, retract), list them, read one with its record."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Response
from pydantic import Field

from server.deps import ControlDep, EngineDep, GuardedRoute
from server.engine import Engine
from server.schemas import TaskCreated, TaskRequest, TaskView, errors, task_url
from server.store import BULKY_RESULT

router = APIRouter(tags=["tasks"], route_class=GuardedRoute)


RECORD_KEYS = ("plans", "path", "predictions", "timings", "holds")  # what a full view adds


def _view(row: dict[str, Any], full: bool, engine: Engine) -> TaskView:
    """A stored task as clients see it; ``full`` adds the record (plans, path, predictions, timings, the
    brakes on slow calls) and the bulky result fields that a listing leaves out."""
    rec = row["record"] or {}
    progress: float | None = 1.0 if row["status"] == "done" else None
    active = engine.state().get("active_task")
    if active and active["id"] == row["id"]:
        progress = active["progress"]
    return TaskView(
        id=row["id"],
        kind=row["kind"],
        status=row["status"],
        request=row["request"],
        progress=progress,
        reason=rec.get("reason", ""),
        fault=rec.get("fault", ""),
        result={k: v for k, v in (rec.get("result") or {}).items() if full or k not in BULKY_RESULT},
        created=row["created"],
        updated=row["updated"],
        url=task_url(row["id"]),
        record={k: rec.get(k) for k in RECORD_KEYS} if full else None,
    )


@router.post(
    "/tasks",
    status_code=201,
    responses=errors(400, 401, 404, 409, 413, 422),
)
def create_task(body: TaskRequest, response: Response, engine: EngineDep, client: ControlDep) -> TaskCreated:
    """The caller keeps control while the task runs (it is heard only when it calls)."""
    task_id = engine.submit(body.type, body.model_dump(exclude={"type"}), owner=client)
    response.headers["Location"] = task_url(task_id)
    return TaskCreated(id=task_id, url=task_url(task_id), status="pending")


@router.get("/tasks", responses=errors(422))
def list_tasks(engine: EngineDep, limit: Annotated[int, Field(ge=1, le=500)] = 100) -> list[TaskView]:
    return [_view(r, False, engine) for r in engine.store.list(limit)]


@router.get("/tasks/{task_id}", responses=errors(404, 422))
def get_task(task_id: str, engine: EngineDep) -> TaskView:
    row = engine.store.get(task_id)
    if row is None:
        raise HTTPException(404, f"no task {task_id}")
    return _view(row, True, engine)
