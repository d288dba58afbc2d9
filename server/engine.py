"""The service's engine: one simulator, one task at a time, frames out. No HTTP here (routes are thin).

Threads: one thread owns the simulator (MuJoCo's GL context is bound to the thread that made it). It runs
tasks one at a time and, between them, keeps the camera live by advancing the simulator at rest. HTTP
handlers read a snapshot and the latest frame, so state and frames never wait on a task; commands reach
the simulator thread through a job queue. No exception ends that thread's loop: a fault in a task's
set-up or clean-up fails the task and holds the tool, one while idle latches STOP and brakes it, and the
loop ticks on (``/health`` reports its last tick). Task records reach SQLite through the store's writer
thread, so the database never holds the control loop.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import logging
import os
import queue
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import numpy as np

from autonomy.perception import NetPerception, OraclePerception, Perception
from autonomy.robot import EyeMotion, Frame, SimRobot
from autonomy.tasks import LandingConfig, TaskConfig, TaskRecord, TaskRunner, TaskStatus
from planning.lie import Array
from server.budget import Budget, TimedPerception, frame_fits
from server.control import Control
from server.errors import Conflict, Invalid
from server.live import Published, Stream
from server.painter import Painter
from server.settings import Settings
from server.store import StoreError, TaskStore
from server.view3d import View3D
from sim.config import RenderConfig, SimConfig, ToolConfig

_log = logging.getLogger(__name__)
SNAPSHOT_EVERY = 5  # control steps between state snapshots in a task (and at each published frame)
FRAME_COSTS = 20  # recent frames whose median time (render and publish) says whether the next one fits


class Engine:
    def __init__(self, settings: Settings, perception: Perception | None = None) -> None:
        self.settings = settings
        self.store = TaskStore(settings.db)
        # STOPs (and idle faults) are numbered as they are acknowledged; a reset clears those numbered up to
        # when it was received, so one acknowledged while a reset is under way stays latched
        self._stop_lock = threading.Lock()
        self._stops = 0  # STOPs acknowledged so far
        self._cleared = 0  # STOPs up to this number are cleared (by a reset received after them)
        self._resets = 0  # resets under way: each halts the running task and bars new ones
        self._stop_why = ""  # what the latest STOP said, the reason a task it stopped ends with
        self._sim_tick = self._control_tick = time.monotonic()  # last pass of the loop, last control step
        self.active: tuple[str, TaskRecord] | None = None
        # the frames out (to the sockets and streams), of the robot's episode now
        self.stream = Stream(settings.jpeg_quality, lambda: self.robot.episode)
        self._snapshot: dict[str, Any] = {}
        self._pace: tuple[float, float] | None = None  # (wall, sim time) when pacing started
        self._frame_due = 0.0  # sim time the next live-view frame of a task is due (on a 1 / camera_fps grid)
        self._frame_cost: collections.deque[float] = collections.deque(maxlen=FRAME_COSTS)  # [s] wall
        self._plans_seen = 0  # the running task's plans already counted in the budget
        self.budget = Budget()  # where the simulator thread's time goes while tasks run (/metrics)
        self._steps = 0  # control steps of tasks, for the snapshot's cadence
        self._last_persist = 0
        self._step_wall: collections.deque[float] = collections.deque(maxlen=2000)  # control-loop periods [s]
        self._prev_step: float | None = None
        self._closing = threading.Event()
        self._jobs: queue.Queue[Callable[[], None]] = queue.Queue()
        self._ready = threading.Event()
        self._done = threading.Event()  # set while no task runs
        self._done.set()
        self._submit_lock = threading.Lock()  # one task at a time, even under concurrent requests
        self._owner: str | None = None  # the client whose task runs
        self.control = Control(
            lambda: self.settings.control_lease_s, lambda: self._owner if self.active is not None else None
        )
        self._startup_error: BaseException | None = None
        self.view = View3D(settings.viser_port, settings.host)
        # One thread owns the simulator: its GL context is bound to the thread that created it.
        self._thread = threading.Thread(
            target=self._sim_thread, args=(perception,), name="retinav-sim", daemon=True
        )
        self._thread.start()
        self._ready.wait()
        if self._startup_error is not None:
            raise RuntimeError(f"the simulator did not start: {self._startup_error}") from self._startup_error

    def _build(self, perception: Perception | None) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        from sim.simulator import EyeSim

        s = self.settings
        if perception is None and s.perception == "net":
            perception = NetPerception(s.checkpoint)
        self.sim = EyeSim(  # rendering as the network's checkpoint records
            SimConfig(
                render=getattr(perception, "render", RenderConfig()),
                tool=ToolConfig(start_height_mm=s.start_height_mm),
            ),
            eye_seed=s.eye_seed,
            episode_seed=s.episode_seed,
            distractor=s.distractor,
        )
        self.robot = SimRobot(
            self.sim, EyeMotion() if s.moving_eye else None, on_frame=self._on_frame, timed=self.budget.part
        )
        cam = self.sim.cfg.camera
        self.painter = Painter(cam.height, cam.width, self._painted)  # the view's frames between the net's
        if perception is None:
            perception = OraclePerception(self.sim)
        self.perception = perception
        self.task_config = TaskConfig(landing=LandingConfig(approach_stages=s.approach_stages))
        self.runner = TaskRunner(
            self.robot,
            TimedPerception(perception, self.budget),
            self.task_config,
            stop=lambda: self.stopped or self._resets > 0,
            on_step=self._on_step,
            truth=lambda: (self.sim.tip_clearance(), self.sim.sclera_error()),
        )
        self.view.new_episode(self.sim)
        self.robot.camera()
        self._update_snapshot()

    # ------------------------------------------------------------------ frames
    @property
    def latest(self) -> Published | None:
        return self.stream.latest

    def _on_frame(self, frame: Frame) -> None:
        """A frame the simulator thread rendered (the network's, or the view's where it drew one)."""
        with self.budget.part("publish"):
            # where the tip and the port are drawn in this frame, for clients (the simulator's truth, as
            # a viewer sees the image; the runner never reads it): the lens inverse is iterative: once a frame
            if self.stream.publish(frame, np.array(self.sim.tip_and_port_pixels())):
                self.budget.count("frames")

    def _painted(self, frame: Frame, pixels: Array) -> None:
        """A frame the painter drew (its thread)."""
        if self.stream.publish(frame, pixels):
            self.budget.count("painted")
            self.budget.count("frames")

    def check_frame(self, frame_id: int) -> None:
        """A click names the frame it was made on: it must exist, be of this episode and be recent."""
        latest = self.latest
        if latest is None or frame_id > latest.frame_id or frame_id < 1:
            raise Invalid(f"unknown frame id {frame_id}")
        pub = self.stream.find(frame_id)
        if pub is None or pub.episode != self.robot.episode:
            raise Conflict(
                f"frame {frame_id} is stale (from before a reset, or too old): click on a live frame"
            )
        age = self.sim.time - pub.time
        if age > self.settings.max_click_age_s:
            raise Conflict(f"frame {frame_id} is {age:.1f} s old (limit {self.settings.max_click_age_s} s)")

    # ------------------------------------------------------------------ loops
    def _sim_thread(self, perception: Perception | None) -> None:
        try:
            self._build(perception)
        except BaseException as e:  # noqa: BLE001 — reported to the constructor
            self._startup_error = e
            self._ready.set()
            return
        self._ready.set()
        period = 1.0 / self.settings.idle_fps
        due = time.monotonic() + period
        while not self._closing.is_set():
            self._sim_tick = time.monotonic()
            try:
                try:
                    job: Callable[[], None] | None = self._jobs.get(timeout=max(0.0, due - time.monotonic()))
                except queue.Empty:
                    job = None
                if job is not None:
                    job()
                # due by the clock, not by a quiet queue: quick jobs back to back (a client sending goal after
                # goal that is refused at once) must not freeze the live view
                if time.monotonic() >= due:
                    self._idle_tick()
                    due = max(due + period, time.monotonic())  # at a fixed rate, without bursts to catch up
            except Exception as e:  # noqa: BLE001 — whatever it was, the loop goes on, the tool braked
                self._fault("the simulator loop", e)
        self.sim.close()

    def _idle_tick(self) -> None:
        try:
            n = max(1, round(1.0 / self.settings.idle_fps / self.robot.config.dt))
            if "fault" in self._snapshot:  # a fault while idle: braked in the world, the eye moving or not
                self.robot.hold()
                for _ in range(n):
                    self.robot.apply(np.zeros(6))
            else:  # at rest on the eye, STOP latched or not: a moving eye's port carries the tool along
                self.runner.ride(n)
            self._control_tick = time.monotonic()
            self.robot.camera()
            self._update_snapshot()
            self.view.pose(self.sim)  # at the idle rate: a moving eye carries the eye and the tool
        except Exception as e:  # noqa: BLE001 — a simulator fault while idle
            self._fault("idle", e)

    def _fault(self, where: str, e: Exception) -> None:
        """A fault outside any task: latch STOP, say why (``fault`` in the state), brake the tool in the
        world (the idle ticks then keep it braked)."""
        why = f"{type(e).__name__}: {e}"
        if self._snapshot.get("fault") != why:  # once, not at every tick it recurs
            _log.error("engine fault (%s): %s", where, why, exc_info=e)
        self._latch(f"by a fault ({where})")
        self._snapshot["fault"] = why
        with contextlib.suppress(Exception):  # the robot itself may be what faulted
            self.robot.hold()

    def call(self, fn: Callable[[], Any], timeout: float = 30.0) -> Any:
        """Run ``fn`` on the simulator thread and wait for its result. Whoever else touches the simulator
        (a test placing the tool) goes through here: a pose set from another thread can land between the
        idle ride's read of the state and its step, and the ride then flies the tool back to its old rest."""
        fut: concurrent.futures.Future[Any] = concurrent.futures.Future()

        def job() -> None:
            try:
                fut.set_result(fn())
            except BaseException as e:  # noqa: BLE001 — handed to the caller
                fut.set_exception(e)

        self._jobs.put(job)
        return fut.result(timeout)

    def _on_step(self) -> None:
        """After every control step of a task (simulator thread)."""
        s = self.settings
        t = self.sim.time
        self._sim_tick = self._control_tick = time.monotonic()
        now = time.perf_counter()
        if self._prev_step is not None:
            self._step_wall.append(now - self._prev_step)
        self._prev_step = now
        active = self.active
        if active is not None:  # the plans the runner made since the last step: their time, in the budget
            plan_ms = active[1].timings["plan_ms"]
            for ms in plan_ms[self._plans_seen :]:
                self.budget.add("planning", ms / 1e3)
            self._plans_seen = len(plan_ms)
        paced = self._pace is not None and s.realtime > 0
        drawn = False
        if t >= self._frame_due - 1e-9:
            drawn = self._view_frame(t, self._ahead() if paced else None)
        if paced and (ahead := self._ahead()) > 0:
            with self.budget.part("wait"):
                time.sleep(ahead)
        self._steps += 1
        if drawn or self._steps % SNAPSHOT_EVERY == 0:  # not all 100 a second: clients read 5 a second
            with self.budget.part("snapshot"):
                self._update_snapshot()
        if active is not None:
            task_id, rec = active
            n = len(rec.path)
            if n - self._last_persist >= 25:  # the record so far survives a crash
                self._last_persist = n
                self.store.update(task_id, "running", rec.to_dict())
            if self.view.task_due():
                with self.budget.part("view3d"):
                    self.view.task(self.sim, self.runner, rec)

    def _ahead(self) -> float:
        """How far [s] the simulator is ahead of its real-time pace (negative: behind)."""
        assert self._pace is not None
        wall0, t0 = self._pace
        return (self.sim.time - t0) / self.settings.realtime - (time.time() - wall0)

    def _view_frame(self, t: float, ahead: float | None) -> bool:
        """The live view's due frame (due on a 1 / ``camera_fps`` grid of simulator time). The painter draws
        it from a copy of this state, at the first step it is free and the loop keeps its real-time pace: a
        painter slower than the grid is handed a view whenever it can be. This thread draws it where the
        view's last frame is an idle frame's period old, or where the painter has stopped (if it fits, else
        it is left out). True: drawn here."""
        painter, drawn = self.painter, False
        if painter.fault is None and t - self.stream.last_time < 1.0 / self.settings.idle_fps - 1e-9:
            if not painter.free or (ahead is not None and ahead < 0):
                return False  # still due at the next step (no painting while the loop is behind its pace)
            painter.submit(self.sim.view(), self.robot.next_frame_id(), self.robot.episode)
        else:
            drawn = self._draw_frame(t, ahead)
        self._frame_due = max(self._frame_due + 1.0 / self.settings.camera_fps, t)
        return drawn

    def _draw_frame(self, t: float, ahead: float | None) -> bool:
        """Draw the live view's due frame if the loop has the time for it (``budget.frame_fits``; the cost is
        the median time, render and publish, of the last frames). The frames the network is shown are drawn
        whatever this says."""
        cost = float(np.median(self._frame_cost)) if self._frame_cost else 0.0
        s = self.settings
        if not frame_fits(ahead, cost, t - self.stream.last_time, s.camera_fps, s.idle_fps):
            self.budget.count("skipped")
            return False
        if ahead is not None and ahead > cost:  # published at its own time, not early
            with self.budget.part("wait"):
                time.sleep(ahead - cost)
        t0, n = time.perf_counter(), self.robot.frames
        self.robot.camera()
        if self.robot.frames != n:  # drawn now, not the frame the network was just shown
            self._frame_cost.append(time.perf_counter() - t0)
        return True

    # ------------------------------------------------------------------ tasks
    def submit(self, kind: str, params: dict[str, Any], owner: str | None = None) -> str:
        """Start a task for ``owner`` (the client in control, whose claim it holds while it runs)."""
        with self._submit_lock:
            if self.stopped:
                raise Conflict("STOP is latched: POST /api/v1/reset before new tasks")
            if self._resets:
                raise Conflict("a reset is under way: try again when it ends")
            if self.active is not None:
                raise Conflict("a task is running: wait for it or POST /api/v1/stop")
            if self.store.failure is not None:  # a task whose record may not be kept does not start
                raise Conflict(f"task records cannot be written now ({self.store.failure})")
            if params.get("frame_id") is not None:
                self.check_frame(int(params["frame_id"]))
            task_id = uuid.uuid4().hex[:12]
            rec = TaskRecord(kind, dict(params))
            try:
                self.store.create(task_id, kind, rec.request)  # recorded before anything moves
            except StoreError as e:
                raise Conflict(f"the task cannot be recorded: {e}") from e
            self.active, self._owner = (task_id, rec), owner
            self._done.clear()
            self._jobs.put(lambda: self._run(task_id, rec))
        return task_id

    def _run(self, task_id: str, rec: TaskRecord) -> None:
        """One task, start to end (simulator thread). A fault in the engine's own part of it (set-up,
        clean-up, its record) fails the task with the reason, holds the tool and leaves the engine ready
        for the next task; the final record is always handed to the store."""
        try:
            self._pace = (time.time(), self.sim.time)
            self._frame_due = self.sim.time
            self._last_persist = self._plans_seen = 0
            self.budget.begin(self.sim.time)
            rec.status = TaskStatus.RUNNING
            self.store.update(task_id, "running", rec.to_dict())
            p = rec.request
            if rec.kind == "navigate":
                self.runner.navigate(float(p["u"]), float(p["v"]), rec)
            elif rec.kind == "localize":
                self.runner.localize(rec)
            elif rec.kind == "vessel":
                self.runner.follow_vessel(np.asarray(p["waypoints"], float), float(p["hover_mm"]), rec)
            elif rec.kind == "retract":
                self.runner.retract(float(p["mm"]), rec)
            else:
                rec.status, rec.reason = TaskStatus.FAILED, f"unknown task kind {rec.kind!r}"
        except Exception as e:  # noqa: BLE001 — the runner ends its own faults; this is the engine's
            self._task_fault(rec, "set-up", e)
        if rec.status == TaskStatus.STOPPED:  # by a STOP (which says why) or by a reset
            rec.reason = f"stopped {self._stop_why}" if self.stopped else "stopped by a reset"
        self.budget.end(self.sim.time)
        self._pace = None
        self._prev_step = None
        try:  # the state shows where the task left the tool before its end is published: a client that
            # sees it stopped, then reads the state, must not get a snapshot up to SNAPSHOT_EVERY steps old
            self.robot.camera()
            self._update_snapshot()
        except Exception as e:  # noqa: BLE001
            self._task_fault(rec, "clean-up", e)
        try:
            self.store.update(task_id, rec.status, rec.to_dict(), final=True)
        except Exception as e:  # noqa: BLE001 — a record that cannot be serialized: its outcome still is
            self._task_fault(rec, "record", e)
            keep = ("kind", "request", "status", "reason", "fault")
            self.store.update(task_id, rec.status, {k: rec.to_dict()[k] for k in keep}, final=True)
        self.view.task(self.sim, self.runner, rec, ended=True)
        if self._owner is not None:
            self.control.touch(self._owner)  # its claim's lapse counts from the task's end
        self.active = None
        try:
            self.robot.camera()
            self._update_snapshot()
        except Exception as e:  # noqa: BLE001 — the task is over: a fault while idle
            self._fault("after a task", e)
        self._done.set()

    def _task_fault(self, rec: TaskRecord, where: str, e: Exception) -> None:
        """The engine faulted in a task's ``where``: it fails (fault ``internal``) and the tool holds."""
        _log.error("engine fault in a %s task's %s: %s: %s", rec.kind, where, type(e).__name__, e, exc_info=e)
        ended = "" if rec.status == TaskStatus.RUNNING else f" (it had ended {rec.status}: {rec.reason})"
        rec.status, rec.fault = TaskStatus.FAILED, "internal"
        rec.reason = f"engine fault in the task's {where}: {type(e).__name__}: {e}{ended}"
        with contextlib.suppress(Exception):  # the robot itself may be what faulted
            self.robot.hold()

    def wait_idle(self, timeout: float | None = None) -> bool:
        return self._done.wait(timeout)

    @property
    def interrupted(self) -> int:
        """Tasks a crash of the last run cut short, failed as interrupted when the store opened."""
        return self.store.interrupted

    @property
    def stopped(self) -> bool:
        """STOP is latched: a STOP (or an idle fault) was acknowledged that no reset received after it
        has cleared."""
        return self._stops > self._cleared

    def _latch(self, why: str) -> None:
        with self._stop_lock:
            self._stops += 1
            self._stop_why = why

    def stop(self, why: str = "by request") -> None:
        """Latch STOP: the running task halts at its next control step; nothing new starts until a reset
        received after this returns. Idle, the tool is already at rest on the eye, and stays so (a moving
        eye carries it along), unless a fault while idle has braked it in the world. ``why`` ends the
        reason of the task it stops: "stopped by request", "stopped as the controlling socket closed"."""
        self._latch(why)

    @property
    def stops_acknowledged(self) -> int:
        """STOPs (and idle faults) latched so far: a reset received now clears these."""
        return self._stops

    def reset(
        self,
        eye_seed: int | None,
        episode_seed: int | None,
        distractor: bool | None,
        received: int | None = None,
    ) -> None:
        """A new episode. It clears the STOPs acknowledged before it was received (``received``: the
        ``stops_acknowledged`` then, for a reset that waited in a queue; default now), never one acknowledged
        since (that one needs a reset of its own); a running task stops first."""
        with self._stop_lock:
            seen = self._stops if received is None else min(received, self._stops)  # the STOPs it clears
            self._resets += 1  # halts the running task (``TaskRunner`` polls it) and bars new ones
        try:
            if not self.wait_idle(10.0):
                raise Conflict("the running task did not stop in time")

            def do() -> None:
                with self.painter.lock:  # the model is not changed while the painter draws from it
                    self.robot.reset(eye_seed, episode_seed, distractor)
                self.view.new_episode(self.sim)
                with self._stop_lock:
                    self._cleared = max(self._cleared, seen)
                    if not self.stopped:  # a fault latched since stays, and says why
                        self._snapshot.pop("fault", None)
                self.robot.camera()
                self._update_snapshot()

            self.call(do)
        finally:
            with self._stop_lock:
                self._resets -= 1

    # ------------------------------------------------------------------ state
    def _update_snapshot(self) -> None:
        st = self.sim.state
        eye = self.runner.current_eye()
        active = self.active
        progress = None
        if active is not None:
            rec = active[1]
            if rec.plans:
                last = rec.plans[-1]
                n = len(rec.path)
                progress = min(1.0, n / max(1, last["path_index"] + last["N"]))
        latest = self.latest
        self._snapshot = {
            "time": self.sim.time,
            "episode": self.robot.episode,
            "eye_seed": self.sim.episode.eye_seed,
            "episode_seed": self.sim.episode.episode_seed,
            "distractor": self.sim.episode.distractor,
            "tool": {
                "tip": st.p.tolist(),
                "axis": st.axis.tolist(),
                "R": st.R.tolist(),
                "speed_mm_s": float(np.linalg.norm(st.v)),
                "tip_uv": self.stream.tip_uv,
                "port_uv": self.stream.port_uv,
            },
            "tip_to_retina_mm": self.sim.tip_clearance(),  # the simulator's truth
            "tip_to_estimate_mm": (eye.radius - float(np.linalg.norm(st.p - eye.centre))) if eye else None,
            "sclera_error_mm": self.sim.sclera_error(),
            "sclera_port": self.sim.port.tolist(),
            "active_task": None if active is None else _task_view(*active, progress),
            "eye_estimate": None if eye is None else {"centre": eye.centre.tolist(), "radius": eye.radius},
            "known_retina": _known_view(self.runner),
            "frame_id": None if latest is None else latest.frame_id,
            "stopped": self.stopped,
            "perception": self.perception.name,
            "viser_port": self.view.port,
            "uncertainty_mm": _last_spread(active[1]) if active else None,
            **({"fault": self._snapshot["fault"]} if "fault" in self._snapshot else {}),
            **({"scene_fault": self.view.fault} if self.view.fault else {}),
        }

    def state(self) -> dict[str, Any]:
        snap = dict(self._snapshot, stopped=self.stopped)
        active = self.active
        if active is not None and snap.get("active_task") is None:  # submitted since the last snapshot
            snap["active_task"] = _task_view(*active, None)
        return snap

    def health(self) -> dict[str, Any]:
        """Liveness: how long ago the simulator loop and the control loop last ticked [s], and whether task
        records are written. Not ok (with the reasons) where the simulator thread has ended, either loop
        has been silent over ``settings.health_stall_s``, or the store cannot write."""
        now, bound = time.monotonic(), self.settings.health_stall_s
        ages = {"simulator_loop_age_s": now - self._sim_tick, "control_loop_age_s": now - self._control_tick}
        reasons = [] if self._thread.is_alive() else ["the simulator thread has ended"]
        reasons += [
            f"the {k.split('_')[0]} loop has not ticked for {age:.1f} s (limit {bound} s)"
            for k, age in ages.items()
            if age > bound
        ]
        failure, waiting = self.store.failure, self.store.pending
        if failure is not None:
            reasons.append(f"task records cannot be written ({waiting} waiting): {failure}")
        return {
            "ok": not reasons,
            "reasons": reasons,
            **ages,
            "store_failure": failure,
            "records_waiting": waiting,
        }

    def loop_stats(self) -> dict[str, float | int | None]:
        """Wall-clock period of the control loop while tasks ran (ms): how steady the 100 Hz loop is."""
        d = np.array(self._step_wall) * 1e3
        if d.size == 0:
            return {"n": 0}
        r = np.array(self.robot.render_s) * 1e3
        return {
            "n": int(d.size),
            "p50_ms": float(np.percentile(d, 50)),
            "p95_ms": float(np.percentile(d, 95)),
            "max_ms": float(d.max()),
            # the stream publishes every frame rendered: its rate is bounded by 1000 / render_ms
            "render_p50_ms": float(np.median(r)) if r.size else None,
        }

    def close(self) -> None:
        self._latch("as the service closed")
        self.wait_idle(10.0)
        self._closing.set()
        self._thread.join(10.0)
        self.painter.close()
        self.view.close()
        self.store.close()


def _task_view(task_id: str, rec: TaskRecord, progress: float | None) -> dict[str, Any]:
    return {
        "id": task_id,
        "kind": rec.kind,
        "progress": progress,
        # where the task last looked for its points (tracked as the eye moves)
        "targets_uv": rec.predictions[-1]["uv"] if rec.predictions else None,
    }


def _last_spread(rec: TaskRecord) -> float | None:
    if not rec.predictions:
        return None
    return float(np.max(rec.predictions[-1]["spread"]))


def _known_view(run: TaskRunner) -> dict[str, Any]:
    """The retina points the tasks have seen sharply, by source, and the running sphere fitted to them
    where the eye has it now (None: too few points yet, or too little spread)."""
    known = run.known_retina()
    fit = known.sphere(run.robot.sclera_point())
    running = None if fit is None else {"centre": fit.centre.tolist(), "radius": fit.radius}
    return {"points": len(known), "sources": known.counts(), "running": running}
