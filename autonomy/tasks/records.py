"""What a task did, how it ended, and the exceptions that end it."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any


class TaskStatus(enum.StrEnum):
    """A task's state: pending and running, then one of four ends. Done; refused (a plan or an estimate
    failed a check before anything moved along it, the tool holds where it is); stopped (the caller's
    stop flag, polled every control step); failed (a fault: tracking, the simulator, a bug)."""

    PENDING = "pending"
    RUNNING = "running"
    DONE = "done"
    REFUSED = "refused"
    STOPPED = "stopped"
    FAILED = "failed"


class TaskRefused(Exception):
    """A check failed before the tool moved along the offending plan or estimate."""


class TaskFault(Exception):
    """A fault while the task ran; ``code`` names its kind (tracking, speed, timeout, …)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code


class TaskStopped(Exception):
    """The caller's stop flag was set."""


@dataclass
class TaskRecord:
    """Everything a task did, in plain lists (JSON-ready through ``to_dict``)."""

    kind: str
    request: dict[str, Any]
    status: TaskStatus = TaskStatus.PENDING
    reason: str = ""
    fault: str = ""
    result: dict[str, Any] = field(default_factory=dict)
    plans: list[dict[str, Any]] = field(default_factory=list)
    path: list[list[float]] = field(default_factory=list)  # [t, x, y, z] per control step
    truth: list[list[float]] = field(default_factory=list)  # [t, clearance, sclera error] (sim only)
    predictions: list[dict[str, Any]] = field(default_factory=list)
    timings: dict[str, list[float]] = field(default_factory=lambda: {"predict_ms": [], "plan_ms": []})
    holds: list[dict[str, Any]] = field(default_factory=list)  # slow calls that braked the tool in flight

    def __post_init__(self) -> None:
        self.status = TaskStatus(self.status)  # a plain string names one too

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "request": self.request,
            "status": self.status.value,
            "reason": self.reason,
            "fault": self.fault,
            "result": self.result,
            "plans": self.plans,
            "path": self.path,
            "truth": self.truth,
            "predictions": self.predictions,
            "timings": self.timings,
            "holds": self.holds,
        }
