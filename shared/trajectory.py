"""The sampled TCP trajectory: the timescaler's output and the kinematics' input.

``TcpTrajectory`` holds the samples at t = k * cycle (SI units, wrist angles in rad) and the
segment table, a ``SegmentInfo`` per segment, that the report and the console show.  It *is* the
``Task`` message (``deltaplan.Task/2``; major 1 carried the bound, the adjustments and the
limits' meaning in an untyped ``extra``): the timescaler (``services.timescaler.core``) makes it,
the bus carries it as it is, the kinematics stage, the console and the client read it.  Its
construction check (one vectorised pass a field, so it holds on decode and in process alike)
refuses NaN / inf samples, segment indices outside the table, a cycle that is not positive, a
negative duration or bound.
"""
from __future__ import annotations

import enum
from dataclasses import field
from typing import Annotated

import numpy as np

from shared.envelope import Message, message
from shared.schema import Array, Payload, payload
from shared.settings import AXIS_LIMITS, PlanSettings, axis_limits_problem


def check_non_negative(owner: str, name: str, value: int | float) -> None:
    """TypeError naming ``owner.name`` when ``value`` is negative (the construction checks of
    the records below; a decoded record's error also names its place in the message)."""
    if value < 0:
        raise TypeError(f"{owner}.{name}: must be non-negative, got {value!r}")


@payload
class SegmentInfo(Payload):
    """What the report says of a segment: times [s], length [m], its TCP limits and the TCP
    speeds it was sampled with [m/s] (``v_start`` / ``v_end`` at its ends, ``v_mid`` in the middle
    of a blend; with ``--fastest`` the chosen ones; ``None`` in messages of earlier versions).
    ``index`` is non-negative; every float finite."""

    index: int
    name: str
    kind: str
    t_start: float
    t_end: float
    length: float
    v_max: float
    a_max: float
    j_max: float
    v_start: float | None = None
    v_end: float | None = None
    v_mid: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_non_negative("SegmentInfo", "index", self.index)

    def to_dict(self) -> dict[str, object]:
        """The row of report.json's segment table (every field, in order)."""
        return self.to_plain()


class LimitsMeaning(enum.StrEnum):
    """What the TCP acceleration and jerk limits bound: ``VECTOR`` the whole Cartesian vector
    (normal parts included; the default), ``PATH`` the motion along the path (``--path-limits``,
    the thesis's meaning; the robot's own TCP limits still bound the vector).  On the wire and
    in report.json its value, ``"vector"`` or ``"path"``."""

    VECTOR = "vector"
    PATH = "path"


@payload
class Adjustment(Payload):
    """A value the planner lowered so that every limit holds: ``quantity`` (``v``, ``v_blend``,
    ``v_along``, ``a_along``, ``j_along`` of the segment's motion law, ``duration`` of a wrist
    span), ``given`` and ``used`` in SI units (finite), ``reason`` (the limit that needed it) and a
    one-line ``message``; ``segment_index`` is non-negative.  With ``--strict`` each one is a
    refusal instead."""

    segment: str
    segment_index: int
    quantity: str
    given: float
    used: float
    reason: str
    message: str

    def __post_init__(self) -> None:
        super().__post_init__()
        check_non_negative("Adjustment", "segment_index", self.segment_index)

    def to_dict(self) -> dict[str, object]:
        """Its entry in report.json (every field, in order)."""
        return self.to_plain()


@message("Task", 2, kind="task")
class TcpTrajectory(Message):
    """The sampled TCP trajectory, the ``Task`` message.  N samples at t = k * cycle.

    t (N,) [s]; segment (N,) int index into ``segments``; pos, vel, acc, jerk (N, 3) [m, m/s,
    m/s^2, m/s^3]; q45, dq45, ddq45, dddq45 (N, 2) wrist angles q4, q5 and derivatives [rad, rad/s,
    ...]; cycle [s] positive; duration: the continuous trajectory's duration [s] (t[-1] >=
    duration), non-negative; time_optimal_bound: the least time along the same path without a
    jerk limit [s] (None: not computed), non-negative; adjustments: what the planner lowered
    (``Adjustment``); limits: their meaning (``LimitsMeaning``); strict: ``--strict`` was asked
    (every adjustment is then a refusal and the trajectory keeps the given values); tool: the
    robot's tool whose TCP ``pos`` is (None: the default tool; shared/tools.py);
    axis_v_max, axis_a_max, axis_j_max: the session's axis limits the plan was made for (5 values,
    A1..A5, rad/s, rad/s^2, rad/s^3; None, or a None in the list: the robot's), which the
    kinematics stage checks it against (``shared.settings.PlanSettings.axes_of``: refused above
    the robot's).
    """

    t: Annotated[np.ndarray, Array("<f8", ("N",))]
    segment: Annotated[np.ndarray, Array("<i8", ("N",))]
    pos: Annotated[np.ndarray, Array("<f8", ("N", 3))]
    vel: Annotated[np.ndarray, Array("<f8", ("N", 3))]
    acc: Annotated[np.ndarray, Array("<f8", ("N", 3))]
    jerk: Annotated[np.ndarray, Array("<f8", ("N", 3))]
    q45: Annotated[np.ndarray, Array("<f8", ("N", 2))]
    dq45: Annotated[np.ndarray, Array("<f8", ("N", 2))]
    ddq45: Annotated[np.ndarray, Array("<f8", ("N", 2))]
    dddq45: Annotated[np.ndarray, Array("<f8", ("N", 2))]
    segments: list[SegmentInfo]
    cycle: float
    duration: float
    time_optimal_bound: float | None = None
    adjustments: list[Adjustment] = field(default_factory=list)
    limits: LimitsMeaning = LimitsMeaning.VECTOR
    strict: bool = False
    tool: str | None = None
    axis_v_max: list[float | None] | None = None
    axis_a_max: list[float | None] | None = None
    axis_j_max: list[float | None] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        seg = self.segment
        if seg.size and (int(seg.min()) < 0 or int(seg.max()) >= len(self.segments)):
            raise TypeError(f"Task.segment: indices {int(seg.min())}..{int(seg.max())} are not all in the "
                            f"segment table of {len(self.segments)}")
        if not self.cycle > 0:
            raise TypeError(f"Task.cycle: must be positive, got {self.cycle!r}")
        check_non_negative("Task", "duration", self.duration)
        if self.time_optimal_bound is not None:
            check_non_negative("Task", "time_optimal_bound", self.time_optimal_bound)
        for name in AXIS_LIMITS:
            values = getattr(self, name)
            problem = None if values is None else axis_limits_problem(name, values)
            if problem:
                raise TypeError(f"Task.{problem}")

    @property
    def samples(self) -> int:
        return int(self.t.shape[0])

    def axis_settings(self) -> PlanSettings:
        """The session's axis limits this plan was made for, as settings (their ``axes_of``
        gives the robot they bound: at most the robot's, LimitError above)."""
        return PlanSettings(**{name: getattr(self, name) for name in AXIS_LIMITS})
