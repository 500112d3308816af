"""Spatial quintic Bezier curve parametrised by arc length (the G2 blend of docs/ph-blend.md).

The curve ``r(u) = sum_k C(5, k) u^k (1 - u)^(5 - k) b_k``, u in [0, 1], control points
``b_0..b_5`` (6, 3) [m], is held in the power basis ``r(u) = b_0 + sum_k c_k u^k`` of the points
relative to b_0 (so r(0) = b_0 exactly, and the coefficients do not cancel the position).
Unlike the PH quintic (shared/ph.py) its parametric speed ``sigma(u) = |r'(u)|`` is not a
polynomial, so the arc length ``S(u) = int_0^u sigma`` is computed by Gauss-Legendre
quadrature: a table at ``PANELS`` equal panels of u (``NODES`` nodes each), and inside a panel
the same rule on [u_k, u].  ``S`` is smooth and increasing (sigma > 0 is checked when the curve
is built: :func:`G2 blend <shared.geometry.G2Blend>`), so the parameter of an arc length ``s``
is found by Newton's method from the table's linear interpolation, a fixed ``NEWTON_STEPS``
steps (each sample depends only on its own s, bit for bit, whatever the batch).

Derivatives with respect to arc length (T = r'/sigma, sigma' = T . r''):
``d1 = T``, ``d2 = (r'' - sigma' T) / sigma^2``,
``d3 = (r''' - sigma'' T - sigma' sigma d2 - 2 sigma' sigma d2) / sigma^3`` with
``sigma'' = sigma d2 . r'' + T . r'''``.  Everything is vectorised.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["QuinticBezier", "PANELS", "NODES", "NEWTON_STEPS", "bernstein_to_power"]

PANELS = 64        # equal panels of u in the arc-length table
NODES = 8          # Gauss-Legendre nodes per panel (and per partial panel)
NEWTON_STEPS = 6   # Newton steps from the table's guess (quadratic: 1e-16 after 3 or 4)

_GL_X, _GL_W = np.polynomial.legendre.leggauss(NODES)
_GL_X = 0.5 * (_GL_X + 1.0)   # nodes on [0, 1]
_GL_W = 0.5 * _GL_W           # weights on [0, 1]


def bernstein_to_power(cp: np.ndarray) -> np.ndarray:
    """Power-basis coefficients c (6, 3) of the quintic with Bernstein control points cp (6, 3):
    c_k = C(5, k) sum_i (-1)^(k - i) C(k, i) b_i."""
    out = np.zeros((6, 3))
    for k in range(6):
        acc = np.zeros(3)
        for i in range(k + 1):
            acc = acc + ((-1) ** (k - i)) * math.comb(k, i) * cp[i]
        out[k] = math.comb(5, k) * acc
    return out


def _horner(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """sum_k c_k u^k for c (m, 3), u (N,) -> (N, 3), column by column."""
    out = np.empty((u.shape[0], 3))
    for j in range(3):
        col = np.full(u.shape[0], c[-1, j])
        for k in range(c.shape[0] - 2, -1, -1):
            col *= u
            col += c[k, j]
        out[:, j] = col
    return out


def _norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1] + a[:, 2] * a[:, 2])


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


class QuinticBezier:
    """A quintic Bezier curve in space with its arc-length table.  ``control_points`` (6, 3)."""

    def __init__(self, control_points: Any) -> None:
        cp = np.array(control_points, dtype=np.float64).reshape(6, 3)
        self.control_points = cp
        # the power basis of the points relative to b_0 (sum of the Bernstein basis = 1), so the
        # alternating sums cancel nothing of the curve's absolute position: a 0.4 mm blend at
        # z = -1.3 m keeps its end curvature to ~1e-10 1/m, not ~1e-5
        c = bernstein_to_power(cp - cp[0])
        c[0] = cp[0]
        self._c = c
        self._c1 = c[1:] * np.arange(1, 6)[:, None]           # r'   (5, 3)
        self._c2 = self._c1[1:] * np.arange(1, 5)[:, None]    # r''  (4, 3)
        self._c3 = self._c2[1:] * np.arange(1, 4)[:, None]    # r''' (3, 3)
        edges = np.linspace(0.0, 1.0, PANELS + 1)
        h = 1.0 / PANELS
        nodes = (edges[:-1, None] + h * _GL_X[None, :]).reshape(-1)
        panel = (self.sigma(nodes).reshape(PANELS, NODES) @ _GL_W) * h
        self._edges = edges
        self._table = np.concatenate([[0.0], np.cumsum(panel)])
        self.length = float(self._table[-1])

    def sigma(self, u: np.ndarray) -> np.ndarray:
        """Parametric speed |r'(u)| (N,) [m per unit u]."""
        return _norm(_horner(self._c1, np.asarray(u, dtype=float).reshape(-1)))

    def arc_length(self, u: np.ndarray) -> np.ndarray:
        """S(u) (N,) [m] for u in [0, 1]: the table up to u's panel and the rule on the rest."""
        u = np.clip(np.asarray(u, dtype=float).reshape(-1), 0.0, 1.0)
        k = np.minimum((u * PANELS).astype(np.int64), PANELS - 1)
        u0 = self._edges[k]
        w = u - u0
        nodes = (u0[:, None] + w[:, None] * _GL_X[None, :]).reshape(-1)
        part = (self.sigma(nodes).reshape(-1, NODES) @ _GL_W) * w
        return self._table[k] + part

    def parameter(self, s: np.ndarray) -> np.ndarray:
        """u (N,) in [0, 1] with S(u) = s, s (N,) in [0, length]: Newton from the table."""
        s = np.asarray(s, dtype=float).reshape(-1)
        u = np.interp(s, self._table, self._edges)
        for _ in range(NEWTON_STEPS):
            u = np.clip(u - (self.arc_length(u) - s) / self.sigma(u), 0.0, 1.0)
        return u

    def derivatives(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(r, r', r'', r''') at u (N,), each (N, 3): parametric derivatives."""
        return _horner(self._c, u), _horner(self._c1, u), _horner(self._c2, u), _horner(self._c3, u)

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position and its first three derivatives with respect to arc length at s (N,)."""
        u = self.parameter(s)
        r, r1, r2, r3 = self.derivatives(u)
        sig = _norm(r1)[:, None]
        t = r1 / sig
        sig1 = _dot(t, r2)[:, None]
        d2 = (r2 - sig1 * t) / sig ** 2
        sig2 = sig * _dot(d2, r2)[:, None] + _dot(t, r3)[:, None]
        d3 = (r3 - sig2 * t - 3.0 * sig1 * sig * d2) / sig ** 3
        return r, t, d2, d3

    def curvature_grid(self, count: int = 401) -> np.ndarray:
        """|d2| (count,) at equally spaced u (for the maximum curvature)."""
        u = np.linspace(0.0, 1.0, count)
        _, r1, r2, _ = self.derivatives(u)
        sig = _norm(r1)
        cross = np.cross(r1, r2)
        return _norm(cross) / sig ** 3
