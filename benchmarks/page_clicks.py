"""``python -m benchmarks.page_clicks``: ten clicks across the image in a row on a fresh eye, at the page in a
real browser, with the network, the server and the 3-D view on this machine, as a surgeon works round the
fundus (the reach issue's browser bar: each lands).

A ``retinav serve`` with its default perception (the shipped network, or ``--checkpoint``) starts on loopback
on the eye given, its 3-D view on; Debian's chromium opens the page; each of
``benchmarks.table1.targets.work_clicks`` (two rows of five over the middle 50 % of the image, the second row
back the other way) is clicked on the live view once the one before it has finished, whatever its outcome.
Each click is scored by its task's status and reason, its wall time from the click to the task's end, and the
simulator's tip-to-retina distance after it (the service's ``tip_to_retina_mm``, its truth: 0 on the retina,
negative inside it). A click **lands** when its task is done with the tip within ``ON_RETINA_MM`` of the
retina. Prints one JSON object: the clicks, how many landed, the deepest, the refusals' reasons.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from server.launch import free_port, get_json

ON_RETINA_MM = 0.05  # a landing this near the retina, either side, is on it (the reach bar's depth)


def landed(task: dict[str, Any], tip_to_retina_mm: float) -> bool:
    """A click landed: its task is done with the tip within ``ON_RETINA_MM`` of the retina."""
    return task["status"] == "done" and abs(tip_to_retina_mm) <= ON_RETINA_MM


def summary(clicks: list[dict[str, Any]]) -> dict[str, Any]:
    """The clicks' count, how many landed, the deepest tip (mm inside the retina, 0 if none went in) and
    the reasons of those that did not land, with their counts."""
    reasons: dict[str, int] = {}
    for c in clicks:
        if not c["landed"]:
            why = c["reason"] or f"{c['status']} {c['tip_to_retina_mm']:.3f} mm from the retina"
            reasons[why] = reasons.get(why, 0) + 1
    return {
        "clicks": len(clicks),
        "landed": sum(c["landed"] for c in clicks),
        "deepest_mm": max([0.0] + [-c["tip_to_retina_mm"] for c in clicks]),
        "not_landed": reasons,
    }


def main(argv: list[str] | None = None) -> int:
    from benchmarks.browser import click_live, page_of, serving, wait_task
    from benchmarks.table1.targets import work_clicks

    ap = argparse.ArgumentParser(prog="python -m benchmarks.page_clicks", description=__doc__.split("\n")[0])
    ap.add_argument(
        "--eye-seed", type=int, default=3007, help="the eye (a test eye the benchmark does not use)"
    )
    ap.add_argument("--timeout-s", type=float, default=180.0, help="a click's task must end within this")
    ap.add_argument("--shots", type=Path, default=None, help="a screenshot after each click, in this folder")
    ap.add_argument("--checkpoint", default=None, help="the network's weights (default: the shipped ones)")
    a = ap.parse_args(argv)
    clicks: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        args = ["--viser-port", str(free_port()), "--eye-seed", str(a.eye_seed)]
        args += ["--checkpoint", a.checkpoint] if a.checkpoint else []
        with serving(Path(tmp) / "tasks.db", *args) as server, page_of(server) as page:
            page.wait_for_function("() => Number(document.querySelector('#frame-id').textContent) > 0")
            page.wait_for_function("() => document.querySelector('#viser').src !== ''", timeout=10000)
            box = page.locator("#frame").bounding_box()
            scale = box["width"] / 640.0
            for k, (u, v) in enumerate(work_clicks(640, 480)):
                before = len([t for t in get_json(server + "/api/v1/tasks") if t["kind"] == "navigate"])
                t0 = time.time()
                click_live(page, server, at=(u * scale, v * scale))
                tasks = "(await (await fetch('/api/v1/tasks')).json())"
                try:
                    page.wait_for_function(
                        f"async () => {tasks}.filter(t => t.kind == 'navigate').length > {before}",
                        timeout=20000,
                    )
                except Exception:  # the service took no task from the click: what the page said is why
                    task = {
                        "status": "not started",
                        "reason": f"the page said {page.text_content('#message')!r}",
                    }
                else:
                    task = wait_task(server, "navigate", a.timeout_s, page=page)
                state = get_json(server + "/api/v1/state")
                clear = float(state["tip_to_retina_mm"])
                clicks.append(
                    {
                        "uv": [float(u), float(v)],
                        "status": task["status"],
                        "reason": task.get("reason"),
                        "wall_s": time.time() - t0,
                        "tip_to_retina_mm": clear,
                        "landed": landed(task, clear),
                    }
                )
                if a.shots is not None:
                    a.shots.mkdir(parents=True, exist_ok=True)
                    page.screenshot(path=str(a.shots / f"click-{k}.png"))
    print(json.dumps({"eye_seed": a.eye_seed, **summary(clicks), "each": clicks}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
