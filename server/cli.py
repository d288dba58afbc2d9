"""The ``retinav`` console script. Subcommands import their modules lazily so each stays light."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable


def _render(argv: list[str]) -> int:
    from sim.render_cli import main

    return main(argv)


def _collect(argv: list[str]) -> int:
    from sim.collect import main

    return main(argv)


def _bench_planner(argv: list[str]) -> int:
    from benchmarks.planner import main

    return main(argv)


def _bench_render(argv: list[str]) -> int:
    from benchmarks.render import main

    return main(argv)


COMMANDS: dict[str, tuple[Callable[[list[str]], int], str]] = {
    "render": (_render, "render a microscope frame or a contact sheet of the simulated eye"),
    "collect": (_collect, "collect expert demonstrations into a sharded dataset"),
    "bench-planner": (_bench_planner, "time the DDP planner on the crocoddyl reference problem"),
    "bench-render": (_bench_render, "measure the simulator's rendering frame rate"),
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
    args, rest = parser.parse_known_args(argv[:1])
    return COMMANDS[args.command][0](argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
