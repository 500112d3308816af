"""The planning pipeline's messages: request -> segments -> task -> joint + report.

Bodies carry typed records (the points file's :class:`shared.points.Point`, the
:class:`shared.settings.PlanSettings`, the segment plan's records) and the domain types themselves
(``Task``, ``Joint``, ``Report``: typed records and the sampled arrays); every float travels as
IEEE double, so a plan through the bus is bit-identical to the in-process plan.  Units: SI and
radians; see docs/messages.md.
"""
from __future__ import annotations

from dataclasses import field
from typing import Annotated, Any

from shared.envelope import Message, message
from shared.frames import MAX_FRAMES, Frame
from shared.joint_trajectory import JointTrajectory
from shared.limits import PLAN_LIMITS
from shared.points import Point, PointTable, check_values
from shared.report import Report
from shared.schema import MaxItems
from shared.segments import Keyframe, SegmentPlan, SegmentRecord
from shared.settings import PlanSettings
from shared.trajectory import TcpTrajectory

__all__ = ["Joint", "JointTrajectory", "PlanRequest", "Report", "Segments", "Task", "TcpTrajectory"]


@message("PlanRequest", 1, kind="request")
class PlanRequest(Message):
    """A client asks for a plan of ``points`` with ``settings``; ``points_file`` names the file.
    More than ``max_points`` points (shared.limits) do not decode: TooManyItemsError, code
    ``too_large``, before a single point is read."""

    points: Annotated[list[Point], MaxItems(PLAN_LIMITS.max_points, "max_points", "points")]
    settings: PlanSettings
    points_file: str = ""
    frames: Annotated[list[Frame], MaxItems(MAX_FRAMES, "max_frames", "frames")] = field(default_factory=list)

    @classmethod
    def of(cls, points: PointTable, settings: PlanSettings, **envelope: Any) -> PlanRequest:
        """The request of a points table (its ``source`` as ``points_file``, its work-object
        ``frames``) and settings."""
        return cls(points=list(points.points), settings=settings, points_file=points.source,
                   frames=list(points.frames), **envelope)

    def table(self) -> PointTable:
        """The points as a table, with the points file's cell rules checked
        (:func:`shared.points.check_values`: PointError naming the point and the field)."""
        return check_values(PointTable(tuple(self.points), self.points_file, frames=tuple(self.frames)))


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


# The Task, Joint and Report messages are the domain types themselves (one declaration each):
# shared.trajectory.TcpTrajectory, shared.joint_trajectory.JointTrajectory, shared.report.Report.
Task = TcpTrajectory
Joint = JointTrajectory
