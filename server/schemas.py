"""Request and response schemas of the API, REST and WebSocket alike. Requests are strict (unknown fields,
strings for numbers, NaN and booleans for integers are refused) because a goal that parses loosely moves a
needle; responses type what the engine's snapshot holds, so the OpenAPI schema says what clients get."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, TypeAdapter

from autonomy.tasks import TaskConfig
from sim.config import CameraConfig, RenderConfig

API_PREFIX = "/api/v1"
WIDTH, HEIGHT = CameraConfig().width, CameraConfig().height
MAX_WAYPOINTS = 32
MAX_BODY = 64 * 1024  # bytes of a request body or a socket message
MAX_RETRACT_MM = TaskConfig().guards.max_retract_mm

# Strict scalars: "1" is not a number and true is not 1; JSON's NaN/Infinity are refused.
U = Annotated[float, Field(ge=0, lt=WIDTH, allow_inf_nan=False, strict=True)]  # pixel column
V = Annotated[float, Field(ge=0, lt=HEIGHT, allow_inf_nan=False, strict=True)]  # pixel row


def _no_text_or_bool(v: Any) -> Any:
    """JSON integers may be written 7 or 7.0; "7" and true are not integers."""
    if isinstance(v, (str, bool)):
        raise ValueError("must be a JSON integer")
    return v


FrameId = Annotated[int, Field(ge=1), BeforeValidator(_no_text_or_bool)]
Seed = Annotated[int, Field(ge=0, le=2**31 - 1), BeforeValidator(_no_text_or_bool)]


def task_url(task_id: str) -> str:
    return f"{API_PREFIX}/tasks/{task_id}"


# ---------------------------------------------------------------------------------------------- requests
class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class NavigateTask(Strict):
    type: Literal["navigate"]
    u: U
    v: V
    frame_id: FrameId


class LocalizeTask(Strict):
    type: Literal["localize"]


class VesselTask(Strict):
    type: Literal["vessel"]
    waypoints: list[tuple[U, V]] = Field(min_length=1, max_length=MAX_WAYPOINTS)
    hover_mm: Annotated[float, Field(ge=0.05, le=1.0, allow_inf_nan=False, strict=True)] = 0.2
    frame_id: FrameId


class RetractTask(Strict):
    """Back the tip out along the shaft (no click: the robot knows its axis)."""

    type: Literal["retract"]
    mm: Annotated[float, Field(gt=0, le=MAX_RETRACT_MM, allow_inf_nan=False, strict=True)] = 1.0


TaskRequest = Annotated[NavigateTask | LocalizeTask | VesselTask | RetractTask, Field(discriminator="type")]
TASK_REQUEST: TypeAdapter[NavigateTask | LocalizeTask | VesselTask | RetractTask] = TypeAdapter(TaskRequest)


class ResetRequest(Strict):
    eye_seed: Seed | None = None
    episode_seed: Seed | None = None
    distractor: Annotated[bool, Field(strict=True)] | None = None


# --------------------------------------------------------------------------------------------- responses
class ErrorOut(BaseModel):
    detail: Any


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The 4xx/5xx answers a route gives, for the OpenAPI schema (clients and fuzzers read it)."""
    return {c: {"model": ErrorOut} for c in codes}


class TaskCreated(BaseModel):
    id: str
    url: str
    status: str


class TaskView(BaseModel):
    id: str
    kind: str
    status: str
    request: dict[str, Any]
    progress: float | None
    reason: str
    fault: str
    result: dict[str, Any]
    created: float
    updated: float
    url: str
    record: dict[str, Any] | None = None


class Stopped(BaseModel):
    stopped: bool


class ToolOut(BaseModel):
    tip: list[float]  # (3,) world [mm]
    axis: list[float]  # (3,) unit, along the shaft
    R: list[list[float]]  # (3, 3) the tool's orientation
    speed_mm_s: float
    tip_uv: list[float] | None  # (2,) the tip's pixel in the latest frame
    port_uv: list[float] | None  # (2,) the sclera port's (often off the image)


class ActiveTaskOut(BaseModel):
    id: str
    kind: str
    progress: float | None
    targets_uv: list[list[float]] | None  # (K, 2) where the task last looked for its points


class EyeEstimateOut(BaseModel):
    centre: list[float]  # (3,) world [mm]
    radius: float


class KnownRetinaOut(BaseModel):
    points: int  # retina points the tasks have seen sharply this episode (landings, hops, survey looks)
    sources: dict[str, int]  # … by source
    running: EyeEstimateOut | None  # the sphere fitted to them; None while too few or too little spread


class StateOut(BaseModel):
    """The engine's snapshot. ``fault`` and ``scene_fault`` are present only while there is one: routes that
    return it exclude unset fields, so the JSON has exactly the snapshot's keys."""

    time: float  # simulator time [s]
    episode: int
    eye_seed: int
    episode_seed: int
    distractor: bool
    tool: ToolOut
    tip_to_retina_mm: float  # the simulator's truth
    tip_to_estimate_mm: float | None  # to the localized eye's wall; None until localized
    sclera_error_mm: float
    sclera_port: list[float]  # (3,) world [mm]
    active_task: ActiveTaskOut | None
    eye_estimate: EyeEstimateOut | None
    known_retina: KnownRetinaOut  # what the tasks have seen of the retina; Localize reuses it
    frame_id: int | None  # the latest published frame
    stopped: bool  # STOP latched (until reset)
    perception: str
    viser_port: int | None  # the 3-D view's port; None: no view
    uncertainty_mm: float | None  # the active task's last prediction spread
    fault: str | None = None  # a simulator fault while idle (STOP latched, tool braked)
    scene_fault: str | None = None  # why the 3-D view is off


class HealthOut(BaseModel):
    """Liveness; served with 503 where ``status`` is ``fail``, whose ``reasons`` say why."""

    status: Literal["ok", "fail"]
    reasons: list[str]  # empty when ok
    perception: str
    frame_id: int | None
    stopped: bool
    simulator_loop_age_s: float  # since the simulator thread's loop (or a task's control step) last ran
    control_loop_age_s: float  # since the tool was last commanded (a task's step, or the idle hold)
    store_failure: str | None  # why task records cannot be written now; None while they are
    records_waiting: int  # task records handed to the store and not yet written


class LoopStatsOut(BaseModel):
    """Control-loop periods while tasks ran [ms]; only ``n`` before any task has run."""

    n: int
    p50_ms: float | None = None
    p95_ms: float | None = None
    max_ms: float | None = None
    render_p50_ms: float | None = None


class MetricsOut(BaseModel):
    control_loop: LoopStatsOut
    # cumulative since start: where the simulator thread's time went while tasks ran (server.budget)
    budget: dict[str, Any]
    render: RenderConfig  # how frames are made (as the network's training)
    tasks: int  # task records in the store
    frame_id: int | None
