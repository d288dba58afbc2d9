"""The live view's frames on their way out: JPEG-encoded, kept in a ring of recent frames (a click names
one), handed to the listeners (the sockets' slots, the MJPEG streams) in order, whichever thread drew them.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2

from autonomy.robot import Frame
from planning.lie import Array


@dataclass(frozen=True)
class Published:
    frame_id: int
    time: float  # simulator time [s]
    wall: float  # wall time it was published
    episode: int
    jpeg: bytes


FrameListener = Callable[[Published], None]


class Stream:
    def __init__(self, jpeg_quality: int, episode: Callable[[], int]) -> None:
        self.jpeg_quality = jpeg_quality
        self.episode = episode  # the robot's episode now: a frame of another is not published
        self.latest: Published | None = None
        self.ring: collections.deque[Published] = collections.deque(maxlen=256)
        self.last_time = -1.0  # the latest frame's simulator time [s]
        self.tip_uv: list[float] | None = None  # the tip's pixel in the latest frame
        self.port_uv: list[float] | None = None  # the sclera port's (often off the image)
        self._lock = threading.Lock()  # frames come from the simulator thread and the painter
        self._listeners: list[FrameListener] = []
        self._listeners_lock = threading.Lock()

    def add_listener(self, fn: FrameListener) -> None:
        with self._listeners_lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: FrameListener) -> None:
        with self._listeners_lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    def find(self, frame_id: int) -> Published | None:
        return next((p for p in self.ring if p.frame_id == frame_id), None)

    def publish(self, frame: Frame, pixels: Array) -> bool:
        """Out to the listeners, with the tip's and the port's pixels (2, 2) in it. A frame older than the one
        last published (a painter's overtaken by the network's), or of an episode since ended, is left out
        (False): viewers see frames in order."""
        bgr = cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR)
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        pub = Published(frame.frame_id, frame.time, time.time(), frame.episode, buf.tobytes())
        with self._lock:
            latest = self.latest
            if frame.episode != self.episode() or (latest is not None and pub.frame_id < latest.frame_id):
                return False
            self.tip_uv, self.port_uv = pixels[0].tolist(), pixels[1].tolist()
            self.latest = pub
            self.ring.append(pub)
            self.last_time = frame.time
        with self._listeners_lock:
            listeners = list(self._listeners)
        for fn in listeners:
            fn(pub)
        return True
