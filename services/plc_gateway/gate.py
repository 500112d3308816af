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
``shared.checks`` with the gate's tolerances.

Why differences bound a good trajectory: the first difference ``(q[k+1] - q[k]) / dt`` is the
mean of q' over the cycle, the second difference the mean of q'' under a hat kernel over two
cycles, the third the mean of q''' under a quadratic B-spline over three: positive kernels of
unit weight, so each is at most the largest |derivative| in its window.  The kinematics stage
checks the derivatives at the samples; between samples a derivative can exceed its sampled
values by at most the next derivative's limit times half a cycle (``slack``; the jerk, which has
no limit above it, by JERK_SLACK of its own).  A trajectory inside its limits between the samples
as well as at them is therefore never refused, and a position step the columns do not show is:
2 mrad in one cycle is 2000 rad/s^2, against a limit of 20.

Shapes: (N, 5) sample-major in the messages, joints q1..q5 [rad] (derivatives [rad/s^r]), machine
units as ``robot.machine``.  Pure numpy, vectorised, in two parts: a screen (:func:`_screen`)
that decides whether anything is refused, on the messages' own layout in cache-sized blocks, by
the same IEEE operations as the diagnosis, so it passes exactly what the diagnosis passes; and,
only for a refusal, the diagnosis (:func:`_diagnose`, on (5, N) axis rows) that names the first
check broken, its sample and its value.  The cost is in bench/gate.py; the verdicts are held to
the gate as it was before the screen by tests/services/plc_gateway/test_gate_reference.py.
"""
from __future__ import annotations

import enum

import numpy as np

from shared.checks import (
    ABS_TOL,
    AXIS_NAMES,
    JOINT_DERIVATIVE_CHECKS,
    exceeds,
    exceeds_threshold,
    joint_position_thresholds,
    joint_position_violations,
)
from shared.config import RobotConfig
from shared.errors import DeltaplanError
from shared.joint_trajectory import JointTrajectory
from shared.kinematics import shaft_v5
from shared.machine import machine_matrix
from shared.plc_interface import machine_limits
from shared.worker import beside, settle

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


#: samples a block of the screen (:func:`_screen`): its six work arrays of 5 (BLOCK + 3) doubles
#: (160 kB each) and the block of the six input arrays stay in the cache (L2 and L3) while every
#: check runs over the block (4096 to 16 384 measure alike; 1024 and less pay per numpy call)
BLOCK = 4096
#: from this many samples on, the screen's second half runs in the worker thread (shared.worker)
SPLIT = 2 * BLOCK


class GateScratch:
    """The screen's work arrays, reusable from one trajectory to the next of at most n samples:
    six float arrays and a mask of 5 (b + 3) values, b = min(n, BLOCK) samples a block.
    A refusal is diagnosed in fresh (5, N) arrays (:func:`_diagnose`): refusals are rare."""

    def __init__(self, n: int) -> None:
        self.n = int(n)
        self.block = max(1, min(self.n, BLOCK))
        width = 5 * (self.block + 3)
        self.bufs = tuple(np.empty(width) for _ in range(6))
        self.mask = np.empty(width, dtype=bool)
        self._partner: GateScratch | None = None

    def partner(self) -> GateScratch:
        """A second scratch of the same size, kept with this one: the worker's (:func:`_screen`)."""
        if self._partner is None:
            self._partner = GateScratch(self.n)
        return self._partner

    @classmethod
    def at_least(cls, work: GateScratch | None, n: int) -> GateScratch:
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


def _step_max(robot: RobotConfig, cycle: float) -> tuple[np.ndarray, np.ndarray]:
    """(5,) the largest machine step per cycle ``(v_max (1 + GATE_TOL) + a_max cycle / 2) cycle``
    and (5,) v_max, of the PLC's machine limits [machine units, per cycle and per s]."""
    lim = machine_limits(robot)
    vmax, amax = np.asarray(lim.velocity_max), np.asarray(lim.acceleration_max)
    return (vmax * (1.0 + GATE_TOL) + amax * cycle / 2) * cycle, vmax


def _step_problem(m_rows: np.ndarray, robot: RobotConfig, cycle: float, work: np.ndarray) -> GateError | None:
    """6. no machine coordinate steps further in a cycle than its velocity limit allows:
    |m[k+1] - m[k]| <= (v_max (1 + GATE_TOL) + a_max cycle / 2) cycle with the PLC's machine
    limits (:func:`shared.plc_interface.machine_limits`).  ``m_rows`` (5, N) the machine rows,
    ``work`` (5, N) scratch."""
    n = m_rows.shape[1]
    if n < 2:
        return None
    step_max, vmax = _step_max(robot, cycle)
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


def _diagnose(joint: JointTrajectory, robot: RobotConfig, cycle: float) -> GateError | None:
    """The first refusal of checks 1-6 in their order, with the sample and the value, or None
    (the gate before its screen, unchanged but for its six fresh (5, N) arrays).

    Each check is a pass or two along the axis rows (contiguous) and the largest |value| of
    each row against its limit with :func:`shared.checks.exceeds` (some sample
    over the limit <=> the largest one is); the sample is located only for a refusal."""
    q = np.asarray(joint.q, dtype=float)
    n = q.shape[0]
    P, M, V, W1, W2, W3 = (np.empty((5, n)) for _ in range(6))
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


def _thresholds(robot: RobotConfig, cycle: float) -> np.ndarray:
    """(15 + C, 5) what the screen compares with, per axis, by the very operations of
    :func:`_diagnose`: the joint box (low, high), the stated v, a, j, the raw 1st..3rd
    differences, the raw agreement of v and a, the machine step (all as
    :func:`shared.checks.exceeds_threshold`), and the machine map's diagonal and
    offset; then [1, 1, 1, 1, gear_a5] and [0, 0, 0, 0, coupling_a4] (:func:`shared.kinematics.shaft_v5`
    on the sample-major layout) and, for each of the C machine axes with a q4 term, that term
    alone in its column."""
    lo_t, hi_t = joint_position_thresholds(robot)
    limits = [getattr(robot, attr) for _c, _w, _u, attr in JOINT_DERIVATIVE_CHECKS]
    slack = derived_slack(robot, cycle)
    agree = agreement_tolerance(robot, cycle)
    checks = [check for check, _w, _u, _a in JOINT_DERIVATIVE_CHECKS]
    scale = (cycle, cycle ** 2, cycle ** 3)
    rows = [lo_t, hi_t]
    rows += [exceeds_threshold(lim, GATE_TOL, ABS_TOL) for lim in limits]
    rows += [exceeds_threshold(lim * sc, GATE_TOL, slack[c] * sc) for lim, sc, c in zip(limits, scale, checks)]
    rows += [exceeds_threshold(agree[c] * sc, 0.0, 0.0) for sc, c in zip(scale, checks[:2])]
    rows.append(exceeds_threshold(_step_max(robot, cycle)[0], 0.0, 0.0))
    A, b = machine_matrix(robot)
    rows += [np.diag(A), b]
    dr = robot.drives
    rows += [np.array([1.0, 1.0, 1.0, 1.0, dr.gear_a5]), np.array([0.0, 0.0, 0.0, 0.0, dr.coupling_a4])]
    for j in _coupled(A):                             # the q4 term of machine axis j alone
        rows.append(np.where(np.arange(5) == j, A[:, 3], 0.0))
    return np.array([np.broadcast_to(np.asarray(r, dtype=float), (5,)) for r in rows])


def _coupled(A: np.ndarray) -> list[int]:
    """The machine axes j != 4 whose map has a q4 term (A[j, 3] != 0), in order."""
    return [j for j in range(5) if j != 3 and A[j, 3] != 0.0]


_LAST: tuple[RobotConfig, float, np.ndarray] | None = None


def _tiles_of(robot: RobotConfig, cycle: float, block: int) -> np.ndarray:
    """:func:`_thresholds` tiled sample-major to at least block + 3 samples, (15 + C, >= 5 (block + 3)),
    kept for the last robot config object (held, so never another one at its address; a
    frozen dataclass) and cycle: computing them costs more than screening 10 000 samples."""
    global _LAST
    last = _LAST
    if last is None or last[0] is not robot or last[1] != cycle or last[2].shape[1] < 5 * (block + 3):
        tiles = np.tile(_thresholds(robot, cycle), (1, max(block, BLOCK) + 3))
        tiles.flags.writeable = False                  # shared by every scratch and thread
        last = _LAST = (robot, cycle, tiles)
    return last[2]


def _screen(joint: JointTrajectory, robot: RobotConfig, cycle: float, w: GateScratch) -> bool:
    """True when checks 1-6 all pass, i.e. exactly when :func:`_diagnose` finds nothing (N >= 4).

    The same values by the same IEEE operations as :func:`_diagnose`, on the sample-major
    layout of the message itself (a block of (L, 5) is L * 5 contiguous values, the r-th
    difference of every axis one subtraction of the block shifted by 5 r): no transposes.  Each
    check is one |x| > threshold pass against the tiled per-axis thresholds, over blocks of
    BLOCK samples (and the 3 after, for the stencils) that stay in the cache while all the
    checks run over them.  "Some value over its threshold" is what the largest |value| of each
    row against it says; the machine map's exact rule (1e-9 (1 + |want|)) runs only on a block
    where |got - want| > 1e-9 somewhere, as in :func:`_diagnose`."""
    arrs = [np.asarray(x, dtype=float) for x in (joint.q, joint.m, joint.dq, joint.dm, joint.ddq, joint.dddq)]
    n = arrs[0].shape[0]
    tiles = _tiles_of(robot, cycle, w.block)
    lo, hi, sv, sa, sj, dv, da, dj, av, aa, sm, diag, off, gt, ct = tiles[:15]
    A, b0 = machine_matrix(robot)
    coupled = [(j - 3, tile) for j, tile in zip(_coupled(A), tiles[15:])]
    # no offsets: want + 0.0 is want (or +0.0 for -0.0, the same |got - want| and |want|)
    offset = bool(b0.any())
    half, dt2 = 0.5 * cycle, cycle ** 2

    def blocks(start: int, stop: int, w: GateScratch) -> bool:
        """The screen of the blocks starting in [start, stop) (each with its 3 samples after),
        in the scratch ``w``."""
        X, W, P, V, D1, D2 = w.bufs
        mask = w.mask

        def over(x: np.ndarray, thr: np.ndarray) -> bool:
            k = x.shape[0]
            a = np.abs(x, out=X[:k])
            return bool(np.greater(a, thr[:k], out=mask[:k]).any())

        def shifted_add(out: np.ndarray, x: np.ndarray, tile: np.ndarray, k: int) -> None:
            """out[i] += x[i - k] * tile[i] (flat; k: columns to the right of the factor's)."""
            F = out.shape[0]
            if k > 0:
                out[k:] += np.multiply(x[:F - k], tile[k:F], out=X[:F - k])
            elif k < 0:
                out[:F + k] += np.multiply(x[-k:F], tile[:F + k], out=X[:F + k])

        def shaft(x: np.ndarray, out: np.ndarray) -> np.ndarray:
            """shaft_v5 into column 5 of ``out``, the rest x: g5 q5 + c4 q4 there (the same sum
            as shaft_v5's c4 q4 + g5 q5), x * 1 + x' * 0 = x in the other columns."""
            F = out.shape[0]
            np.multiply(x, gt[:F], out=out)
            shifted_add(out, x, ct, 1)
            return out

        for s in range(start, stop, w.block):
            e = min(s + w.block + 3, n)
            L = e - s
            if s and L <= 3:                                  # inside the block before's stencils
                break
            F = 5 * L
            q, m, dq, dm, ddq, dddq = (np.ascontiguousarray(a[s:e]).reshape(F) for a in arrs)
            # 1. the joint box
            if np.less(q, lo[:F], out=mask[:F]).any() or np.greater(q, hi[:F], out=mask[:F]).any():
                return False
            # 5. m, dm the machine map of q, dq
            for x, got, b in ((q, m, off if offset else None), (dq, dm, None)):
                want = np.multiply(x, diag[:F], out=W[:F])
                for k, tile in coupled:
                    shifted_add(want, x, tile, k)
                if b is not None:
                    want += b[:F]
                diff = np.subtract(got, want, out=X[:F])
                np.abs(diff, out=diff)
                if np.greater(diff, 1e-9, out=mask[:F]).any():
                    lim = np.abs(want, out=want)
                    lim += 1.0
                    lim *= 1e-9
                    if np.greater(diff, lim, out=mask[:F]).any():
                        return False
            # 3. the differences of q (axis space)
            p = shaft(q, P[:F])
            d1 = np.subtract(p[5:], p[:-5], out=D1[:F - 5])
            if over(d1, dv):
                return False
            d2 = np.subtract(d1[5:], d1[:-5], out=D2[:F - 10])
            if over(d2, da):
                return False
            if over(np.subtract(d2[5:], d2[:-5], out=P[:F - 15]), dj):
                return False
            # 2. and 4. the stated columns, and their agreement with the differences
            v = shaft(dq, V[:F])
            if over(v, sv):
                return False
            e1 = np.add(v[:-5], v[5:], out=X[:F - 5])
            e1 *= half
            e1 -= d1
            if over(e1, av):
                return False
            shaft(ddq, v)
            if over(v, sa):
                return False
            e2 = np.multiply(v[5:-5], dt2, out=X[:F - 10])
            e2 -= d2
            if over(e2, aa):
                return False
            shaft(dddq, v)
            if over(v, sj):
                return False
            # 6. the machine step
            if over(np.subtract(m[5:], m[:-5], out=X[:F - 5]), sm):
                return False
        return True

    # a long trajectory: the blocks of its second half in the worker thread meanwhile
    # (shared.worker), in a scratch of their own; the same blocks, so the same verdict
    mid = (n // 2) // w.block * w.block
    other = beside(blocks, mid, n, w.partner()) if n >= SPLIT and mid > 0 else None
    try:
        ok = blocks(0, n if other is None else mid, w)
    except BaseException:
        settle(other)
        raise
    if other is None:
        return ok
    return other.result() and ok                           # waited for either way


def trajectory_problem(joint: JointTrajectory, robot: RobotConfig, cycle: float,
                       work: GateScratch | None = None) -> GateError | None:
    """Checks 1-6 of the module docstring on a finite trajectory of consistent shapes (the
    caller checks shapes, finiteness and the spacing of t); the first refusal, or None.
    ``work``: scratch arrays of at least N samples to reuse (None: fresh ones).

    The fast screen (:func:`_screen`) decides whether anything is refused; only then does
    :func:`_diagnose` find the first refusal, its sample and its value (N < 4: it alone)."""
    n = np.shape(joint.q)[0]
    if n >= 4 and _screen(joint, robot, cycle, GateScratch.at_least(work, n)):
        return None
    return _diagnose(joint, robot, cycle)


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
