"""The check of a TCP trajectory: joint and machine trajectory plus the check report.

The kinematics stage (services.kinematics.service) runs it on every Task; the timescaler's
planning loop and the in-process pipeline call it too, so it lives in shared/.

Inverse kinematics of every sample with velocities, accelerations and jerks (analytic Jacobian
and its derivatives), then the checks: reachability and singularity, the work zone of point E,
joint position limits, joint velocity / acceleration / jerk limits (A5 on the coupled shaft), and
the TCP speed, acceleration (the whole vector: tangential and normal v^2 * kappa) and jerk against
the segment's limits.  The violations come root cause first (reach, work zone, joint positions,
then the derivatives); the joint rates over a stretch out of reach are summarised in one
``not_evaluated`` line each (shared.checks).  Finally the machine coordinates for the PLC.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from shared import kinematics as kin
from shared import machine
from shared.checks import (
    AXIS_NAMES,
    Cause,
    LimitScratch,
    by_cause,
    cause_of,
    joint_derivative_checks,
    joint_position_violations,
    limit_check,
    unreachable_stretches,
    workzone_violations,
)
from shared.config import RobotConfig
from shared.errors import KinematicsError
from shared.joint_trajectory import JointTrajectory
from shared.report import CheckName, Peak, Report, Violation
from shared.trajectory import LimitsMeaning, TcpTrajectory
from shared.worker import beside, settle

if TYPE_CHECKING:
    from shared.worker import Piece

MAX_VIOLATIONS = 200
_JOINT_RATES = (CheckName.JOINT_VELOCITY, CheckName.JOINT_ACCELERATION, CheckName.JOINT_JERK)


def _check_finite(t: np.ndarray, arrays: tuple[tuple[str, np.ndarray], ...]) -> None:
    """KinematicsError when a machine value is not finite (joint velocities so large that the
    map's scaling overflows) never reach the PLC or a file as NaN or inf.  One pass over each
    array in the common case."""
    for name, arr in arrays:
        with np.errstate(over="ignore", invalid="ignore"):
            total = arr.sum()                     # finite iff every entry is (or it overflowed)
        if np.isfinite(total) or np.isfinite(arr).all():
            continue
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        if bad.size:
            raise KinematicsError(f"{name} is not finite at {bad.size} samples (the first at t = "
                                  f"{float(t[bad[0]]):.6g} s): the TCP samples are too large to compute with",
                                  indices=bad, reason="overflow")


def strict_violations(task: TcpTrajectory) -> list[Violation]:
    """With ``--strict`` every value the planner would have lowered is a violation (check
    ``strict``), at the start of its segment: ``value`` the given value, ``limit`` the highest
    that keeps every limit."""
    out = []
    starts = {s.index: s.t_start for s in task.segments}
    for adj in task.adjustments:
        t0 = starts.get(adj.segment_index, 0.0)
        k = int(min(max(round(t0 / task.cycle), 0), max(task.samples - 1, 0)))
        out.append(Violation(check=CheckName.STRICT, segment=adj.segment, segment_index=adj.segment_index, sample=k,
                             t=float(t0), axis="tcp", value=adj.given, limit=adj.used,
                             message=f"{adj.message}: --strict keeps the given value, which breaks {adj.reason}"))
    return out


def _norm3(x: np.ndarray) -> np.ndarray:
    """Row norms of (N, 3) [same unit] -> (N,); elementwise (faster than a reduction over 3)."""
    return np.sqrt(x[:, 0] ** 2 + x[:, 1] ** 2 + x[:, 2] ** 2)


def tcp_limit_table(task: TcpTrajectory, robot: RobotConfig) -> np.ndarray:
    """(S, 3): the TCP speed [m/s], acceleration [m/s^2] and jerk [m/s^3] limit each of the S
    segments of ``task`` is checked against (row k of segment index k): the segment's ``v_max``,
    ``a_max``, ``j_max``; with ``--path-limits`` (``LimitsMeaning.PATH``) the segments' a / j
    bound the motion along the path (their laws keep them by construction) and the whole vector
    is checked against the robot's own TCP acceleration and jerk."""
    table = np.array([[s.v_max, s.a_max, s.j_max] for s in task.segments], dtype=np.float64).reshape(-1, 3)
    if task.limits == LimitsMeaning.PATH:
        table[:, 1] = robot.tcp.acceleration
        table[:, 2] = robot.tcp.jerk
    return table


def check(task: TcpTrajectory, robot: RobotConfig) -> tuple[JointTrajectory, Report]:
    """IK of every sample (of the TCP of the task's tool), every check, machine coordinates.  The
    joint limits are the robot's, or the session's lower axis limits the task carries
    (``task.axis_v_max`` ...; LimitError for one above the robot's: nothing beyond the robot
    reaches the PLC)."""
    robot = task.axis_settings().axes_of(robot.with_tool(task.tool))
    t = task.t
    ik = kin.inverse(task.pos, task.q45, robot, vel=task.vel, dq45=task.dq45, acc=task.acc, ddq45=task.ddq45,
                     jerk=task.jerk, dddq45=task.dddq45, strict=False)
    dq, ddq, dddq, nonfinite = ik.dq, ik.ddq, ik.dddq, ik.nonfinite
    # given vel, acc and jerk (and strict=False), inverse returns every one of these
    assert dq is not None and ddq is not None and dddq is not None and nonfinite is not None
    if nonfinite.any():
        bad = np.flatnonzero(nonfinite)
        raise KinematicsError(f"q, dq, ddq or dddq is not finite at {bad.size} samples (the first at t = "
                              f"{float(t[bad[0]]):.6g} s): the TCP samples are too large to compute with",
                              indices=bad, reason="overflow")
    # the machine map needs only q and dq: in the worker thread while the checks run (shared.worker)
    mapped = beside(machine.to_machine, ik.q, robot, dq)
    try:
        joint, report = _checked(task, robot, ik, mapped)
    except BaseException:
        settle(mapped)                          # the worker is done before the arrays go
        raise
    return joint, report


def _checked(task: TcpTrajectory, robot: RobotConfig, ik: kin.IKResult,
             mapped: Piece | None) -> tuple[JointTrajectory, Report]:
    """The checks of :func:`check` after the IK; ``mapped``: the machine map being computed
    beside them (None: computed here)."""
    t, seg = task.t, task.segment
    names = [s.name for s in task.segments]
    dq, ddq, dddq = ik.dq, ik.ddq, ik.dddq
    assert dq is not None and ddq is not None and dddq is not None
    valid = ik.ok
    violations: list[Violation] = []
    for mask, check_name, msg in ((ik.unreachable, CheckName.REACH, "the pose is out of the robot's reach"),
                                  (ik.singular & ~ik.unreachable, CheckName.SINGULAR, "the pose is singular")):
        idx = np.flatnonzero(mask)
        if not idx.size:
            continue
        segs = seg[idx]
        for s in np.unique(segs):
            k = int(idx[segs == s][0])
            p = task.pos[k]
            violations.append(Violation(check=check_name, segment=names[int(s)], segment_index=int(s), sample=k,
                                        t=float(t[k]), axis="tcp", value=1.0, limit=0.0,
                                        message=f"{msg} at ({p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}) m in {names[int(s)]} "
                                        f"at t = {float(t[k]):.3f} s ({int((segs == s).sum())} samples)"))
    violations += workzone_violations(ik.e, robot.workzone, seg, t, names, valid)
    violations += joint_position_violations(ik.q, robot, seg, t, names, valid)
    all_valid = None if valid.all() else valid
    rates_valid = all_valid                     # where the joint derivatives are checked
    if all_valid is not None:
        # out of reach: the rates near and over the stretch are summarised, not listed
        stretch, found = unreachable_stretches(
            ~valid, {c: [x[:, 0], x[:, 1], x[:, 2], x[:, 3], kin.shaft_v5(x[:, 3], x[:, 4], robot)]
                     for c, x in zip(_JOINT_RATES,
                                     (dq, ddq, dddq))}, robot, seg, t, names)
        rates_valid = valid & ~stretch
        violations += found
    work = LimitScratch(t.shape[0])             # reused by all 18 magnitude checks
    # axis space without (N, 5) copies: columns a1..a4 as they are, the A5 shaft v5 computed
    # (into one reused array, order by order)
    shaft = np.empty(t.shape[0])
    joint_peaks: dict[str, dict[str, Peak]] = {}
    for check_name, x in zip(_JOINT_RATES, (dq, ddq, dddq)):
        cols = [x[:, 0], x[:, 1], x[:, 2], x[:, 3], kin.shaft_v5(x[:, 3], x[:, 4], robot, out=shaft)]
        found, order_peaks = joint_derivative_checks({check_name: cols}, robot, seg, t, names, rates_valid, work)
        violations += found
        joint_peaks.update(order_peaks)
    table = tcp_limit_table(task, robot)
    limits = [table[seg, 0], table[seg, 1], table[seg, 2]]
    peaks: dict[str, Peak] = {}
    for (check_name, unit, what), x, lim in zip(((CheckName.TCP_VELOCITY, "m/s", "TCP speed"),
                                                 (CheckName.TCP_ACCELERATION, "m/s^2", "TCP acceleration"),
                                                 (CheckName.TCP_JERK, "m/s^3", "TCP jerk")),
                                                (task.vel, task.acc, task.jerk), limits):
        found, peaks[check_name] = limit_check(check_name, "tcp", _norm3(x), lim, seg, t, names, unit, what,
                                               all_valid, mask_violations=False, work=work)
        violations += found
    violations = by_cause(violations)           # root causes first
    if task.strict and task.adjustments:
        # --strict: the values it kept, after the root causes (reach, work zone, axis ranges),
        # before the derivative limits they break
        at = next((i for i, v in enumerate(violations) if cause_of(v.check) is Cause.DERIVATIVE), len(violations))
        violations[at:at] = strict_violations(task)
    for ax in AXIS_NAMES:
        for check_name in _JOINT_RATES:
            peaks[f"{ax}_{check_name[6:]}"] = joint_peaks[check_name][ax]
    m, dm = mapped.result() if mapped is not None else machine.to_machine(ik.q, robot, dq=dq)
    assert dm is not None  # given dq
    _check_finite(t, (("m", m), ("dm", dm)))      # the IK's own values are finite (nonfinite above)
    joint = JointTrajectory(t=t, segment=seg, q=ik.q, dq=dq, ddq=ddq, dddq=dddq, m=m, dm=dm, e=ik.e)
    lower = task.time_optimal_bound
    ratio = task.duration / lower if lower else None
    report = Report(ok=not violations, robot=robot.name, duration=task.duration, cycle=task.cycle,
                    samples=task.samples, segments=task.segments, violations=violations[:MAX_VIOLATIONS],
                    peaks=peaks, violation_count=len(violations), time_optimal_bound=lower,
                    bound_ratio=ratio, adjustments=task.adjustments, limits=task.limits)
    return joint, report
