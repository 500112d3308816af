"""The simulated PLC's watchdog on the gateway's heartbeat (pure: times are passed in).

While a run executes, the gateway writes a new value to the ``Heartbeat`` variable every
``HEARTBEAT_PERIOD`` (10 ms).  The watchdog is *armed* for a run when a heartbeat came at most
``timeout`` before Start, or when one comes while the robot moves (so a client that never sends
heartbeats, a test bench or an older gateway, is not stopped); once armed, a gap of more than
``timeout`` since the last new value means nobody supervises the motion any more, and the PLC
stops it (:meth:`services.plc_sim.model.PlcModel.watchdog_stop`).  It disarms when the motion
ends.  Times are the wall clock's [s] (the gateway's heartbeat runs on it, whatever the
simulated PLC's time scale).
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class Watchdog:
    """timeout: the largest gap between two heartbeats [s]; ``None``: no watchdog."""

    timeout: float | None
    last_value: int | None = None
    last_beat: float = -math.inf
    armed: bool = False
    beats: int = 0

    def beat(self, value: int, t: float, moving: bool) -> bool:
        """A Heartbeat write of ``value`` at ``t``; only a new value counts.  Arms the watchdog
        when the robot is ``moving``.  Returns whether it counted."""
        if value == self.last_value:
            return False
        self.last_value, self.last_beat = value, t
        self.beats += 1
        if moving and self.timeout is not None:
            self.armed = True
        return True

    def arm(self, t: float) -> bool:
        """At Start (time ``t``): armed when the last heartbeat is at most ``timeout`` old."""
        self.armed = self.timeout is not None and t - self.last_beat <= self.timeout
        return self.armed

    def disarm(self) -> None:
        self.armed = False

    def expired(self, t: float) -> float | None:
        """The gap since the last heartbeat [s] when armed and longer than ``timeout``; else None."""
        if not self.armed or self.timeout is None:
            return None
        gap = t - self.last_beat
        return gap if gap > self.timeout else None
