"""Limit checks of a sampled trajectory, each violation named by check, segment, time and axis.

Pure numpy: a check gives a boolean mask over the samples and a value per sample; a violation is
reported once per (check, axis, segment), at the worst sample of that segment.  The report lists
them root cause first (:class:`Cause`, :func:`by_cause`); the joint rates of a stretch out of
reach are summarised in one line (:func:`unreachable_stretches`), not listed.
"""
from __future__ import annotations

from enum import IntEnum
from typing import Any

import numpy as np

from shared.config import RobotConfig, WorkZone
from shared.report import NO_PEAK, CheckName, Peak, Violation

#: a value exceeds its limit when value > limit * (1 + REL_TOL) + ABS_TOL
REL_TOL = 1e-9
ABS_TOL = 1e-12
AXIS_NAMES = ("a1", "a2", "a3", "a4", "a5")


def exceeds(value: np.ndarray, limit: np.ndarray | float, rel_tol: float = REL_TOL,
            abs_tol: np.ndarray | float = ABS_TOL) -> np.ndarray:
    """(N,) bool: |value| above the limit beyond rounding: ``|value| > limit * (1 + rel_tol) +
    abs_tol`` (``abs_tol`` in the value's unit; the gateway's gate passes the slack that finite
    differences of a trajectory inside its limits may show)."""
    return np.abs(value) > exceeds_threshold(limit, rel_tol, abs_tol)


def exceeds_threshold(limit: np.ndarray | float, rel_tol: float = REL_TOL,
                      abs_tol: np.ndarray | float = ABS_TOL) -> np.ndarray:
    """The threshold of :func:`exceeds`: ``limit * (1 + rel_tol) + abs_tol`` (the same IEEE
    operations, so a value exceeds its limit exactly when ``|value| > exceeds_threshold(...)``)."""
    return np.asarray(limit) * (1.0 + rel_tol) + abs_tol


class LimitScratch:
    """Work arrays of N samples for :func:`limit_check`, reused by every check of one trajectory
    (on a long trajectory a fresh array for each |x|, mask and ratio costs its page faults)."""

    def __init__(self, n: int) -> None:
        self.a = np.empty(n)
        self.ratio = np.empty(n)
        self.over = np.empty(n, dtype=bool)


def limit_check(check: str, axis: str, value: np.ndarray, limit: np.ndarray | float, segment: np.ndarray,
                t: np.ndarray, names: list[str], unit: str, what: str, valid: np.ndarray | None,
                mask_violations: bool = True, work: LimitScratch | None = None,
                rel_tol: float = REL_TOL, abs_tol: float = ABS_TOL
                ) -> tuple[list[Violation], Peak]:
    """One magnitude check and its peak from a single pass over ``|value|``.

    ``value`` (N,) (a strided column is fine), ``limit`` a scalar or (N,) [the value's unit],
    ``valid`` (N,) bool or None (every sample valid), ``work`` scratch arrays of N samples (or
    None: fresh ones).  Returns the violations of :func:`worst_per_segment` (over the valid
    samples only when ``mask_violations``) and the :class:`Peak`: the largest ``|value| / limit``
    over the valid samples (the first one on a tie; all zero for N = 0).  A value is over when
    ``|value| > limit * (1 + rel_tol) + abs_tol`` (as :func:`exceeds`)."""
    work = LimitScratch(value.shape[0]) if work is None else work
    a = np.abs(value, out=work.a)
    lim = np.asarray(limit) if np.ndim(limit) else float(limit)
    over = np.greater(a, np.asarray(lim) * (1.0 + rel_tol) + abs_tol, out=work.over)
    if valid is not None:
        if mask_violations:
            over &= valid
        np.copyto(a, 0.0, where=~valid)
    out = worst_per_segment(check, axis, over, value, limit, segment, t, names, unit, what) if over.any() else []
    if not a.size:
        return out, NO_PEAK
    if isinstance(lim, np.ndarray):
        ratio = np.divide(a, np.where(lim > 0, lim, 1.0), out=work.ratio)
        k = int(np.argmax(ratio))
        peak_lim, peak_ratio = float(lim[k]), float(ratio[k])
    else:
        ratio = np.divide(a, lim if lim > 0 else 1.0, out=work.ratio)
        k = int(np.argmax(ratio))
        peak_lim, peak_ratio = lim, float(ratio[k])
    return out, Peak(value=float(a[k]), limit=peak_lim, ratio=peak_ratio, t=float(t[k]))


