"""The in-process pipeline: points -> segments -> TCP trajectory -> joints + report.

The same core functions the services call (one implementation, two transports): the
segmenter, then the planning loop (``services.timescaler.planning.plan_segments``: time-scale,
check, repair) with the kinematics stage's check passed in.
"""
from __future__ import annotations

from dataclasses import dataclass

from shared.config import RobotConfig
from shared.joint_trajectory import JointTrajectory
from shared.points import PointTable
from shared.report import Report
from shared.segmenting import build_segments
from shared.segments import SegmentPlan
from shared.settings import PlanSettings
from shared.trajectory import TcpTrajectory
from shared.trajectory_check import check

from services.timescaler.planning import plan_segments


@dataclass(frozen=True)
class PlanResult:
    """``plan``: the segment plan that was sampled, with the speeds actually used (the ones
    chosen for blanks and the lowered caps, not the segmenter's)."""

    plan: SegmentPlan
    task: TcpTrajectory
    joint: JointTrajectory
    report: Report


def plan(points: PointTable, robot: RobotConfig, settings: PlanSettings | None = None) -> PlanResult:
    """Plan a points table for a robot: raises a DeltaplanError for invalid input; a plan that
    breaks limits (or, with ``--strict``, needs a given value lowered) comes back with
    ``report.ok`` False and its violations."""
    segments = build_segments(points, settings or PlanSettings(), robot)
    planned = plan_segments(segments, robot, check)
    return PlanResult(planned.plan, planned.task, planned.joint, planned.report)


#: the former name, kept for the callers of earlier versions
plan_points = plan
