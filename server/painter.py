"""The live view's frames between the network's, drawn on a thread of their own.

The simulator thread renders the frames the network is shown; the frames the view is due between them are
drawn here, from a ``sim.view.View`` the simulator thread copies between control steps, with a renderer
of this thread's own (its GL context, and Mesa's workers started from it). The thread runs at the lowest
CPU priority, so it draws with the time the control loop leaves of the machine and never takes time from
it. One frame at a time: the simulator thread hands over a view only while the painter is free, and a view
handed over replaces one not yet begun.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
from collections.abc import Callable

import numpy as np

from autonomy.robot import Frame
from sim.view import View, ViewRenderer

_log = logging.getLogger(__name__)
NICE = 19  # the painter's CPU priority (Linux nice: 19 is the lowest)

Publish = Callable[[Frame, np.ndarray], None]  # a frame drawn, and the tip's and the port's pixels (2, 2)


class Painter:
    def __init__(self, height: int, width: int, publish: Publish) -> None:
        self._publish = publish
        self._size = (height, width)
        self._cv = threading.Condition()
        self._job: tuple[View, int, int] | None = None  # (view, frame id, episode)
        self._busy = False
        self._closing = False
        self.fault: str | None = None  # why the painter stopped drawing (the simulator thread then draws)
        self.frames = 0  # frames drawn
        self.native_id: int | None = None  # the thread's id for the OS (its priority)
        # held while a frame is drawn: whoever changes the simulator's model (a reset) holds it meanwhile
        self.lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="retinav-painter", daemon=True)
        self._thread.start()

    @property
    def free(self) -> bool:
        """Working, and neither drawing nor holding a view."""
        return self.fault is None and not self._busy and self._job is None

    def submit(self, view: View, frame_id: int, episode: int) -> None:
        with self._cv:
            self._job = (view, frame_id, episode)
            self._cv.notify()

    def _run(self) -> None:
        self.native_id = threading.get_native_id()
        with contextlib.suppress(OSError):  # a thread may lower its own priority; where it cannot, it runs
            os.setpriority(os.PRIO_PROCESS, self.native_id, NICE)
        renderer = ViewRenderer(*self._size)
        try:
            while True:
                with self._cv:
                    while self._job is None and not self._closing:
                        self._cv.wait()
                    if self._closing:
                        return
                    job, self._job, self._busy = self._job, None, True
                assert job is not None
                view, frame_id, episode = job
                try:
                    with self.lock:
                        image = renderer.render(view)
                    self._publish(Frame(image, frame_id, view.time, episode), view.pixels())
                    self.frames += 1
                except Exception as e:  # noqa: BLE001 — the view is drawn by the simulator thread instead
                    _log.exception("the live view's painter failed; the simulator thread draws the view")
                    self.fault = f"{type(e).__name__}: {e}"
                    return
                finally:
                    self._busy = False
        finally:
            renderer.close()

    def close(self) -> None:
        with self._cv:
            self._closing = True
            self._cv.notify()
        self._thread.join(10.0)