def worst_per_segment(check: str, axis: str, mask: np.ndarray, value: np.ndarray, limit: np.ndarray | float,
                      segment: np.ndarray, t: np.ndarray, names: list[str], unit: str,
                      what: str) -> list[Violation]:
    """Violations of one check (a :class:`CheckName` value) on one axis: the worst sample
    (largest |value| / limit) of each segment where ``mask`` holds.  ``value``, ``segment``, ``t``
    (N,); ``limit`` scalar or (N,)."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    lim = np.broadcast_to(np.asarray(limit, dtype=float), value.shape)
    ratio = np.abs(value[idx]) / np.where(lim[idx] > 0, lim[idx], 1.0)
    segs = segment[idx]
    out = []
    for s in np.unique(segs):
        sel = segs == s
        k = int(idx[sel][np.argmax(ratio[sel])])
        name = names[int(s)]
        out.append(Violation(check=CheckName(check), segment=name, segment_index=int(s), sample=k, t=float(t[k]),
                             axis=axis, value=float(value[k]), limit=float(lim[k]),
                             message=f"{what} {abs(float(value[k])):.6g} {unit} exceeds {float(lim[k]):.6g} {unit} "
                             f"in {name} at t = {float(t[k]):.3f} s"))
    return out


def workzone_violations(e: np.ndarray, zone: WorkZone, segment: np.ndarray, t: np.ndarray,
                        names: list[str], valid: np.ndarray) -> list[Violation]:
    """Point E (N, 3) [m] outside the sphere or inside a blocked box (by more than ABS_TOL: the
    depth, the distance to the box's nearest face, is reported).  ``valid`` (N,) bool.

    A box is skipped without a pass over the samples when the range of E (over all samples)
    keeps E out of it on some axis: the depth is increasing in max(x - lo) and in max(hi - x),
    so ``max(x) - lo <= ABS_TOL`` or ``hi - min(x) <= ABS_TOL`` rules out every sample."""
    out = []
    c = zone.sphere_center
    ex, ey, ez = e[:, 0], e[:, 1], e[:, 2]
    dist = np.sqrt((ex - c[0]) ** 2 + (ey - c[1]) ** 2 + (ez - c[2]) ** 2)
    mask = dist > zone.sphere_radius * (1 + REL_TOL)
    if mask.any():
        mask &= valid
        out += worst_per_segment(CheckName.WORKZONE, "E", mask, dist, zone.sphere_radius, segment, t, names, "m",
                                 "point E is outside the work sphere: distance from its centre")
    if not zone.blocked or not e.shape[0]:
        return out
    cols = (ex, ey, ez)
    e_min = [float(x.min()) for x in cols]
    e_max = [float(x.max()) for x in cols]
    for box in zone.blocked:
        lo, hi = box.min, box.max
        if any(e_max[ax] - lo[ax] <= ABS_TOL or hi[ax] - e_min[ax] <= ABS_TOL for ax in range(3)):
            continue
        depth = np.minimum(cols[0] - lo[0], hi[0] - cols[0])
        for ax in (1, 2):
            x = cols[ax]
            np.minimum(depth, np.minimum(x - lo[ax], hi[ax] - x), out=depth)
        inside = valid & (depth > ABS_TOL)
        if not inside.any():
            continue
        idx = np.flatnonzero(inside)
        segs = segment[idx]
        for s in np.unique(segs):
            sel = idx[segs == s]
            k = int(sel[np.argmax(depth[sel])])
            name = names[int(s)]
            p = e[k]
            out.append(Violation(check=CheckName.WORKZONE, segment=name, segment_index=int(s), sample=k, t=float(t[k]),
                                 axis=f"E in {box.name}",
                                 value=float(depth[k]), limit=0.0,
                                 message=f"point E enters the blocked zone '{box.name}' by {depth[k] * 1000:.3f} mm at "
                                 f"({p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}) m in {name} at t = {float(t[k]):.3f} s"))
    return out


def joint_position_thresholds(robot: RobotConfig) -> tuple[np.ndarray, np.ndarray]:
    """(5,), (5,) [rad]: a joint position is out of its box when ``q < lo_t`` or ``q > hi_t``,
    the limits widened by ABS_TOL + REL_TOL |limit| (rounding)."""
    lo, hi = robot.position_min, robot.position_max
    return lo - ABS_TOL - REL_TOL * np.abs(lo), hi + ABS_TOL + REL_TOL * np.abs(hi)


def joint_position_violations(q: np.ndarray, robot: RobotConfig, segment: np.ndarray, t: np.ndarray,
                              names: list[str], valid: np.ndarray) -> list[Violation]:
    """Joint position limits of q1..q5: q (N, 5) [rad], ``valid`` (N,) bool."""
    out: list[Violation] = []
    lo, hi = robot.position_min, robot.position_max
    lo_t, hi_t = joint_position_thresholds(robot)
    if not ((q < lo_t).any() or (q > hi_t).any()):   # the common case, in two passes
        return out
    for i, ax in enumerate(AXIS_NAMES):
        col = q[:, i]
        below = col < lo_t[i]
        above = col > hi_t[i]
        for mask, limit, side in ((below, lo[i], "below"), (above, hi[i], "above")):
            if mask.any():
                idx = np.flatnonzero(mask & valid)
                segs = segment[idx]
                for s in np.unique(segs):
                    sel = idx[segs == s]
                    k = int(sel[np.argmax(np.abs(q[sel, i] - limit))])
                    name = names[int(s)]
                    out.append(Violation(check=CheckName.JOINT_POSITION, segment=name, segment_index=int(s), sample=k,
                                         t=float(t[k]), axis=ax, value=float(q[k, i]), limit=float(limit),
                                         message=f"{ax} position {q[k, i]:.6g} rad is {side} its limit "
                                                 f"{limit:.6g} rad in {name} at t = {float(t[k]):.3f} s"))
    return out


#: the joint derivative checks: (check, word, unit, RobotConfig limit attribute)
JOINT_DERIVATIVE_CHECKS: tuple[tuple[str, str, str, str], ...] = (
    (CheckName.JOINT_VELOCITY, "velocity", "rad/s", "velocity_max"),
    (CheckName.JOINT_ACCELERATION, "acceleration", "rad/s^2", "acceleration_max"),
    (CheckName.JOINT_JERK, "jerk", "rad/s^3", "jerk_max"))


def joint_limit_band(robot: RobotConfig, check: str) -> tuple[np.ndarray, np.ndarray]:
    """(5,), (5,): the band a joint check holds each axis in, in the check's unit: for
    ``joint_position`` [position_min, position_max] of q1..q5 [rad]; for a check of
    JOINT_DERIVATIVE_CHECKS -limit .. +limit of a1..a4 and the A5 shaft v5 (its robot attribute).
    A value is out of the band beyond rounding as :func:`exceeds` and
    :func:`joint_position_thresholds` say."""
    if check == CheckName.JOINT_POSITION:
        return robot.position_min, robot.position_max
    for name, _word, _unit, attr in JOINT_DERIVATIVE_CHECKS:
        if name == check:
            limit = np.asarray(getattr(robot, attr), dtype=np.float64)
            return -limit, limit
    raise ValueError(f"not a joint check: {check!r}")


def joint_derivative_checks(columns: dict[str, Any], robot: RobotConfig, segment: np.ndarray, t: np.ndarray,
                            names: list[str], valid: np.ndarray | None, work: LimitScratch | None = None,
                            rel_tol: float = REL_TOL, abs_tol: dict[str, np.ndarray] | None = None
                            ) -> tuple[list[Violation], dict[str, dict[str, Peak]]]:
    """Joint velocity / acceleration / jerk limits of a1..a4 and the A5 shaft, and their peaks.

    ``columns`` maps checks of JOINT_DERIVATIVE_CHECKS (the ones to run) to the five axis-space
    columns (N,) (column 5 = shaft v5), either a sequence of five arrays or an (N, 5) array;
    ``valid`` (N,) bool or None (all valid); ``work`` see :func:`limit_check`; ``rel_tol`` and
    ``abs_tol`` (``{check: (5,) slack in the check's unit}``, default ABS_TOL) the tolerances of
    :func:`limit_check`.  Returns the violations (check by check, axis by axis) and the peaks as
    ``{check: {axis: peak}}``."""
    out: list[Violation] = []
    peaks: dict[str, dict[str, Peak]] = {}
    for check, word, unit, attr in JOINT_DERIVATIVE_CHECKS:
        if check not in columns:
            continue
        limits = getattr(robot, attr)
        x = columns[check]
        peaks[check] = {}
        for i, ax in enumerate(AXIS_NAMES):
            label = f"{ax} {word}" if i < 4 else f"A5 shaft {word}"
            col = x[:, i] if isinstance(x, np.ndarray) else x[i]
            slack = ABS_TOL if abs_tol is None or check not in abs_tol else float(abs_tol[check][i])
            found, peaks[check][ax] = limit_check(check, ax, col, float(limits[i]), segment, t, names, unit, label,
                                                  valid, work=work, rel_tol=rel_tol, abs_tol=slack)
            out += found
    return out, peaks


def joint_violations(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, dddq: np.ndarray, robot: RobotConfig,
                     segment: np.ndarray, t: np.ndarray, names: list[str], valid: np.ndarray) -> list[Violation]:
    """Joint position limits (of q1..q5) and velocity / acceleration / jerk limits (of a1..a4 and the
    A5 shaft): q (N, 5) [rad]; dq, ddq, dddq (N, 5) already in axis space (column 5 = shaft v5)."""
    out = joint_position_violations(q, robot, segment, t, names, valid)
    found, _ = joint_derivative_checks({CheckName.JOINT_VELOCITY: dq, CheckName.JOINT_ACCELERATION: ddq,
                                        CheckName.JOINT_JERK: dddq}, robot, segment, t, names, valid)
    return out + found


class Cause(IntEnum):
    """The order the report gives violations in, root causes first: a pose out of reach (or
    singular, and the joint values over such a stretch that were not evaluated), then the work
    zone, then the joint position limits, then every derivative limit (joints and TCP)."""

    REACH = 0
    WORKZONE = 1
    POSITION = 2
    DERIVATIVE = 3


#: the cause of each check (any other check is a derivative one) and its rank inside the cause
CHECK_CAUSE: dict[str, Cause] = {CheckName.REACH: Cause.REACH, CheckName.SINGULAR: Cause.REACH,
                                 CheckName.NOT_EVALUATED: Cause.REACH, CheckName.WORKZONE: Cause.WORKZONE,
                                 CheckName.JOINT_POSITION: Cause.POSITION}
_RANK: dict[str, int] = {CheckName.REACH: 0, CheckName.SINGULAR: 1, CheckName.NOT_EVALUATED: 2}


def cause_of(check: str) -> Cause:
    """The :class:`Cause` of a violation's ``check``."""
    return CHECK_CAUSE.get(check, Cause.DERIVATIVE)


def by_cause(violations: list[Violation]) -> list[Violation]:
    """The violations root cause first (:class:`Cause`), then by time, check and axis."""
    return sorted(violations, key=lambda v: (cause_of(v.check), _RANK.get(v.check, 0), v.t, v.check, v.axis))


def _axes_words(axes: list[int]) -> str:
    """``[0, 1, 2]`` -> ``A1..A3``; ``[0, 2, 4]`` -> ``A1, A3, A5 shaft``."""
    names = [f"A{i + 1}" + (" shaft" if i == 4 else "") for i in axes]
    if len(axes) >= 3 and axes == list(range(axes[0], axes[-1] + 1)) and axes[-1] < 4:
        return f"A{axes[0] + 1}..A{axes[-1] + 1}"
    return ", ".join(names)


def _and(words: list[str]) -> str:
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]


def unreachable_stretches(bad: np.ndarray, columns: dict[str, list[np.ndarray]], robot: RobotConfig,
                          segment: np.ndarray, t: np.ndarray, names: list[str], max_out: int = 200
                          ) -> tuple[np.ndarray, list[Violation]]:
    """Where the joint derivatives are not evaluated: each run of samples out of reach or
    singular (``bad`` (N,) bool), widened by the runs of joint derivative samples over their
    limits that touch it (the rates grow without bound as a pose nears the edge of reach; they
    are its consequence, not a cause of their own).

    ``columns`` maps checks of JOINT_DERIVATIVE_CHECKS to the five axis-space columns (N,)
    (column 5 the A5 shaft).  Returns the (N,) bool mask of the widened stretches (the joint
    derivative checks skip it) and one ``not_evaluated`` violation a stretch (at most
    ``max_out``): sample and t at its start, ``value`` its length [s], ``limit`` 0, the message
    naming the axes and quantities that were over their limits there."""
    n = bad.shape[0]
    over: list[tuple[str, int, np.ndarray]] = []
    any_over = np.zeros(n, dtype=bool)
    with np.errstate(invalid="ignore"):
        for check, word, _, attr in JOINT_DERIVATIVE_CHECKS:
            if check not in columns:
                continue
            limits = getattr(robot, attr)
            for i, col in enumerate(columns[check]):
                o = exceeds(col, float(limits[i])) & ~bad      # NaN compares False
                if o.any():
                    over.append((word, i, o))
                    any_over |= o
    m = bad | any_over
    start = m.copy()
    start[1:] &= ~m[:-1]
    label = np.cumsum(start)
    label[~m] = 0
    k = int(label[-1]) + 1 if n else 1
    has_bad = np.bincount(label, weights=bad, minlength=k) > 0
    has_bad[0] = False
    mask = has_bad[label]
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.view(np.int8), [0]))))
    spans = edges.reshape(-1, 2)[:max_out]
    # which (quantity, axis) was over its limit in which stretch: per label, no loop over samples
    seen = [(word, i, np.bincount(label[o], minlength=k) > 0) for word, i, o in over]
    out = []
    for i0, i1 in spans:
        lab = int(label[i0])
        words = [w for w in ("velocity", "acceleration", "jerk") if any(s[lab] for ww, _, s in seen if ww == w)]
        axes = sorted({i for _, i, s in seen if s[lab]})
        what = f"{_axes_words(axes)} {_and(words)}" if words else "the joint values"
        segs = list(dict.fromkeys(names[int(s)] for s in np.unique(segment[i0:i1])))
        s0 = int(segment[i0])
        out.append(Violation(check=CheckName.NOT_EVALUATED, segment=names[s0], segment_index=s0, sample=int(i0),
                             t=float(t[i0]), axis="joints",
                             value=float(t[i1 - 1] - t[i0]), limit=0.0,
                             message=f"{what} not evaluated over the unreachable stretch t = {float(t[i0]):.3f}-"
                             f"{float(t[i1 - 1]):.3f} s ({', '.join(segs[:4])}{' ...' if len(segs) > 4 else ''})"))
    return mask, out


