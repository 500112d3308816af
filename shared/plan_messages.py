"""The planning pipeline's messages: request -> segments -> task -> joint + report.

Bodies carry typed records (the points file's :class:`shared.points.Point`, the
:class:`shared.settings.PlanSettings`) and the cores' own plain forms (``SegmentPlan.to_dict``,
``Report.to_dict``) and the sampled arrays; every float travels as IEEE double, so a plan through
the bus is bit-identical to the in-process plan.  Units: SI and radians; see docs/messages.md.
"""
from __future__ import annotations

from dataclasses import field
from typing import Annotated, Any

import numpy as np

from shared.limits import PLAN_LIMITS
from shared.messages import Array, MaxItems, Message, message
from shared.points import Point, PointTable, check_values
from shared.segments import Keyframe, SegmentPlan, SegmentRecord
from shared.settings import PlanSettings


@message("PlanRequest", 1, kind="request")
class PlanRequest(Message):
    """A client asks for a plan of ``points`` with ``settings``; ``points_file`` names the file.
    More than ``max_points`` points (shared.limits) do not decode: TooManyItemsError, code
    ``too_large``, before a single point is read."""

    points: Annotated[list[Point], MaxItems(PLAN_LIMITS.max_points, "max_points", "points")]
    settings: PlanSettings
    points_file: str = ""

    @classmethod
    def of(cls, points: PointTable, settings: PlanSettings, **envelope: Any) -> PlanRequest:
        """The request of a points table (its ``source`` as ``points_file``) and settings."""
        return cls(points=list(points.points), settings=settings, points_file=points.source, **envelope)

    def table(self) -> PointTable:
        """The points as a table, with the points file's cell rules checked
        (:func:`shared.points.check_values`: PointError naming the point and the field)."""
        return check_values(PointTable(tuple(self.points), self.points_file))


@message("Segments", 2, kind="segments")
class Segments(Message):
    """The segmenter's output, the segment plan itself: ``segments`` in path order (typed
    records, geometry a record per kind), the wrist ``keyframes`` [rad], the resolved
    ``settings`` and the ``point_names``.  Build it with :meth:`of`, read it with
    :meth:`segment_plan` (which checks the plan's rules).  Major 2: major 1 carried the same
    plan as an untyped map ``plan``."""

    segments: list[SegmentRecord]
    keyframes: list[Keyframe]
    settings: PlanSettings
    point_names: list[str]

    @classmethod
    def of(cls, plan: SegmentPlan, **envelope: Any) -> Segments:
        """The message of a segment plan."""
        return cls(segments=[SegmentRecord.of(s) for s in plan.segments], keyframes=list(plan.keyframes),
                   settings=plan.settings, point_names=list(plan.point_names), **envelope)

    def segment_plan(self) -> SegmentPlan:
        """The plan, strictly checked (:meth:`shared.segments.SegmentPlan.from_dict`: an
        InputError naming the segment and the field: a reorientation without its angles, a
        kind without its geometry, segments out of order, a point index out of range,
        unresolved settings...; the types and finiteness are checked at decoding)."""
        return SegmentPlan.from_dict({
            "segments": [s.to_plain() for s in self.segments],
            "keyframes": [[k.point, k.q4, k.q5] for k in self.keyframes],
            "settings": self.settings.to_dict(), "point_names": list(self.point_names)})


@message("Task", 1, kind="task")
class Task(Message):
    """The sampled TCP trajectory (N samples at t = k * cycle): time [s], segment index, TCP
    position [m], velocity [m/s], acceleration [m/s^2], jerk [m/s^3], wrist q4, q5 [rad] and their
    derivatives; ``segments`` the segment table (name, kind, t_start, t_end [s], length [m],
    limits); ``duration`` [s] of the continuous trajectory; ``extra`` further scalars of the plan."""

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
    segments: list[dict]
    cycle: float
    duration: float
    extra: dict = field(default_factory=dict)


@message("Joint", 1, kind="joint")
class Joint(Message):
    """The joint trajectory: time [s], segment index, q1..q5 [rad] and derivatives [rad/s,
    rad/s^2, rad/s^3], machine positions and velocities (machine units), point E [m]."""

    t: Annotated[np.ndarray, Array("<f8", ("N",))]
    segment: Annotated[np.ndarray, Array("<i8", ("N",))]
    q: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    dq: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    ddq: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    dddq: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    m: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    dm: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    e: Annotated[np.ndarray, Array("<f8", ("N", 3))]


@message("Report", 1, kind="report")
class Report(Message):
    """The check report of a run: ``report`` is ``Report.to_dict()`` (ok, duration [s], cycle [s],
    samples, segments, violations with check, segment, t [s], axis, value, limit, message)."""

    report: dict
