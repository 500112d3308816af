"""The streaming messages (issue 13; docs/streaming.md): a run whose trajectory crosses the bus
in windows while the robot moves.

::

    client ──StreamRequest (stream)──► timescaler ──TaskWindow (task_window)──► kinematics
       │                                  ▲   ▲                                     │
       │──StreamCommand (command)─────────┘   │ Progress (the ring: read index)     │ JointWindow
       │◄─StreamAck (ack)─────────────────────┘                                     ▼ (joint_window)
       └──Execute (execute)─────────────────────────────────────────────────► plc_gateway ──► PLC ring

The request is the :class:`~shared.plan_messages.PlanRequest` itself (points, settings, the
points file's name and frames: one declaration) with the window length; the windows carry the
trajectory types themselves (:class:`~shared.trajectory.TcpTrajectory`,
:class:`~shared.joint_trajectory.JointTrajectory`, :class:`~shared.report.Report`), so a window
is checked on decoding as a whole Task / Joint is, and the samples are bit for bit the
timescaler's.  The ring state for flow control is the gateway's
:class:`~shared.messages.Progress` (its ``index``: the sample being executed); no message of its
own.  Units: SI, radians, samples (``offset``: a window's first sample in the stream).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Annotated

from shared.envelope import Message, message
from shared.errors import InputError
from shared.frames import MAX_FRAMES, Frame  # noqa: F401 - PlanRequest's annotations, resolved here
from shared.joint_trajectory import JointTrajectory
from shared.limits import PLAN_LIMITS, STREAM_LIMITS
from shared.plan_messages import PlanRequest
from shared.points import Point
from shared.report import Report
from shared.schema import MaxItems
from shared.settings import PlanSettings  # noqa: F401 - PlanRequest's annotations, resolved here
from shared.trajectory import TcpTrajectory

__all__ = ["CommandKind", "Effect", "JointWindow", "StreamAck", "StreamCommand", "StreamRequest", "TaskWindow"]

#: the shortest and longest window a stream request may ask for [s]
MIN_WINDOW_S, MAX_WINDOW_S = 0.01, 5.0


@message("StreamRequest", 1, kind="stream")
class StreamRequest(PlanRequest):
    """A client asks for a streamed run of ``points`` with ``settings`` (the fields of
    :class:`~shared.plan_messages.PlanRequest`, one declaration), given out in windows of
    ``window_s`` seconds (rounded to whole cycles, :data:`MIN_WINDOW_S` .. :data:`MAX_WINDOW_S`);
    a program of any length: at most ``STREAM_LIMITS.max_points`` points (shared.limits).
    ``paced``: given out only as the gateway's ring needs them (an executed stream); False: as
    fast as they are planned (a stream only planned: no PLC consumes it).  ``follow``: appends
    are taken until a ``close`` command (False: the program is ``points`` and their end ends the
    stream)."""

    points: Annotated[list[Point], MaxItems(STREAM_LIMITS.max_points, "max_points", "points")]
    window_s: float = 0.25
    paced: bool = True
    follow: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if not MIN_WINDOW_S <= self.window_s <= MAX_WINDOW_S:
            raise InputError(f"the window length {self.window_s!r} s is not within {MIN_WINDOW_S:g}.."
                             f"{MAX_WINDOW_S:g} s", column="window_s", value=self.window_s)


def _unstamped(*nested: Message) -> None:
    """A window's trajectories are fields, not messages of their own: no stamp (0), so that a
    window decodes to the same value every time (a nested message's envelope is not sent)."""
    for m in nested:
        if m.stamp_ns:
            object.__setattr__(m, "stamp_ns", 0)


@message("TaskWindow", 1, kind="task_window")
class TaskWindow(Message):
    """A window of a streamed run's TCP trajectory (timescaler -> kinematics): ``index`` 0, 1,
    ...; ``offset`` its first sample's index in the stream; ``segment_offset`` the stream index
    of the first entry of ``task.segments``; ``stop`` [s] the program time of the stop point the
    look-ahead reached (from the window's end the planned path runs to rest there); ``last``
    whether it ends the program; ``task`` its samples (t on the program's clock)."""

    index: int
    offset: int
    segment_offset: int
    stop: float
    last: bool
    task: TcpTrajectory

    def __post_init__(self) -> None:
        super().__post_init__()
        _unstamped(self.task)


@message("JointWindow", 1, kind="joint_window")
class JointWindow(Message):
    """The same window checked by the kinematics stage (kinematics -> gateway): ``joint`` its
    joint trajectory and machine coordinates, ``report`` the check of the window as a whole plan
    (always ok: a window that breaks a limit is an Error of the run instead)."""

    index: int
    offset: int
    stop: float
    last: bool
    joint: JointTrajectory
    report: Report

    def __post_init__(self) -> None:
        super().__post_init__()
        _unstamped(self.joint, self.report)


class CommandKind(enum.StrEnum):
    """What a :class:`StreamCommand` asks of a running stream (the online program's commands,
    services/timescaler/online.py)."""

    APPEND = "append"       # more points at the program's end
    RETARGET = "retarget"   # replace what is not yet given out by a path through these points
    STOP = "stop"           # a path stop within the limits (no more motion after it)
    RESUME = "resume"       # go on after a stop
    CLOSE = "close"         # no more appends: the program's end ends the stream


@dataclass(frozen=True)
class Effect:
    """What an accepted command did: ``sample`` the stream sample index from which the stream
    changes (the first sample not yet given when it came, or later: a stop ramp that the path's
    limits refuse where it would start begins where they accept it; an append's points follow
    the program's end, which may be later still), ``t`` its stream time [s] (sample * cycle),
    ``detail`` one line saying what and until when.  The online program's answer
    (services/timescaler/online.py) and the client's (a :class:`StreamAck`'s ``sample``, ``t``,
    ``detail``)."""

    kind: CommandKind
    sample: int
    t: float
    detail: str


@message("StreamCommand", 1, kind="command")
class StreamCommand(Message):
    """An online change of a running stream (client -> timescaler): ``kind``, ``points`` (append,
    retarget; empty for stop / resume), ``seq`` the client's sequence number (1, 2, ...: a
    command whose ``seq`` is not above the last one taken is refused as a replay)."""

    kind: CommandKind
    seq: int
    points: Annotated[list[Point], MaxItems(PLAN_LIMITS.max_points, "max_points", "points")]


@message("StreamAck", 1, kind="ack")
class StreamAck(Message):
    """The timescaler's answer to the :class:`StreamCommand` of ``seq`` (-1 and ``kind`` None: a
    command that did not decode): ``accepted``; if so the Effect: ``sample`` the stream sample
    from which it takes effect and ``t`` its program time [s], ``detail`` one line; if not,
    ``code`` (an :class:`~shared.run_state.ErrorCode` value) and ``message`` name why (the
    motion goes on as before)."""

    seq: int
    kind: CommandKind | None
    accepted: bool
    sample: int = -1
    t: float = 0.0
    detail: str = ""
    code: str = ""
    message: str = ""

