"""The planning pipeline's messages: request -> segments -> task -> joint + report.

Bodies carry typed point records, the segmenter's plain form (``SegmentPlan.to_dict``) and the
domain types themselves (``Task``, ``Joint``, ``Report``: typed records and the sampled arrays);
every float travels as IEEE double, so a plan through the bus is bit-identical to the in-process
plan.  Units: SI and radians; see docs/messages.md.
"""
from __future__ import annotations

from typing import Annotated

from shared.envelope import Message, message
from shared.joint_trajectory import JointTrajectory
from shared.limits import PLAN_LIMITS
from shared.report import Report
from shared.schema import MaxItems, Payload, payload
from shared.trajectory import TcpTrajectory

__all__ = ["Joint", "JointTrajectory", "PlanRequest", "PointRecord", "Report", "Segments", "SettingsRecord",
           "Task", "TcpTrajectory"]


@payload
class PointRecord(Payload):
    """One point of the points file: position [m], blend radius [m], arc flag, wrist angles
    [rad] (None: not defined), speeds [m/s] and TCP limit overrides (None: blank), file row."""

    name: str
    x: float
    y: float
    z: float
    rho: float = 0.0
    arc: bool = False
    q4: float | None = None
    q5: float | None = None
    v: float | None = None
    v_blend: float | None = None
    v_max: float | None = None
    a_max: float | None = None
    j_max: float | None = None
    row: int = 0


@payload
class SettingsRecord(Payload):
    """TCP limits [m/s, m/s^2, m/s^3] and cycle [s]; None: the robot's value."""

    v_max: float | None = None
    a_max: float | None = None
    j_max: float | None = None
    cycle: float | None = None
    fastest: bool = False       # a no-op since blank speeds are always as fast as allowed
    strict: bool = False        # keep the given speeds and limits; fail instead of lowering them
    path_limits: bool = False   # a_max / j_max bound the motion along the path (the thesis meaning)


@message("PlanRequest", 1, kind="request")
class PlanRequest(Message):
    """A client asks for a plan of ``points`` with ``settings``; ``points_file`` names the file.
    More than ``max_points`` points (shared.limits) do not decode: TooManyItemsError, code
    ``too_large``, before a single point is read."""

    points: Annotated[list[PointRecord], MaxItems(PLAN_LIMITS.max_points, "max_points", "points")]
    settings: SettingsRecord
    points_file: str = ""


@message("Segments", 1, kind="segments")
class Segments(Message):
    """The segmenter's output: ``plan`` is ``SegmentPlan.to_dict()`` (segments with geometry,
    speeds [m/s] and limits, wrist keyframes [rad], resolved settings, point names)."""

    plan: dict


# The Task, Joint and Report messages are the domain types themselves (one declaration each):
# shared.trajectory.TcpTrajectory, shared.joint_trajectory.JointTrajectory, shared.report.Report.
Task = TcpTrajectory
Joint = JointTrajectory
