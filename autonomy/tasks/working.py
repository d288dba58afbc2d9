"""The known retina at work: what the tasks keep of it, how it checks the network, and leaving contact.

Landings and transit hops leave their retina points with the runner's ``KnownRetina`` (``learn``); on an
eye not localized a goal estimate far off its running sphere is refused (``check_on_known``); a task begun
with the tip still at its landing first backs it out along the shaft (``lift_off``); a transit that sees
nothing sharply from where the tool is sets out again from a rest where it did (``to_known_rest``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from autonomy.tasks.fusion import off_sphere
from autonomy.tasks.records import TaskRecord, TaskRefused
from planning.lie import Array

if TYPE_CHECKING:
    from autonomy.tasks.runner import TaskRunner

REST_MM = 0.05  # the tip this near a rest is at it


def learn(run: TaskRunner, points: Array, pixels: Array, source: str, rest: Array | None = None) -> None:
    """Keep retina points (K, 3) seen sharply at pixels (K, 2) now (from the tip at ``rest``, where given),
    and refit the running sphere."""
    known, port = run.known_retina(), run.robot.sclera_point().copy()
    known.add(points, pixels, port, source)
    if rest is not None:
        known.add_rest(rest, np.atleast_2d(pixels)[0], port)
    loc = run.cfg.localize
    known.refit(port, loc.ransac, run.port_anchor(port), loc.radius_range_mm, run.cfg.known)


def check_on_known(run: TaskRunner, points: Array, brake: bool = False) -> None:
    """Property: on an eye not localized, a goal estimate far off the running sphere of the retina points
    known (``known.max_off_mm``) is not acted on, however certain the network says it is: its depth is
    confidently wrong there (a hover over one such went 0.6 mm into the retina). ``brake``: in flight."""
    known = run.known_retina()
    sphere = known.sphere(run.robot.sclera_point())
    if sphere is None:
        return
    off = float(off_sphere(np.atleast_2d(points), sphere).max())
    if off > run.cfg.known.max_off_mm:
        if brake:
            run.robot.hold()
        raise TaskRefused(
            f"predicted goal {off:.2f} mm off the sphere of the {len(known)} retina points known (limit "
            f"{run.cfg.known.max_off_mm} mm): its depth is not trusted; stopped, localize the eye or "
            "click elsewhere"
        )


def to_known_rest(run: TaskRunner, rec: TaskRecord, uv: Array) -> bool:
    """Fly to the known rest (``KnownRetina.rests``) that looked nearest the pixel uv (2,), from where
    the network was sharp, where the tip is not there already: straight, inside the eye's ball, whose
    clearance along a chord is never less than at its ends. False where there is none to go to."""
    known, port = run.known_retina(), run.robot.sclera_point()
    if not len(known.rests):
        return False
    rest = known.rests_now(port)[int(np.argmin(np.linalg.norm(known.rest_pixels - uv, axis=1)))]
    if np.linalg.norm(rest - run.robot.state()[0:3]) < REST_MM:
        return False
    run.fly_to(rec, rest)
    run.check_stop()
    return True


def lift_off(run: TaskRunner, rec: TaskRecord) -> bool:
    """Back the tip out ``guards.lift_mm`` along the shaft where it rests at the landing it made (the
    known retina's last point): from contact the network's look beneath and beside the tip is least
    sure of its depth, and a hover over a point seen from there went 0.8 mm into the retina. Backing
    out along the shaft moves the tip toward the port, inside the eye's ball and away from the wall.
    True where it lifted."""
    known = run.known_retina()
    if not len(known) or known.sources[-1] != "landing":
        return False
    if np.linalg.norm(known.now(run.robot.sclera_point())[-1] - run.robot.state()[0:3]) > 0.02:
        return False  # moved since it landed
    return back_out(run, rec, run.cfg.guards.lift_mm)


def back_out(run: TaskRunner, rec: TaskRecord, mm: float) -> bool:
    """Back the tip out up to ``mm`` along the shaft, toward the port (never nearer it than a retract
    leaves it), validated; False where it did not move."""
    p, axis, inside = run.insertion()
    back = min(mm, inside - run.cfg.guards.min_insertion_mm)
    if back <= 0:
        return False
    run.fly_to(rec, p - back * axis)
    run.check_stop()
    return True
