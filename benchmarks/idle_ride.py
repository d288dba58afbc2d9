"""``python -m benchmarks.idle_ride``: the tool at rest between tasks on a moving eye (``EyeMotion``: 0.3 mm
at 0.2 Hz, turning ±0.5° at 0.13 Hz), as the service's idle ticks leave it, riding with the eye
(``TaskRunner.ride``) and, for reference in the same run, still in the world (zero wrench).

On each eye (test eyes by default, each its own anatomy) the tip starts 2.5 mm above a point beside that
eye's clicked pixel (``CLICKS``, in turn), idles ``--seconds``, lands on the clicked pixel (exact
perception: the landing itself is not what is measured), and idles ``--seconds`` more. Reported per mode:
the sclera error's max while idle before and after the landing (against the true port), the landed tip's
clearance range (mm; negative: in the retina), and how far the landed tip slid from its point in the eye's
(turning) frame. Prints one JSON object."""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

from autonomy.perception import OraclePerception
from autonomy.robot import EyeMotion, SimRobot
from autonomy.tasks import TaskConfig, TaskRunner
from sim.simulator import EyeSim

# a clicked pixel per eye, in turn; the tip starts 2.5 mm above the retina at the pixel beside it
CLICKS = np.array([[300.0, 220.0], [220.0, 160.0], [420.0, 300.0], [380.0, 160.0], [240.0, 300.0]])
BESIDE = np.array([45.0, 35.0])


def _idle(
    run: TaskRunner, sim: EyeSim, seconds: float, tip_eye: np.ndarray | None, ride: bool
) -> dict[str, float]:
    sclera, clear, slide = [], [], []
    steps = round(seconds / sim.cfg.robot.dt)
    for _ in range(0, steps, 5):  # the service rides in ticks of several steps
        if ride:
            run.ride(5)
        else:
            for _ in range(5):
                run.robot.apply(np.zeros(6))
        sclera.append(sim.sclera_error())
        if tip_eye is not None:
            clear.append(sim.tip_clearance())
            slide.append(float(np.linalg.norm(sim.to_eye(sim.state.p) - tip_eye)))
    out = {"sclera_max_mm": max(sclera)}
    if tip_eye is not None:
        out |= {"clearance_min_mm": min(clear), "clearance_max_mm": max(clear), "slide_max_mm": max(slide)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--eye-seeds", default="3000,3001,3002,3003,3004")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument(
        "--rotation-deg", type=float, default=EyeMotion.rotation_deg, help="the eye's turn (0: none)"
    )
    a = ap.parse_args()
    sim = EyeSim()
    motion = EyeMotion(rotation_deg=a.rotation_deg)
    report: dict[str, object] = {"seconds": a.seconds, "motion": dataclasses.asdict(motion)}
    for ride in (True, False):
        run = TaskRunner(SimRobot(sim, motion), OraclePerception(sim), TaskConfig())
        rows = []
        for j, seed in enumerate(int(s) for s in a.eye_seeds.split(",")):
            click = CLICKS[j % len(CLICKS)]
            run.robot.reset(seed, 11, False)  # type: ignore[attr-defined]
            sim.place_tip_above(click + BESIDE, 2.5)
            before = _idle(run, sim, a.seconds, None, ride)
            rec = run.navigate(*click)
            after = _idle(run, sim, a.seconds, sim.to_eye(sim.state.p), ride)
            rows.append(
                {
                    "eye_seed": seed,
                    "uv": click.tolist(),
                    "status": rec.status,
                    "before": before,
                    "after": after,
                }
            )
        worst = {
            k: (min if k.startswith("clearance_min") else max)(
                r[p][k] for r in rows for p in ("before", "after") if k in r[p]
            )
            for k in ("sclera_max_mm", "clearance_min_mm", "clearance_max_mm", "slide_max_mm")
        }
        report["riding" if ride else "still_in_the_world"] = {"worst": worst, "eyes": rows}
    sim.close()
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
