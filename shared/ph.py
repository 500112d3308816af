"""Planar Pythagorean-hodograph (PH) quintic corner blend (thesis 3.3, corrected).

The planar curve lives in its own frame: it starts at the origin, the arriving line runs along
+y, and the curve turns toward +x (clockwise) by the turning angle ``alpha`` (the angle between
the arriving and the leaving direction of travel, 0 < alpha < pi).  The corner is at (0, rho),
the curve ends at (rho sin alpha, rho (1 + cos alpha)), tangent to (sin alpha, cos alpha).

PH quintic with preimage polynomials (quadratic Bernstein, thesis 3.37)
    u(g) = u0 (1-g)^2 + 2 u1 (1-g) g + u2 g^2,   v(g) = v0 (1-g)^2 + 2 v1 (1-g) g + v2 g^2,
hodograph (first line along +y)
    x'(g) = 2 u v,   y'(g) = u^2 - v^2,   |X'(g)| = sigma(g) = u^2 + v^2,
and v0 = u1 = v1 = 0 (start tangent +y, zero curvature at both ends).  With h = alpha / 2:

    u0 = sqrt(30 rho cos h / (1 + 6 cos h)),   u2 = u0 cos h,   v2 = u0 sin h.

This is the thesis' "solution 4" (the loop-free, non-degenerate branch) of (3.43), (3.44),
(3.47), written without the removable singularities of the printed closed form (3.50);
docs/ph-blend.md has the derivation and the list of corrections.

Everything here is vectorised over the parameter array; no per-sample Python loops.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["blend_coefficients", "control_points", "PHQuinticBlend", "NEWTON_MAX_ITER", "NEWTON_TOL", "TABLE_SIZE"]

NEWTON_MAX_ITER = 60   # bound on the safeguarded Newton iterations (bisection needs < 55 for 1e-16)
NEWTON_TOL = 1e-14     # stop when every Newton step in gamma is below this (gamma in [0, 1])
TABLE_SIZE = 32        # intervals of the table that gives Newton its initial guess and bracket
CHUNK = 8192           # samples per vectorised block (temporaries stay in cache)


def blend_coefficients(rho: float, cos_half: float, sin_half: float) -> tuple[float, float, float]:
    """(u0, u2, v2) of the symmetric blend for corner distance ``rho`` and half turning angle h.

    ``cos_half`` = cos(alpha / 2), ``sin_half`` = sin(alpha / 2), both in [0, 1].  Passing the
    half-angle cosine and sine (which can be computed without cancellation from the two unit
    directions: |n_in + n_out| / 2 and |n_out - n_in| / 2) keeps the formula accurate at both
    ends of the range; there is no division by a vanishing quantity anywhere.
    """
    if not (rho > 0 and math.isfinite(rho)):
        raise ValueError(f"rho must be positive and finite, got {rho!r}")
    if not (0.0 <= cos_half <= 1.0 and 0.0 <= sin_half <= 1.0):
        raise ValueError(f"half-angle cosine/sine out of [0, 1]: {cos_half!r}, {sin_half!r}")
    u0 = math.sqrt(30.0 * rho * cos_half / (1.0 + 6.0 * cos_half))
    return u0, u0 * cos_half, u0 * sin_half


def control_points(u0: float, u2: float, v2: float) -> np.ndarray:
    """Bezier control points P0..P5 (6, 2) of the planar quintic, v0 = u1 = v1 = 0 (thesis 3.41).

    The curve is X(g) = sum_k C(5, k) g^k (1-g)^(5-k) P_k: note the binomial coefficients of the
    Bernstein basis, which the printed (3.34) omits.  P_{k+1} - P_k = h_k / 5 with h_k the
    Bernstein coefficients of the quartic hodograph (2uv, u^2 - v^2).
    """
    p0 = np.zeros(2)
    p1 = p0 + np.array([0.0, u0 * u0]) / 5.0
    p2 = p1.copy()
    p3 = p2 + np.array([u0 * v2, u0 * u2]) / 15.0
    p4 = p3.copy()
    p5 = p4 + np.array([2.0 * u2 * v2, u2 * u2 - v2 * v2]) / 5.0
    return np.stack([p0, p1, p2, p3, p4, p5])


@dataclass(frozen=True)
class PHQuinticBlend:
    """The planar PH quintic with v0 = u1 = v1 = 0, parametrised by g in [0, 1].

    Fields are the three preimage coefficients; use :meth:`for_corner` to build the symmetric
    blend of a corner.  Requires u0 > 0, u2 >= 0, v2 >= 0 (then u(g) > 0 on [0, 1), so
    sigma > 0 and the arc length is strictly increasing).  The curvature formulas and
    :attr:`max_curvature` assume the symmetric family u2^2 + v2^2 = u0^2, which is checked.
    """

    u0: float
    u2: float
    v2: float

    def __post_init__(self) -> None:
        for name in ("u0", "u2", "v2"):
            value = getattr(self, name)
            if not isinstance(value, float):
                object.__setattr__(self, name, float(value))
        u0, u2, v2 = self.u0, self.u2, self.v2
        if not (u0 > 0 and u2 >= 0 and v2 >= 0 and math.isfinite(u0 + u2 + v2)):
            raise ValueError(f"PH blend needs u0 > 0, u2 >= 0, v2 >= 0, got {u0!r}, {u2!r}, {v2!r}")
        if abs(u2 * u2 + v2 * v2 - u0 * u0) > 1e-12 * u0 * u0:
            raise ValueError("PH blend is not symmetric: u2^2 + v2^2 != u0^2")
        # Bernstein coefficients of sigma (degree 4) are (u0^2, 0, u0 u2 / 3, 0, u2^2 + v2^2);
        # the arc length s(g) (degree 5) has the cumulative sums / 5: all non-negative, so
        # evaluating it in Bernstein form has no cancellation.
        s1 = u0 * u0 / 5.0
        s3 = s1 + u0 * u2 / 15.0
        s5 = s3 + (u2 * u2 + v2 * v2) / 5.0
        object.__setattr__(self, "_s1", s1)
        object.__setattr__(self, "_s3", s3)
        object.__setattr__(self, "_length", s5)
        object.__setattr__(self, "_cp", control_points(u0, u2, v2))
        # table for the initial guess of the inverse: s(g_i) and dg/ds = 1/sigma(g_i) at
        # g_i = i / TABLE_SIZE (cubic Hermite interpolation of g(s), error ~1e-6 relative)
        nodes = np.arange(TABLE_SIZE + 1) / TABLE_SIZE
        tab_s = self.arc_length(nodes)
        tab_s[0], tab_s[-1] = 0.0, s5
        object.__setattr__(self, "_tab_s", tab_s)
        object.__setattr__(self, "_tab_m", 1.0 / self.sigma(nodes))

    # ----------------------------------------------------------------- construction
    @classmethod
    def for_corner(cls, rho: float, cos_half: float, sin_half: float) -> PHQuinticBlend:
        """The symmetric blend of a corner at distance ``rho`` with half turning angle h."""
        return cls(*blend_coefficients(rho, cos_half, sin_half))

    @classmethod
    def for_turn(cls, rho: float, alpha: float) -> PHQuinticBlend:
        """The symmetric blend for turning angle ``alpha`` (rad, 0 <= alpha < pi)."""
        return cls.for_corner(rho, math.cos(0.5 * alpha), math.sin(0.5 * alpha))

    # ----------------------------------------------------------------- scalars
    @property
    def length(self) -> float:
        """Arc length s(1) = u0^2 (6 + cos h) / 15 for the symmetric blend (thesis 3.51 at g = 1)."""
        return self._length  # type: ignore[attr-defined]

    @property
    def control_points(self) -> np.ndarray:
        return control_points(self.u0, self.u2, self.v2)

    @property
    def max_curvature(self) -> float:
        """kappa(1/2) = u0 v2 / sigma(1/2)^2: for the symmetric family kappa(g) = 4 u0 v2 p /
        sigma^2 with p = g (1 - g), and p / sigma(p)^2 increases on [0, 1/4] (docs/ph-blend.md)."""
        sig = 0.0625 * (self.u0 * self.u0 + 2.0 * self.u0 * self.u2 + self.u2 * self.u2
                        + self.v2 * self.v2)
        return self.u0 * self.v2 / (sig * sig)

    # ----------------------------------------------------------------- functions of g
    def preimage(self, g: np.ndarray) -> tuple[np.ndarray, ...]:
        """u, u', u'', v, v', v'' at g (u''' = v''' = 0)."""
        g = np.asarray(g, dtype=float)
        a = 1.0 - g
        u0, u2, v2 = self.u0, self.u2, self.v2
        u = u0 * a * a + u2 * g * g
        du = 2.0 * (u2 * g - u0 * a)
        ddu = np.full_like(g, 2.0 * (u0 + u2))
        v = v2 * g * g
        dv = 2.0 * v2 * g
        ddv = np.full_like(g, 2.0 * v2)
        return u, du, ddu, v, dv, ddv

    def sigma(self, g: np.ndarray) -> np.ndarray:
        """Parametric speed sigma(g) = u^2 + v^2 = |X'(g)| (> 0 on [0, 1])."""
        g = np.asarray(g, dtype=float)
        a = 1.0 - g
        a2 = a * a
        b2 = g * g
        u0, u2, v2 = self.u0, self.u2, self.v2
        return (u0 * u0) * (a2 * a2) + (2.0 * u0 * u2) * (a2 * b2) + (u2 * u2 + v2 * v2) * (b2 * b2)

    def arc_length(self, g: np.ndarray) -> np.ndarray:
        """s(g) = integral of sigma from 0 to g (thesis 3.51), in Bernstein form (no cancellation)."""
        g = np.asarray(g, dtype=float)
        a = 1.0 - g
        ab = a * g
        a2 = a * a
        b2 = g * g
        # s1 (B1 + B2) + s3 (B3 + B4) + s5 B5 with B_k = C(5,k) g^k (1-g)^(5-k)
        return (self._s1 * (5.0 * a2 * a2 * g + 10.0 * a2 * ab * g)  # type: ignore[attr-defined]
                + self._s3 * (10.0 * a2 * b2 * g + 5.0 * a * b2 * b2)  # type: ignore[attr-defined]
                + self._length * (b2 * b2 * g))  # type: ignore[attr-defined]

    def initial_gamma(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Initial guess and bracket for g(s), s already in [0, length]: cubic Hermite
        interpolation of g(s) on the table (exact slopes dg/ds = 1/sigma), and the table
        interval [g_i, g_i+1] that contains the root (s(g) is increasing)."""
        tab_s = self._tab_s  # type: ignore[attr-defined]
        tab_m = self._tab_m  # type: ignore[attr-defined]
        i = np.clip(np.searchsorted(tab_s, s, side="right") - 1, 0, TABLE_SIZE - 1)
        s0 = tab_s[i]
        ds = tab_s[i + 1] - s0
        t = (s - s0) / ds
        omt = 1.0 - t
        lo = i * (1.0 / TABLE_SIZE)
        hi = (i + 1) * (1.0 / TABLE_SIZE)
        g = (lo + (t * t * (3.0 - 2.0 * t)) * (1.0 / TABLE_SIZE)
             + (ds * t * omt) * (omt * tab_m[i] - t * tab_m[i + 1]))
        return np.clip(g, lo, hi), lo, hi

    def gamma(self, s: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`arc_length`: g(s) for s in [0, length] (clipped), vectorised.

        Safeguarded Newton: start from :meth:`initial_gamma` (a cubic Hermite guess inside the
        bracketing table interval; the linear guess s / length also works, with ~3 more
        iterations), keep the bracket [lo, hi] up to date from the sign of s(g) - s (s(g) is
        strictly increasing since sigma > 0), take the Newton step -(s(g) - s) / sigma(g) and
        bisect when the step leaves the bracket.  sigma / max(sigma) lies in [1/8, 1] for the
        symmetric blend, so Newton converges quadratically from the first step: two or three
        iterations; the count is bounded by NEWTON_MAX_ITER.  Converged when every step is
        below NEWTON_TOL; that last step is applied, so g is accurate to rounding (~1e-16).
        """
        length = self._length  # type: ignore[attr-defined]
        s = np.clip(np.asarray(s, dtype=float), 0.0, length)
        flat = s.reshape(-1)
        if flat.size <= CHUNK:
            return self._gamma(flat).reshape(s.shape)
        out = np.empty_like(flat)
        for i0 in range(0, flat.size, CHUNK):      # chunks keep the temporaries in cache
            out[i0:i0 + CHUNK] = self._gamma(flat[i0:i0 + CHUNK])
        return out.reshape(s.shape)

    def _gamma(self, s: np.ndarray) -> np.ndarray:
        """Newton on a 1-D array already clipped to [0, length].  Each element stops (frozen,
        with its last step applied) once its own step is below NEWTON_TOL, so the result for
        one s does not depend on the other values in the batch (bit-for-bit)."""
        g, lo, hi = self.initial_gamma(s)     # lo, hi: fresh arrays of g's shape, the brackets to update
        active = np.ones(g.shape, dtype=bool)
        all_active = True
        for _ in range(NEWTON_MAX_ITER):
            f, sig = self._arc_length_sigma(g)
            f -= s
            np.copyto(hi, g, where=f > 0.0)
            np.copyto(lo, g, where=f < 0.0)
            f /= sig
            g_new = g - f
            outside = (g_new < lo) | (g_new > hi)
            if outside.any():
                g_new = np.where(outside, 0.5 * (lo + hi), g_new)
            done = np.abs(g_new - g) <= NEWTON_TOL
            g = g_new if all_active else np.where(active, g_new, g)
            if done.any():
                active &= ~done
                all_active = False
                if not active.any():
                    break
        return g

    def _arc_length_sigma(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`arc_length` and :meth:`sigma` at g (N,) together, sharing (1 - g)^2, g^2 and
        g^4; every value is computed by the same expression as there (bit-identical)."""
        a = 1.0 - g
        ab = a * g
        a2 = a * a
        b2 = g * g
        b4 = b2 * b2
        length = (self._s1 * (5.0 * a2 * a2 * g + 10.0 * a2 * ab * g)  # type: ignore[attr-defined]
                  + self._s3 * (10.0 * a2 * b2 * g + 5.0 * a * b2 * b2)  # type: ignore[attr-defined]
                  + self._length * (b4 * g))  # type: ignore[attr-defined]
        u0, u2, v2 = self.u0, self.u2, self.v2
        sig = (u0 * u0) * (a2 * a2) + (2.0 * u0 * u2) * (a2 * b2) + (u2 * u2 + v2 * v2) * b4
        return length, sig

    def point_derivatives(self, g: np.ndarray) -> tuple[np.ndarray, ...]:
        """X, X', X'', X''' with respect to g, each (N, 2), and sigma, sigma', sigma'' (N,)."""
        g = np.asarray(g, dtype=float)
        u, du, ddu, v, dv, ddv = self.preimage(g)
        # position: Bernstein form with the control points (P1 = P2, P3 = P4)
        a = 1.0 - g
        a2 = a * a
        b2 = g * g
        cp = self.control_points
        w1 = 5.0 * a2 * a2 * g + 10.0 * a2 * a * b2          # B1 + B2
        w3 = 10.0 * a2 * b2 * g + 5.0 * a * b2 * b2          # B3 + B4
        w5 = b2 * b2 * g                                     # B5
        x = w1 * cp[1, 0] + w3 * cp[3, 0] + w5 * cp[5, 0]
        y = w1 * cp[1, 1] + w3 * cp[3, 1] + w5 * cp[5, 1]
        pos = np.stack([x, y], axis=-1)
        d1 = np.stack([2.0 * u * v, u * u - v * v], axis=-1)
        d2 = np.stack([2.0 * (du * v + u * dv), 2.0 * (u * du - v * dv)], axis=-1)
        d3 = np.stack([2.0 * (ddu * v + 2.0 * du * dv + u * ddv),
                       2.0 * (du * du + u * ddu - dv * dv - v * ddv)], axis=-1)
        sig = u * u + v * v
        dsig = 2.0 * (u * du + v * dv)
        ddsig = 2.0 * (du * du + u * ddu + dv * dv + v * ddv)
        return pos, d1, d2, d3, sig, dsig, ddsig

    def curvature_at(self, g: np.ndarray) -> np.ndarray:
        """Unsigned curvature kappa(g) = 2 |u v' - u' v| / sigma^2 = 4 u0 v2 g (1 - g) / sigma^2
        (the printed thesis 3.46 lacks the square on sigma)."""
        g = np.asarray(g, dtype=float)
        sig = self.sigma(g)
        return 4.0 * self.u0 * self.v2 * g * (1.0 - g) / (sig * sig)

    # ----------------------------------------------------------------- functions of s
    def evaluate_components(self, s: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Like :meth:`evaluate`, as (x, y) pairs of (N,) arrays: (pos, d1, d2, d3)."""
        g = self.gamma(s)
        u0, u2, v2 = self.u0, self.u2, self.v2
        a = 1.0 - g
        b2 = g * g
        u = u0 * a * a + u2 * b2
        v = v2 * b2
        du = 2.0 * (u2 * g - u0 * a)
        dv = (2.0 * v2) * g
        ddu = 2.0 * (u0 + u2)
        ddv = 2.0 * v2
        uu = u * u
        vv = v * v
        du2 = du * du
        dv2 = dv * dv
        # hodograph and its g-derivatives (first line along +y: x' = 2uv, y' = u^2 - v^2)
        x1 = 2.0 * u * v
        y1 = uu - vv
        x2 = 2.0 * (du * v + u * dv)
        y2 = 2.0 * (u * du - v * dv)
        x3 = 2.0 * (ddu * v + 2.0 * du * dv + ddv * u)
        y3 = 2.0 * (du2 - dv2 + ddu * u - ddv * v)
        sig = uu + vv
        dsig = 2.0 * (u * du + v * dv)
        ddsig = 2.0 * (du2 + dv2 + ddu * u + ddv * v)
        # chain rule: g_s = 1/sigma, g_ss = -sigma'/sigma^3, g_sss = (3 sigma'^2 - sigma sigma'')/sigma^5
        gs = 1.0 / sig
        gs2 = gs * gs
        gs3 = gs2 * gs
        gss = -dsig * gs3
        gsss = (3.0 * dsig * dsig - sig * ddsig) * (gs3 * gs2)
        c2 = 3.0 * gs * gss
        d1 = (x1 * gs, y1 * gs)
        d2 = (x2 * gs2 + x1 * gss, y2 * gs2 + y1 * gss)
        d3 = (x3 * gs3 + x2 * c2 + x1 * gsss, y3 * gs3 + y2 * c2 + y1 * gsss)
        # position, Bernstein form with P0 = 0, P1 = P2 (x = 0), P3 = P4:
        # B1 + B2 = 5 a^3 g (1 + g),  B3 + B4 = 5 a g^3 (2 - g),  B5 = g^5
        cp = self._cp  # type: ignore[attr-defined]
        w1 = 5.0 * a * a * a * g * (1.0 + g)
        w3 = 5.0 * a * b2 * g * (2.0 - g)
        w5 = b2 * b2 * g
        pos = (w3 * cp[3, 0] + w5 * cp[5, 0], w1 * cp[1, 1] + w3 * cp[3, 1] + w5 * cp[5, 1])
        return pos, d1, d2, d3

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Planar position and the first three ARC-LENGTH derivatives at s, each (N, 2).

        Chain rule with g_s = 1/sigma, g_ss = -sigma'/sigma^3, g_sss = (3 sigma'^2 - sigma
        sigma'')/sigma^5:  X_s = X' g_s,  X_ss = X'' g_s^2 + X' g_ss,
        X_sss = X''' g_s^3 + 3 X'' g_s g_ss + X' g_sss  (thesis 3.53-3.58 written in s).
        """
        pos, d1, d2, d3 = (np.stack(c, axis=-1) for c in self.evaluate_components(s))
        return pos, d1, d2, d3
