"""Helpers of a bus process: a signal-set stop flag and a free port."""
from __future__ import annotations

import signal
import socket
import threading
from typing import Any


class StopFlag:
    """SIGINT / SIGTERM set an event instead of raising: ``while not stop.wait(0.5): ...``.
    Install from the main thread."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, _frame: Any) -> None:
        self.signal = signum
        self.event.set()

    def wait(self, timeout: float | None = None) -> bool:
        return self.event.wait(timeout)

    def is_set(self) -> bool:
        return self.event.is_set()

    def set(self) -> None:
        self.event.set()


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (for tests and ``deltaplan up --endpoint tcp/...:0``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]
