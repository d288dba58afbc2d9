"""The ``retinav`` console script. Each subcommand is a module's ``main(argv) -> int``, imported only
when it runs, so that ``retinav render`` never pays for torch and ``retinav train`` never for MuJoCo."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("server.serve", "run the service: simulator, REST + WebSocket API, web page and 3-D view"),
    "render": ("sim.render_cli", "render a microscope frame or a contact sheet of the simulated eye"),
    "collect": ("sim.collect", "collect expert demonstrations into a sharded dataset"),
    "train": ("models.train", "train GoalNet on collected demonstrations"),
    "eval": ("models.evaluate", "evaluate a GoalNet checkpoint on a split: per-axis error in mm"),
    "bench": (
        "benchmarks.table1.cli",
        "the paper's Table 1 in simulation: navigate, distractor, localize, vessel",
    ),
    "bench-stream": ("benchmarks.stream", "WebSocket viewers on loopback: fps per viewer and frame latency"),
    "bench-soak": (
        "benchmarks.soak",
        "a bounded soak: random tasks, viewers and polls at once; memory, jitter, records",
    ),
    "bench-render": ("benchmarks.render", "measure the simulator's rendering frame rate"),
    "bench-predict": ("benchmarks.predict", "time GoalNet predictions with the shipped checkpoint"),
    "bench-planner": ("benchmarks.planner", "time the DDP planner on the crocoddyl reference problem"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering (Mesa) unless told otherwise
    parser = argparse.ArgumentParser(
        prog="retinav", description="RetiNav: autonomous retinal needle navigation"
    )
    parser.add_argument(
        "command", choices=sorted(COMMANDS), help="; ".join(f"{k}: {v[1]}" for k, v in COMMANDS.items())
    )
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0 if argv else 2
    command = parser.parse_args(argv[:1]).command
    run = importlib.import_module(COMMANDS[command][0]).main
    return int(run(argv[1:]))


if __name__ == "__main__":
    raise SystemExit(main())
