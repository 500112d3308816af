"""The motion law of a joint move (``ptp`` segment): one normalised S-curve for all five axes.

Phase synchronisation: every axis follows ``q = q_start + sigma(t) dq`` with one rest-to-rest
7-phase S-curve ``sigma`` from 0 to 1 (:mod:`shared.joint_move`).  Its limits are the
tightest of each axis's limits over its displacement (:func:`shared.joint_move.ptp_rates`),
so the slowest axis runs its own time-optimal profile and sets the duration, and every other
axis arrives with it at a fraction of its limits (a straight line in joint space).

The TCP limits of the segment (the arriving point's ``v_max`` / ``a_max`` / ``j_max``, else the
plan's) bound the TCP vector of a joint move like any other move: where the axis-optimal profile
would exceed one, the profile is stretched uniformly in time by the least factor k that keeps
all three (speed / k, acceleration / k^2, jerk / k^3: ``SCurve.scaled``), measured on a grid of
``GRID`` points over the move (``MARGIN`` below each limit, for the samples between).
"""
from __future__ import annotations

import math

import numpy as np

from shared.config import RobotConfig
from shared.errors import SegmentError
from shared.joint_move import JointMove, ptp_rates
from shared.segments import Segment

from services.timescaler.scurve import SCurve, plan_scurve

__all__ = ["ptp_profile", "ptp_law", "GRID", "MARGIN"]

#: points of the grid on which the TCP's peaks of a joint move are measured
GRID = 2001
#: the stretched profile keeps the TCP peaks this share below the segment's limits
MARGIN = 1e-3


def ptp_profile(move: JointMove, robot: RobotConfig, name: str) -> SCurve:
    """The axis-time-optimal normalised profile (length 1) of ``move``; SegmentError naming the
    segment when no axis moves (the two poses have the same joints)."""
    v, a, j = ptp_rates(move.delta, robot)
    if not math.isfinite(v):
        raise SegmentError(name, "the joints do not move (the two points are the same pose)")
    return plan_scurve(1.0, 0.0, 0.0, v, a, j, name=name)


def tcp_peaks(move: JointMove, law: SCurve, robot: RobotConfig, n: int = GRID) -> tuple[float, float, float, bool]:
    """Peak TCP speed, acceleration and jerk [m/s, m/s^2, m/s^3] of ``move`` along ``law`` on
    ``n`` evenly spaced times, and whether some of them has no FK / IK solution."""
    t = np.linspace(0.0, law.duration, n)
    s, sd, sdd, sddd = law.evaluate(t)
    (_, vel, acc, jerk), _, bad = move.motion(s, sd, sdd, sddd, robot)
    ok = ~bad
    if not ok.any():
        return 0.0, 0.0, 0.0, True
    peaks = [float(np.sqrt((x[ok] ** 2).sum(axis=1)).max()) for x in (vel, acc, jerk)]
    return peaks[0], peaks[1], peaks[2], bool(bad.any())


def ptp_law(seg: Segment, robot: RobotConfig) -> SCurve:
    """The law of a ``ptp`` segment: :func:`ptp_profile`, stretched where the TCP limits of the
    segment need it (module docstring).  SegmentError naming the segment when a pose on the
    way has no FK solution (or one whose IK is another root)."""
    move = seg.geometry
    assert isinstance(move, JointMove)
    law = ptp_profile(move, robot, seg.name)
    v, a, j, bad = tcp_peaks(move, law, robot)
    if bad:
        raise SegmentError(seg.name, "the joint move passes through a pose the kinematics cannot solve "
                           "(out of reach or singular): add a point between its ends", index=seg.index)
    cap = 1.0 - MARGIN
    k = max(1.0, v / (seg.v_max * cap), math.sqrt(a / (seg.a_max * cap)), (j / (seg.j_max * cap)) ** (1.0 / 3.0))
    return law if k == 1.0 else law.scaled(law.duration * k)
