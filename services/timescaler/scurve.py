"""Jerk-limited 7-phase S-curve (double S) motion law, time-optimal for the given limits.

Thesis 3.2.1; Biagiotti & Melchiorri, *Trajectory Planning for Automatic Machines and Robots*,
section 3.4 (double S with nonzero boundary speeds).  Assumptions: symmetric limits
(``a_min = -a_max``, ``j_min = -j_max``), displacement ``h >= 0``, boundary speeds
``0 <= v0, v1 <= v_max`` and zero boundary accelerations.

The profile is an *acceleration part* ``v0 -> v_lim`` (phases 1-3, duration ``t_a``, jerk
phases ``t_j1``), a *cruise* at ``v_lim`` (phase 4, ``t_v``) and a *deceleration part*
``v_lim -> v1`` (phases 5-7, ``t_d``, jerk phases ``t_j2``).  A part that changes the speed by
``dv`` lasts ``T = 2 sqrt(dv / j)`` (triangular acceleration, peak ``sqrt(dv j)``) when
``dv j < a^2``, else ``T = a/j + dv/a`` (trapezoidal, peak ``a``), and covers
``(v_start + v_end) / 2 * T``.

Time optimality: when ``v_max`` cannot be reached, the peak speed ``v_lim`` in
``[max(v0, v1), v_max]`` is solved so that both parts cover ``h`` exactly (the covered
distance is strictly increasing in ``v_lim``): in closed form when both parts reach ``a_max``,
otherwise by a bracketed, safeguarded Newton iteration to machine precision.  Biagiotti's
iterative reduction of ``a_max`` (the ``gamma`` loop) is not used: it gives a slower profile.
See docs/motion-laws.md for the cases.

Pure numpy; ``evaluate`` is vectorised (no Python loop over samples).
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from shared.errors import SegmentError

__all__ = ["SCurve", "plan_scurve", "reachable_speed"]

# A displacement shorter than the minimum by at most this relative amount is accepted (and
# planned as exactly the minimum): it absorbs rounding in the caller's own distance sums.
SHORT_TOLERANCE = 1e-12


@dataclass(frozen=True)
class SCurve:
    """A planned double-S profile.  SI units (or rad for a rotary axis).

    ``v_max, a_max, j_max`` are the limits the profile is time-optimal for (and the jerk used in
    its jerk phases is ``j_max``).  ``v_lim`` is the speed reached (the cruise speed when
    ``t_v > 0``), ``a_lim_a`` / ``a_lim_d`` the magnitudes of the acceleration reached in the
    acceleration / deceleration part (the deceleration is ``-a_lim_d``).
    """

    length: float
    v0: float
    v1: float
    v_max: float
    a_max: float
    j_max: float
    t_j1: float
    t_a: float
    t_v: float
    t_j2: float
    t_d: float
    v_lim: float
    a_lim_a: float
    a_lim_d: float

    @property
    def duration(self) -> float:
        """Total time ``t_a + t_v + t_d`` [s]."""
        return self.t_a + self.t_v + self.t_d

    def evaluate(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration and jerk at times ``t`` (clipped to [0, duration]).

        ``s(duration) == length`` and ``v(duration) == v1`` exactly: the deceleration part is
        evaluated backwards from the end.  ``s`` is kept in ``[0, length]``.
        """
        T = self.duration
        t = np.clip(np.asarray(t, dtype=float), 0.0, T)
        if t.ndim == 1 and t.size >= _SORTED_MIN and (t[1:] >= t[:-1]).all():   # sorted, no NaN
            return self._evaluate_sorted(t)
        j = self.j_max
        acc = _part(t, self.v0, self.v_lim, self.t_j1, self.t_a, self.a_lim_a, j)
        u = np.clip(T - t, 0.0, self.t_d)          # time to go, the deceleration part mirrored
        dec = _part(u, self.v1, self.v_lim, self.t_j2, self.t_d, self.a_lim_d, j)
        dist_a = 0.5 * (self.v0 + self.v_lim) * self.t_a
        conds = [t < self.t_a, t < self.t_a + self.t_v]
        s = np.select(conds, [acc[0], dist_a + self.v_lim * (t - self.t_a)], self.length - dec[0])
        v = np.select(conds, [acc[1], self.v_lim], dec[1])
        a = np.select(conds, [acc[2], 0.0], -dec[2])
        jerk = np.select(conds, [acc[3], 0.0], dec[3])
        start = t <= 0.0
        s = np.clip(np.where(start, 0.0, s), 0.0, self.length)
        v = np.where(start, self.v0, v)
        return s, v, a, jerk

    def _evaluate_sorted(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` for non-decreasing times t (N,) already clipped to [0, duration], with
        the same results bit for bit: the phases are then contiguous slices, so each formula is
        evaluated on its own samples only (not on all of them, then selected)."""
        n = t.shape[0]
        out = np.empty((4, n))
        s, v, a, jerk = out
        i1 = int(np.count_nonzero(t < self.t_a))                  # acceleration part [0, i1)
        i2 = int(np.count_nonzero(t < self.t_a + self.t_v))        # cruise [i1, i2), then deceleration
        i2 = max(i2, i1)
        j = self.j_max
        if i1:
            _part_sorted(t[:i1], self.v0, self.v_lim, self.t_j1, self.t_a, self.a_lim_a, j,
                         out[:, :i1], ascending=True)
        if i2 > i1:
            tc = t[i1:i2]
            s[i1:i2] = 0.5 * (self.v0 + self.v_lim) * self.t_a + self.v_lim * (tc - self.t_a)
            v[i1:i2] = self.v_lim
            a[i1:i2] = 0.0
            jerk[i1:i2] = 0.0
        if n > i2:
            u = np.clip(self.duration - t[i2:], 0.0, self.t_d)     # time to go, mirrored
            dec = out[:, i2:]
            _part_sorted(u, self.v1, self.v_lim, self.t_j2, self.t_d, self.a_lim_d, j, dec, ascending=False)
            np.subtract(self.length, dec[0], out=dec[0])
            np.negative(dec[2], out=dec[2])
        k0 = int(np.count_nonzero(t <= 0.0))                       # t = 0: exactly at rest at v0
        s[:k0] = 0.0
        v[:k0] = self.v0
        np.clip(s, 0.0, self.length, out=s)
        return s, v, a, jerk

    def scaled(self, duration: float) -> SCurve:
        """The same profile stretched uniformly in time to ``duration`` (``t -> t k``,
        ``k = duration / self.duration``): speeds / k, accelerations / k^2, jerk / k^3.

        The result is the time-optimal profile for the scaled limits ``v_max/k, a_max/k^2,
        j_max/k^3``.  Only for rest-to-rest profiles (``v0 == v1 == 0``) and
        ``duration >= self.duration``; else ``ValueError``.  A zero-length profile stretched to
        ``duration > 0`` is a standstill of that duration (a cruise at speed 0).
        """
        duration = float(duration)
        if not math.isfinite(duration):
            raise ValueError(f"scaled: duration must be finite, got {duration!r}")
        if self.v0 != 0.0 or self.v1 != 0.0:
            raise ValueError("scaled: only a rest-to-rest profile (v0 == v1 == 0) can be stretched")
        T = self.duration
        if duration < T:
            raise ValueError(f"scaled: duration {duration!r} s is shorter than the "
                             f"time-optimal {T!r} s")
        if duration == T:
            return self
        if T == 0.0:
            # length 0: stand still for `duration`
            return SCurve(self.length, 0.0, 0.0, self.v_max, self.a_max, self.j_max,
                          0.0, 0.0, duration, 0.0, 0.0, 0.0, 0.0, 0.0)
        k = duration / T
        t_a, t_d = self.t_a * k, self.t_d * k
        t_v = self.t_v * k
        t_a, t_v, t_d = _fit_sum(t_a, t_v, t_d, duration)
        return SCurve(self.length, 0.0, 0.0, self.v_max / k, self.a_max / k**2,
                      self.j_max / k**3, self.t_j1 * k, t_a, t_v, self.t_j2 * k, t_d,
                      self.v_lim / k, self.a_lim_a / k**2, self.a_lim_d / k**2)

    def to_dict(self) -> dict[str, float]:
        """Plain form: every field as a float (round-trips exactly through ``from_dict``)."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SCurve:
        """Inverse of ``to_dict``; a missing or unknown field is a ``ValueError``."""
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in data]
        unknown = sorted(set(data) - set(names))
        if missing or unknown:
            raise ValueError(f"SCurve.from_dict: missing fields {missing}, unknown fields {unknown}")
        return cls(**{n: float(data[n]) for n in names})


def _fit_sum(t_a: float, t_v: float, t_d: float, total: float) -> tuple[float, float, float]:
    """Adjust one phase time by a few ulp so that ``t_a + t_v + t_d == total`` in floating
    point: t_v first (when there is a cruise, or a vanishing one can absorb it), then t_d, then
    t_a (rounding to even can make some sums unreachable through one term)."""
    times = [t_a, t_v, t_d]
    if t_a + t_v + t_d == total:
        return t_a, t_v, t_d
    order = ([1] if t_v > 0.0 or t_a + t_v + t_d < total else []) + [2, 0]
    step = 8.0 * math.ulp(total)
    for i in order:
        lo, hi = max(times[i] - step, 0.0), times[i] + step
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            trial = times.copy()
            trial[i] = mid
            val = trial[0] + trial[1] + trial[2]
            if val == total:
                return trial[0], trial[1], trial[2]
            if mid in (lo, hi):
                break
            if val < total:
                lo = mid
            else:
                hi = mid
    return t_a, t_v, t_d


def _part(tau: np.ndarray, vs: float, ve: float, tj: float, tp: float, alim: float,
          j: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """An acceleration part vs -> ve (ve >= vs) at local time tau in [0, tp]: jerk j for tj,
    constant acceleration alim, jerk -j for tj.  Phase 3 is written from its end, so that
    v(tp) == ve exactly."""
    tau = np.clip(tau, 0.0, tp)
    r = tp - tau
    conds = [tau < tj, tau < tp - tj]
    tau2, r2 = tau * tau, r * r
    s = np.select(conds, [vs * tau + j * tau2 * tau / 6.0,
                          vs * tau + alim * (3.0 * tau2 - 3.0 * tj * tau + tj * tj) / 6.0],
                  0.5 * (vs + ve) * tp - ve * r + j * r2 * r / 6.0)
    v = np.select(conds, [vs + 0.5 * j * tau2, vs + alim * (tau - 0.5 * tj)], ve - 0.5 * j * r2)
    a = np.select(conds, [j * tau, alim], j * r)
    # r = tp - tau carries the rounding of tp (~1e-16 tp): keep v and a within their exact ranges
    v = np.clip(v, vs, ve)
    a = np.minimum(a, alim)
    if tp > 0.0:
        jerk = np.select(conds, [j, 0.0], -j) * np.ones_like(tau)
    else:
        jerk = np.zeros_like(tau)
    return s, v, a, jerk


def _part_sorted(tau: np.ndarray, vs: float, ve: float, tj: float, tp: float, alim: float, j: float,
                 out: np.ndarray, ascending: bool) -> None:
    """:func:`_part` for monotone tau (non-decreasing when ``ascending``, else non-increasing),
    written into ``out`` (4, N) = s, v, a, jerk; bit-identical to :func:`_part`: its three phases
    are contiguous there, so each formula runs on its own slice."""
    n = tau.shape[0]
    tau = np.clip(tau, 0.0, tp)
    n1 = int(np.count_nonzero(tau < tj))               # phase 1 (jerk j), a prefix when ascending
    n2 = max(int(np.count_nonzero(tau < tp - tj)), n1)  # phases 1 and 2
    if ascending:
        p1, p2, p3 = slice(0, n1), slice(n1, n2), slice(n2, n)
    else:
        p3, p2, p1 = slice(0, n - n2), slice(n - n2, n - n1), slice(n - n1, n)
    s, v, a, jerk = out
    x = tau[p1]
    x2 = x * x
    s[p1] = vs * x + j * x2 * x / 6.0
    v[p1] = vs + 0.5 * j * x2
    a[p1] = j * x
    x = tau[p2]
    x2 = x * x
    s[p2] = vs * x + alim * (3.0 * x2 - 3.0 * tj * x + tj * tj) / 6.0
    v[p2] = vs + alim * (x - 0.5 * tj)
    a[p2] = alim
    r = tp - tau[p3]
    r2 = r * r
    s[p3] = 0.5 * (vs + ve) * tp - ve * r + j * r2 * r / 6.0
    v[p3] = ve - 0.5 * j * r2
    a[p3] = j * r
    # r = tp - tau carries the rounding of tp (~1e-16 tp): keep v and a within their exact ranges
    np.clip(v, vs, ve, out=v)
    np.minimum(a, alim, out=a)
    if tp > 0.0:
        jerk[p1] = j
        jerk[p2] = 0.0
        jerk[p3] = -j
    else:
        jerk[:] = 0.0


#: evaluate() takes the sliced path for sorted times from this many samples on
_SORTED_MIN = 16


def _part_time(dv: float, a: float, j: float) -> tuple[float, float, float]:
    """(jerk-phase time, part time, acceleration reached) of a speed change dv >= 0."""
    if dv <= 0.0:
        return 0.0, 0.0, 0.0
    if dv * j < a * a:
        tj = math.sqrt(dv / j)
        return tj, 2.0 * tj, j * tj
    tj = a / j
    return tj, tj + dv / a, a


def _part_dist(vs: float, ve: float, a: float, j: float) -> float:
    """Distance of the part between speeds vs and ve (either order)."""
    return 0.5 * (vs + ve) * _part_time(abs(ve - vs), a, j)[1]


def reachable_speed(v0: float, length: float, a: float, j: float, v_cap: float) -> float:
    """Largest speed in [v0, v_cap] [m/s] an S-curve part can reach from v0 within ``length``
    [m] under a [m/s^2] and j [m/s^3] (by symmetry also the largest speed from which it can
    come down to v0).  Bisection on the part's distance, 60 halvings."""
    if _part_dist(v0, v_cap, a, j) <= length:
        return v_cap
    lo, hi = v0, v_cap
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _part_dist(v0, mid, a, j) <= length * (1.0 - 1e-12):
            lo = mid
        else:
            hi = mid
    return lo


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def plan_scurve(length: float, v0: float, v1: float, v_max: float, a_max: float, j_max: float,
                *, name: str = "segment") -> SCurve:
    """Time-optimal double-S profile over ``length`` from speed ``v0`` to ``v1``.

    Raises :class:`SegmentError` naming ``name`` for a nonfinite or negative input, a
    nonpositive limit, a boundary speed above ``v_max``, or a displacement too short for the
    speed change (``value`` = the displacement, ``limit`` = the minimum needed).
    """
    vals = {"length": length, "v0": v0, "v1": v1, "v_max": v_max, "a_max": a_max,
            "j_max": j_max}
    for key, val in vals.items():
        try:
            f = float(val)
        except (TypeError, ValueError):
            raise SegmentError(name, f"{key} must be a number, got {val!r}", value=val) from None
        if not math.isfinite(f):
            raise SegmentError(name, f"{key} must be finite, got {f!r}", value=f)
        vals[key] = f
    h, v0, v1 = vals["length"], vals["v0"], vals["v1"]
    vm, a, j = vals["v_max"], vals["a_max"], vals["j_max"]
    for key in ("v_max", "a_max", "j_max"):
        if vals[key] <= 0.0:
            raise SegmentError(name, f"{key} must be positive, got {_fmt(vals[key])}",
                               value=vals[key], limit=0.0)
        if vals[key] < sys.float_info.min:  # subnormal (5e-324): the profile's products underflow to 0
            raise SegmentError(name, f"{key} = {vals[key]!r} is too small to plan with (below "
                               f"{sys.float_info.min!r})", value=vals[key], limit=sys.float_info.min)
    if h < 0.0:
        raise SegmentError(name, f"length must be >= 0, got {_fmt(h)} m", value=h, limit=0.0)
    for key, vb in (("v0", v0), ("v1", v1)):
        if vb < 0.0:
            raise SegmentError(name, f"{key}={_fmt(vb)} m/s is negative", value=vb, limit=0.0)
        if vb > vm:
            raise SegmentError(name, f"{key}={_fmt(vb)} m/s exceeds v_max={_fmt(vm)} m/s",
                               value=vb, limit=vm)

    v_lo = max(v0, v1)
    d_min = _part_dist(v0, v1, a, j)
    if h < d_min:
        if h < d_min * (1.0 - SHORT_TOLERANCE):
            raise SegmentError(
                name,
                f"too short ({_fmt(h)} m) to change speed from {_fmt(v0)} to {_fmt(v1)} m/s "
                f"within a={_fmt(a)} m/s^2, j={_fmt(j)} m/s^3: needs {_fmt(d_min)} m",
                value=h, limit=d_min)
        vp, excess, cruise = v_lo, 0.0, False
    elif h == d_min:
        vp, excess, cruise = v_lo, 0.0, False
    elif _part_dist(v0, vm, a, j) + _part_dist(vm, v1, a, j) <= h:
        vp, excess, cruise = vm, 0.0, True
    else:
        excess = _solve_excess(h, v0, v1, vm, a, j)
        vp, cruise = min(v_lo + excess, vm), False

    # the speed changes from the excess vp - max(v0, v1), not from the rounded vp: a tiny
    # triangular part lasts 2 sqrt(dv / j), which is sensitive to the rounding of dv
    if cruise:
        dv_a, dv_d = vm - v0, vm - v1
    else:
        dv_a, dv_d = (v_lo - v0) + excess, (v_lo - v1) + excess
    t_j1, t_a, a_lim_a = _part_time(dv_a, a, j)
    t_j2, t_d, a_lim_d = _part_time(dv_d, a, j)
    t_v = 0.0
    if cruise:
        dist = 0.5 * (v0 + vp) * t_a + 0.5 * (v1 + vp) * t_d
        t_v = max((h - dist) / vp, 0.0)
    return SCurve(h, v0, v1, vm, a, j, t_j1, t_a, t_v, t_j2, t_d, vp, a_lim_a, a_lim_d)


def _solve_excess(h: float, v0: float, v1: float, vm: float, a: float, j: float) -> float:
    """The excess vp - max(v0, v1) of the peak speed vp in (max(v0, v1), vm) at which the two
    parts cover exactly h (no cruise).  Precondition: D(max(v0, v1)) < h < D(vm), D the
    distance of both parts, increasing in vp."""
    v_lo = max(v0, v1)
    w = a * a / j                     # speed change at which a part just reaches a_max
    # Both parts reach a_max when vp >= v_lo + w: D is quadratic there,
    # D = vp^2/a + vp a/j + a (v0 + v1)/(2j) - (v0^2 + v1^2)/(2a).
    if v_lo + w < vm and _part_dist(v0, v_lo + w, a, j) + _part_dist(v_lo + w, v1, a, j) <= h:
        c = a * (a * (v0 + v1) / (2.0 * j) - (v0 * v0 + v1 * v1) / (2.0 * a) - h)  # < 0
        vp = -2.0 * c / (w + math.sqrt(w * w - 4.0 * c))     # root of vp^2 + w vp + c = 0
        return min(max(vp, v_lo + w), vm) - v_lo

    # Otherwise at least one part is triangular.  Solve in x = sqrt(vp - v_lo): D(x) is smooth
    # and increasing on the bracket, so a Newton step kept inside the bracket (bisection when
    # it leaves it) converges to machine precision.
    sj = math.sqrt(j)

    def f_df(x: float) -> tuple[float, float]:
        x2 = x * x
        vp = v_lo + x2
        total, deriv = -h, 0.0
        for vs in (v0, v1):
            dv = (v_lo - vs) + x2
            if dv * j < a * a:
                sq = math.sqrt(dv)
                total += (vs + vp) * sq / sj
                ratio = x / sq if sq > 0.0 else 1.0
                deriv += (2.0 * x * sq + (vs + vp) * ratio) / sj
            else:
                total += 0.5 * (vs + vp) * (a / j + dv / a)
                deriv += 2.0 * x * (0.5 * a / j + vp / a)
        return total, deriv

    lo, hi = 0.0, math.sqrt(min(vm, v_lo + w) - v_lo)
    x = 0.5 * (lo + hi)
    best_x, best_f = hi, math.inf
    for _ in range(200):
        fx, dfx = f_df(x)
        if abs(fx) < best_f:
            best_x, best_f = x, abs(fx)
        if fx == 0.0:
            break
        if fx < 0.0:
            lo = x
        else:
            hi = x
        xn = x - fx / dfx if dfx > 0.0 else math.nan
        if not lo < xn < hi:
            xn = 0.5 * (lo + hi)
        if xn == x or not lo < xn < hi:   # bracket collapsed to adjacent floats
            break
        x = xn
    return best_x * best_x
