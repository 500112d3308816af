"""The kinematics stage as a service: Task -> Joint + Report, TaskWindow -> JointWindow (or
Error)."""
from __future__ import annotations

from shared.config import RobotConfig
from shared.envelope import Message
from shared.errors import WindowError
from shared.limits import PLAN_LIMITS, check_count
from shared.plan_messages import Task
from shared.stream_messages import JointWindow, TaskWindow
from shared.trajectory_check import check

NAME, INPUT, OUTPUT = "kinematics", "task", None
#: the streamed run's windows, through the same lanes (one worker: in order)
ALSO = ("task_window",)


def handle(msg: Task | TaskWindow, robot: RobotConfig) -> list[Message]:
    """Publishes the joint trajectory first, then the report that ends the planning of a run.
    A task of more than ``max_samples`` samples is refused before the work (shared.limits).
    A task window is checked like a Task (:func:`handle_window`)."""
    if isinstance(msg, TaskWindow):
        return [handle_window(msg, robot)]
    check_count("samples", len(msg.t), "max_samples", PLAN_LIMITS.max_samples,
                ": plan it in parts")
    joint, report = check(msg, robot)    # Task is the trajectory type: checked at its decoding
    return [joint, report]


def handle_window(msg: TaskWindow, robot: RobotConfig) -> JointWindow:
    """The joint window of a task window, checked as a whole plan (IK of every sample, every
    limit); a window whose check is not ok is a :class:`~shared.errors.WindowError` naming the
    window, its time span, the check, the segment (its index in the stream), value and limit:
    the run's Error, on which the gateway stops the stream along the path."""
    task = msg.task
    check_count("samples", len(task.t), "max_samples", PLAN_LIMITS.max_samples, ": a window")
    joint, report = check(task, robot)
    if not report.ok:
        raise WindowError.of(f"window {msg.index}", float(task.t[0]), float(task.t[-1]), report.violations[0],
                             window=msg.index, index_offset=msg.segment_offset)
    return JointWindow(index=msg.index, offset=msg.offset, stop=msg.stop, last=msg.last, joint=joint,
                       report=report)


def is_large(msg: Task | TaskWindow) -> bool:
    """A large run (the stage's large lane, shared.service): over ``large_samples`` samples
    (decoding a Task is cheap: its arrays are views of the payload, so no byte rule).  A window
    is never large: the windows of a run stay in order on the small lane."""
    return isinstance(msg, Task) and len(msg.t) > PLAN_LIMITS.large_samples
