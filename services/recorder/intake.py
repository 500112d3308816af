"""The recorder's intake: the queue between the Zenoh callback and the writer thread.

Bounded twice, by messages and by payload bytes.  A sample that does not fit is dropped at once
in the callback (which must never block: Zenoh's thread is shared with every other subscriber)
and counted: ``dropped`` messages, ``dropped_bytes``, and ``last_drop_ns`` (ns since epoch).
The writer reports the count (an ``Error`` of code ``busy`` and its health, see
:mod:`services.recorder.recorder`); nothing is dropped silently.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

MAX_MESSAGES = 100_000      # messages waiting for the writer
MAX_BYTES = 256 << 20       # their payloads [bytes]


class Intake:
    """A FIFO of ``(key, payload, recv_ns)`` bounded by ``max_messages`` and ``max_bytes``."""

    def __init__(self, max_messages: int = MAX_MESSAGES, max_bytes: int = MAX_BYTES) -> None:
        if max_messages < 1 or max_bytes < 1:
            raise ValueError(f"queue bounds must be positive, got {max_messages} messages, "
                             f"{max_bytes} bytes")
        self.max_messages, self.max_bytes = int(max_messages), int(max_bytes)
        self._items: deque[tuple[str, bytes, int]] = deque()
        self._cond = threading.Condition()
        self.bytes = 0              # payload bytes waiting
        self.peak = 0               # most messages ever waiting
        self.accepted = 0
        self.dropped = 0
        self.dropped_bytes = 0
        self.last_drop_ns = 0

    def put(self, key: str, payload: bytes, recv_ns: int) -> bool:
        """Queue one sample; ``False`` (and counted) if either bound would be exceeded."""
        size = len(payload)
        with self._cond:
            if len(self._items) >= self.max_messages or self.bytes + size > self.max_bytes:
                self.dropped += 1
                self.dropped_bytes += size
                self.last_drop_ns = time.time_ns()
                return False
            self._items.append((key, payload, recv_ns))
            self.bytes += size
            self.accepted += 1
            self.peak = max(self.peak, len(self._items))
            self._cond.notify()
        return True

    def get(self, timeout: float) -> tuple[str, bytes, int] | None:
        """The oldest sample, waiting up to ``timeout`` seconds; ``None`` if there is none."""
        with self._cond:
            if not self._items:
                self._cond.wait(timeout)
                if not self._items:
                    return None
            item = self._items.popleft()
            self.bytes -= len(item[1])
            return item

    def __len__(self) -> int:
        return len(self._items)

    def empty(self) -> bool:
        return not self._items

    def counters(self) -> dict[str, Any]:
        """Queue state for the health report (a consistent snapshot)."""
        with self._cond:
            return {"queued": len(self._items), "queued_bytes": self.bytes,
                    "queue_peak": self.peak, "queue_limit": self.max_messages,
                    "queue_limit_bytes": self.max_bytes, "dropped": self.dropped,
                    "dropped_bytes": self.dropped_bytes}
