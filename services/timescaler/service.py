"""The timescaler as a service: Segments -> Task (or Error)."""
from __future__ import annotations

from shared.config import RobotConfig
from shared.limits import PLAN_LIMITS
from shared.plan_messages import Segments, Task

from services.segmenter.wire import segments_from_message
from services.timescaler.core import time_scale
from services.timescaler.wire import task_message

NAME, INPUT, OUTPUT = "timescaler", "segments", "task"


def handle(msg: Segments, robot: RobotConfig) -> Task:
    return task_message(time_scale(segments_from_message(msg), robot))


def is_large(msg: Segments) -> bool:
    """A large run (the stage's large lane, shared.service): over two segments a point of
    ``large_points``, or with --fastest of ``large_fastest_points`` (its optimisation costs
    about 80 ms a blend)."""
    segments, settings = msg.plan.get("segments"), msg.plan.get("settings")
    n = len(segments) if isinstance(segments, list) else 0
    fastest = isinstance(settings, dict) and settings.get("fastest") is True
    return n > 2 * PLAN_LIMITS.large_points or (fastest and n > 2 * PLAN_LIMITS.large_fastest_points)
