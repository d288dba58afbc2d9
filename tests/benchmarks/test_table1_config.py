"""benchmarks/table1/config.py: a run's settings are checked where they are made, and ``--set`` overrides
reach the fields of nested dataclasses, typed like their defaults and checked by the dataclasses."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from autonomy.tasks import GuardConfig, TaskConfig
from benchmarks.table1.cli import parse_args
from benchmarks.table1.config import BenchConfig, parse_task_set, task_config, with_overrides


@dataclasses.dataclass(frozen=True)
class Landing:
    stages: int = 0
    fraction: float = 0.25
    grid: tuple[int, int] = (9, 7)

    def __post_init__(self) -> None:
        if not (self.stages >= 0 and 0 < self.fraction < 1 and min(self.grid) >= 0):
            raise ValueError("bad landing")


@dataclasses.dataclass(frozen=True)
class Tasks:
    """A composite config: a sub-config and fields of its own, checked together."""

    max_spread_mm: float = 0.5
    receding: bool = True
    landing: Landing = dataclasses.field(default_factory=Landing)

    def __post_init__(self) -> None:
        if self.max_spread_mm <= 0 or self.landing.fraction > self.max_spread_mm:
            raise ValueError("bad tasks")


def test_overrides_are_typed_like_their_defaults_at_any_depth() -> None:
    items = ["landing.stages=2", "landing.fraction=0.4", "landing.grid=3,4", "receding=false",
             "max_spread_mm=1"]  # fmt: skip
    got = parse_task_set(items, Tasks())
    assert got == {"landing.stages": 2, "landing.fraction": 0.4, "landing.grid": (3, 4), "receding": False,
                   "max_spread_mm": 1.0}  # fmt: skip
    assert type(got["max_spread_mm"]) is float and type(got["landing.stages"]) is int
    cfg = with_overrides(Tasks(), got)
    assert cfg == Tasks(max_spread_mm=1.0, receding=False, landing=Landing(2, 0.4, (3, 4)))


@pytest.mark.parametrize(
    "bad",
    [
        "landing.stages=2.5",  # an int field takes an int
        "landing.stages",  # no value
        "landing=1",  # a whole sub-config is no number
        "landing.nonsense=1",
        "nonsense=1",
        "nonsense.stages=1",
        "receding.stages=1",  # not a dataclass
        "receding=maybe",
        "landing.grid=3",  # two numbers
        "landing.grid=3,4.5",
        "landing.grid=3,-1",  # the sub-config rejects it
        "landing.fraction=0.6",  # the sub-config takes it, the composite does not (over max_spread_mm)
        "max_spread_mm=0.2",  # … nor this, against the sub-config's default fraction
    ],
)
def test_a_bad_override_is_a_value_error(bad: str) -> None:
    with pytest.raises(ValueError):
        parse_task_set([bad], Tasks())


def test_overrides_of_a_group_and_the_composite_are_checked_together() -> None:
    """One at a time each is rejected (above); together they make a valid config."""
    got = parse_task_set(["landing.fraction=0.6", "max_spread_mm=0.8"], Tasks())
    assert with_overrides(Tasks(), got).landing.fraction == 0.6


def test_with_overrides_leaves_the_rest_and_the_original_alone() -> None:
    base = Tasks()
    assert with_overrides(base, {}) is base
    cfg = with_overrides(base, {"landing.stages": 3})
    assert cfg.landing == Landing(stages=3) and cfg.max_spread_mm == base.max_spread_mm
    assert base.landing.stages == 0
    with pytest.raises(ValueError):
        with_overrides(base, {"landing.nonsense": 3})


def _numeric_fields(config: Any, prefix: str = "") -> dict[str, Any]:
    """Every number, flag and tuple of numbers of a (nested) dataclass, by dotted name."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        v = getattr(config, f.name)
        if dataclasses.is_dataclass(v):
            out |= _numeric_fields(v, f"{prefix}{f.name}.")
        elif isinstance(v, int | float) or (
            isinstance(v, tuple) and all(isinstance(x, int | float) for x in v)
        ):
            out[prefix + f.name] = v
    return out


def test_every_number_of_the_task_config_parses_back_to_its_default() -> None:
    """TaskConfig's own fields (at whatever depth) are what ``--set`` changes when no defaults are given."""
    fields = _numeric_fields(TaskConfig())
    assert fields
    text = {k: ",".join(map(repr, v)) if isinstance(v, tuple) else str(v).lower() if isinstance(v, bool)
            else repr(v) for k, v in fields.items()}  # fmt: skip
    got = parse_task_set([f"{k}={t}" for k, t in text.items()])
    assert got == fields and all(type(got[k]) is type(v) for k, v in fields.items())
    assert with_overrides(TaskConfig(), got) == TaskConfig()


def test_a_run_checks_its_settings_where_it_is_made(tmp_path: Path) -> None:
    cfg = BenchConfig(out=str(tmp_path), tasks=["navigate"], eye_seeds=["3001"], points=3)  # type: ignore[arg-type]
    assert cfg.out == tmp_path and cfg.tasks == ("navigate",) and cfg.eye_seeds == (3001,)
    bad_settings: list[dict[str, Any]] = [
        {"tasks": ("navigate", "fly")}, {"eye_seeds": ()}, {"points": 0}, {"eye_diameter_mm": 0.0},
        {"threads": -1}, {"perception": "psychic"}, {"task_set": {"nonsense": 1}}, {"max_spread_mm": 0.0},
    ]  # fmt: skip
    for bad in bad_settings:
        with pytest.raises(ValueError):
            BenchConfig(out=tmp_path, **bad)


def test_the_tasks_config_takes_the_run_s_bound_and_overrides(tmp_path: Path) -> None:
    (name, value), *_ = _numeric_fields(TaskConfig()).items()  # any field: its own default, set again
    cfg = BenchConfig(out=tmp_path, max_spread_mm=0.7, task_set={name: value})
    default = TaskConfig()
    assert task_config(cfg) == dataclasses.replace(default, guards=GuardConfig(max_spread_mm=0.7))


def test_the_command_line_maps_onto_the_config(tmp_path: Path) -> None:
    cfg = parse_args(["--perception", "oracle", "--tasks", "navigate,vessel", "--eye-seeds", "3001,3002",
                      "--points", "4", "--threads", "2", "--hover-mm", "0.3", "--moving-eye",
                      "--eye-diameter-mm", "22", "--max-spread-mm", "0.6",
                      "--out", str(tmp_path)])  # fmt: skip
    assert cfg == BenchConfig(out=tmp_path, tasks=("navigate", "vessel"), eye_seeds=(3001, 3002), points=4,
                              perception="oracle", threads=2, hover_mm=0.3, moving_eye=True,
                              eye_diameter_mm=22.0, max_spread_mm=0.6)  # fmt: skip
    assert parse_args(["--out", str(tmp_path)]) == BenchConfig(out=tmp_path)


@pytest.mark.parametrize(
    "flags",
    [
        ["--tasks", "navigate,fly"],
        ["--points", "0"],
        ["--eye-seeds", ""],
        ["--eye-seeds", "3000,x"],
        ["--eye-diameter-mm", "-1"],
        ["--threads", "-2"],
        ["--perception", "psychic"],
        ["--set", "nonsense=1"],
        ["--set", "max_spread_mm"],
        ["--hover-mm", "high"],
        [],  # no --out
    ],
)
def test_the_command_line_rejects_bad_flags(flags: list[str], tmp_path: Path) -> None:
    out = [] if not flags else ["--out", str(tmp_path)]
    with pytest.raises(SystemExit) as e:
        parse_args([*flags, *out])
    assert e.value.code == 2
