"""An independent check of a planned trajectory's limits from its sampled positions alone.

It shares no code with the planner's checks (shared.checks, which use the
analytic derivatives): the TCP velocity, acceleration and jerk vectors are finite differences of
the sampled TCP positions (first, second and third differences over the cycle), and the axes'
the same of the sampled joint positions, in the robot's axis space (A1..A4, and the A5 input
shaft v5 = coupling_a4 * q4 + gear_a5 * q5, read from the robot config here).

Why a finite difference may be compared with the limit directly: the n-th difference of samples
of a C^(n-1) function with a piecewise continuous n-th derivative over n cycles is the integral
of that derivative against a B-spline kernel (non-negative, integral 1), so its magnitude is at
most the largest magnitude of the derivative over those n cycles (the triangle inequality for
vectors too).  A trajectory that keeps a limit therefore has differences within it, up to the
rounding of the samples: an n-th difference of values of magnitude X, each within ``ulps`` units
in the last place, is off by at most 2^n * ulps * eps * X / dt^n (positions of 1.46 m at 1 ms:
1e-5 m/s^3 of jerk for 4 ulps), which is added to each limit with the relative ``tol``; a
difference above that proves a violation.

Usage::

    problems = limit_problems(t, pos, q, robot, v_max=0.05, a_max=0.2, j_max=0.4)
    assert not problems, problems

``v_max`` / ``a_max`` / ``j_max``: scalars or (N,) arrays of the limit at each sample (the
limit of the segment a sample belongs to; the difference's limit is the largest over its
stencil).  Returns one line per broken limit (empty: every limit kept).
"""
from __future__ import annotations

from typing import Any

import numpy as np


