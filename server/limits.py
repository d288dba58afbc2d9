"""Caps on the clients the service holds at once: open sockets and MJPEG streams. Each holds a connection,
a sender and a share of the event loop, so without a cap enough idle viewers starve the live view."""

from __future__ import annotations

import threading
from dataclasses import dataclass

from server.settings import Settings


class Slots:
    """A count of clients held against a cap: taken on admission, given back when the client ends."""

    def __init__(self, cap: int) -> None:
        self.cap = cap
        self.held = 0
        self._lock = threading.Lock()

    def take(self, reserve: int = 0) -> bool:
        """One slot, if one is free beyond the ``reserve`` kept for others."""
        with self._lock:
            if self.held >= self.cap - reserve:
                return False
            self.held += 1
            return True

    def give(self) -> None:
        with self._lock:
            self.held = max(0, self.held - 1)


@dataclass
class Clients:
    sockets: Slots
    streams: Slots

    @classmethod
    def of(cls, settings: Settings) -> Clients:
        return cls(Slots(settings.max_sockets), Slots(settings.max_streams))