def pose_problems(ok: np.ndarray, e: np.ndarray, q: np.ndarray, robot: RobotConfig) -> list[tuple[np.ndarray, str]]:
    """What is wrong with each of N poses, by the rules of the checks above: ``ok`` (N,) bool the
    IK's (reachable, not singular), ``e`` (N, 3) point E [m], ``q`` (N, 5) [rad].  Returns
    ``[(mask (N,) bool, words), ...]`` in :class:`Cause` order: out of reach, outside the work
    sphere, in each blocked box, each axis beyond its range; a pose is feasible where no mask
    holds."""
    zone = robot.workzone
    c = zone.sphere_center
    dist = np.sqrt((e[:, 0] - c[0]) ** 2 + (e[:, 1] - c[1]) ** 2 + (e[:, 2] - c[2]) ** 2)
    out = [(~ok, "the pose is out of reach"),
           (ok & (dist > zone.sphere_radius * (1 + REL_TOL)), "point E leaves the work sphere")]
    for box in zone.blocked:
        depth = np.minimum.reduce([np.minimum(e[:, ax] - box.min[ax], box.max[ax] - e[:, ax]) for ax in range(3)])
        out.append((ok & (depth > ABS_TOL), f"point E enters the blocked zone '{box.name}'"))
    lo, hi = robot.position_min, robot.position_max
    for i, ax in enumerate(AXIS_NAMES):
        with np.errstate(invalid="ignore"):
            beyond = ((q[:, i] < lo[i] - ABS_TOL - REL_TOL * abs(lo[i]))
                      | (q[:, i] > hi[i] + ABS_TOL + REL_TOL * abs(hi[i])))
        out.append((ok & beyond, f"{ax.upper()} leaves its position range"))
    return out
