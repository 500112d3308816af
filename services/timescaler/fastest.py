"""Fastest feasible speeds: every speed the points file leaves blank is chosen to minimise the
duration under every limit (TCP velocity, acceleration with its normal part, jerk; joint
velocity, acceleration and jerk of A1..A4 and the A5 shaft).  Speeds the file gives stay, or with
``capped`` (the planning loop's default, ``services.timescaler.planning``) are caps lowered only
as far as a limit needs.  The whole-plan check is passed in (``check``): this module does not
import the kinematics stage.

What is chosen (docs/fastest.md):

* the speed at each blend entry (``v`` left blank): as high as the lines on both sides can reach
  and the blend can take (a forward-backward pass over the S-curve reach of the lines);
* the speed profile through each blend: :class:`SpeedSplineLaw`, the speed as a C2 cubic spline
  of arc length (zero slope at the ends, so the acceleration is zero where the lines meet),
  optimised by SLSQP for the least time under all the limits on a grid; the quintic law of the
  thesis with the best mid speed is the fallback and is taken where it is faster.  A user
  ``v_blend`` fixes the spline at the blend's middle and caps it at the larger of the entry
  speed and ``v_blend`` everywhere (a slow-down stays a slow-down);
* the S-curve limits of lines and arcs (v, a, j of the law, never above the TCP limits): lowered
  only as far as the joints (and on an arc the normal acceleration v^2 kappa and its jerk) need;
* an arc whose S-curve had to lower its speed or acceleration: :class:`ArcSplineLaw` (jerk
  ramps from rest around a speed spline optimised like a blend's) where it is faster.

Every candidate is checked on the segment's own samples (the path derivatives along s from
``services.timescaler.bound.chain_path``, exact IK derivatives, interpolated to the law's
samples) with a small margin; the chosen plan is then checked as a whole exactly as the
kinematics stage does, and any segment that still breaks a limit (the wrist, which the local
checks take linear in arc length, or a sample phase) is slowed by time-scaling its limits until
none does.  If the result is not faster than the plan with the blanks at their default meaning,
and that plan is feasible, that plan is returned.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from shared.checks import CHECK_CAUSE
from shared.config import RobotConfig
from shared.errors import SegmentError
from shared.segments import PIECES, Segment, SegmentKind, SegmentPlan, meets_blend

from services.timescaler import core as ts
from services.timescaler.bound import chain_path
from services.timescaler.quintic import QuinticLaw, plan_quintic
from services.timescaler.scurve import SCurve, plan_scurve, reachable_speed
from services.timescaler.slsqp import Result, minimize_slsqp
from services.timescaler.slsqp import direct as slsqp_direct

__all__ = ["KNOTS", "MARGIN", "ArcSplineLaw", "Choice", "SpeedSplineLaw", "choose"]

#: local checks keep every quantity at or below (1 - MARGIN) of its limit
MARGIN = 2e-4
#: knot intervals of the blend speed spline: KNOTS when only the TCP limits can bind in the
#: blend, KNOTS_JOINTS when joint rows enter the NLP (SLSQP's cost grows with rows x variables^2)
KNOTS = 24
KNOTS_JOINTS = 16
#: Gauss-Legendre nodes on [0, 1] for the time integral 1 / v
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
#: table intervals per knot interval for the inverse s(t)
_TABLE = 24
#: the blend NLP starts with the rows whose g (1 - quantity / limit) is below this; rows that
#: end up broken are added from those below it too (``_BlendProblem.solve``)
SCREEN = 0.6


# --------------------------------------------------------------------------- BLAS threads
_BLAS: list[Any] = []     # the threadpoolctl controller, made once (see _single_thread_blas)


def _single_thread_blas() -> Any:
    """Context: BLAS on one thread, restored afterwards (threadpoolctl).  SLSQP solves many tiny
    least-squares problems; BLAS threads make each one tens of times slower on a busy machine.
    The controller (which lists the loaded libraries, ~2 ms a time) is made once, at the first
    solve, when scipy's libraries are loaded (the caller imports scipy.optimize first)."""
    if not _BLAS:
        from threadpoolctl import ThreadpoolController
        _BLAS.append(ThreadpoolController())
    return _BLAS[0].limit(limits=1, user_api="blas")


# --------------------------------------------------------------------------- the blend law
def clamped_knots(length: float, intervals: int, breaks: Any = None) -> np.ndarray:
    """Knot vector of a clamped cubic B-spline with ``intervals`` equal intervals on [0, length],
    or on the given ``breaks`` (increasing, 0 .. length, intervals + 1 of them)."""
    inner = np.linspace(0.0, length, intervals + 1) if breaks is None else np.asarray(breaks, dtype=float)
    return np.concatenate([[inner[0]] * 3, inner, [inner[-1]] * 3])


def graded_breaks(length: float, intervals: int, grade: float = 0.8) -> np.ndarray:
    """Breakpoints on [0, length] denser at both ends: s = length (x - grade sin(2 pi x) / (2 pi))
    at equal steps of x; the end intervals are (1 - grade) of the mean, the middle ones
    (1 + grade) (an arc's spline meets its ramps from rest there, where the speed bends most)."""
    x = np.linspace(0.0, 1.0, intervals + 1)
    out = length * (x - grade * np.sin(2.0 * np.pi * x) / (2.0 * np.pi))
    out[0], out[-1] = 0.0, length
    return out


class SpeedSplineLaw:
    """Speed as a function of arc length: ``sdot = v(s)``, a clamped cubic B-spline on equal
    knot intervals over [0, length] with ``coefficients`` c_0..c_{K+2}; c_0 = c_1 and
    c_{K+1} = c_{K+2} give zero slope at both ends.

    Then sddot = v v', sdddot = v (v'^2 + v v''): v is C2, the acceleration is zero at both ends
    and the trajectory is C2 where it meets a line's S-curve (which ends at zero acceleration).
    The speed stays within [min c, max c] (convex hull of the B-spline).  Time t(s) = integral
    ds / v (Gauss-Legendre); ``evaluate(t)`` inverts it (a table, cubic Hermite guess, two Newton
    steps), vectorised.  Interface of the other laws: ``duration``, ``evaluate``, ``to_dict`` /
    ``from_dict``; ``v0`` / ``v1`` the end speeds, ``v_mid`` v(length / 2)."""

    def __init__(self, length: float, coefficients: Any, sloped: bool = False, breaks: Any = None) -> None:
        self.length = float(length)
        c = np.asarray(coefficients, dtype=float)
        self.coefficients = c
        self.sloped = bool(sloped)
        if not (self.length > 0 and c.ndim == 1 and c.size >= 4 and np.all(np.isfinite(c))
                and np.all(c > 0) and (self.sloped or (c[0] == c[1] and c[-1] == c[-2]))):
            raise ValueError("SpeedSplineLaw: positive coefficients with c0 == c1 and c[-1] == c[-2] "
                             "(zero slope at the ends), length > 0")
        intervals = c.size - 3
        self.breaks = None if breaks is None else np.asarray(breaks, dtype=float)
        if self.breaks is not None and not (self.breaks.shape == (intervals + 1,) and self.breaks[0] == 0.0
                                            and abs(self.breaks[-1] - self.length) <= 1e-12 * self.length
                                            and np.all(np.diff(self.breaks) > 0)):
            raise ValueError("SpeedSplineLaw: breaks 0 .. length, increasing, one more than the intervals")
        self.knots = clamped_knots(self.length, intervals, self.breaks)
        from scipy.interpolate import BSpline  # scipy only where the optimiser runs (start-up)
        self.spline = BSpline(self.knots, c, 3, extrapolate=False)
        self._d1 = self.spline.derivative(1)
        self._d2 = self.spline.derivative(2)
        br = self.knots[3:-3]
        tab_s = np.concatenate([(br[:-1, None] + np.diff(br)[:, None] * np.arange(_TABLE)[None, :] / _TABLE)
                                .reshape(-1), [self.length]])
        h = np.diff(tab_s)
        nodes = tab_s[:-1, None] + h[:, None] * _GL_X[None, :]
        dt = (h[:, None] * _GL_W[None, :] / self.spline(nodes)).sum(axis=1)
        self._tab_s = tab_s
        self._tab_t = np.concatenate([[0.0], np.cumsum(dt)])
        self._tab_v = self.spline(tab_s)
        self.duration = float(self._tab_t[-1])
        self.v0 = float(c[0])
        self.v1 = float(c[-1])
        self.v_mid = float(self.spline(0.5 * self.length))

    def _t_of_s(self, s: np.ndarray, i: np.ndarray) -> np.ndarray:
        s0 = self._tab_s[i]
        h = s - s0
        nodes = s0[:, None] + h[:, None] * _GL_X[None, :]
        return self._tab_t[i] + (h[:, None] * _GL_W[None, :] / self.spline(nodes)).sum(axis=1)

    def s_of_t(self, t: Any) -> np.ndarray:
        """Arc length at times ``t`` (clipped to [0, duration])."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)
        tt, ss, vv = self._tab_t, self._tab_s, self._tab_v
        i = np.clip(np.searchsorted(tt, t, side="right") - 1, 0, tt.size - 2)
        h = tt[i + 1] - tt[i]
        u = (t - tt[i]) / h
        h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
        h01, h11 = -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
        s = h00 * ss[i] + h10 * h * vv[i] + h01 * ss[i + 1] + h11 * h * vv[i + 1]
        s = np.clip(s, ss[i], ss[i + 1])
        # the Hermite guess is accurate to ~(table step)^4; one Newton step on t(s) - t with
        # t'(s) = 1 / v(s) takes it to rounding
        j = np.clip(np.searchsorted(ss, s, side="right") - 1, 0, ss.size - 2)
        s = np.clip(s - (self._t_of_s(s, j) - t) * self.spline(s), 0.0, self.length)
        return np.where(t <= 0.0, 0.0, np.where(t >= self.duration, self.length, s))

    def evaluate(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, speed, acceleration and jerk along the path at times ``t`` (clipped)."""
        s = self.s_of_t(t)
        v = self.spline(s)
        vs = self._d1(s)
        vss = self._d2(s)
        return s, v, v * vs, v * (vs * vs + v * vss)

    def to_dict(self) -> dict[str, Any]:
        out = {"length": self.length, "coefficients": self.coefficients.tolist(), "sloped": self.sloped}
        if self.breaks is not None:
            out["breaks"] = self.breaks.tolist()
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SpeedSplineLaw:
        return cls(d["length"], d["coefficients"], bool(d.get("sloped", False)), d.get("breaks"))


