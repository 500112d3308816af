"""The segmenter as a service: PlanRequest -> Segments (or Error)."""
from __future__ import annotations

from shared.config import RobotConfig
from shared.limits import PLAN_LIMITS, check_points, leaves_speeds_blank
from shared.plan_messages import PlanRequest, Segments
from shared.segmenting import build_segments

NAME, INPUT, OUTPUT = "segmenter", "request", "segments"


def handle(msg: PlanRequest, robot: RobotConfig) -> Segments:
    """The segments of a request; too many points are refused before the points are even read
    (build_segments checks the rest of shared.limits)."""
    check_points(len(msg.points), leaves_speeds_blank(msg.points))
    return Segments.of(build_segments(msg.table(), msg.settings, robot))


def is_large(msg: PlanRequest) -> bool:
    """A large run (the stage's large lane, shared.service): over ``large_points`` points."""
    return len(msg.points) > PLAN_LIMITS.large_points
