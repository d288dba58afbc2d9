"""Who controls the tool: one client at a time, by a claim that lapses when the client goes quiet, and
holds while a task it submitted runs."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from server.errors import Conflict


class Control:
    """The claim on the tool. ``lease_s`` () → s: how long a claim lives unheard (read at each use: a
    setting); ``running_owner`` () → the client whose task runs, if any."""

    def __init__(self, lease_s: Callable[[], float], running_owner: Callable[[], str | None]) -> None:
        self._lease_s = lease_s
        self._running_owner = running_owner
        self._lock = threading.Lock()
        self._holder: tuple[str, float] | None = None  # (client id, last heard, monotonic s)

    def claim(self, client: str) -> None:
        """``client`` takes control unless another holds a live claim: heard within the lease, or the
        submitter of the running task (a REST caller is heard only when it calls)."""
        now = time.monotonic()
        with self._lock:
            c = self._holder
            live = c is not None and (now - c[1] < self._lease_s() or self._running_owner() == c[0])
            if c is not None and c[0] != client and live:
                raise Conflict(
                    "another client is in control; its claim ends when it disconnects or goes quiet"
                )
            self._holder = (client, now)

    def touch(self, client: str) -> None:
        """``client`` was heard: its claim, if it holds it, lives on from now."""
        with self._lock:
            if self._holder is not None and self._holder[0] == client:
                self._holder = (client, time.monotonic())

    def release(self, client: str) -> None:
        with self._lock:
            if self._holder is not None and self._holder[0] == client:
                self._holder = None

    def release_all(self) -> None:
        """Drop any claim (an operator's override, and between tests)."""
        with self._lock:
            self._holder = None
