"""The timescaler's streamed runs (docs/streaming.md): the online program of each run, paced by
the gateway's ring.  Pure logic, no bus: :mod:`services.timescaler.stream_service` is its adapter.

A :class:`StreamRequest` starts a run: its points become an
:class:`~services.timescaler.online.OnlineProgram` (which segments them itself with
``shared.segmenting.lazy_segments``, passed in, the segmenter stage's own code, building the
segments as the windows' look-ahead reaches them: where points appended to a running program
join it is known only once the program is timed, so the program's segments and its timing live
in one place, the timescaler).  Without commands its windows are the windowed planner's
(:class:`~services.timescaler.windows.WindowPlanner`: the batch plan of the
same points, bit for bit).

:meth:`StreamHost.due` gives out a run's windows only while the ring needs them: while ``given -
read < lead + window`` samples, ``given`` the end of the windows given out and ``read`` the
sample the PLC executes (the gateway's Progress ``index``; 0 before it moves); ``lead`` at most
the ring's capacity less two windows (``Progress.ring``).  So the timescaler holds the program's
look-ahead, the gateway at most ``lead`` plus a window, for a program of any length.  After an
accepted command the windows up to the one holding its Effect's sample (the first it changes)
go out at once, whatever the pacing (within the ring's capacity less two windows): the first
changed setpoints reach the ring as soon as they are planned.  A request with ``paced`` False is given
out as fast as it is planned (a stream that is planned, not executed).

**Rest windows.**  While the program has nothing to give and has not ended (stopped and at
rest, or its end given and more appends may come: ``follow``), the host gives out the program's
hold (:meth:`~services.timescaler.online.OnlineProgram.hold`: a window at rest at the last pose,
on the stream's counter), paced like the others, so the PLC's ring never runs dry under a robot
at rest.  The program's end, once it is closed, is a window marked ``last`` (one sample at rest
if the end was given before the close).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from shared.config import RobotConfig
from shared.errors import BusyError, DeltaplanError, InputError
from shared.limits import STREAM_LIMITS, check_points, leaves_speeds_blank
from shared.points import PointTable, check_values
from shared.run_state import ErrorCode
from shared.segmenting import lazy_segments
from shared.stream_messages import CommandKind, Effect, StreamAck, StreamCommand, StreamRequest, TaskWindow

from services.timescaler.fastest import Check
from services.timescaler.online import OnlineProgram

#: the most streamed runs a timescaler holds at once
MAX_STREAMS = 8
#: default lead [s of program time]: the samples kept ahead of the PLC's read index (the
#: simulated PLC's ring of 4 s holds it and two windows; 3 s margin against a stalled stage)
LEAD_S = 3.0
#: a run with no window out and no progress for this long is dropped [s]
IDLE_S = 120.0


@dataclass
class StreamRun:
    """One streamed run: its program, the samples given out, the PLC's read index (-1: no
    progress yet) and ring capacity (None: not told), the last command ``seq`` taken, the last
    window given out, whether the
    windows go out whatever the pacing until the one holding sample ``eager`` (after a command:
    its Effect's sample, the first it changes; -1: none), and when it last moved [monotonic s]."""

    run: str
    program: OnlineProgram
    paced: bool
    given: int = 0
    read: int = -1
    capacity: int | None = None
    seq: int = 0
    done: bool = False
    index: int = 0
    eager: int = -1
    last: TaskWindow | None = None
    touched: float = field(default_factory=time.monotonic)

    @property
    def size(self) -> int:
        return self.program.size


class StreamHost:
    """The streamed runs of one timescaler.  ``check`` the kinematics stage's whole-plan check
    (as in the planning loop); ``lead_s`` the lead [s] (rounded to cycles)."""

    def __init__(self, robot: RobotConfig, check: Check, *, lead_s: float = LEAD_S,
                 max_streams: int = MAX_STREAMS, idle_s: float = IDLE_S) -> None:
        if not lead_s >= 0:
            raise ValueError(f"the stream lead must not be negative, got {lead_s!r}")
        self.robot, self.check = robot, check
        self.lead_s, self.max_streams, self.idle_s = lead_s, max_streams, idle_s
        self.runs: dict[str, StreamRun] = {}

    def start(self, msg: StreamRequest) -> None:
        """Take a stream request (its run id from the envelope): segment it and make its program
        (checked as far as its first window).  Raises the DeltaplanError that refuses it (points,
        segments, limits, too many streams: ``busy``)."""
        if msg.run in self.runs:
            raise InputError(f"run {msg.run} is streaming already: a stream request is taken once")
        self.drop_idle()
        if len(self.runs) >= self.max_streams:
            raise BusyError(f"the timescaler streams {len(self.runs)} runs already (at most "
                            f"{self.max_streams}): try again later", value=len(self.runs),
                            limit=self.max_streams)
        check_points(len(msg.points), leaves_speeds_blank(msg.points), STREAM_LIMITS)
        program = OnlineProgram(msg.table(), msg.settings, self.robot, self.check, msg.window_s,
                                segments=lazy_segments, follow=msg.follow)
        self.runs[msg.run] = StreamRun(msg.run, program, msg.paced)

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
        lead = round(self.lead_s / sr.program.cycle)
        return lead if sr.capacity is None else max(min(lead, sr.capacity - 2 * sr.size), 0)

    def due(self, run: str) -> TaskWindow | None:
        """The next window of ``run`` if the ring needs it now (None: not needed, or the run is
        done or unknown).  A program's refusal (WindowError, ...) is raised, the run dropped."""
        sr = self.runs.get(run)
        if sr is None or sr.done:
            return None
        ahead = sr.given - max(sr.read, 0)
        if sr.paced and ahead >= self.lead(sr) + sr.size and not (
                sr.given <= sr.eager and (sr.capacity is None or ahead + 2 * sr.size <= sr.capacity)):
            return None
        try:
            w = sr.program.next_window()
        except DeltaplanError:
            del self.runs[run]
            raise
        if w is None and not sr.program.finished():
            w = sr.program.hold()                # at rest, waiting: samples that hold the pose
        if w is None:
            if sr.last is None or not sr.program.finished():
                return None
            window = self._end(sr)               # closed after its end was given: mark the end
        else:
            window = TaskWindow(index=sr.index, offset=w.offset, segment_offset=w.segment_offset, stop=w.stop,
                                last=w.last, task=w.task)
        sr.given = window.offset + window.task.samples
        sr.done = window.last
        sr.index += 1
        sr.last = window
        sr.touched = time.monotonic()
        return window

    def _end(self, sr: StreamRun) -> TaskWindow:
        """One sample holding the last window's last pose (at rest: zero derivatives), marked
        ``last``: the end of a program closed after its end was given out."""
        assert sr.last is not None
        n, prev = 1, sr.last.task
        offset = sr.given
        t = np.arange(offset, offset + n, dtype=float)
        t *= sr.program.cycle
        zeros3, zeros2 = np.zeros((n, 3)), np.zeros((n, 2))
        task = replace(prev, t=t, segment=np.zeros(n, dtype=np.int64), pos=np.repeat(prev.pos[-1:], n, axis=0),
                       vel=zeros3, acc=zeros3, jerk=zeros3, q45=np.repeat(prev.q45[-1:], n, axis=0), dq45=zeros2,
                       ddq45=zeros2, dddq45=zeros2, segments=[prev.segments[int(prev.segment[-1])]],
                       duration=float(t[-1]), time_optimal_bound=None, adjustments=[])
        return TaskWindow(index=sr.index, offset=offset, segment_offset=sr.last.segment_offset + int(prev.segment[-1]),
                          stop=float(t[-1]), last=True, task=task)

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
        """The answer to an online command (its run from the envelope): the program's
        :class:`Effect` on the stream's counter; refused ``no_stream`` for a run that does not
        stream here, ``stale`` for a ``seq`` not above the last one taken (a replay), or the
        program's own error (points out of reach, malformed, beyond a limit: the program goes
        on unchanged)."""
        sr = self.runs.get(msg.run)
        if sr is None:
            return _refused(msg, ErrorCode.NO_STREAM, f"{msg.kind} {msg.seq} refused: run {msg.run} is not "
                                                      f"streaming (ended, or never started)")
        if msg.seq <= sr.seq:
            return _refused(msg, ErrorCode.STALE, f"{msg.kind} {msg.seq} refused: command {msg.seq} is not "
                                                  f"newer than command {sr.seq} (a replay?)")
        sr.seq = msg.seq
        program = sr.program
        try:
            if msg.kind in (CommandKind.APPEND, CommandKind.RETARGET):
                table = check_values(PointTable(tuple(msg.points), f"{msg.kind} {msg.seq}"))
                effect = (program.append if msg.kind == CommandKind.APPEND else program.retarget)(table)
            elif msg.kind == CommandKind.STOP:
                effect = program.stop()
            elif msg.kind == CommandKind.RESUME:
                effect = program.resume()
            else:
                program.close()
                k = program.given()
                effect = Effect(CommandKind.CLOSE, k, k * program.cycle, "close: no more appends; the program's "
                                "end ends the stream")
        except DeltaplanError as exc:
            return _refused(msg, exc.code, f"{msg.kind} {msg.seq} refused: {exc}")
        sr.eager = max(effect.sample, sr.given)
        return StreamAck(seq=msg.seq, kind=msg.kind, accepted=True, sample=effect.sample, t=effect.t,
                         detail=effect.detail)


def _refused(msg: StreamCommand, code: str, text: str) -> StreamAck:
    return StreamAck(seq=msg.seq, kind=msg.kind, accepted=False, code=str(code), message=text)
