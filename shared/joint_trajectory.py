"""The joint and machine trajectory: the kinematics stage's output, the PLC gateway's input.

Made by ``shared.trajectory_check.check``; read by the gateway, the console, the client and
the wire adapters.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class JointTrajectory:
    """Joint and machine trajectory, N samples.

    t (N,) [s]; segment (N,) int; q, dq, ddq, dddq (N, 5) joints q1..q5 [rad, rad/s, rad/s^2,
    rad/s^3]; m, dm (N, 5) machine positions and velocities (units of the robot's machine map);
    e (N, 3) point E [m].
    """

    t: np.ndarray
    segment: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    dddq: np.ndarray
    m: np.ndarray
    dm: np.ndarray
    e: np.ndarray