class ArcSplineLaw:
    """An arc from rest to rest: a jerk ramp from rest (jerk ``jerk`` [m/s^3] for ``tau`` [s]:
    s = j t^3 / 6, speed v_e = j tau^2 / 2, acceleration a_e = j tau at its end), then the speed
    as a cubic B-spline of arc length (:class:`SpeedSplineLaw` with ``coefficients``, its end
    slopes v' = +-a_e / v_e so that the acceleration v v' is continuous at both merges), then
    the mirrored ramp to rest.  Position, speed and acceleration are continuous (C2); the jerk
    jumps at the two merges as an S-curve's does between its phases.  Interface of the other
    laws: ``duration``, ``evaluate``, ``to_dict`` / ``from_dict``, ``v0`` = ``v1`` = 0."""

    def __init__(self, length: float, jerk: float, tau: float, coefficients: Any, grade: float = 0.0) -> None:
        self.length, self.jerk, self.tau = float(length), float(jerk), float(tau)
        j, tau = self.jerk, self.tau
        self.v_e, self.a_e, self.s_e = 0.5 * j * tau * tau, j * tau, j * tau ** 3 / 6.0
        if not (math.isfinite(j) and math.isfinite(tau) and j > 0 and tau > 0
                and 0.0 < 2.0 * self.s_e < self.length):
            raise ValueError("ArcSplineLaw: jerk > 0, tau > 0 and the two ramps shorter than the arc")
        self.grade = float(grade)
        c = np.asarray(coefficients, dtype=float)
        lm = self.length - 2.0 * self.s_e
        br = graded_breaks(lm, c.size - 3, self.grade)
        self.middle = SpeedSplineLaw(lm, c, sloped=True, breaks=br)
        ends = _arc_ends(lm, c.size - 3, self.grade, j, tau)
        got = (c[0], c[1], c[-2], c[-1])
        if not all(abs(x - y) <= 1e-9 * max(abs(y), 1e-12) for x, y in zip(got, ends)):
            raise ValueError("ArcSplineLaw: the spline must meet the ramps with their speed, acceleration and jerk")
        self.coefficients = c
        self.duration = 2.0 * tau + self.middle.duration
        self.v0 = self.v1 = 0.0
        self.v_mid = self.middle.v_mid

    def evaluate(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, speed, acceleration and jerk along the path at times ``t`` (clipped)."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)
        j, tau = self.jerk, self.tau
        s, v, a, jj = (np.empty_like(t) for _ in range(4))
        head = t < tau
        tail = (t > self.duration - tau) & ~head
        mid = ~head & ~tail
        th = t[head]
        s[head], v[head], a[head], jj[head] = j * th ** 3 / 6.0, 0.5 * j * th ** 2, j * th, j
        r = self.duration - t[tail]
        s[tail], v[tail], a[tail], jj[tail] = self.length - j * r ** 3 / 6.0, 0.5 * j * r ** 2, -j * r, j
        sm, vm, am, jm = self.middle.evaluate(t[mid] - tau)
        s[mid], v[mid], a[mid], jj[mid] = self.s_e + sm, vm, am, jm
        return s, v, a, jj

    def to_dict(self) -> dict[str, Any]:
        return {"length": self.length, "jerk": self.jerk, "tau": self.tau,
                "coefficients": self.coefficients.tolist(), "grade": self.grade}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ArcSplineLaw:
        return cls(d["length"], d["jerk"], d["tau"], d["coefficients"], d.get("grade", 0.0))


# --------------------------------------------------------------------------- local checks
@dataclass
class _Path:
    """One segment's path data on its arc-length grid (see bound.ChainPath), with the limits
    the local checks use: TCP (v, a, j) and joints (N... per axis)."""

    s: np.ndarray
    data: np.ndarray            # (N, 24): d1, d2, d3, qs, qss, qsss
    gram: np.ndarray            # (N, 6): d1.d1, d2.d2, d3.d3, d1.d2, d1.d3, d2.d3
    kappa: np.ndarray
    qs: np.ndarray
    qss: np.ndarray
    qsss: np.ndarray
    ok: np.ndarray
    straight: bool
    #: (N - 1, 24): data[i + 1] - data[i], the step of the linear interpolation of every column
    #: (made once; the local checks interpolate thousands of samples per candidate law)
    step: np.ndarray = field(init=False, repr=False)
    #: (first column, last + 1) -> contiguous copies of those columns of ``data`` and ``step``
    #: (the local checks gather them by row: ``np.take`` of a contiguous block is twice as fast
    #: as fancy-indexing a column slice, and gives the same values)
    blocks: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.step = self.data[1:] - self.data[:-1]
        self.blocks = {ab: (np.ascontiguousarray(self.data[:, ab[0]:ab[1]]),
                            np.ascontiguousarray(self.step[:, ab[0]:ab[1]]))
                       for ab in ((0, 9), (9, 14), (14, 19), (19, 24))}


def _segment_path(plan: SegmentPlan, robot: RobotConfig, k: int) -> _Path:
    # the wrist (A4 and the A5 shaft) follows its own S-curve by the clock, not the arc length:
    # its limits are kept by the span's duration (``choose`` stretches a span shorter than the
    # wrist's own time), so the local checks take the path with the wrist's motion left out
    # (the same path for a still wrist); the whole-plan check sees both together
    cp = chain_path(plan, robot, (k,), jerk=True, wrist_still=True)
    d1, d2, d3 = cp.d1, cp.d2, cp.d3
    assert cp.qs is not None and cp.qss is not None and cp.qsss is not None  # jerk=True gives all three
    data = np.hstack([d1, d2, d3, cp.qs, cp.qss, cp.qsss])
    gram = np.stack([np.einsum("ij,ij->i", a, b) for a, b in
                     ((d1, d1), (d2, d2), (d3, d3), (d1, d2), (d1, d3), (d2, d3))], axis=1)
    return _Path(cp.s, data, gram, cp.kappa, cp.qs, cp.qss, cp.qsss, cp.ok,
                 plan.segments[k].kind == SegmentKind.LINE or float(cp.kappa.max()) == 0.0)


@dataclass(frozen=True)
class _Limits:
    """Limits a law must keep: TCP v, a, j and joint (5,) arrays; ``scale`` is the time-scaling
    factor lambda of a repaired segment (TCP and joint limits times lambda^order)."""

    v: float
    a: float
    j: float
    jv: np.ndarray
    ja: np.ndarray
    jj: np.ndarray

    def scaled(self, lam: float) -> _Limits:
        return _Limits(self.v * lam, self.a * lam ** 2, self.j * lam ** 3, self.jv * lam,
                       self.ja * lam ** 2, self.jj * lam ** 3)


def _limits(seg: Segment, robot: RobotConfig, lam: float = 1.0) -> _Limits:
    lim = _Limits(seg.v_max, seg.a_max, seg.j_max, np.asarray(robot.velocity_max, dtype=float),
                  np.asarray(robot.acceleration_max, dtype=float), np.asarray(robot.jerk_max, dtype=float))
    return lim if lam == 1.0 else lim.scaled(lam)


def _interp(path: _Path, s: np.ndarray) -> np.ndarray:
    g = path.s
    i = np.clip(np.searchsorted(g, s, side="right") - 1, 0, g.size - 2)
    w = ((s - g[i]) / (g[i + 1] - g[i]))[:, None]
    return path.data[i] * (1.0 - w) + path.data[i + 1] * w


def _ratio(path: _Path, lim: _Limits, s: np.ndarray, sd: np.ndarray, sdd: np.ndarray,
           sddd: np.ndarray, tcp: bool = True, stop: float = math.inf) -> float:
    """Largest |quantity| / limit over the samples (TCP and joints; TCP skipped on a line where
    the law's own limits already hold it); with ``stop``, a ratio above it as soon as one is
    found (the TCP's, then the joints' order by order: the rest cannot lower it), else the
    largest."""
    g = path.s
    i = np.clip(np.searchsorted(g, s, side="right") - 1, 0, g.size - 2)
    w = ((s - g[i]) / (g[i + 1] - g[i]))[:, None]

    def cols(a: int, b: int) -> np.ndarray:
        # lo + (hi - lo) w with hi - lo the path's step (the same subtraction, made once)
        lo, step = path.blocks[(a, b)]
        return np.take(lo, i, axis=0) + np.take(step, i, axis=0) * w

    sd_, sdd_, sddd_ = sd[:, None], sdd[:, None], sddd[:, None]
    r = 0.0
    if tcp:
        d = cols(0, 9)
        d1, d2, d3 = d[:, 0:3], d[:, 3:6], d[:, 6:9]
        acc = d2 * sd_ ** 2 + d1 * sdd_
        jerk = d3 * sd_ ** 3 + 3.0 * d2 * (sd_ * sdd_) + d1 * sddd_
        # the speed is not a sampled peak of a derivative: up to the limit itself is fine
        r = max(float(np.abs(sd).max()) / lim.v * (1.0 - MARGIN) / (1.0 + 1e-10),
                float(np.sqrt(np.einsum("ij,ij->i", acc, acc).max())) / lim.a,
                float(np.sqrt(np.einsum("ij,ij->i", jerk, jerk).max())) / lim.j)
        if r > stop:
            return r
    # the joints order by order, each column block interpolated when it is needed: above
    # ``stop`` after velocity or acceleration, the higher orders cannot lower the ratio
    qs = cols(9, 14)
    r = max(r, float((np.abs(qs * sd_) / lim.jv).max()))
    if r > stop:
        return r
    qss = cols(14, 19)
    r = max(r, float((np.abs(qs * sdd_ + qss * sd_ ** 2) / lim.ja).max()))
    if r > stop:
        return r
    qsss = cols(19, 24)
    q3 = qs * sddd_ + 3.0 * qss * (sd_ * sdd_) + qsss * sd_ ** 3
    return max(r, float((np.abs(q3) / lim.jj).max()))


_AXES = ("A1", "A2", "A3", "A4", "the A5 shaft")


def binding(path: _Path, lim: _Limits, law: Any, cycle: float, tcp: bool = True) -> str:
    """The limit a law breaks most by the local check, e.g. ``the A3 jerk limit 400 rad/s^3``
    or ``the TCP jerk limit 0.4 m/s^3`` (to say why a value was lowered)."""
    s, sd, sdd, sddd = law.evaluate(_law_samples(law, cycle))
    d = _interp(path, s)
    d1, d2, d3 = d[:, 0:3], d[:, 3:6], d[:, 6:9]
    qs, qss, qsss = d[:, 9:14], d[:, 14:19], d[:, 19:24]
    sd_, sdd_, sddd_ = sd[:, None], sdd[:, None], sddd[:, None]
    found: list[tuple[float, str]] = []
    if tcp:
        acc = d2 * sd_ ** 2 + d1 * sdd_
        jerk = d3 * sd_ ** 3 + 3.0 * d2 * (sd_ * sdd_) + d1 * sddd_
        found += [(float(np.sqrt(np.einsum("ij,ij->i", acc, acc).max())) / lim.a,
                   f"the TCP acceleration limit {lim.a:.4g} m/s^2"),
                  (float(np.sqrt(np.einsum("ij,ij->i", jerk, jerk).max())) / lim.j,
                   f"the TCP jerk limit {lim.j:.4g} m/s^3")]
    for q, L, what, unit in ((qs * sd_, lim.jv, "velocity", "rad/s"),
                             (qs * sdd_ + qss * sd_ ** 2, lim.ja, "acceleration", "rad/s^2"),
                             (qs * sddd_ + 3.0 * qss * (sd_ * sdd_) + qsss * sd_ ** 3, lim.jj, "jerk", "rad/s^3")):
        r = (np.abs(q) / L).max(axis=0)
        k = int(np.argmax(r))
        found.append((float(r[k]), f"the {_AXES[k]} {what} limit {L[k]:.4g} {unit}"))
    return max(found)[1]


def _law_samples(law: Any, cycle: float) -> np.ndarray:
    """Local sample times of a law: four per cycle (the real check samples at the cycle, in a
    phase the local check does not know), at least 256, at most 3000."""
    T = law.duration
    n = int(min(max(math.ceil(min(4.0 * T / cycle, 3000.0)), 256), 3000))  # min first: T may be 1e306 s
    return np.linspace(0.0, T, n + 1)


def _law_ratio(path: _Path, lim: _Limits, law: Any, cycle: float, tcp: bool = True,
               stop: float = math.inf, memo: dict | None = None) -> float:
    """:func:`_ratio` over the law's local samples (:func:`_law_samples`); with a ``memo`` (a
    plan's), a law already evaluated at this cycle is not evaluated again (the same law object:
    see :func:`_speed_spline`)."""
    key = ("samples", id(law), cycle)
    if memo is not None and key in memo:
        s, sd, sdd, sddd = memo[key][1]
    else:
        s, sd, sdd, sddd = law.evaluate(_law_samples(law, cycle))
        if memo is not None:
            memo[key] = (law, (s, sd, sdd, sddd))     # the law kept with it: its id stays its own
    return _ratio(path, lim, s, sd, sdd, sddd, tcp, stop)


def _speed_spline(length: float, coefficients: np.ndarray, memo: dict | None) -> SpeedSplineLaw:
    """``SpeedSplineLaw(length, coefficients)``; with a ``memo`` (a plan's), one object for equal
    length and coefficients (bit for bit), which is what a new one would compute (the congruent
    blends of a cuboid get equal coefficients from the NLP's memo).  Raises ValueError as the
    law does."""
    if memo is None:
        return SpeedSplineLaw(length, coefficients)
    key = ("spline", float(length), np.asarray(coefficients, dtype=float).tobytes())
    if key not in memo:
        try:
            memo[key] = SpeedSplineLaw(length, coefficients)
        except ValueError as e:
            memo[key] = e
    got = memo[key]
    if isinstance(got, ValueError):
        raise got
    return got


# --------------------------------------------------------------------------- S-curve limits
@dataclass
class _SLimits:
    """S-curve limits of a line or an arc: v, a, j of the law."""

    v: float
    a: float
    j: float


def _scurve(seg: Segment, v0: float, v1: float, sl: _SLimits) -> SCurve:
    return plan_scurve(seg.length, v0, v1, sl.v, sl.a, sl.j, name=seg.name)


def _velocity_cap(path: _Path, lim: _Limits) -> float:
    """Largest constant speed at which every joint velocity stays in its limit on the path."""
    qs = np.abs(path.qs[path.ok])
    with np.errstate(divide="ignore"):
        caps = np.where(qs > 0, lim.jv / np.where(qs > 0, qs, 1.0), np.inf)
    return float(caps.min()) if caps.size else math.inf


def _conservative(path: _Path, lim: _Limits) -> _SLimits:
    """S-curve limits (v, a, j) under which every joint limit holds on a straight segment for any
    profile within them (|q2| <= |q_s| a + |q_ss| v^2, |q3| <= |q_s| j + 3 |q_ss| v a +
    |q_sss| v^3 pointwise, q2 and q3 the joint acceleration and jerk); the speed is lowered until
    acceleration and jerk keep a useful share of the TCP limits."""
    ok = path.ok
    qs, qss, qsss = np.abs(path.qs[ok]), np.abs(path.qss[ok]), np.abs(path.qsss[ok])
    target = 1.0 - MARGIN
    v = min(lim.v, _velocity_cap(path, lim) * target)
    a, j = lim.a, lim.j
    for _ in range(40):
        with np.errstate(divide="ignore", invalid="ignore"):
            a_c = np.where(qs > 0, (lim.ja * target - qss * v * v) / np.where(qs > 0, qs, 1.0), np.inf)
            a = float(min(lim.a, a_c.min(initial=np.inf)))
            j_c = np.where(qs > 0, (lim.jj * target - 3 * qss * v * a - qsss * v ** 3)
                           / np.where(qs > 0, qs, 1.0), np.inf)
            j = float(min(lim.j, j_c.min(initial=np.inf)))
        if a >= 0.25 * lim.a and j >= 0.25 * lim.j:
            break
        v *= 0.85
    return _SLimits(v, max(a, 1e-9 * lim.a), max(j, 1e-9 * lim.j))


def _fit_scurve(seg: Segment, path: _Path, lim: _Limits, v0: float, v1: float, cycle: float,
                start: _SLimits | None = None, why: dict[int, str] | None = None
                ) -> tuple[_SLimits, SCurve] | None:
    """The fastest S-curve limits (v, a, j), each at most the TCP limit, for which the law from
    v0 to v1 keeps every limit on the segment (lines: joints; arcs: TCP with the normal part
    and joints); None when even slow limits fail (e.g. v0, v1 themselves break a limit).
    ``why``: where the law at the TCP limits breaks a limit, the one it breaks most is recorded
    by segment index (:func:`binding`)."""
    tcp = not path.straight
    v_floor = max(v0, v1)
    target = (1.0 - MARGIN)

    def ratio(sl: _SLimits) -> float:
        try:
            law = _scurve(seg, v0, v1, sl)
        except SegmentError:
            return math.inf
        return _law_ratio(path, lim, law, cycle, tcp, stop=target)

    v_cap = min(lim.v, _velocity_cap(path, lim) * target)
    if not path.straight:
        kmax = float(path.kappa.max())
        if kmax > 0:
            v_cap = min(v_cap, math.sqrt(lim.a / kmax) * target, (lim.j / kmax ** 2) ** (1 / 3) * target)
    v_cap = max(v_cap, v_floor)
    if why is not None and seg.index not in why:
        try:
            top_law = _scurve(seg, v0, v1, _SLimits(max(lim.v, v_floor), lim.a, lim.j))
            if _law_ratio(path, lim, top_law, cycle, tcp) > target:
                why[seg.index] = binding(path, lim, top_law, cycle, tcp)
        except SegmentError:
            pass
    sl = start or _SLimits(v_cap, lim.a, lim.j)
    sl = _SLimits(min(max(sl.v, v_floor), v_cap), min(sl.a, lim.a), min(sl.j, lim.j))
    r = ratio(sl)
    jerk_only = None
    if r > target and tcp:
        # on a curve the normal part adds to the jerk where the tangential jerk phases run: the
        # jerk along the path alone lowered (the speed and acceleration kept) is often enough
        # and costs only the jerk phases' time
        lo, hi = 0.0, sl.j
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            if ratio(replace(sl, j=mid)) <= target:
                lo = mid
            else:
                hi = mid
        if lo > 0.02 * sl.j:
            jerk_only = replace(sl, j=lo)
            if lo > 0.5 * sl.j:     # at most halved: taken without the time-scaled search (which lowers v and a too)
                return jerk_only, _scurve(seg, v0, v1, jerk_only)
    if r > target:
        # time-scale the law's limits down (lambda, lambda^2, lambda^3) until it fits
        lo, hi = 0.0, 1.0
        best = None
        for _ in range(40):
            mid = 0.5 * (lo + hi) if best is not None or hi < 1.0 else 0.5
            cand = _SLimits(max(sl.v * mid, v_floor), sl.a * mid * mid, sl.j * mid ** 3)
            if ratio(cand) <= target:
                lo, best = mid, cand
            else:
                hi = mid
            if hi - lo < 1e-3:
                break
        if best is None:
            return None
        sl = best
    # raise each limit in turn toward the TCP limit while the law stays feasible
    for _ in range(2):
        changed = False
        for name, top in (("a", lim.a), ("j", lim.j), ("v", v_cap)):
            cur = getattr(sl, name)
            if cur >= top * (1.0 - 1e-9):
                continue
            trial = replace(sl, **{name: top})
            if ratio(trial) <= target:
                sl, changed = trial, True
                continue
            lo, hi = cur, top
            for _ in range(14):
                mid = 0.5 * (lo + hi)
                if ratio(replace(sl, **{name: mid})) <= target:
                    lo = mid
                else:
                    hi = mid
                if hi - lo <= 2e-3 * hi:      # 0.2 %: finer costs a check a step for less time
                    break
            if lo > cur * (1.0 + 1e-4):
                sl, changed = replace(sl, **{name: lo}), True
        if not changed:
            break
    law = _scurve(seg, v0, v1, sl)
    if jerk_only is not None:
        alt = _scurve(seg, v0, v1, jerk_only)
        if alt.duration < law.duration:
            return jerk_only, alt
    return sl, law


# --------------------------------------------------------------------------- blend laws
class _BlendProblem:
    """The NLP of a blend's speed B-spline: variables are the interior coefficients and, when
    ``u_free``, the end speed u (the four end coefficients, so the slope stays zero), all
    scaled by v_ref; the least time under the TCP and joint limits on a grid, with analytic
    gradients.  Speed bounds are bounds on the coefficients (convex hull: v <= max c); a fixed
    mid speed is one linear equality."""

    def __init__(self, path: _Path, lim: _Limits, length: float, u: float, m_fixed: float | None,
                 knots: int = KNOTS, per: int = 6, u_free: bool = False, m_cap: float | None = None,
                 c_ends: tuple[float, ...] | None = None, breaks: Any = None,
                 v_ref: float | None = None, memo: dict | None = None) -> None:
        self.path, self.lim, self.L, self.u, self.m_fixed = path, lim, length, u, m_fixed
        #: solves already made in this plan, by their inputs' exact bytes (see :meth:`solve`)
        self.memo = memo
        self.m_cap = m_cap
        K = knots
        self.K = K
        n = K + 3
        self.n = n
        t = clamped_knots(length, K, breaks)
        br = t[3:-3]
        hb = np.diff(br)
        grid = np.concatenate([(br[:-1, None] + hb[:, None] * np.arange(per)[None, :] / per).reshape(-1), [length]])
        from scipy.interpolate import BSpline  # scipy only where the optimiser runs (start-up)
        basis = BSpline(t, np.eye(n), 3, extrapolate=False)
        # variables -> coefficients: c = E (w v_ref) + c_fixed
        ends = [0, 1, n - 2, n - 1] if c_ends is None or len(c_ends) == 4 else [0, 1, 2, n - 3, n - 2, n - 1]
        interior = [k for k in range(n) if k not in ends]
        self.u_free = u_free
        E = np.zeros((n, len(interior) + (1 if u_free else 0)))
        col = 0
        if u_free:
            E[ends, 0] = 1.0
            col = 1
        for i, k in enumerate(interior):
            E[k, col + i] = 1.0
        self.E = E
        self.c_fixed = np.zeros(n)
        if not u_free:
            # the four end coefficients: u and u (zero slope), or ``c_ends`` (four or six: an
            # arc's spline meeting its ramps from rest with their acceleration and jerk)
            self.c_fixed[ends] = u if c_ends is None else c_ends
        self.v_ref = max(u, m_fixed or 0.0, m_cap or 0.0, 1e-6) if v_ref is None else v_ref
        B0 = np.nan_to_num(basis(grid))
        self.B0, self.B1, self.B2 = B0, np.nan_to_num(basis.derivative(1)(grid)), \
            np.nan_to_num(basis.derivative(2)(grid))
        self.B0E, self.B1E, self.B2E = (M @ E * self.v_ref for M in (self.B0, self.B1, self.B2))
        qn = (br[:-1, None] + hb[:, None] * _GL_X[None, :]).reshape(-1)
        Bq = np.nan_to_num(basis(qn))
        self.Bq, self.BqE = Bq, Bq @ E * self.v_ref
        self.wq = (hb[:, None] * _GL_W[None, :]).reshape(-1)
        self.Bmid = np.nan_to_num(basis(np.array([0.5 * length])))[0]
        d = _interp(path, grid)
        self.grid = grid
        gi = np.clip(np.searchsorted(path.s, grid, side="right") - 1, 0, path.s.size - 2)
        w = ((grid - path.s[gi]) / (path.s[gi + 1] - path.s[gi]))[:, None]
        self.G = path.gram[gi] * (1 - w) + path.gram[gi + 1] * w
        self.qs, self.qss, self.qsss = d[:, 9:14], d[:, 14:19], d[:, 19:24]
        # joint rows that can bind somewhere (conservative over |sdot| <= v_hi, |sddot| <= a,
        # |sdddot| <= j + kappa^2 v_hi^3); the others are left out of the NLP
        vc = self.v_hi = lim.v
        kap2 = np.maximum(self.G[:, 1], 0.0)[:, None]
        b1 = np.abs(self.qs) * vc
        b2 = np.abs(self.qs) * lim.a + np.abs(self.qss) * vc * vc
        b3 = np.abs(self.qs) * (lim.j + kap2 * vc ** 3) + 3 * np.abs(self.qss) * vc * lim.a \
            + np.abs(self.qsss) * vc ** 3
        self.rows1 = b1 > lim.jv * 0.999
        self.rows2 = b2 > lim.ja * 0.999
        self.rows3 = b3 > lim.jj * 0.999
        # the joint rows as (grid index, axis) pairs by order, those of an order none of which
        # can bind left out (as empty pairs)
        self._orders = (1, 2, 3)
        self._pairs = [np.nonzero(r) for r in (self.rows1, self.rows2, self.rows3)]
        self._blocks: tuple[bytes | None, list[tuple[np.ndarray, ...]]] | None = None
        self.scale = 1.0
        self.result: Result | None = None

    @property
    def size(self) -> int:
        return self.E.shape[1]

    def coefficients(self, w: np.ndarray) -> np.ndarray:
        return self.E @ (np.asarray(w) * self.v_ref) + self.c_fixed

    def objective(self, w: np.ndarray) -> tuple[float, np.ndarray]:
        c = self.coefficients(w)
        v = np.maximum(self.Bq @ c, 1e-9)
        T = float((self.wq / v).sum())
        return T, -(self.wq / v ** 2) @ self.BqE

    def _row_blocks(self, active: np.ndarray | None) -> list[tuple[Any, ...]]:
        """The rows asked for, block by block (TCP acceleration and jerk over the grid, then each
        joint order's one-sided pairs - and + over its rows that can bind, as one block: the -
        rows first, their count last), from a mask over all the rows (None: every row), with
        what the rows need that does not change with the iterate gathered once: (grid indices,
        then the path data and the basis rows B0E, B1E, B2E of those indices); cached for the
        last mask (SLSQP asks with one mask many times)."""
        key = None if active is None else active.tobytes()
        if self._blocks is not None and self._blocks[0] == key:
            return self._blocks[1]
        N = self.grid.size
        sizes = [N, N]
        for ii, _ in self._pairs:
            sizes += [ii.size, ii.size]
        if active is None:
            picks = [np.arange(n) for n in sizes]
        else:
            edges = np.concatenate([[0], np.cumsum(sizes)])
            picks = [np.flatnonzero(active[edges[k]:edges[k + 1]]) for k in range(len(sizes))]
        G, B0, B1, B2 = self.G, self.B0E, self.B1E, self.B2E
        ia, ij = picks[0], picks[1]
        out: list[tuple[Any, ...]] = [(ia, G[ia, 1], G[ia, 3], B0[ia], B1[ia]),
                                      (ij, G[ij], B0[ij], B1[ij], B2[ij])]
        for n, (ii_all, aa_all) in enumerate(self._pairs):
            minus, plus = picks[2 + 2 * n], picks[3 + 2 * n]
            ii = np.concatenate([ii_all[minus], ii_all[plus]])
            aa = np.concatenate([aa_all[minus], aa_all[plus]])
            out.append((ii, aa, self.qs[ii, aa], self.qss[ii, aa], self.qsss[ii, aa], B0[ii], B1[ii], B2[ii],
                        minus.size))
        self._blocks = (key, out)
        return out

    def constraints(self, w: np.ndarray, active: np.ndarray | None = None,
                    jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """g(w) >= 0 and its Jacobian (rows x variables); with ``active`` (a mask over all the
        rows) only those rows, in their order (the same values as the full rows' subset: every
        row is computed by the same elementwise operations); without ``jacobian`` None for it.
        The rows are written into one array (and the Jacobian into one matrix) block by block,
        the Jacobian's sums in place: the same operations in the same order as summing
        temporaries, so the same bits."""
        c = self.coefficients(w)
        x, y, z = self.B0 @ c, self.B1 @ c, self.B2 @ c
        lim = self.lim
        sc = self.scale
        blocks = self._row_blocks(active)
        rows = sum(int(b[0].size) for b in blocks)
        g = np.empty(rows)
        J = np.empty((rows, self.size)) if jacobian else None
        # TCP acceleration |d2 x^2 + d1 x y| <= a and jerk |alpha d3 + beta d2 + gamma d1| <= j
        # as norms (squares grow too fast for SLSQP's linearisation)
        ia, k2, c12, B0a, B1a = blocks[0]
        r0, r1 = 0, ia.size
        xa, ya = x[ia], y[ia]
        acc2 = k2 * xa ** 4 + xa * xa * ya * ya + 2 * c12 * xa ** 3 * ya
        an = np.sqrt(np.maximum(acc2, 1e-30))
        g[r0:r1] = 1.0 - an / (lim.a * sc)
        if J is not None:
            dax = 4 * k2 * xa ** 3 + 2 * xa * ya * ya + 6 * c12 * xa * xa * ya
            day = 2 * xa * xa * ya + 2 * c12 * xa ** 3
            fa = 0.5 / (an * lim.a * sc)
            Jb = J[r0:r1]
            np.multiply((fa * dax)[:, None], B0a, out=Jb)
            Jb += (fa * day)[:, None] * B1a
            np.negative(Jb, out=Jb)
        ij, Gj, B0j, B1j, B2j = blocks[1]
        r0, r1 = r1, r1 + ij.size
        xj, yj, zj = x[ij], y[ij], z[ij]
        al, be, ga = xj ** 3, 3 * xj * xj * yj, xj * yj * yj + xj * xj * zj
        g11, g22, g33, g12, g13, g23 = Gj[:, 0], Gj[:, 1], Gj[:, 2], Gj[:, 3], Gj[:, 4], Gj[:, 5]
        j2 = (al * al * g33 + be * be * g22 + ga * ga * g11 + 2 * al * be * g23 + 2 * al * ga * g13
              + 2 * be * ga * g12)
        jn = np.sqrt(np.maximum(j2, 1e-30))
        g[r0:r1] = 1.0 - jn / (lim.j * sc)
        if J is not None:
            dal = 2 * al * g33 + 2 * be * g23 + 2 * ga * g13
            dbe = 2 * be * g22 + 2 * al * g23 + 2 * ga * g12
            dga = 2 * ga * g11 + 2 * al * g13 + 2 * be * g12
            djx = dal * 3 * xj * xj + dbe * 6 * xj * yj + dga * (yj * yj + 2 * xj * zj)
            djy = dbe * 3 * xj * xj + dga * 2 * xj * yj
            djz = dga * xj * xj
            fj = 0.5 / (jn * lim.j * sc)
            Jb = J[r0:r1]
            np.multiply((fj * djx)[:, None], B0j, out=Jb)
            Jb += (fj * djy)[:, None] * B1j
            Jb += (fj * djz)[:, None] * B2j
            np.negative(Jb, out=Jb)
        # joints (only the rows that can bind), one-sided pairs: g = 1 - f / L on the - rows,
        # 1 + f / L on the + rows, the Jacobian -df / L and df / L ((-a) / b is -(a / b))
        for n, order in enumerate(self._orders):
            ii, aa, a_, b_, c_, B0i, B1i, B2i, k_minus = blocks[2 + n]
            if ii.size == 0:
                continue
            r0, r1 = r1, r1 + ii.size
            lim_ax = (lim.jv, lim.ja * sc ** 2, lim.jj * sc ** 3)[order - 1]
            xs, ys, zs = x[ii], y[ii], z[ii]
            L = lim_ax[aa]
            if order == 1:
                f = a_ * xs
            elif order == 2:
                f = a_ * xs * ys + b_ * xs * xs
            else:
                f = a_ * (xs * ys * ys + xs * xs * zs) + 3 * b_ * xs * xs * ys + c_ * xs ** 3
            q = f / L
            g[r0:r0 + k_minus] = 1.0 - q[:k_minus]
            g[r0 + k_minus:r1] = 1.0 + q[k_minus:]
            if J is None:
                continue
            Jb = J[r0:r1]
            if order == 1:
                np.multiply(a_[:, None], B0i, out=Jb)
            elif order == 2:
                np.multiply((a_ * ys + 2 * b_ * xs)[:, None], B0i, out=Jb)
                Jb += (a_ * xs)[:, None] * B1i
            else:
                fx = a_ * (ys * ys + 2 * xs * zs) + 6 * b_ * xs * ys + 3 * c_ * xs * xs
                fy = a_ * 2 * xs * ys + 3 * b_ * xs * xs
                np.multiply(fx[:, None], B0i, out=Jb)
                Jb += fy[:, None] * B1i
                Jb += (a_ * xs * xs)[:, None] * B2i
            np.divide(Jb, L[:, None], out=Jb)
            np.negative(Jb[:k_minus], out=Jb[:k_minus])
        return g, J

    def bounds(self, u_cap: float) -> list[tuple[float, float]]:
        hi = self.v_hi / self.v_ref
        if self.m_fixed is not None:
            # a given v_blend is a slow-down: the speed stays at or below the larger of the
            # entry speed and v_blend (the convex hull bound; unbounded, SLSQP rushes between
            # the entry and the middle and back, e.g. 0.05 -> 0.32 -> 0.03 m/s)
            hi = min(hi, max(u_cap, self.m_fixed) / self.v_ref)
        if self.m_cap is not None:    # a given v_blend as a cap: a slow-down stays one, likewise
            hi = min(hi, max(u_cap, self.m_cap) / self.v_ref)
        b = [(0.02, hi)] * self.size
        if self.u_free:
            b[0] = (0.02, u_cap / self.v_ref)
        return b

    def inputs(self, w0: np.ndarray, u_cap: float | None, maxiter: int) -> tuple:
        """Everything :meth:`solve` reads, as exact bytes and numbers: the basis rows, the
        quadrature, the fixed coefficients, the path data of the rows that enter the NLP (the
        TCP's Gram columns on the grid, the joint derivatives only at the joint rows that can
        bind), the limits, the scale, the bounds, the start and the iteration cap.  Two problems
        with equal inputs run the same floating-point operations (SLSQP and BLAS on one thread
        are deterministic), so their results are equal bit for bit: the congruent blends of a
        cuboid at the thesis limits, whose joint rows cannot bind, are one solve."""
        lim = self.lim
        arrays = [self.B0, self.B1, self.B2, self.Bq, self.wq, self.E, self.c_fixed, self.Bmid, self.G,
                  lim.jv, lim.ja, lim.jj, np.asarray(w0, dtype=float)]
        for ii, aa in self._pairs:
            arrays += [ii, aa, self.qs[ii, aa], self.qss[ii, aa], self.qsss[ii, aa]]
        scalars = (self.v_ref, self.v_hi, self.scale, lim.v, lim.a, lim.j, self.m_fixed, self.m_cap,
                   self.u_free, self.u if u_cap is None else u_cap, maxiter, SCREEN)
        return tuple((a.dtype.str, a.shape, a.tobytes()) for a in map(np.ascontiguousarray, arrays)) + scalars

    def solve(self, w0: np.ndarray, u_cap: float | None = None, maxiter: int = 60) -> np.ndarray:
        """SLSQP on the rows near their limit (g < SCREEN) at the start; rows that end up broken
        are added and the solve repeated (SLSQP's cost grows with the rows).  With a ``memo``, a
        solve whose inputs (:meth:`inputs`) were solved before in the plan returns that result
        (the same bits) without running SLSQP again."""
        if self.memo is None:
            return self._solve(w0, u_cap, maxiter)
        key = self.inputs(w0, u_cap, maxiter)
        if key not in self.memo:
            self.memo[key] = (self._solve(w0, u_cap, maxiter), self.result)
        w, self.result = self.memo[key]
        return w.copy()

    def _solve(self, w0: np.ndarray, u_cap: float | None, maxiter: int) -> np.ndarray:
        w = np.asarray(w0, dtype=float)
        g, _ = self.constraints(w, jacobian=False)
        active = g < SCREEN
        cache: dict = {}

        def cons(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            key = x.tobytes()
            if key not in cache:
                cache.clear()
                cache[key] = self.constraints(x, active)
            return cache[key]

        eq = extra = None
        bm = self.Bmid @ self.E
        rest = float(self.Bmid @ self.c_fixed)
        if self.m_fixed is not None:
            m_fixed = self.m_fixed

            def eq(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                return np.array([bm @ x + rest / self.v_ref - m_fixed / self.v_ref]), bm[None, :]
        if self.m_cap is not None:        # the middle at most the given v_blend
            m_cap = self.m_cap

            def extra(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                return np.array([m_cap / self.v_ref - rest / self.v_ref - bm @ x]), -bm[None, :]
        bounds = self.bounds(self.u if u_cap is None else u_cap)
        slsqp_direct()          # scipy.optimize imported (its libraries loaded) before the BLAS limit
        for _ in range(4):
            with _single_thread_blas():
                res = minimize_slsqp(self.objective, w, bounds, cons, eq, extra, maxiter=maxiter, ftol=1e-10)
            w = np.clip(np.asarray(res.x), [b[0] for b in bounds], [b[1] for b in bounds])
            g, _ = self.constraints(w, jacobian=False)
            add = (g < SCREEN) & ~active
            if not (add & (g < 0.0)).any():
                break
            active |= add
            cache.clear()
        self.result = res
        return w

    def start(self, profile: np.ndarray, u: float) -> np.ndarray:
        """Variables (scaled) whose spline follows ``profile`` (speeds on the grid) with end
        speed u, in the least-squares sense."""
        c_fixed = self.c_fixed.copy()
        E = self.E
        if self.u_free:
            c_fixed[[0, 1, self.n - 2, self.n - 1]] = u
            E = E[:, 1:]
        rhs = profile - self.B0 @ c_fixed
        w, *_ = np.linalg.lstsq(self.B0 @ E * self.v_ref, rhs, rcond=None)
        if self.u_free:
            w = np.concatenate([[u / self.v_ref], w])
        return np.clip(w, 0.02, self.v_hi / self.v_ref)


def _quintic_best(seg: Segment, path: _Path, lim: _Limits, u: float, m_fixed: float | None,
                  cycle: float, m_cap: float | None = None) -> QuinticLaw | None:
    """The thesis law at entry speed u with the fastest feasible mid speed (or the given one),
    the mid speed at most ``m_cap`` (a given v_blend taken as a cap) and the speed limit."""
    target = 1.0 - MARGIN

    def law(m: float) -> QuinticLaw | None:
        try:
            return plan_quintic(seg.length, u, m, name=seg.name)
        except SegmentError:
            return None

    def ok(m: float) -> bool:
        q = law(m)
        return q is not None and _law_ratio(path, lim, q, cycle) <= target

    if m_fixed is not None:
        return law(m_fixed) if ok(m_fixed) else None
    cap = lim.v if m_cap is None else min(lim.v, m_cap)
    if cap > 0 and ok(cap):
        return law(cap)
    # the time falls as m grows; feasibility is usually an interval [m_lo, m_hi]: find a
    # feasible m (from u down, coarse), then bisect up toward the cap (infeasible)
    top = min(u, cap) if u > 0 else cap
    lo = next((m for m in (top, 0.85 * top, 0.7 * top, 0.5 * top, 0.3 * top, 0.1 * top)
               if 0 < m < cap and ok(m)), None)
    if lo is None:
        return None
    hi = cap
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return law(lo)


def _end_caps(path: _Path, lim: _Limits) -> float:
    """Largest speed a blend can be entered with at all: at its ends the path's own jerk
    d3 v^3 (the curvature rising from zero), the normal acceleration d2 v^2 (a G2 blend meets
    an arc's curvature there) and the joint velocity and acceleration at constant speed must
    fit."""
    cap = math.inf
    for i in (0, path.s.size - 1):
        k2 = math.sqrt(max(path.gram[i, 1], 0.0))                          # |d2|
        if k2 > 0:
            cap = min(cap, math.sqrt(lim.a / k2), (lim.j / k2 ** 2) ** (1 / 3))
        n3 = math.sqrt(max(path.gram[i, 2] - path.gram[i, 4] ** 2, 0.0))    # d3 across d1
        if n3 > 0:
            cap = min(cap, (lim.j / n3) ** (1 / 3))
        qs, qss = np.abs(path.qs[i]), np.abs(path.qss[i])
        with np.errstate(divide="ignore"):
            cap = min(cap, float(np.min(np.where(qs > 0, lim.jv / np.where(qs > 0, qs, 1), np.inf))),
                      float(np.min(np.where(qss > 0, np.sqrt(lim.ja / np.where(qss > 0, qss, 1)), np.inf))))
    return min(lim.v, cap * (1.0 - MARGIN))


def _constant_cap(path: _Path, lim: _Limits) -> float:
    """Largest constant speed feasible on the whole segment (closed form: at constant speed
    acc = d2 v^2, jerk = d3 v^3, q' = q_s v, q'' = q_ss v^2, q''' = q_sss v^3)."""
    g = path.gram
    ok = path.ok
    caps = [lim.v]
    k = np.sqrt(np.maximum(g[ok, 1], 0.0)).max(initial=0.0)
    if k > 0:
        caps.append(math.sqrt(lim.a / k))
    j3 = np.sqrt(np.maximum(g[ok, 2], 0.0)).max(initial=0.0)
    if j3 > 0:
        caps.append((lim.j / j3) ** (1 / 3))
    for arr, L, p in ((path.qs, lim.jv, 1), (path.qss, lim.ja, 2), (path.qsss, lim.jj, 3)):
        m = np.abs(arr[ok]).max(axis=0, initial=0.0)
        for i in range(5):
            if m[i] > 0:
                caps.append((L[i] / m[i]) ** (1 / p))
    return min(caps) * (1.0 - MARGIN)


def _spline_law(seg: Segment, path: _Path, lim: _Limits, u: float, m_fixed: float | None,
                cycle: float, knots: int | None = None, u_free: bool = False,
                m_cap: float | None = None, memo: dict | None = None) -> SpeedSplineLaw | None:
    """The speed B-spline of least time from the NLP (started at constant speed u; with
    ``u_free`` the end speed is a variable up to u), checked on the law's samples; the grid
    limits are tightened and the NLP re-run when a peak between the grid points breaks the
    margin.  None when no feasible spline is found."""
    target = 1.0 - MARGIN
    prob = _BlendProblem(path, lim, seg.length, u, m_fixed, knots=knots or KNOTS, u_free=u_free, m_cap=m_cap,
                         memo=memo)
    if knots is None and (prob.rows1.any() or prob.rows2.any() or prob.rows3.any()):
        prob = _BlendProblem(path, lim, seg.length, u, m_fixed, knots=KNOTS_JOINTS, u_free=u_free, m_cap=m_cap,
                             memo=memo)
    if any(lo > hi for lo, hi in prob.bounds(u)):
        return None  # the feasible speeds are below the NLP's floor of 2 % of v_ref: no spline
    start = u if m_fixed is None else min(u, m_fixed)
    w0 = prob.start(np.full(prob.grid.shape, start if m_cap is None else min(start, m_cap)), u)
    for _ in range(4):
        w = prob.solve(w0, u_cap=u)
        try:
            law = _speed_spline(seg.length, prob.coefficients(w), memo)
        except ValueError:
            return None
        if m_fixed is not None and abs(law.v_mid - m_fixed) > 1e-9 * max(m_fixed, 1e-9):
            return None
        if m_cap is not None and law.v_mid > m_cap * (1.0 + 1e-9):
            return None
        r = _law_ratio(path, lim, law, cycle, memo=memo)
        if r <= target:
            return law
        if r > 1.2:                          # the NLP failed, not a peak between grid points
            return None
        prob.scale *= (target / r) * (1.0 - 2e-4)
        w0 = w
    return None


def _arc_ends(length: float, knots: int, grade: float, j: float, tau: float) -> tuple[float, float, float, float]:
    """The two coefficients at each end of an arc's speed spline (on ``graded_breaks``) that
    continue the ramp from rest (jerk j for tau): v = v_e = j tau^2 / 2 and v v' = a_e = j tau,
    so speed and acceleration are continuous at the merges (the jerk jumps there, as between an
    S-curve's phases); (c0, c1, c_{n-2}, c_{n-1}), mirrored.  For a clamped cubic B-spline
    v'(0) = 3 (c1 - c0) / h1, h1 the first interval."""
    v_e, a_e = 0.5 * j * tau * tau, j * tau
    h1 = float(graded_breaks(length, knots, grade)[1])
    c1 = v_e + a_e * h1 / (3.0 * v_e)
    return (v_e, c1, c1, v_e)


#: knot intervals of an arc's speed spline (its middle, between the ramps from rest)
ARC_KNOTS = 24
#: grading of its breakpoints toward the ramps (graded_breaks)
ARC_GRADE = 0.8
#: NLP grid points per knot interval of an arc (as the blends: fewer leaves peaks between them)
ARC_PER = 6
#: the arc NLP's limits start this share inside the local checks' (see _arc_spline)
ARC_TIGHTEN = 5e-3
#: SLSQP iterations of the arc NLP (a solve that fails costs them all; the S-curve then stays)
ARC_ITER = 40
#: the ramp from rest: this share of the fitted S-curve's first jerk phase (shorter leaves the
#: spline more of the speed-up, but the speed bends sharply after a short ramp, which the NLP
#: on its grid resolves badly: 0.25 was the fastest of 0.2 .. 0.5 on bench.limits' arcs)
ARC_RAMP = 0.25


def _arc_spline(seg: Segment, path: _Path, lim: _Limits, cycle: float, base: SCurve,
                knots: int = ARC_KNOTS, grade: float = ARC_GRADE, jerk: float | None = None,
                tau: float | None = None, memo: dict | None = None) -> ArcSplineLaw | None:
    """A rest-to-rest arc law faster than the fitted S-curve ``base`` where the normal parts
    bind: the start of ``base``'s own first jerk phase from rest (ARC_RAMP of it: feasible, as
    it is the S-curve's), then the
    speed spline of least time under every limit (the blend NLP, :class:`_BlendProblem`, on the
    arc between the ramps, started at ``base``'s speed), then the mirrored ramp.  Checked on the
    law's own samples like every candidate; None when the NLP finds nothing feasible."""
    j = base.j_max if jerk is None else jerk
    tau = ARC_RAMP * base.t_j1 if tau is None else tau
    if not (tau > 0 and j > 0 and base.duration > 2 * tau):
        return None
    target = 1.0 - MARGIN
    v_e, s_e = 0.5 * j * tau * tau, j * tau ** 3 / 6.0
    length = seg.length - 2.0 * s_e
    if not (length > 0 and v_e > 0):
        return None
    br = graded_breaks(length, knots, grade)
    ends = _arc_ends(length, knots, grade, j, tau)
    shifted = replace(path, s=path.s - s_e)
    prob = _BlendProblem(shifted, lim, length, v_e, None, knots=knots, per=ARC_PER, c_ends=ends, breaks=br,
                         v_ref=max(base.v_lim, v_e), memo=memo)
    if any(lo > hi for lo, hi in prob.bounds(v_e)):
        return None
    t_b = np.linspace(0.0, base.duration, 2001)
    s_b, v_b = base.evaluate(t_b)[:2]
    w0 = prob.start(np.interp(prob.grid + s_e, s_b, v_b), v_e)
    # the grid limits a little inside the margin from the start: the peaks between the grid
    # points then rarely need a second solve (which would double the arc's plan time)
    prob.scale = 1.0 - ARC_TIGHTEN
    for _ in range(2):
        w = prob.solve(w0, u_cap=v_e, maxiter=ARC_ITER)
        try:
            law = ArcSplineLaw(seg.length, j, tau, prob.coefficients(w), grade)
        except ValueError:
            return None
        r = _law_ratio(path, lim, law, cycle)
        if r <= target:
            return law
        if r > 1.2 or (r > 1.05 and not getattr(prob.result, "success", False)):
            return None         # the NLP failed (not a peak between grid points): the S-curve stays
        prob.scale *= (target / r) * (1.0 - 2e-4)
        w0 = w
    return None


#: whether a plan's NLP solves and speed splines are shared by equal inputs (``_memo``); off,
#: every blend is solved on its own (the reference the tests compare with, bit for bit)
REUSE = True


def _memo(cache: dict) -> dict | None:
    """The plan's memo of NLP solves and speed splines (in ``cache``, so it lives as long as one
    ``choose``), or None with :data:`REUSE` off."""
    return cache.setdefault("nlp", {}) if REUSE else None


def _highest_entry_quintic(seg: Segment, path: _Path, lim: _Limits, u_cap: float, m_fixed: float | None,
                           cycle: float, m_cap: float | None, steps: int) -> QuinticLaw | None:
    """The thesis law (:func:`_quintic_best`) at the highest entry speed in (0, u_cap) at which
    one is feasible, by ``steps`` halvings of [0, u_cap] (feasible below, infeasible above);
    None when none of the tried speeds is feasible.  The last resort of :func:`_blend_law` when
    u_cap itself is infeasible."""
    law = None
    lo, hi = 0.0, u_cap
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        cand = _quintic_best(seg, path, lim, mid, m_fixed, cycle, m_cap)
        if cand is not None:
            lo, law = mid, cand
        else:
            hi = mid
    return law


def _blend_law(seg: Segment, path: _Path, lim: _Limits, u_cap: float, m_fixed: float | None,
               u_fixed: bool, cycle: float, cache: dict, m_cap: float | None = None) -> Any | None:
    """The fastest feasible law of a blend entered and left at a speed u <= u_cap (u == u_cap
    when ``u_fixed``): constant speed u_cap when that is feasible at the speed limit (nothing is
    faster), else the faster of that and the speed B-spline with u a variable, else the thesis
    quintic with the best mid speed (and, for a free u, the highest feasible u); None when
    nothing is feasible."""
    key = (seg.index, u_cap, m_fixed, u_fixed, m_cap, lim.v, lim.a, lim.j, tuple(lim.ja), tuple(lim.jj))
    if key in cache:
        return cache[key]
    law: QuinticLaw | SpeedSplineLaw | None
    if m_cap is not None:
        # a given v_blend taken as a cap: the thesis law with the highest feasible mid speed up
        # to it, or the speed spline with its middle at most the cap, whichever is faster, at
        # the entry speed u_cap or, when neither is feasible there, the highest lower one
        law = _quintic_best(seg, path, lim, u_cap, None, cycle, m_cap) if u_cap + m_cap > 0 else None
        if (law is None or law.v_mid < m_cap * (1.0 - 1e-9)) and seg.geometry is not None and u_cap > 0:
            spline = _spline_law(seg, path, lim, u_cap, None, cycle, u_free=not u_fixed, m_cap=m_cap,
                                 memo=_memo(cache))
            if spline is not None and (law is None or spline.duration < law.duration):
                law = spline
        if law is None and not u_fixed:
            law = _highest_entry_quintic(seg, path, lim, u_cap, None, cycle, m_cap, steps=12)
        cache[key] = law
        return law
    target = 1.0 - MARGIN
    law = None
    if u_cap > 0 and (m_fixed is None or m_fixed == u_cap) and u_cap <= _constant_cap(path, lim) * (1 + 1e-12):
        q = plan_quintic(seg.length, u_cap, u_cap, name=seg.name)
        if _law_ratio(path, lim, q, cycle) <= target:
            law = q
    at_limit = u_cap >= lim.v * (1.0 - 1e-9)
    if (law is None or (not at_limit and m_fixed is None)) and seg.geometry is not None and u_cap > 0:
        # below the speed limit the blend may speed up in its middle: the spline can be faster
        # than the constant speed
        spline = _spline_law(seg, path, lim, u_cap, m_fixed, cycle, u_free=not u_fixed,
                             memo=_memo(cache))
        if spline is not None and (law is None or spline.duration < law.duration):
            law = spline
    if law is None:
        law = _quintic_best(seg, path, lim, u_cap, m_fixed, cycle) if u_cap > 0 else None
        if law is None and not u_fixed:
            law = _highest_entry_quintic(seg, path, lim, u_cap, m_fixed, cycle, None, steps=10)
    cache[key] = law
    return law


# --------------------------------------------------------------------------- choice of a chain
@dataclass
class Choice:
    """The outcome: ``plan`` with the chosen speeds in its segments (v_start, v_end, v_mid) and
    ``laws`` the motion law of every moving segment by index (S-curves with their possibly
    lowered limits, blend laws); ``task`` the sampled trajectory of that plan when it was
    checked as a whole (without the bound), else None."""

    plan: SegmentPlan
    laws: dict[int, Any]
    iterations: int = 0
    fallback: bool = False
    task: Any = None
    report: Any = None
    joint: Any = None
    #: time-scaling factor of every slowed segment (its limits times lambda^order)
    lam: dict[int, float] = field(default_factory=dict)
    #: wrist spans that set the pace: (segment indices, the span's time before, the wrist's time) [s]
    wait: tuple[tuple[tuple[int, ...], float, float], ...] = ()
    #: the limit the law at the segment's own limits broke most (local check), by segment index
    why: dict[int, str] = field(default_factory=dict)


def _choose_chain(plan: SegmentPlan, robot: RobotConfig, idx: tuple[int, ...], paths: dict,
                  lam: dict[int, float], cycle: float, cache: dict, capped: bool = False
                  ) -> tuple[dict[int, Segment], dict[int, Any]]:
    """Speeds and laws of one chain (lines and blends, or an arc); with ``capped`` a given speed
    is a cap (lowered where a limit needs it) instead of fixed."""
    segs = plan.segments
    new: dict[int, Segment] = {}
    laws: dict[int, Any] = {}
    if segs[idx[0]].kind == SegmentKind.ARC and len(idx) == 1:     # an arc from rest to rest
        k = idx[0]
        seg = segs[k]
        lim = _limits(seg, robot, lam.get(k, 1.0))
        fit = _fit_scurve(seg, paths[k], lim, 0.0, 0.0, cycle, why=cache.setdefault("why", {}))
        if fit is None:
            laws[k] = _scurve(seg, 0.0, 0.0, _SLimits(seg.v_max, seg.a_max, seg.j_max))
            cache.setdefault("hopeless", set()).add(k)
        else:
            laws[k] = fit[1]
            # where the S-curve had to lower its speed or acceleration (the normal acceleration
            # v^2 kappa or a joint binds at its cruise), a speed spline can ride the limit the
            # S-curve keeps its whole way; a lowered jerk alone it does not beat (bench.limits)
            key = ("arc", k, lim.v, lim.a, lim.j, tuple(lim.jv), tuple(lim.ja), tuple(lim.jj))   # the fit follows
            if key in cache:
                spline = cache[key]
            elif fit[0].v < lim.v * (1.0 - 1e-6) or fit[0].a < lim.a * (1.0 - 1e-6):
                spline = cache[key] = _arc_spline(seg, paths[k], lim, cycle, fit[1],
                                                  memo=_memo(cache))
            else:
                spline = None
            if spline is not None and spline.duration < fit[1].duration:
                laws[k] = spline
        return new, laws
    lines = [k for k in idx if segs[k].kind in PIECES]    # lines and the arcs that meet a blend
    blends = [k for k in idx if segs[k].kind == SegmentKind.BLEND]
    lims = {k: _limits(segs[k], robot, lam.get(k, 1.0)) for k in idx}
    # junction j sits at blend j (between lines j and j + 1)
    nb = len(blends)
    given_u = [segs[lines[j]].v_end if segs[lines[j]].fixed_speed else math.inf for j in range(nb)]
    fixed_u = [segs[lines[j]].fixed_speed and not capped for j in range(nb)]
    u = [segs[lines[j]].v_end for j in range(nb)]
    m_fixed = [segs[b].v_mid if segs[b].fixed_speed and not capped else None for b in blends]
    m_cap = [segs[b].v_mid if segs[b].fixed_speed and capped else None for b in blends]
    # S-curve limits of the lines that keep the joints whatever the boundary speeds (for the
    # reach of the junction speeds; the final fit raises them for the actual speeds)
    sl: dict[int, _SLimits] = {k: _conservative(paths[k], lims[k]) for k in lines}
    caps = []
    for j, b in enumerate(blends):
        lim = lims[b]
        cap = min(lim.v, sl[lines[j]].v, sl[lines[j + 1]].v, _end_caps(paths[b], lim))
        caps.append(cap)
    for j in range(nb):
        if not fixed_u[j]:
            u[j] = min(caps[j], given_u[j])
    for _round in range(8):
        # reach: forward and backward over the lines with their S-curve limits
        for _ in range(2):
            prev = 0.0
            for j in range(nb):
                k = lines[j]
                if not fixed_u[j]:
                    u[j] = min(u[j], reachable_speed(prev, segs[k].length, sl[k].a, sl[k].j, max(u[j], prev)))
                prev = u[j]
            nxt = 0.0
            for j in range(nb - 1, -1, -1):
                k = lines[j + 1]
                if not fixed_u[j]:
                    u[j] = min(u[j], reachable_speed(nxt, segs[k].length, sl[k].a, sl[k].j, max(u[j], nxt)))
                nxt = u[j]
        # blends with entry speeds up to these (lowered where a blend cannot take more); a
        # relative slow-down p keeps the middle at (1 - p) of the entry speed
        lowered = False
        for j, b in enumerate(blends):
            p = segs[b].slow_down
            if p is not None and segs[b].fixed_speed:
                if capped:
                    m_cap[j] = (1.0 - p) * u[j]
                else:
                    m_fixed[j] = (1.0 - p) * u[j]
            law = _blend_law(segs[b], paths[b], lims[b], u[j], m_fixed[j], fixed_u[j], cycle, cache, m_cap[j])
            laws[b] = law
            if law is not None and not fixed_u[j] and law.v0 < u[j] * (1.0 - 1e-12):
                u[j] = float(law.v0)
                lowered = True
        if not lowered:
            break
    # lines: the fastest S-curve limits for their boundary speeds
    for i, k in enumerate(lines):
        v0 = u[i - 1] if i > 0 else 0.0
        v1 = u[i] if i < nb else 0.0
        seg = segs[k]
        fit = _fit_scurve(seg, paths[k], lims[k], v0, v1, cycle, _SLimits(max(sl[k].v, v0, v1), sl[k].a, sl[k].j),
                          why=cache.setdefault("why", {}))
        if fit is None and (i == 0 or fixed_u[i - 1]) and (i == nb or fixed_u[i]):
            cache.setdefault("hopeless", set()).add(k)      # both ends given: slowing cannot help
        if fit is None:
            try:
                laws[k] = _scurve(seg, v0, v1, _SLimits(max(seg.v_max, v0, v1), seg.a_max, seg.j_max))
            except SegmentError:
                laws[k] = None
        else:
            laws[k] = fit[1]
        new[k] = replace(seg, v_start=v0, v_end=v1)
    for j, b in enumerate(blends):
        law = laws[b]
        if law is None:
            cache.setdefault("hopeless", set()).add(b)       # nothing feasible, even slowed down
            fixed = m_fixed[j]
            try:
                law = plan_quintic(segs[b].length, u[j], fixed if fixed is not None else u[j],
                                   name=segs[b].name)
            except SegmentError:
                law = None
            laws[b] = law
        fixed = m_fixed[j]
        mid = fixed if fixed is not None else (law.v_mid if law is not None else segs[b].v_mid)
        assert mid is not None, f"{segs[b].name}: no mid speed"
        new[b] = replace(segs[b], v_start=u[j], v_end=u[j], v_mid=float(mid))
    return new, laws


def _speed_chains(plan: SegmentPlan) -> list[tuple[int, ...]]:
    """Runs of line, blend, line, ... (or one arc, or one reorientation) joined by blends: a
    given speed 0 at a blend stays inside its run (a fixed junction speed), unlike the
    bound's chains, which rest there."""
    out: list[list[int]] = []
    cur: list[int] = []
    segs = plan.segments
    for k, seg in enumerate(segs):
        if seg.kind in (SegmentKind.REORIENT, SegmentKind.PTP) or (
                seg.kind == SegmentKind.ARC and not meets_blend(segs, k)):
            if cur:
                out.append(cur)
                cur = []
            out.append([k])
            continue
        cur.append(k)
        nxt = segs[k + 1] if k + 1 < len(segs) else None
        if seg.kind in PIECES and not (nxt is not None and nxt.kind == SegmentKind.BLEND
                                       and nxt.point == seg.point):
            out.append(cur)
            cur = []
    if cur:
        out.append(cur)
    return [tuple(c) for c in out]


def _assemble(plan: SegmentPlan, robot: RobotConfig, lam: dict[int, float], paths: dict, cache: dict,
              capped: bool = False) -> tuple[SegmentPlan, dict[int, Any]]:
    cycle = plan.settings.resolved("cycle")
    segs = list(plan.segments)
    laws: dict[int, Any] = {}
    for idx in _speed_chains(plan):
        if plan.segments[idx[0]].kind in _OWN_LAW:
            continue
        new, chain_laws = _choose_chain(plan, robot, idx, paths, lam, cycle, cache, capped)
        for k, s in new.items():
            segs[k] = s
        laws.update(chain_laws)
    laws = {k: v for k, v in laws.items() if v is not None}
    return replace(plan, segments=tuple(segs)), laws


#: segments whose law is their own, not chosen here: a reorientation (the wrist's S-curve) and
#: a joint move (the axes' S-curve, ``services.timescaler.ptp``, which keeps the TCP limits)
_OWN_LAW = frozenset({SegmentKind.REORIENT, SegmentKind.PTP})

#: violations of the path itself (reach, work zone, axis ranges): no timing repairs them
ROOT_CAUSES = frozenset(CHECK_CAUSE)

#: the whole-plan check: the kinematics stage's ``check(task, robot) -> (joint, report)``
Check = Callable[[Any, RobotConfig], tuple[Any, Any]]


def _stretch_wrist(timed: tuple, spans: tuple, lam: dict[int, float],
                   waits: dict[tuple[int, ...], tuple[float, float]]) -> bool:
    """Slow the segments of every wrist span that is shorter than the wrist's own time by the
    ratio of the times (a rest-to-rest S-curve with its limits scaled by lambda, lambda^2,
    lambda^3 takes exactly 1 / lambda its time), so the TCP and the wrist arrive together.
    Records each span in ``waits`` (its segments -> its first time, the wrist's time)."""
    slowed = False
    for sp in spans:
        if sp.profile is None:
            continue
        need = sp.profile.duration
        have = sp.t_end - sp.t_start
        if have < need * (1.0 + 1e-9):
            ratio = max(have / need, 0.05) * (1.0 - 2e-4)
            inside = tuple(t_seg.segment.index for t_seg in timed
                           if t_seg.segment.kind not in _OWN_LAW and t_seg.t_end > sp.t_start + 1e-12
                           and t_seg.t_start < sp.t_end - 1e-12)
            for k in inside:
                lam[k] = lam.get(k, 1.0) * ratio
                slowed = True
            if inside:
                first = waits.get(inside, (have, need))[0]
                waits[inside] = (first, need)
    return slowed


def choose(plan: SegmentPlan, robot: RobotConfig, check: Check, *, verify: bool = True,
           max_repairs: int = 12, capped: bool = False) -> Choice:
    """Choose the free speeds and the laws for the least duration under every limit; with
    ``capped`` the given speeds are caps (lowered where a limit needs it), else fixed.

    With ``verify`` the whole trajectory is checked by ``check`` (the kinematics stage's);
    segments whose wrist span is shorter than the wrist's own time are slowed by the ratio of
    the times first, and segments that still break a limit have their limits time-scaled by 0.9
    per round, until none does or ``max_repairs`` rounds."""
    paths = {s.index: _segment_path(plan, robot, s.index) for s in plan.segments if s.kind not in _OWN_LAW}
    lam: dict[int, float] = {}
    waits: dict[tuple[int, ...], tuple[float, float]] = {}
    cache: dict = {}
    chosen, laws = _assemble(plan, robot, lam, paths, cache, capped)
    if not verify:
        return Choice(chosen, laws)
    rounds = 0
    report = joint = None
    checked = checked_task = None
    for rounds in range(max_repairs + 1):  # noqa: B007 - returned after the loop
        try:
            timed = ts.time_segments(chosen, robot, laws)
            spans = ts.wrist_spans(timed, chosen, robot)
        except SegmentError:
            break
        # wrist spans shorter than the wrist's own time: stretch their segments first
        if not _stretch_wrist(timed, spans, lam, waits):
            task = ts.time_scale(chosen, robot, laws=laws, bound=False)
            joint, report = check(task, robot)
            checked, checked_task = chosen, task
            if report.ok or any(v.check in ROOT_CAUSES for v in report.violations):
                break       # a pose out of reach or range: slowing down cannot help, the path must change
            bad = {v.segment_index for v in report.violations if v.check not in ROOT_CAUSES}
            bad = {k for k in bad if plan.segments[k].kind not in _OWN_LAW} - cache.get("hopeless", set())
            if not bad:
                break
            for k in bad:
                lam[k] = lam.get(k, 1.0) * 0.9
        chosen, laws = _assemble(plan, robot, lam, paths, cache, capped)
    try:
        duration = ts.time_segments(chosen, robot, laws)[-1].t_end
        if checked is not chosen:
            checked_task = ts.time_scale(chosen, robot, laws=laws, bound=False)
            joint, report = check(checked_task, robot)
            checked = chosen
        assert report is not None   # the chosen plan was checked, in the loop or just above
        ok = report.ok
    except SegmentError:
        ok, duration = False, math.inf
    wait = tuple((k, have, need) for k, (have, need) in waits.items())
    # never worse than the plan as given (blanks at the segmenter's values), when that is feasible
    try:
        default = ts.time_segments(plan, robot)[-1].t_end
    except SegmentError:
        default = math.inf
    if (default < duration or not ok) and math.isfinite(default) and _locally_feasible(plan, robot, paths):
        base_task = ts.time_scale(plan, robot, laws={}, bound=False)
        base_joint, base = check(base_task, robot)
        if base.ok:
            return Choice(plan, {}, rounds, fallback=True, task=base_task, report=base, joint=base_joint)
    same = checked is chosen
    return Choice(chosen, laws, rounds, task=checked_task if same else None, report=report if same else None,
                  joint=joint if same else None, lam=dict(lam), wait=wait, why=dict(cache.get("why", {})))


def _locally_feasible(plan: SegmentPlan, robot: RobotConfig, paths: dict) -> bool:
    """Whether every segment's default law keeps its limits by the local checks (a cheap
    screen before the whole default plan is checked)."""
    cycle = plan.settings.resolved("cycle")
    for ts_ in ts.time_segments(plan, robot):
        seg = ts_.segment
        if ts_.law is None or seg.index not in paths:
            continue
        r = _law_ratio(paths[seg.index], _limits(seg, robot), ts_.law, cycle, tcp=seg.kind != SegmentKind.LINE)
        if r > 1.0 + 1e-6:
            return False
    return True
