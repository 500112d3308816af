"""Quintic blend motion law (thesis 3.2.2, eqs. 3.23-3.33).

``s(t) = a0 + a1 t + a2 t^2 + a3 t^3 + a4 t^4 + a5 t^5`` over ``[0, T]`` with ``s(0) = 0``,
``s(T) = L``, ``v(0) = v(T) = v0``, ``a(0) = a(T) = 0`` (the caller adds the start position).
With ``D = L - v0 T`` (eq. 3.27): ``a0 = 0, a1 = v0, a2 = 0, a3 = 10 D / T^3,
a4 = -15 D / T^4, a5 = 6 D / T^5``.  The speed at ``T/2`` is ``v_mid = (15 L - 7 T v0) / (8 T)``
(eq. 3.30), hence ``T = 15 L / (7 v0 + 8 v_mid)`` (eq. 3.31).

In normalised time ``tau = t / T`` the law is ``s = v0 t + D (10 tau^3 - 15 tau^4 + 6 tau^5)``,
``v = v0 + (v_mid - v0) 16 tau^2 (1 - tau)^2``: the speed moves monotonically from ``v0`` to
``v_mid`` and back, so it stays within ``[min(v0, v_mid), max(v0, v_mid)]`` and is never negative
when both are >= 0.  The acceleration ``(D / T^2) 60 tau (1 - tau)(1 - 2 tau)`` peaks at the
roots ``tau = (3 -+ sqrt 3) / 6`` of the jerk, ``|a|max = (16 sqrt 3 / 9) |v_mid - v0| / T``;
the jerk ``(D / T^3) 60 (1 - 6 tau + 6 tau^2)`` peaks at the ends, ``60 |D| / T^3``.

Pure numpy; ``evaluate`` is vectorised.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from shared.errors import SegmentError

__all__ = ["QuinticLaw", "plan_quintic", "plan_quintic_duration"]


@dataclass(frozen=True)
class QuinticLaw:
    """A planned quintic blend law.  ``coefficients`` are ``(a0, ..., a5)`` of eq. (3.23) in
    powers of t [s] (``a0 = 0``)."""

    length: float
    v0: float
    v_mid: float
    duration: float
    coefficients: tuple[float, float, float, float, float, float]

    @property
    def _d(self) -> float:
        """Displacement beyond the constant-speed motion, D = L - v0 T."""
        return self.length - self.v0 * self.duration

    def evaluate(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration and jerk at times ``t`` (clipped to [0, T]).
        The boundary values are exact: s(0) = 0, s(T) = length, v = v0 and a = 0 at both ends."""
        T = self.duration
        t = np.clip(np.asarray(t, dtype=float), 0.0, T)
        tau = t / T
        om = 1.0 - tau
        d = self._d
        s = self.v0 * t + d * tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        s = np.clip(np.where(t >= T, self.length, s), 0.0, self.length)
        v = self.v0 + (30.0 * d / T) * (tau * om) ** 2
        a = (60.0 * d / T**2) * tau * om * (om - tau)
        jerk = (60.0 * d / T**3) * (1.0 - 6.0 * tau * om)
        return s, v, a, jerk

    def _extremes(self, order: int) -> tuple[float, float]:
        """(min, max) over [0, T] of the derivative of the given order (1 = speed,
        2 = acceleration, 3 = jerk), from the real roots of the next derivative in [0, T]."""
        poly = np.polynomial.Polynomial(self.coefficients)
        f = poly.deriv(order)
        cand = [0.0, self.duration]
        df = f.deriv()
        if np.any(df.coef != 0.0):
            for r in df.roots():
                re = float(r.real)
                if abs(r.imag) <= 1e-9 * max(abs(re), 1e-300) and 0.0 <= re <= self.duration:
                    cand.append(re)
        values = self.evaluate(np.array(cand))[order]
        return float(values.min()), float(values.max())

    @property
    def peak_acceleration(self) -> float:
        """max |a| over [0, T] (at the roots of the jerk polynomial)."""
        lo, hi = self._extremes(2)
        return max(-lo, hi)

    @property
    def peak_jerk(self) -> float:
        """max |jerk| over [0, T] (at the ends: 60 |L - v0 T| / T^3)."""
        lo, hi = self._extremes(3)
        return max(-lo, hi)

    @property
    def min_speed(self) -> float:
        """Minimum speed over [0, T] (= min(v0, v_mid))."""
        return self._extremes(1)[0]

    @property
    def max_speed(self) -> float:
        """Maximum speed over [0, T] (= max(v0, v_mid))."""
        return self._extremes(1)[1]

    def to_dict(self) -> dict[str, Any]:
        """Plain form: floats, coefficients as a list (round-trips exactly)."""
        return {"length": float(self.length), "v0": float(self.v0), "v_mid": float(self.v_mid),
                "duration": float(self.duration),
                "coefficients": [float(c) for c in self.coefficients]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> QuinticLaw:
        """Inverse of ``to_dict``; a missing or unknown field or a wrong coefficient count is
        a ``ValueError``."""
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in data]
        unknown = sorted(set(data) - set(names))
        if missing or unknown:
            raise ValueError(f"QuinticLaw.from_dict: missing fields {missing}, "
                             f"unknown fields {unknown}")
        coef = tuple(float(c) for c in data["coefficients"])
        if len(coef) != 6:
            raise ValueError(f"QuinticLaw.from_dict: 6 coefficients expected, got {len(coef)}")
        return cls(float(data["length"]), float(data["v0"]), float(data["v_mid"]),
                   float(data["duration"]), coef)


