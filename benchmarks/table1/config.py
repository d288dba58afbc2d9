"""What one Table 1 benchmark run is asked to do, checked once where it is made so that a bad setting fails
before a simulator starts, and the ``--set FIELD=VALUE`` overrides of the tasks' config, typed and applied
over nested dataclasses alike."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from autonomy.tasks import TaskConfig

TASKS = (
    "navigate",
    "distractor",
    "localize",
    "vessel",
    "near",
    "far",
    "localized",
    "worked",
    "frame-localize",
)
DEFAULT_EYES = (3000, 3001, 3002, 3003, 3004)  # held-out eyes: the network never trained on them
PERCEPTIONS = ("net", "oracle")


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """One run of the benchmark. Units mm."""

    out: Path  # the directory that bench.json, rows.json, BENCH.md and the figures are written to
    tasks: tuple[str, ...] = TASKS  # which of TASKS to run, in this order
    eye_seeds: tuple[int, ...] = DEFAULT_EYES  # the eyes; a task's targets are spread round-robin over them
    eye_diameter_mm: float | None = None  # every eye a sphere of this diameter; None: each eye's own anatomy
    perception: str = "net"  # "net": GoalNet; "oracle": the simulator's ground truth
    checkpoint: str | None = None  # GoalNet checkpoint (None: the shipped one); used with "net" only
    points: int = 50  # targets of each navigation task, over all eyes together
    threads: int | None = None  # the network's torch threads (None: torch's count; 0: tuned to the load)
    hover_mm: float = 0.2  # the vessel task's height above the localized retina
    moving_eye: bool = False  # the eye moves under the tasks (EyeMotion's defaults)
    max_spread_mm: float = TaskConfig().guards.max_spread_mm  # uncertainty bound above which tasks refuse
    task_set: Mapping[str, Any] = dataclasses.field(default_factory=dict)  # parse_task_set's overrides

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "tasks", tuple(self.tasks))
        object.__setattr__(self, "eye_seeds", tuple(int(s) for s in self.eye_seeds))
        object.__setattr__(self, "task_set", dict(self.task_set))
        bad = [t for t in self.tasks if t not in TASKS]
        if bad:
            raise ValueError(f"unknown tasks {sorted(set(bad))}; choose from {TASKS}")
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception {self.perception!r}: one of {PERCEPTIONS}")
        if (
            not self.eye_seeds
            or self.points < 1
            or (self.eye_diameter_mm is not None and not self.eye_diameter_mm > 0)
            or (self.threads or 0) < 0
        ):
            raise ValueError("need at least one eye seed, one point, a positive diameter and threads ≥ 0")
        task_config(self)  # the overrides and the bound, checked together by TaskConfig


def task_config(cfg: BenchConfig) -> TaskConfig:
    """The tasks' config of a run: the defaults with the run's uncertainty bound and ``--set`` overrides."""
    return with_overrides(TaskConfig(), {"guards.max_spread_mm": cfg.max_spread_mm, **cfg.task_set})


D = TypeVar("D")


def with_overrides(config: D, overrides: Mapping[str, Any]) -> D:
    """``config`` (a dataclass) with each ``FIELD`` or dotted ``GROUP.FIELD`` of ``overrides`` set. Each
    dataclass on the way is rebuilt with ``dataclasses.replace``, so that its ``__post_init__`` checks the
    new values together with the rest; an unknown name is a ValueError."""
    own: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for name, value in overrides.items():
        head, dot, rest = name.partition(".")
        if head not in _field_names(config):
            raise ValueError(f"{type(config).__name__} has no field {head!r}")
        if dot:
            nested.setdefault(head, {})[rest] = value
        else:
            own[head] = value
    for head, sub in nested.items():
        inner = own.get(head, getattr(config, head))
        if not _is_dataclass_instance(inner):
            raise ValueError(f"{type(config).__name__}.{head} is not a dataclass: no field {head}.<name>")
        own[head] = with_overrides(inner, sub)
    return dataclasses.replace(config, **own) if own else config  # type: ignore[type-var]


def parse_task_set(items: list[str], defaults: Any = None) -> dict[str, Any]:
    """``FIELD=VALUE`` strings → overrides of ``defaults`` (a dataclass; TaskConfig() unless given). FIELD
    is a field's name or a dotted path to a field of a nested dataclass (``landing.approach_stages``). Each
    value is typed as the field's default (int, float or bool, or a tuple of numbers written ``A,B``), so
    that a typo cannot turn a number into a string; anything else, and any value ``defaults`` rejects, is a
    ValueError."""
    if defaults is None:
        defaults = TaskConfig()
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        default = _default_at(defaults, name)
        if sep and isinstance(default, tuple) and all(isinstance(v, (int, float)) for v in default):
            parts = text.split(",")
            if len(parts) != len(default):
                raise ValueError(f"--set {item!r}: {name} takes {len(default)} numbers, comma-separated")
            out[name] = tuple(type(v)(t) for v, t in zip(default, parts, strict=True))
        elif not sep or not isinstance(default, (int, float)):  # bool is an int
            kind = type(defaults).__name__
            raise ValueError(f"--set {item!r}: not FIELD=VALUE for a number or flag of {kind}")
        elif isinstance(default, bool):
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"--set {item!r}: {name} is true or false")
            out[name] = text.lower() in ("true", "1")
        else:
            out[name] = type(default)(text)  # int("2.5") raises: an int field takes an int
    with_overrides(defaults, out)  # the dataclasses check the values together
    return out


def _default_at(config: Any, name: str) -> Any:
    """The value of the field that dotted ``name`` reaches in ``config``; None where there is none."""
    obj = config
    for part in name.split("."):
        if not _is_dataclass_instance(obj) or part not in _field_names(obj):
            return None
        obj = getattr(obj, part)
    return obj


def _field_names(config: Any) -> set[str]:
    return {f.name for f in dataclasses.fields(config) if f.init}


def _is_dataclass_instance(x: Any) -> bool:
    return dataclasses.is_dataclass(x) and not isinstance(x, type)
