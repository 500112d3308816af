"""The gate: the gateway's own check of a joint trajectory just before it goes to the PLC.

It recomputes, it never trusts.  Nothing of the ``Joint`` message is taken on its word except
the joint positions ``q``; everything else must follow from them:

1. the joint positions are inside the robot's box (:func:`joint_position_violations`);
2. the stated velocity, acceleration and jerk columns (axis space: A5 on its coupled shaft) are
   within the robot's limits;
3. **the velocity, acceleration and jerk derived from q itself** by finite differences at the
   cycle are within the limits, with the slack :func:`derived_slack` documents;
4. the stated velocity and acceleration agree with the derived ones within
   :func:`agreement_tolerance` (the jerk is held by checks 2 and 3 alone: it may switch between
   two samples, so no tighter agreement than two limits holds, and checks 2 and 3 give that);
5. the machine coordinates ``m``, ``dm`` are the machine map of ``q``, ``dq``;
6. no machine coordinate steps further in one cycle than the PLC's machine velocity limit
   allows (:func:`shared.plc_interface.machine_limits`);

and, with the PLC's actual position, :func:`start_problem`: the first sample is where the robot
is.  The limits are the robot config's (``shared.config.RobotConfig``), the checks those of
``services.kinematics.checks`` with the gate's tolerances.

Why differences bound a good trajectory: the first difference ``(q[k+1] - q[k]) / dt`` is the
mean of q' over the cycle, the second difference the mean of q'' under a hat kernel over two
cycles, the third the mean of q''' under a quadratic B-spline over three: positive kernels of
unit weight, so each is at most the largest |derivative| in its window.  The kinematics stage
checks the derivatives at the samples; between samples a derivative can exceed its sampled
values by at most the next derivative's limit times half a cycle (``slack``).  A trajectory whose
jerk respects its limit is therefore never refused, and a position step the columns do not
show is: 2 mrad in one cycle is 2000 rad/s^2, against a limit of 20.

Shapes: (N, 5) sample-major, joints q1..q5 [rad] (derivatives [rad/s^r]), machine units as
``robot.machine``.  Pure numpy, vectorised; about 5 passes over the trajectory per order.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from shared.config import RobotConfig
from shared.errors import DeltaplanError
from shared.joint_trajectory import JointTrajectory
from shared.kinematics import axis_space
from shared.machine import to_machine
from shared.plc_interface import machine_limits

from services.kinematics.checks import (AXIS_NAMES, JOINT_DERIVATIVE_CHECKS, joint_derivative_checks,
                                        joint_position_violations)

#: the gate lets a stated column pass up to limit * (1 + GATE_TOL): looser than the kinematics
#: stage's (1e-9), so it never refuses what the stage passed by rounding alone
GATE_TOL = 1e-6
#: the relative slack of the jerk derived from q (its kernel spans three cycles, and the joint
#: jerk varies smoothly between samples inside a motion phase)
JERK_SLACK = 1e-2
#: agreement of a stated column with the derived one: this many times the bound a trajectory
#: inside its jerk limit keeps (see :func:`agreement_tolerance`)
AGREEMENT_FACTOR = 2.0
#: the default tolerance of the first-sample rule [machine units]: 0.05 motor-side degrees is
#: 16 urad on an arm joint (gear 55)
START_TOLERANCE = 0.05

_WORDS = {check: (word, unit) for check, word, unit, _attr in JOINT_DERIVATIVE_CHECKS}
#: stencil of each order's difference: (first sample, last sample) relative to its index
_STENCIL = {"joint_velocity": (0, 1), "joint_acceleration": (0, 2), "joint_jerk": (0, 3)}


class GateCode(str, enum.Enum):
    """Why the gate refuses a trajectory."""

    limits = "limits"               # a limit is broken (stated or derived)
    inconsistent = "inconsistent"   # a column does not belong to q
    start = "start"                 # the first sample is not where the robot is


class GateError(DeltaplanError):
    """The gate refuses a trajectory: ``code`` (:class:`GateCode` value), the ``check``
    (``derived_acceleration``, ``agreement_velocity``, ``machine_step``, ``first_sample``, ...),
    the ``axis`` (``a1``..``a5``), the samples of the finite-difference stencil
    (``first``..``last``; equal for a per-sample check), the offending ``value`` and the
    ``limit`` (or tolerance) in ``unit``."""

    exit_code = 3

    def __init__(self, code: GateCode, check: str, axis: str, first: int, last: int,
                 value: float, limit: float, unit: str, message: str) -> None:
        super().__init__(message, check=check, axis=axis, sample=first, last=last, value=value,
                         limit=limit, unit=unit)
        self.code = code.value
        self.check, self.axis, self.first, self.last = check, axis, first, last
        self.sample = first
        self.value, self.limit, self.unit = value, limit, unit


def derived_slack(robot: RobotConfig, cycle: float) -> dict[str, np.ndarray]:
    """How far above its limit a derived value of a good trajectory may lie, per check (5,) in
    the check's unit: velocity ``a_max * cycle / 2``, acceleration ``j_max * cycle / 2``, jerk
    ``JERK_SLACK * j_max``."""
    return {"joint_velocity": robot.acceleration_max * cycle / 2,
            "joint_acceleration": robot.jerk_max * cycle / 2,
            "joint_jerk": JERK_SLACK * robot.jerk_max}


def agreement_tolerance(robot: RobotConfig, cycle: float) -> dict[str, np.ndarray]:
    """Largest |stated - derived| accepted, per check (5,) in the check's unit: AGREEMENT_FACTOR
    times the bound a trajectory inside its jerk limit J keeps.

    - velocity: the first difference against the mean of the two stated velocities (the
      trapezoid rule): ``J cycle^2 / 12`` (3.3e-5 rad/s on the arms);
    - acceleration: the second difference against the stated acceleration at its centre
      (|q''(t) - q''(k)| <= J |t - k| under the hat kernel): ``J cycle / 3`` (0.13 rad/s^2).

    The jerk has no agreement check: a jerk may switch between two samples, so its column and
    the third difference may differ by up to 2 J, which the two limit checks already allow."""
    j = robot.jerk_max
    return {"joint_velocity": AGREEMENT_FACTOR * j * cycle ** 2 / 12,
            "joint_acceleration": AGREEMENT_FACTOR * j * cycle / 3}


def _derived(qa: np.ndarray, cycle: float) -> dict[str, np.ndarray]:
    """Differences of the axis-space positions qa (N, 5): velocity (N-1, 5) between samples,
    acceleration (N-2, 5) centred on samples 1..N-2, jerk (N-3, 5) between samples 1..N-2."""
    v = np.diff(qa, axis=0)
    v /= cycle
    a = np.diff(v, axis=0)
    a /= cycle
    j = np.diff(a, axis=0)
    j /= cycle
    return {"joint_velocity": v, "joint_acceleration": a, "joint_jerk": j}


def _stated(x: np.ndarray, check: str) -> np.ndarray:
    """The stated column (N, 5) at the points of the derived one of ``check`` (velocity or
    acceleration)."""
    if check == "joint_velocity":
        return 0.5 * (x[:-1] + x[1:])
    return x[1:-1]


def _first(mask: np.ndarray) -> tuple[int, int]:
    k, j = np.argwhere(mask)[0]
    return int(k), int(j)


def _label(j: int, word: str) -> str:
    return f"A{j + 1}{' shaft' if j == 4 else ''} {word}"


def trajectory_problem(joint: JointTrajectory, robot: RobotConfig, cycle: float) -> GateError | None:
    """Checks 1-6 of the module docstring on a finite trajectory of consistent shapes (the
    caller checks shapes, finiteness and the spacing of t); the first refusal, or None."""
    q = np.asarray(joint.q, dtype=float)
    n = q.shape[0]
    one = np.zeros(n, dtype=np.int64)
    t = np.arange(n) * cycle
    names = ["the trajectory"]
    found = joint_position_violations(q, robot, one, t, names, np.ones(n, dtype=bool))
    if found:
        v = found[0]
        j = AXIS_NAMES.index(v.axis)
        return GateError(GateCode.limits, "position", v.axis, v.sample, v.sample, v.value, v.limit, "rad",
                         f"q{j + 1} = {v.value:.6g} rad at sample {v.sample} is outside the robot's "
                         f"range [{robot.position_min[j]:.6g}, {robot.position_max[j]:.6g}] rad")
    stated = {check: axis_space(np.asarray(x, dtype=float), robot) for check, x in
              (("joint_velocity", joint.dq), ("joint_acceleration", joint.ddq), ("joint_jerk", joint.dddq))}
    found, _ = joint_derivative_checks(stated, robot, one, t, names, None, rel_tol=GATE_TOL)
    if found:
        v = found[0]
        word, unit = _WORDS[v.check]
        j = AXIS_NAMES.index(v.axis)
        return GateError(GateCode.limits, f"stated_{word}", v.axis, v.sample, v.sample, v.value, v.limit, unit,
                         f"{_label(j, word)} {abs(v.value):.6g} {unit} at sample {v.sample} exceeds its "
                         f"limit {v.limit:.6g} {unit} although the report says ok")
    if n >= 4:
        derived = _derived(axis_space(q, robot), cycle)
        for check, d in derived.items():
            m = d.shape[0]
            found, _ = joint_derivative_checks({check: d}, robot, one[:m], t[:m], names, None,
                                               rel_tol=GATE_TOL, abs_tol=derived_slack(robot, cycle))
            if found:
                v = found[0]
                word, unit = _WORDS[check]
                j = AXIS_NAMES.index(v.axis)
                lo, hi = (v.sample + s for s in _STENCIL[check])
                return GateError(GateCode.limits, f"derived_{word}", v.axis, lo, hi, v.value, v.limit, unit,
                                 f"{_label(j, word)} {abs(v.value):.6g} {unit} derived from the joint "
                                 f"positions of samples {lo}..{hi} exceeds its limit {v.limit:.6g} {unit}")
        tol = agreement_tolerance(robot, cycle)
        for check, t_c in tol.items():
            d = derived[check]
            off = np.abs(_stated(stated[check], check) - d)
            bad = off > tol[check]
            if bad.any():
                k, j = _first(bad)
                word, unit = _WORDS[check]
                lo, hi = (k + s for s in _STENCIL[check])
                return GateError(GateCode.inconsistent, f"agreement_{word}", AXIS_NAMES[j], lo, hi,
                                 float(off[k, j]), float(t_c[j]), unit,
                                 f"the stated {_label(j, word)} at samples {lo}..{hi} is "
                                 f"{off[k, j]:.6g} {unit} off the one derived from the joint positions "
                                 f"(tolerance {t_c[j]:.6g} {unit}): the columns do not belong to q")
    m_want, dm_want = to_machine(q, robot, np.asarray(joint.dq, dtype=float))
    m_got, dm_got = np.asarray(joint.m, dtype=float), np.asarray(joint.dm, dtype=float)
    for label, want, got in (("position", m_want, m_got), ("velocity", dm_want, dm_got)):
        bad = np.abs(got - want) > 1e-9 * (1.0 + np.abs(want))
        if bad.any():
            k, j = _first(bad)
            return GateError(GateCode.inconsistent, f"machine_{label}", AXIS_NAMES[j], k, k,
                             float(got[k, j]), float(want[k, j]), robot.machine[j].unit,
                             f"machine {label} m{j + 1} = {got[k, j]:.9g} at sample {k} is not the "
                             f"machine map of the joints ({want[k, j]:.9g})")
    if n >= 2:
        lim = machine_limits(robot)
        vmax, amax = np.asarray(lim.velocity_max), np.asarray(lim.acceleration_max)
        step_max = (vmax * (1.0 + GATE_TOL) + amax * cycle / 2) * cycle     # (5,) per cycle
        step = np.abs(np.diff(m_got, axis=0))
        bad = step > step_max
        if bad.any():
            k, j = _first(bad)
            unit = robot.machine[j].unit
            return GateError(GateCode.limits, "machine_step", AXIS_NAMES[j], k, k + 1, float(step[k, j]),
                             float(step_max[j]), unit,
                             f"machine coordinate m{j + 1} steps {step[k, j]:.6g} {unit} from sample {k} "
                             f"to {k + 1}, more than the {step_max[j]:.6g} {unit} per cycle its velocity "
                             f"limit {vmax[j]:.6g} {unit}/s allows")
    return None


def start_problem(first: np.ndarray, actual: np.ndarray, robot: RobotConfig,
                  tolerance: float = START_TOLERANCE) -> GateError | None:
    """The first-sample rule: machine positions ``first`` (5,) of sample 0 must equal the PLC's
    actual machine positions ``actual`` (5,) within ``tolerance`` [machine units] on every axis;
    the refusal names the axis furthest off and the distance."""
    first = np.asarray(first, dtype=float).ravel()
    actual = np.asarray(actual, dtype=float).ravel()
    if actual.shape != (5,) or not np.isfinite(actual).all():
        return GateError(GateCode.start, "first_sample", "", 0, 0, float("nan"), tolerance, "",
                         f"the PLC reports no valid actual position ({actual.tolist()}): the first "
                         f"sample cannot be checked")
    off = np.abs(first - actual)
    j = int(np.argmax(off))
    if off[j] <= tolerance:
        return None
    unit = robot.machine[j].unit
    return GateError(GateCode.start, "first_sample", AXIS_NAMES[j], 0, 0, float(off[j]), tolerance, unit,
                     f"the first sample is not where the robot is: A{j + 1} is {off[j]:.6g} {unit} away "
                     f"(robot at {actual[j]:.6g} {unit}, first sample at {first[j]:.6g} {unit}; "
                     f"tolerance {tolerance:g} {unit})")