def _number(name: str, key: str, value: Any) -> float:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise SegmentError(name, f"{key} must be a number, got {value!r}", value=value) from None
    if not math.isfinite(f):
        raise SegmentError(name, f"{key} must be finite, got {f!r}", value=f)
    return f


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _build(length: float, v0: float, v_mid: float, T: float) -> QuinticLaw:
    d = length - v0 * T
    coef = (0.0, v0, 0.0, 10.0 * d / T**3, -15.0 * d / T**4, 6.0 * d / T**5)
    return QuinticLaw(length, v0, v_mid, T, coef)


def _check_common(name: str, length: float, v0: float) -> None:
    if length <= 0.0:
        raise SegmentError(name, f"blend length must be positive, got {_fmt(length)} m",
                           value=length, limit=0.0)
    if v0 < 0.0:
        raise SegmentError(name, f"entry speed v0={_fmt(v0)} m/s is negative", value=v0, limit=0.0)


def plan_quintic(length: float, v0: float, v_mid: float, *, name: str = "blend") -> QuinticLaw:
    """Quintic law over ``length`` entering and leaving at ``v0`` with speed ``v_mid`` at half
    time; ``T = 15 L / (7 v0 + 8 v_mid)`` (eq. 3.31).

    :class:`SegmentError` naming ``name``: nonfinite input, ``length <= 0``, ``v0 < 0``,
    ``v_mid < 0``, ``v0 + v_mid == 0`` (the blend would take forever).  With ``v0, v_mid >= 0``
    the speed can never become negative (it stays between ``v0`` and ``v_mid``).
    """
    length = _number(name, "length", length)
    v0 = _number(name, "v0", v0)
    v_mid = _number(name, "v_mid", v_mid)
    _check_common(name, length, v0)
    if v_mid < 0.0:
        raise SegmentError(name, f"mid speed v_mid={_fmt(v_mid)} m/s is negative",
                           value=v_mid, limit=0.0)
    den = 7.0 * v0 + 8.0 * v_mid
    if den <= 0.0:
        raise SegmentError(name, "v0 and v_mid are both 0: the blend would take forever",
                           value=0.0, limit=0.0)
    T = 15.0 * length / den
    if not (math.isfinite(T) and T > 0.0):
        raise SegmentError(name, f"duration {T!r} s is not a positive finite number", value=T)
    return _build(length, v0, v_mid, T)


def plan_quintic_duration(length: float, v0: float, duration: float, *,
                          name: str = "blend") -> QuinticLaw:
    """The same law given its duration ``T`` instead of ``v_mid``:
    ``v_mid = (15 L - 7 T v0) / (8 T)`` (eq. 3.30).

    The speed at half time is negative when ``T > 15 L / (7 v0)``: that is a
    :class:`SegmentError` with ``value`` = T and ``limit`` = that bound (``T`` equal to the
    bound gives ``v_mid = 0``, a momentary stop).  Also nonfinite input, ``length <= 0``,
    ``v0 < 0``, ``duration <= 0``.
    """
    length = _number(name, "length", length)
    v0 = _number(name, "v0", v0)
    T = _number(name, "duration", duration)
    _check_common(name, length, v0)
    if T <= 0.0:
        raise SegmentError(name, f"duration must be positive, got {_fmt(T)} s", value=T, limit=0.0)
    if v0 > 0.0:
        t_max = 15.0 * length / (7.0 * v0)
        if t_max < T:
            raise SegmentError(
                name, f"duration {_fmt(T)} s is too long for a blend of {_fmt(length)} m "
                f"entered at {_fmt(v0)} m/s: the speed would become negative "
                f"(at most 15 L / (7 v0) = {_fmt(t_max)} s)", value=T, limit=t_max)
    v_mid = max((15.0 * length - 7.0 * T * v0) / (8.0 * T), 0.0)
    return _build(length, v0, v_mid, T)
