"""The timescaler's streamed runs (docs/streaming.md): the online program of each run, paced by
the gateway's ring.  Pure logic, no bus: :mod:`services.timescaler.stream_service` is its adapter.

A :class:`StreamRequest` starts a run: its points are segmented here (``build_segments``, the
segmenter's own function, not the segmenter service: where points appended to a running program
join it is known only once the program is timed, so the program's segments and its timing live
in one place, the timescaler) and planned by the windowed planner
(:class:`~services.timescaler.windows.WindowPlanner`: the batch plan of the same points, cut
into checked windows, bit for bit).  :meth:`StreamHost.due` gives out a run's windows only while
the ring needs them: while ``given - read < lead + window`` samples, ``given`` the end of the
windows given out and ``read`` the sample the PLC executes (the gateway's Progress ``index``;
0 before it moves).  So the timescaler holds the look-ahead, the gateway at most ``lead`` plus a
window, and a command takes effect ``lead`` + a window after it at the latest, for a program of
any length.  A request with ``paced`` False is given out as fast as it is planned (a stream
that is planned, not executed).
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from shared.config import RobotConfig
from shared.errors import BusyError, DeltaplanError, InputError
from shared.limits import check_points, leaves_speeds_blank
from shared.run_state import ErrorCode
from shared.segments import SegmentPlan
from shared.stream_messages import StreamAck, StreamCommand, StreamRequest, TaskWindow

from services.timescaler.fastest import Check
from services.timescaler.windows import WindowPlanner

#: the most streamed runs a timescaler holds at once
MAX_STREAMS = 8
#: default lead [s of program time]: the samples kept ahead of the PLC's read index
LEAD_S = 1.0
#: a run whose gateway shows no progress for this long after its windows are all out, or that
#: never moves, is dropped [s]
IDLE_S = 120.0

Segment = Callable[[StreamRequest, RobotConfig], SegmentPlan]


@dataclass
class StreamRun:
    """One streamed run: its planner, the samples given out, the PLC's read index (-1: no
    progress yet), the last command ``seq`` taken, and when it last moved [monotonic s]."""

    run: str
    planner: WindowPlanner
    paced: bool
    given: int = 0
    read: int = -1
    capacity: int | None = None
    seq: int = 0
    done: bool = False
    touched: float = field(default_factory=time.monotonic)

    @property
    def size(self) -> int:
        return self.planner.size


class StreamHost:
    """The streamed runs of one timescaler.  ``segment(request, robot) -> SegmentPlan`` makes
    the segment plan of a request's points; ``check`` the kinematics stage's whole-plan check
    (as in the planning loop); ``lead_s`` the lead [s] (rounded to cycles)."""

    def __init__(self, robot: RobotConfig, check: Check, segment: Segment, *, lead_s: float = LEAD_S,
                 max_streams: int = MAX_STREAMS, idle_s: float = IDLE_S) -> None:
        if not lead_s >= 0:
            raise ValueError(f"the stream lead must not be negative, got {lead_s!r}")
        self.robot, self.check, self.segment = robot, check, segment
        self.lead_s, self.max_streams, self.idle_s = lead_s, max_streams, idle_s
        self.runs: dict[str, StreamRun] = {}

    def start(self, msg: StreamRequest) -> None:
        """Take a stream request (its run id from the envelope): segment it and make its planner
        (nothing is planned yet).  Raises the DeltaplanError that refuses it (points, segments,
        limits, too many streams: ``busy``)."""
        if msg.run in self.runs:
            raise InputError(f"run {msg.run} is streaming already: a stream request is taken once")
        self.drop_idle()
        if len(self.runs) >= self.max_streams:
            raise BusyError(f"the timescaler streams {len(self.runs)} runs already (at most "
                            f"{self.max_streams}): try again later", value=len(self.runs),
                            limit=self.max_streams)
        check_points(len(msg.points), leaves_speeds_blank(msg.points))
        plan = self.segment(msg, self.robot)
        planner = WindowPlanner(plan, self.robot, self.check, msg.window_s)
        self.runs[msg.run] = StreamRun(msg.run, planner, msg.paced)

    def progress(self, run: str, index: int, capacity: int | None = None) -> None:
        """The gateway's Progress of ``run``: ``index`` the sample the PLC executes, ``capacity``
        its ring's [samples] (``Progress.ring``; None: not told)."""
        sr = self.runs.get(run)
        if sr is not None and index >= sr.read:
            sr.read = index
            sr.touched = time.monotonic()
            if capacity is not None:
                sr.capacity = capacity

    def lead(self, sr: StreamRun) -> int:
        """The lead of ``sr`` [samples]: ``lead_s``, at most what the PLC's ring holds beside the
        window being written (once a Progress told its capacity)."""
        lead = round(self.lead_s / sr.planner.cycle)
        return lead if sr.capacity is None else max(min(lead, sr.capacity - 2 * sr.size), 0)

    def due(self, run: str) -> TaskWindow | None:
        """The next window of ``run`` if the ring needs it now (None: not needed, or the run is
        done or unknown).  A planner's refusal (WindowError, ...) is raised, the run dropped."""
        sr = self.runs.get(run)
        if sr is None or sr.done:
            return None
        if sr.paced and sr.given - max(sr.read, 0) >= self.lead(sr) + sr.size:
            return None
        try:
            w = next(sr.planner)
        except StopIteration:
            sr.done = True
            return None
        except DeltaplanError:
            del self.runs[run]
            raise
        sr.given = w.offset + w.samples
        sr.done = w.last
        sr.touched = time.monotonic()
        return TaskWindow(index=w.index, offset=w.offset, segment_offset=w.segment_offset, stop=w.stop,
                          last=w.last, task=w.task)

    def finish(self, run: str) -> None:
        """Forget ``run`` (its stream ended at the gateway: done, stopped, failed)."""
        self.runs.pop(run, None)

    def drop_idle(self, now: float | None = None) -> list[str]:
        """Forget the runs idle for ``idle_s`` (no window, no progress); their ids."""
        now = time.monotonic() if now is None else now
        gone = [r for r, sr in self.runs.items() if now - sr.touched > self.idle_s]
        for r in gone:
            del self.runs[r]
        return gone

    def command(self, msg: StreamCommand) -> StreamAck:
        """The answer to an online command (its run from the envelope): refused ``no_stream``
        for a run that does not stream here, ``stale`` for a ``seq`` not above the last one
        taken (a replay); the commands themselves are the online program's."""
        sr = self.runs.get(msg.run)
        if sr is None:
            return _refused(msg, ErrorCode.NO_STREAM, f"{msg.kind} refused: run {msg.run} is not streaming "
                                                      f"(ended, or never started)")
        if msg.seq <= sr.seq:
            return _refused(msg, ErrorCode.STALE, f"{msg.kind} refused: command {msg.seq} is not newer "
                                                  f"than command {sr.seq} (a replay?)")
        sr.seq = msg.seq
        return _refused(msg, ErrorCode.INPUT, f"{msg.kind} refused: run {msg.run} is planned by the "
                                              f"windowed planner, which takes no online commands")


def _refused(msg: StreamCommand, code: str, text: str) -> StreamAck:
    return StreamAck(seq=msg.seq, kind=msg.kind, accepted=False, code=str(code), message=text)
