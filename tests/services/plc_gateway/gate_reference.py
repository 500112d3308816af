# ruff: noqa
"""A frozen copy of the gate as it was before its fast screen (services/plc_gateway/gate.py at
c494788, the whole module verbatim below this docstring): the reference the fast gate must
agree with exactly, verdict for verdict and number for number
(tests/services/plc_gateway/test_gate_reference.py).  Do not edit it to follow the gate: it is
the truth the gate is measured against."""
from __future__ import annotations

import enum

import numpy as np

from shared.config import RobotConfig
from shared.errors import DeltaplanError
from shared.joint_trajectory import JointTrajectory
from shared.kinematics import shaft_v5
from shared.machine import machine_matrix
from shared.plc_interface import machine_limits

from shared.checks import (ABS_TOL, AXIS_NAMES, JOINT_DERIVATIVE_CHECKS, exceeds,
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


class GateScratch:
    """Six work arrays (5, n) for :func:`trajectory_problem`, reusable from one trajectory to the
    next of at most n samples.  On a long trajectory every fresh (5, N) array costs its page
    faults (8 MB at 200 000 samples, more than the arithmetic on it), so the gate computes in
    these six and nothing else of that size."""

    def __init__(self, n: int) -> None:
        self.n = int(n)
        self.bufs = tuple(np.empty((5, self.n)) for _ in range(6))

    @classmethod
    def at_least(cls, work: "GateScratch | None", n: int) -> "GateScratch":
        return work if work is not None and work.n >= n else cls(n)


def _peak(rows: np.ndarray) -> np.ndarray:
    """(5, M) -> (5,) largest |value| of each row (0 for M = 0)."""
    if rows.shape[1] == 0:
        return np.zeros(rows.shape[0])
    return np.maximum(rows.max(axis=1), -rows.min(axis=1))


def _label(j: int, word: str) -> str:
    return f"A{j + 1}{' shaft' if j == 4 else ''} {word}"


def _over(rows: np.ndarray, limit: np.ndarray, rel_tol: float, abs_tol: np.ndarray | float = ABS_TOL
          ) -> tuple[int, int] | None:
    """The first axis whose row breaks ``exceeds(value, limit, rel_tol, abs_tol)`` somewhere, and
    the worst sample of it, as (axis, index); None when every row keeps its limit."""
    peak = _peak(rows)
    over = exceeds(peak, limit, rel_tol, abs_tol)
    if not over.any():
        return None
    j = int(np.argmax(over))
    return j, int(np.argmax(np.abs(rows[j])))


def _axis_rows(x, out: np.ndarray, robot: RobotConfig) -> np.ndarray:
    """(N, 5) -> its rows in ``out`` (5, N), row 5 the A5 shaft (axis space)."""
    np.copyto(out, np.asarray(x, dtype=float).T)
    shaft_v5(out[3], out[4], robot, out=out[4])
    return out


def _machine_rows(x: np.ndarray, A: np.ndarray, b: np.ndarray | None, out: np.ndarray) -> np.ndarray:
    """The machine map ``A x + b`` of joint rows ``x`` (5, N) into ``out`` (5, N): row j is
    ``A[j, j] x_j + A[j, 3] x_4 (+ b_j)`` (shared.machine.machine_matrix: diagonal plus the
    coupling column of q4)."""
    for j in range(5):
        np.multiply(x[j], A[j, j], out=out[j])
        if j != 3 and A[j, 3] != 0.0:
            out[j] += A[j, 3] * x[3]
        if b is not None:
            out[j] += b[j]
    return out


def _step_problem(m_rows: np.ndarray, robot: RobotConfig, cycle: float, work: np.ndarray) -> GateError | None:
    """6. no machine coordinate steps further in a cycle than its velocity limit allows:
    |m[k+1] - m[k]| <= (v_max (1 + GATE_TOL) + a_max cycle / 2) cycle with the PLC's machine
    limits (:func:`shared.plc_interface.machine_limits`).  ``m_rows`` (5, N) the machine rows,
    ``work`` (5, N) scratch."""
    n = m_rows.shape[1]
    if n < 2:
        return None
    lim = machine_limits(robot)
    vmax, amax = np.asarray(lim.velocity_max), np.asarray(lim.acceleration_max)
    step_max = (vmax * (1.0 + GATE_TOL) + amax * cycle / 2) * cycle     # (5,) per cycle
    step = np.subtract(m_rows[:, 1:], m_rows[:, :-1], out=work[:, :n - 1])
    hit = _over(step, step_max, 0.0, 0.0)
    if hit is None:
        return None
    j, k = hit
    unit = robot.machine[j].unit
    return GateError(GateCode.limits, "machine_step", AXIS_NAMES[j], k, k + 1,
                     float(abs(step[j, k])), float(step_max[j]), unit,
                     f"machine coordinate m{j + 1} steps {abs(step[j, k]):.6g} {unit} from "
                     f"sample {k} to {k + 1}, more than the {step_max[j]:.6g} {unit} per cycle "
                     f"its velocity limit {vmax[j]:.6g} {unit}/s allows")


def trajectory_problem(joint: JointTrajectory, robot: RobotConfig, cycle: float,
                       work: GateScratch | None = None) -> GateError | None:
    """Checks 1-6 of the module docstring on a finite trajectory of consistent shapes (the
    caller checks shapes, finiteness and the spacing of t); the first refusal, or None.
    ``work``: scratch arrays of at least N samples to reuse (None: fresh ones).

    Each check is a pass or two along the axis rows (contiguous) and the largest |value| of
    each row against its limit with :func:`shared.checks.exceeds` (some sample
    over the limit <=> the largest one is); the sample is located only for a refusal."""
    q = np.asarray(joint.q, dtype=float)
    n = q.shape[0]
    w = GateScratch.at_least(work, n)
    P, M, V, W1, W2, W3 = (buf[:, :n] for buf in w.bufs)
    np.copyto(P, q.T)                                  # joint rows q1..q5
    # 1. the joint box (q5 itself: its position limit is of q5), with the kinematics stage's rule
    summary = np.vstack([P.min(axis=1), P.max(axis=1)])
    if joint_position_violations(summary, robot, np.zeros(2, dtype=np.int64), np.zeros(2), ["the trajectory"],
                                 np.ones(2, dtype=bool)):
        v = joint_position_violations(q, robot, np.zeros(n, dtype=np.int64), np.arange(n) * cycle,
                                      ["the trajectory"], np.ones(n, dtype=bool))[0]
        j = AXIS_NAMES.index(v.axis)
        return GateError(GateCode.limits, "position", v.axis, v.sample, v.sample, v.value, v.limit, "rad",
                         f"q{j + 1} = {v.value:.6g} rad at sample {v.sample} is outside the robot's "
                         f"range [{robot.position_min[j]:.6g}, {robot.position_max[j]:.6g}] rad")
    # 5 (while P and V hold q and dq). m and dm are the machine map of q and dq: |got - want| <=
    # 1e-9 (1 + |want|), screened on the largest |got - want| of each axis against 1e-9, the
    # smallest tolerance (the exact rule decides only when that fails)
    A, b = machine_matrix(robot)
    np.copyto(M, np.asarray(joint.m, dtype=float).T)   # machine rows, kept for check 6
    np.copyto(V, np.asarray(joint.dq, dtype=float).T)
    for label, x, got, off in (("position", P, M, b), ("velocity", V, None, None)):
        want = _machine_rows(x, A, off, W1)
        if got is None:
            got = W3
            np.copyto(got, np.asarray(joint.dm, dtype=float).T)
        diff = np.subtract(got, want, out=W2)
        if (_peak(diff) > 1e-9).any():
            bad = np.abs(diff) > 1e-9 * (1.0 + np.abs(want))
            if bad.any():
                j, k = (int(i) for i in np.argwhere(bad)[0])
                return GateError(GateCode.inconsistent, f"machine_{label}", AXIS_NAMES[j], k, k,
                                 float(got[j, k]), float(want[j, k]), robot.machine[j].unit,
                                 f"machine {label} m{j + 1} = {got[j, k]:.9g} at sample {k} is not the "
                                 f"machine map of the joints ({want[j, k]:.9g})")
    shaft_v5(P[3], P[4], robot, out=P[4])             # P and V are axis space from here on
    shaft_v5(V[3], V[4], robot, out=V[4])
    limits = {check: getattr(robot, attr) for check, _w, _u, attr in JOINT_DERIVATIVE_CHECKS}
    slack = derived_slack(robot, cycle)
    agree = agreement_tolerance(robot, cycle)

    def stated_problem(check: str, x: np.ndarray) -> GateError | None:
        """2. a stated column (axis rows) within its limit."""
        hit = _over(x, limits[check], GATE_TOL)
        if hit is None:
            return None
        j, k = hit
        word, unit = _WORDS[check]
        return GateError(GateCode.limits, f"stated_{word}", AXIS_NAMES[j], k, k, float(x[j, k]),
                         float(limits[check][j]), unit,
                         f"{_label(j, word)} {abs(x[j, k]):.6g} {unit} at sample {k} exceeds its "
                         f"limit {limits[check][j]:.6g} {unit} although the report says ok")

    def derived_problem(check: str, d: np.ndarray, scale: float) -> GateError | None:
        """3. a raw r-th difference of q against limit * cycle^r (no pass to scale it)."""
        hit = _over(d, limits[check] * scale, GATE_TOL, slack[check] * scale)
        if hit is None:
            return None
        j, k = hit
        word, unit = _WORDS[check]
        lo, hi = (k + s for s in _STENCIL[check])
        value = float(d[j, k]) / scale
        return GateError(GateCode.limits, f"derived_{word}", AXIS_NAMES[j], lo, hi, value,
                         float(limits[check][j]), unit,
                         f"{_label(j, word)} {abs(value):.6g} {unit} derived from the joint "
                         f"positions of samples {lo}..{hi} exceeds its limit {limits[check][j]:.6g} {unit}")

    def agreement_problem(check: str, e: np.ndarray, scale: float) -> GateError | None:
        """4. stated - derived, in the raw units of the difference, within the tolerance."""
        tol = agree[check]
        hit = _over(e, tol * scale, 0.0, 0.0)
        if hit is None:
            return None
        j, k = hit
        word, unit = _WORDS[check]
        lo, hi = (k + s for s in _STENCIL[check])
        value = abs(float(e[j, k])) / scale
        return GateError(GateCode.inconsistent, f"agreement_{word}", AXIS_NAMES[j], lo, hi,
                         value, float(tol[j]), unit,
                         f"the stated {_label(j, word)} at samples {lo}..{hi} is "
                         f"{value:.6g} {unit} off the one derived from the joint positions "
                         f"(tolerance {tol[j]:.6g} {unit}): the columns do not belong to q")

    def derivatives_problem() -> GateError | None:
        problem = stated_problem("joint_velocity", V)
        if problem or n < 4:
            return (problem or stated_problem("joint_acceleration", _axis_rows(joint.ddq, W1, robot))
                    or stated_problem("joint_jerk", _axis_rows(joint.dddq, W1, robot)))
        dt = cycle
        d1 = np.subtract(P[:, 1:], P[:, :-1], out=W1[:, :n - 1])       # first difference
        problem = derived_problem("joint_velocity", d1, dt)
        if problem:
            return problem
        d2 = np.subtract(d1[:, 1:], d1[:, :-1], out=W2[:, :n - 2])     # second difference
        problem = derived_problem("joint_acceleration", d2, dt ** 2)
        if problem:
            return problem
        d3 = np.subtract(d2[:, 1:], d2[:, :-1], out=W3[:, :n - 3])     # third difference
        problem = derived_problem("joint_jerk", d3, dt ** 3)
        if problem:
            return problem
        e1 = np.add(V[:, :-1], V[:, 1:], out=P[:, :n - 1])             # (v[k] + v[k+1]) dt / 2 - d1
        e1 *= 0.5 * dt
        e1 -= d1
        problem = agreement_problem("joint_velocity", e1, dt)
        if problem:
            return problem
        acc = _axis_rows(joint.ddq, V, robot)                          # (V done)
        problem = stated_problem("joint_acceleration", acc)
        if problem:
            return problem
        e2 = np.multiply(acc[:, 1:-1], dt ** 2, out=W1[:, :n - 2])     # a[k] dt^2 - d2 (d1 done)
        e2 -= d2
        return (agreement_problem("joint_acceleration", e2, dt ** 2)
                or stated_problem("joint_jerk", _axis_rows(joint.dddq, V, robot)))

    return derivatives_problem() or _step_problem(M, robot, cycle, W1)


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
