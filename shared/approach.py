"""The approach move: from the robot's current joints to a program's first sample, as a joint move.

:func:`approach_points` makes the two-point program ``current -> start`` whose second point is a
``ptp`` move; it plans like any points table (the in-process pipeline, or a ``PlanRequest`` on
the bus), so the approach is a synchronised jerk-limited joint move whose TCP path is checked
against the work zone and every limit like any other.  Pure: forward and inverse kinematics
only.  Units: rad, m.
"""
from __future__ import annotations

import numpy as np

from shared import kinematics as kin
from shared.config import RobotConfig
from shared.errors import InputError
from shared.points import MoveKind, Point, PointTable

__all__ = ["approach_points", "AT_TARGET", "CURRENT", "START"]

#: rad: joints this close to the target on every axis need no approach move
AT_TARGET = 1e-9
#: rad: the IK of the current pose must give back the current joints within this (the IK's
#: elbow-out root; another one is not a pose the planner can start from)
SAME_BRANCH = 1e-7
CURRENT, START = "current", "start"


def _pose(q: np.ndarray, robot: RobotConfig, what: str) -> np.ndarray:
    """TCP (3,) [m] of the joints q (5,): InputError naming ``what`` for joints the FK cannot
    solve or whose IK is another root."""
    fk = kin.forward(q[None, :], robot, strict=False)
    back = kin.inverse(fk.tcp, q[None, 3:], robot, strict=False)
    if not (fk.ok[0] and back.ok[0]) or float(np.abs(back.q[0, :3] - q[:3]).max()) > SAME_BRANCH:
        raise InputError(f"approach: the {what} joints {np.round(q, 6).tolist()} rad are singular, out of reach "
                         "or not the planner's (elbow-out) pose of their TCP")
    return fk.tcp[0]


def approach_points(current: np.ndarray, first: np.ndarray, robot: RobotConfig) -> PointTable | None:
    """The program ``current -> start`` (``start`` a ``ptp`` move) from the joints ``current``
    (5,) [rad] to the joints ``first`` (5,) [rad] of a program's first sample (its
    ``JointTrajectory.q[0]``); None when every joint is within AT_TARGET already.  The points
    are the FK of the joints with q4, q5 as they are; no limits line (the TCP limits are the
    planner's settings, else the robot's).  InputError for joints that are not 5 finite numbers,
    or out of reach."""
    q0 = np.asarray(current, dtype=float).reshape(-1)
    q1 = np.asarray(first, dtype=float).reshape(-1)
    for q, what in ((q0, "current"), (q1, "first")):
        if q.shape != (5,) or not np.all(np.isfinite(q)):
            raise InputError(f"approach: the {what} joints must be 5 finite numbers [rad], got {q.tolist()!r:.80}")
    if float(np.abs(q1 - q0).max()) <= AT_TARGET:
        return None
    a, b = _pose(q0, robot, "current"), _pose(q1, robot, "first")
    points = (Point(name=CURRENT, x=float(a[0]), y=float(a[1]), z=float(a[2]), q4=float(q0[3]), q5=float(q0[4])),
              Point(name=START, x=float(b[0]), y=float(b[1]), z=float(b[2]), q4=float(q1[3]), q5=float(q1[4]),
                    move=MoveKind.PTP))
    return PointTable(points, "approach")
