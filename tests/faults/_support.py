"""Helpers of the fault tests: the children of a `deltaplan up`, a stream of runs in the
background, waiting for a service to come back."""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass

from shared import bus
from shared.errors import TransportError

from bench.load import Outcome, _submit
from tests.conftest import wait_until


def children(parent: int) -> dict[str, int]:
    """``{what: pid}`` of the processes whose parent is ``parent``: ``router`` for
    ``python -m shared.bus router``, ``<name>`` for ``python -m services.<name>``."""
    out: dict[str, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                argv = [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
        except (OSError, ValueError, IndexError):
            continue
        if ppid != parent or "-m" not in argv:
            continue
        mod = argv[argv.index("-m") + 1] if argv.index("-m") + 1 < len(argv) else ""
        if mod == "shared.bus" and "router" in argv:
            out["router"] = int(entry)
        elif mod.startswith("services."):
            out[mod.split(".", 1)[1]] = int(entry)
    return out


def alive_pids(session, robot: str) -> dict[str, int]:
    """``{service: pid}`` of the services answering their alive queryable."""
    try:
        return {a.service: a.pid for a in bus.query_alive(session, robot, timeout=1.0)}
    except Exception:  # noqa: BLE001 - the router may be down right now
        return {}


class Comebacks:
    """When each service's liveliness token appears (``up``) and goes (``down``), from a
    liveliness subscriber: the precise moment a restarted service listens again."""

    def __init__(self, session, robot: str) -> None:
        self.lock = threading.Lock()
        self.events: list[tuple[float, str, bool]] = []
        self.watcher = bus.AliveWatcher(session, robot, on_change=self._on)

    def _on(self, _robot: str, service: str, up: bool) -> None:
        with self.lock:
            self.events.append((time.monotonic(), service, up))

    def up_after(self, service: str, t: float) -> float | None:
        """The first time ``service`` came up after ``t``."""
        with self.lock:
            return next((e for e, s, u in self.events if s == service and u and e > t), None)

    def close(self) -> None:
        self.watcher.close()


@dataclass
class Timed:
    outcome: Outcome
    start: float
    end: float


class Stream:
    """Runs submitted back to back from a background thread on its own session, each with
    ``stage_timeout``; every outcome kept with its start and end (monotonic)."""

    def __init__(self, endpoint: str, points, settings, robot: str, *,
                 stage_timeout: float = 3.0, pause: float = 0.05) -> None:
        self.endpoint, self.points, self.settings, self.robot = endpoint, points, settings, robot
        self.stage_timeout, self.pause = stage_timeout, pause
        self.results: list[Timed] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, name="run-stream", daemon=True)

    def __enter__(self) -> Stream:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(self.stage_timeout * 4 + 10)

    def _loop(self) -> None:
        from shared import keys
        with bus.open_session(self.endpoint) as s:
            while not self._stop.is_set():
                t0 = time.monotonic()
                o = _submit(s, self.points, self.settings, self.robot, keys.new_run_id(),
                            self.stage_timeout)
                with self._lock:
                    self.results.append(Timed(o, t0, time.monotonic()))
                self._stop.wait(self.pause)

    def snapshot(self) -> list[Timed]:
        with self._lock:
            return list(self.results)

    def ok_since(self, t: float) -> int:
        return sum(1 for r in self.snapshot() if r.start >= t and r.outcome.kind == "ok")


def wait_for(predicate, timeout: float, what: str, interval: float = 0.05):
    """:func:`tests.conftest.wait_until` with the argument order of these tests."""
    return wait_until(predicate, timeout=timeout, interval=interval, what=what)


__all__ = ["children", "alive_pids", "Comebacks", "Stream", "Timed", "wait_for", "TransportError"]
