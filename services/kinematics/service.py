"""The kinematics stage as a service: Task -> Joint + Report (or Error)."""
from __future__ import annotations

from shared.config import RobotConfig
from shared.envelope import Message
from shared.limits import PLAN_LIMITS, check_count
from shared.plan_messages import Task
from shared.trajectory_check import check

NAME, INPUT, OUTPUT = "kinematics", "task", None


def handle(msg: Task, robot: RobotConfig) -> list[Message]:
    """Publishes the joint trajectory first, then the report that ends the planning of a run.
    A task of more than ``max_samples`` samples is refused before the work (shared.limits)."""
    check_count("samples", len(msg.t), "max_samples", PLAN_LIMITS.max_samples,
                ": plan it in parts")
    joint, report = check(msg, robot)    # Task is the trajectory type: checked at its decoding
    return [joint, report]


def is_large(msg: Task) -> bool:
    """A large run (the stage's large lane, shared.service): over ``large_samples`` samples
    (decoding a Task is cheap: its arrays are views of the payload, so no byte rule)."""
    return len(msg.t) > PLAN_LIMITS.large_samples
