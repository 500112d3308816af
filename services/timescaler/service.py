"""The timescaler as a service: Segments -> Task (or Error).

The planning loop (``services.timescaler.planning``) needs the whole-plan check; this adapter,
the stage's composition root, hands it the kinematics stage's ``check`` (the core modules of the
timescaler import no other stage).  The kinematics service checks the Task again and makes the
report, which carries the adjustments and the limits' meaning from the Task's ``extra``.
"""
from __future__ import annotations

from shared.config import RobotConfig
from shared.plan_messages import Segments, Task

from services.kinematics.core import check
from services.segmenter.wire import segments_from_message
from services.timescaler.planning import plan_segments
from services.timescaler.wire import task_message

NAME, INPUT, OUTPUT = "timescaler", "segments", "task"


def handle(msg: Segments, robot: RobotConfig) -> Task:
    return task_message(plan_segments(segments_from_message(msg), robot, check).task)