def differences(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First, second and third finite differences of (N, ...) samples divided by dt^n:
    (N-1, ...), (N-2, ...), (N-3, ...)."""
    d1 = np.diff(x, axis=0) / dt
    d2 = np.diff(x, n=2, axis=0) / dt ** 2
    d3 = np.diff(x, n=3, axis=0) / dt ** 3
    return d1, d2, d3


def _window_max(lim: np.ndarray, n: int) -> np.ndarray:
    """Largest limit over each stencil of n + 1 consecutive samples: (N - n,)."""
    out = lim[: lim.shape[0] - n].copy()
    for k in range(1, n + 1):
        np.maximum(out, lim[k: lim.shape[0] - n + k], out=out)
    return out


def _rounding(x: np.ndarray, order: int, dt: float, ulps: float) -> float:
    """Largest rounding error of an ``order``-th difference of the samples ``x`` / dt^order."""
    return 2.0 ** order * ulps * float(np.finfo(float).eps) * float(np.abs(x).max(initial=0.0)) / dt ** order


def axis_space(q: np.ndarray, robot: Any) -> np.ndarray:
    """(N, 5) joint positions -> (N, 5) axis positions: q1..q4 and the A5 shaft
    v5 = coupling_a4 * q4 + gear_a5 * q5 (rad)."""
    out = np.array(q, dtype=float, copy=True)
    out[:, 4] = robot.drives.coupling_a4 * q[:, 3] + robot.drives.gear_a5 * q[:, 4]
    return out


def limit_problems(t: np.ndarray, pos: np.ndarray, q: np.ndarray | None, robot: Any, *,
                   v_max: Any, a_max: Any, j_max: Any, tol: float = 1e-9, ulps: float = 4.0,
                   joints: bool = True) -> list[str]:
    """Every limit the samples break, by finite differences: TCP |v|, |a|, |j| against
    ``v_max``, ``a_max``, ``j_max``; with ``joints`` (and ``q`` (N, 5) [rad]) every axis's
    velocity, acceleration and jerk against the robot config's limits, and the joint
    positions against their ranges."""
    t = np.asarray(t, dtype=float)
    pos = np.asarray(pos, dtype=float)
    n = t.shape[0]
    problems: list[str] = []
    if n < 4:
        return ["fewer than 4 samples: nothing to difference"]
    dt = float(t[1] - t[0])
    if not np.allclose(np.diff(t), dt, rtol=1e-9, atol=1e-12):
        problems.append("the samples are not evenly spaced in time")
    lims = [np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (v_max, a_max, j_max)]
    for order, (d, lim, what, unit) in enumerate(zip(differences(pos, dt), lims,
                                                     ("TCP speed", "TCP acceleration", "TCP jerk"),
                                                     ("m/s", "m/s^2", "m/s^3")), start=1):
        mag = np.sqrt((d * d).sum(axis=1))
        bound = _window_max(lim, order)
        over = mag > bound * (1 + tol) + _rounding(pos, order, dt, ulps)
        if over.any():
            k = int(np.argmax(np.where(over, mag / bound, 0.0)))
            problems.append(f"{what} {mag[k]:.6g} {unit} > {bound[k]:.6g} at t = {t[k]:.4f} s "
                            f"({int(over.sum())} differences)")
    if joints and q is not None:
        x = axis_space(np.asarray(q, dtype=float), robot)
        for order, d in enumerate(differences(x, dt), start=1):
            for i, axis in enumerate(robot.axes):
                lim = (axis.velocity, axis.acceleration, axis.jerk)[order - 1]
                mag = np.abs(d[:, i])
                over = mag > lim * (1 + tol) + _rounding(x[:, i], order, dt, ulps)
                if over.any():
                    k = int(np.argmax(mag))
                    name = "A5 shaft" if i == 4 else f"A{i + 1}"
                    what = ("velocity", "acceleration", "jerk")[order - 1]
                    problems.append(f"{name} {what} {mag[k]:.6g} > {lim:g} at t = {t[k]:.4f} s "
                                    f"({int(over.sum())} differences)")
        qq = np.asarray(q, dtype=float)
        for i, axis in enumerate(robot.axes):
            lo, hi = axis.position
            if (qq[:, i] < lo - 1e-12).any() or (qq[:, i] > hi + 1e-12).any():
                problems.append(f"A{i + 1} position leaves [{lo:g}, {hi:g}] rad")
    return problems


def excess(t: np.ndarray, pos: np.ndarray, q: np.ndarray, robot: Any, *, v_max: Any, a_max: Any,
           j_max: Any, tol: float = 1e-9, ulps: float = 4.0) -> dict[str, float]:
    """Each limit's largest finite difference over the limit (times 1 + ``tol``, plus the
    rounding): ``tcp v_max`` / ``tcp a_max`` / ``tcp j_max``, ``A1 v`` .. ``A5 j`` (A5: the
    shaft), ``position`` (the largest excursion past an axis range over 1e-9 rad); above 1 is a
    broken limit (the same differences :func:`limit_problems` words)."""
    t = np.asarray(t, dtype=float)
    pos = np.asarray(pos, dtype=float)
    n = t.shape[0]
    dt = float(t[1] - t[0])
    lims = [np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (v_max, a_max, j_max)]
    out: dict[str, float] = {}
    for order, (d, lim, key) in enumerate(zip(differences(pos, dt), lims, ("v_max", "a_max", "j_max")), start=1):
        mag = np.sqrt((d * d).sum(axis=1))
        bound = _window_max(lim, order) * (1 + tol) + _rounding(pos, order, dt, ulps)
        out[f"tcp {key}"] = float((mag / bound).max(initial=0.0))
    x = axis_space(np.asarray(q, dtype=float), robot)
    for order, d in enumerate(differences(x, dt), start=1):
        for i, axis in enumerate(robot.axes):
            lim = (axis.velocity, axis.acceleration, axis.jerk)[order - 1]
            bound = lim * (1 + tol) + _rounding(x[:, i], order, dt, ulps)
            out[f"A{i + 1} {'vaj'[order - 1]}"] = float((np.abs(d[:, i]) / bound).max(initial=0.0))
    qq = np.asarray(q, dtype=float)
    lo = np.array([a.position[0] for a in robot.axes])
    hi = np.array([a.position[1] for a in robot.axes])
    out["position"] = float(max(np.max(lo - qq), np.max(qq - hi), 0.0) / 1e-9)
    return out


def result_problems(result: Any, robot: Any, **kw: Any) -> list[str]:
    """``limit_problems`` of a PlanResult with each sample's limits from its segment's
    (``--v-max`` / ``--a-max`` / ``--j-max`` or the points' own)."""
    task = result.task
    seg = np.asarray(task.segment)
    lims = {k: np.array([getattr(s, k) for s in task.segments])[seg] for k in ("v_max", "a_max", "j_max")}
    return limit_problems(task.t, task.pos, result.joint.q, robot, **lims, **kw)
