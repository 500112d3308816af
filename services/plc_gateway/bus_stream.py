"""The joint windows of streamed runs as the gateway receives them (docs/streaming.md): a bounded
queue per run, the source of :func:`~services.plc_gateway.stream.stream_to_plc`.

Pure (no bus, no PLC): the service puts each decoded :class:`~shared.stream_messages.JointWindow`
and each stage Error of a run here; :meth:`BusStreams.source` is the stream's
``Iterable[Window | None]``.  Nothing here judges a window: whether it follows the last one
(its offset), and the gate on its samples, are ``stream_to_plc``'s, so a window that is
replayed, out of order, or forged with a wrong offset or values beyond a limit is refused there,
with the robot stopped along the path.  Bounds: at most :data:`MAX_STREAMS` runs (a new one
drops the oldest not executing) and :data:`MAX_WINDOWS` windows a run (the timescaler paces
them by the ring, so more mean a stream that is not paced: the run's problem, named at Execute
or as its next window).
"""
from __future__ import annotations

import asyncio
from collections import OrderedDict, deque
from collections.abc import Iterator
from dataclasses import dataclass, field

from shared.client import RemoteError
from shared.errors import DeltaplanError
from shared.messages import Error
from shared.run_state import ErrorCode
from shared.stream_messages import JointWindow

from services.plc_gateway.stream import Window

#: streamed runs the gateway holds windows of
MAX_STREAMS = 4
#: windows held for one run before it is executed or fed
MAX_WINDOWS = 64


class StreamProblem(DeltaplanError):
    """The windows of a run cannot be streamed (``inconsistent``): the queue overran, a window
    did not decode.  The message names the run."""

    exit_code = 3
    code = ErrorCode.INCONSISTENT


@dataclass
class Incoming:
    """One run's windows in arrival order, and what ends its stream early (a stage's Error, a
    problem of the gateway's own).  ``arrived`` is set at each window and failure (the
    feeder's ``wake``: it writes a window as it comes, not at its next step)."""

    windows: deque[JointWindow] = field(default_factory=deque)
    failure: DeltaplanError | None = None
    executing: bool = False
    received: int = 0
    arrived: asyncio.Event = field(default_factory=asyncio.Event)


class BusStreams:
    """The streamed runs' incoming windows (bounded, see the module docstring)."""

    def __init__(self, max_streams: int = MAX_STREAMS, max_windows: int = MAX_WINDOWS) -> None:
        self.max_streams, self.max_windows = max_streams, max_windows
        self._runs: OrderedDict[str, Incoming] = OrderedDict()

    def has(self, run: str) -> bool:
        return run in self._runs

    def get(self, run: str) -> Incoming | None:
        return self._runs.get(run)

    def _entry(self, run: str) -> Incoming:
        entry = self._runs.get(run)
        if entry is None:
            while len(self._runs) >= self.max_streams:
                idle = next((r for r, e in self._runs.items() if not e.executing), None)
                if idle is None:
                    break
                del self._runs[idle]
            entry = self._runs[run] = Incoming()
        return entry

    def put(self, run: str, window: JointWindow) -> None:
        """A window of ``run`` as it came."""
        entry = self._entry(run)
        entry.received += 1
        if entry.failure is not None:
            return
        entry.arrived.set()
        if len(entry.windows) >= self.max_windows:
            entry.windows.clear()
            entry.failure = StreamProblem(f"run {run}: more than {self.max_windows} windows queued at the "
                                          f"gateway (a stream not paced by the ring?)", run=run)
            return
        entry.windows.append(window)

    def error(self, run: str, err: Error) -> None:
        """A stage's Error of ``run``: its stream ends at the next window."""
        entry = self._entry(run)
        if entry.failure is None:
            entry.failure = RemoteError(err)
            entry.arrived.set()

    def problem(self, run: str, text: str) -> None:
        entry = self._entry(run)
        if entry.failure is None:
            entry.failure = StreamProblem(f"run {run}: {text}", run=run)
            entry.arrived.set()

    def wake(self, run: str) -> asyncio.Event:
        """The event set when a window or a failure of ``run`` arrives (``stream_to_plc``'s
        ``wake``)."""
        return self._entry(run).arrived

    def drop(self, run: str) -> None:
        self._runs.pop(run, None)

    def source(self, run: str) -> Iterator[Window | None]:
        """The windows of ``run`` for ``stream_to_plc``: the next queued one, None while none
        is queued, the end after a window marked ``last``; a failure is raised in their place
        (the stream's ``SourceRefused``)."""
        entry = self._entry(run)
        entry.executing = True
        while True:
            if entry.failure is not None:
                raise entry.failure
            if not entry.windows:
                yield None
                continue
            jw = entry.windows.popleft()
            yield Window(jw.offset, jw.joint)
            if jw.last:
                return
