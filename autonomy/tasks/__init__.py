"""The paper's three tasks as closed loops over a ``Robot``: navigate, localize, follow a vessel (and
retract). ``TaskRunner`` runs them; each validates every plan before the tool moves and records what it
did in a ``TaskRecord`` that ends done, refused, stopped or failed."""

from autonomy.tasks.config import (
    EyeMotionConfig,
    FlightConfig,
    FusionConfig,
    GuardConfig,
    LandingConfig,
    LocalizeConfig,
    TaskConfig,
    TransitConfig,
    VesselConfig,
)
from autonomy.tasks.records import TaskFault, TaskRecord, TaskRefused, TaskStatus, TaskStopped
from autonomy.tasks.runner import TaskRunner

__all__ = [
    "EyeMotionConfig",
    "FlightConfig",
    "FusionConfig",
    "GuardConfig",
    "LandingConfig",
    "LocalizeConfig",
    "TaskConfig",
    "TaskFault",
    "TaskRecord",
    "TaskRefused",
    "TaskRunner",
    "TaskStatus",
    "TaskStopped",
    "TransitConfig",
    "VesselConfig",
]
