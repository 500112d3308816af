"""The timescaler as a service: Segments -> Task (or Error).

The planning loop (``services.timescaler.planning``) needs the whole-plan check; this adapter,
the stage's composition root, hands it the kinematics stage's ``check`` (the core modules of the
timescaler import no other stage).  The kinematics service checks the Task again and makes the
report, which carries the adjustments and the limits' meaning from the Task.
"""
from __future__ import annotations

from shared.config import RobotConfig
from shared.limits import PLAN_LIMITS
from shared.plan_messages import Segments, Task
from shared.trajectory_check import check

from services.timescaler.planning import plan_segments

NAME, INPUT, OUTPUT = "timescaler", "segments", "task"


def handle(msg: Segments, robot: RobotConfig) -> Task:
    return plan_segments(msg.segment_plan(), robot, check).task


def is_large(msg: Segments) -> bool:
    """A large run (the stage's large lane, shared.service): over two segments a point of
    ``large_points``, or, with a speed left blank (chosen by the planning loop's optimisation,
    about 80 ms a blend), of ``large_fastest_points``."""
    n = len(msg.segments)
    free = any(not s.fixed_speed for s in msg.segments)
    return n > 2 * PLAN_LIMITS.large_points or (free and n > 2 * PLAN_LIMITS.large_fastest_points)
