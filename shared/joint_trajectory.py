"""The joint and machine trajectory: the kinematics stage's output, the PLC gateway's input.

``JointTrajectory`` *is* the ``Joint`` message (``deltaplan.Joint/1``).  Made by
``shared.trajectory_check.check``; read by the gateway, the console and the client.  Its
construction check (on decode and in process alike) refuses NaN / inf and arrays whose sample
counts differ.
"""
from __future__ import annotations

from typing import Annotated

import numpy as np

from shared.envelope import Message, message
from shared.schema import Array


@message("Joint", 1, kind="joint")
class JointTrajectory(Message):
    """Joint and machine trajectory, N samples, the ``Joint`` message.

    t (N,) [s]; segment (N,) int; q, dq, ddq, dddq (N, 5) joints q1..q5 [rad, rad/s, rad/s^2,
    rad/s^3]; m, dm (N, 5) machine positions and velocities (units of the robot's machine map);
    e (N, 3) point E [m].
    """

    t: Annotated[np.ndarray, Array("<f8", ("N",))]
    segment: Annotated[np.ndarray, Array("<i8", ("N",))]
    q: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    dq: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    ddq: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    dddq: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    m: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    dm: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    e: Annotated[np.ndarray, Array("<f8", ("N", 3))]
