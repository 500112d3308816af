"""Robot model of the 5-axis hybrid Delta robot: forward and inverse kinematics with time
derivatives, vectorised over N samples (no per-sample Python loops).

Conventions (thesis ch. 2, ``docs/kinematics.md``): SI units (m, rad, s); the pose is
``[x_H, y_H, z_H, q4, q5]`` (H is the TCP, i.e. the flange centre plus the tool length along
the swivel arm); joint space is ``q = [q1, q2, q3, q4, q5]``.  Arm i (0-based index ``i`` in the
arrays, 1-based in the docs) sits at azimuth ``a_i = 0, 120, 240`` deg with
``e_i = (cos a_i, sin a_i, 0)``; ``theta_i = q_i - q0``;
``B_i = (r0 + l1 cos theta_i) e_i + (0, 0, l1 sin theta_i)``; ``C_i = D + r3 e_i``;
``|C_i - B_i| = l2``.  Wrist (thesis eq. 2.2) with ``r5' = r5 + tool_length``:
``H = D + [(r4 + r5' sin q5) cos q4, (r4 + r5' sin q5) sin q4, -h4 - r5' cos q5]``.
Point E (checked against the work zone) is ``D + (r4 cos q4, r4 sin q4, 0)``: at the height of D,
directly above the worm-wheel centre F.

Bad samples are detected, never silently produced:

* ``unreachable``: IK ``|K / R| > 1`` for an arm (no real root) or a degenerate arm geometry; FK
  no intersection of the three spheres.
* ``singular``: IK ``|w_i . b'_i| < singular_tol * l1 * l2`` (forearm perpendicular to the
  elbow's path, i.e. arm and forearm aligned in the arm plane: joint rates blow up) or
  ``|det[w_1 w_2 w_3]| < singular_tol * l2**3`` (forearms coplanar: parallel singularity, the
  platform is not held); FK the latter.

With ``strict=True`` (default) any bad sample raises :class:`shared.errors.KinematicsError`
(``indices`` = all bad samples, ``reason`` = why the first one is bad).  With ``strict=False`` the
result carries boolean masks ``unreachable`` and ``singular`` of shape (N,) and every array is
finite (values at bad samples are clamped and meaningless).

Non-finite values: :func:`forward` refuses a NaN or infinity in its input with ``ValueError`` (a
programming error upstream).  :func:`inverse` reports them: a sample whose input holds a NaN or
infinity, or whose computation does not stay finite (a TCP so far away that its squares
overflow, derivatives so large that the joint rates overflow), is ``unreachable`` and also in
the result's ``nonfinite`` mask; its returned values are 0, never NaN.  Every comparison of the
reach test is written so that NaN fails it (``not (x >= 0)`` rather than ``x < 0``).
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from shared.config import RobotConfig
from shared.errors import KinematicsError
from shared.plural import plural
from shared.worker import beside, settle

__all__ = [
    "ARM_AZIMUTHS", "SINGULAR_TOL", "FKResult", "IKResult", "forward", "inverse",
    "wrist_offset", "point_e", "shaft_v5", "axis_space",
]

#: Azimuths of the arms A1, A2, A3 [rad].
ARM_AZIMUTHS = (0.0, 2.0 * np.pi / 3.0, 4.0 * np.pi / 3.0)
#: Default relative threshold of the singularity tests (dimensionless, ~ the sine of the angle
#: by which the configuration misses the singular one).
SINGULAR_TOL = 1e-3

_CA = np.cos(np.array(ARM_AZIMUTHS))[:, None]   # (3, 1)
_SA = np.sin(np.array(ARM_AZIMUTHS))[:, None]   # (3, 1)
_CA[np.abs(_CA) < 1e-15] = 0.0
_SA[np.abs(_SA) < 1e-15] = 0.0


# --------------------------------------------------------------------------- result types

@dataclass(frozen=True)
class FKResult:
    """Result of :func:`forward` for N samples.

    ``d``, ``e``, ``tcp``: positions of the platform centre D, the wrist point E and the TCP H,
    shape (N, 3) [m].  ``d_vel``, ``tcp_vel`` (N, 3) [m/s] and ``d_acc``, ``tcp_acc`` (N, 3)
    [m/s^2] are ``None`` unless ``dq`` (and ``ddq``) were given.  ``unreachable`` and
    ``singular``: boolean masks (N,); all False when the call was strict.
    """

    d: np.ndarray
    e: np.ndarray
    tcp: np.ndarray
    d_vel: np.ndarray | None
    d_acc: np.ndarray | None
    tcp_vel: np.ndarray | None
    tcp_acc: np.ndarray | None
    unreachable: np.ndarray
    singular: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        """(N,) bool: the sample is neither unreachable nor singular."""
        return ~(self.unreachable | self.singular)


@dataclass(frozen=True)
class IKResult:
    """Result of :func:`inverse` for N samples.

    ``q`` (N, 5) [rad]: joints q1..q5 (q4, q5 copied from the input).  ``dq`` (N, 5) [rad/s],
    ``ddq`` (N, 5) [rad/s^2], ``dddq`` (N, 5) [rad/s^3]: joint derivatives, ``None`` unless the
    TCP derivative of that order was given.  ``d``, ``e`` (N, 3) [m]: platform centre D and wrist
    point E.  ``unreachable`` and ``singular``: boolean masks (N,); all False when strict.
    ``nonfinite`` (N,) bool: the samples whose input or computed values were not finite (a
    subset of ``unreachable``; every value returned for them is 0).
    """

    q: np.ndarray
    dq: np.ndarray | None
    ddq: np.ndarray | None
    dddq: np.ndarray | None
    d: np.ndarray
    e: np.ndarray
    unreachable: np.ndarray
    singular: np.ndarray
    nonfinite: np.ndarray | None = None

    @property
    def ok(self) -> np.ndarray:
        """(N,) bool: the sample is neither unreachable nor singular."""
        return ~(self.unreachable | self.singular)


# --------------------------------------------------------------------------- small helpers

def _array(x, n: int | None, cols: int, name: str, finite: bool = True) -> np.ndarray:
    """``x`` as a float64 (N, cols) array (``ValueError`` for another shape); with ``finite``
    also ``ValueError`` naming the first sample that holds a NaN or infinity."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != cols or (n is not None and a.shape[0] != n):
        want = f"({'N' if n is None else n}, {cols})"
        raise ValueError(f"{name}: expected shape {want}, got {a.shape}")
    if finite:
        bad = _nonfinite_rows(a)
        if bad is not None:
            raise ValueError(f"{name}: non-finite value at sample {int(np.flatnonzero(bad)[0])}")
    return a


def _nonfinite_rows(a: np.ndarray) -> np.ndarray | None:
    """(N,) bool mask of the rows of ``a`` (N, k) that hold a NaN or infinity, or None when
    there is none (the common case, decided by one sum: a sum is finite iff no entry is NaN or
    inf, except on overflow, when the entries are checked one by one)."""
    with np.errstate(over="ignore", invalid="ignore"):
        total = a.sum()
    if np.isfinite(total) or np.isfinite(a).all():
        return None
    return ~np.isfinite(a).all(axis=1)


def _check(kind: str, unreachable: np.ndarray, singular: np.ndarray) -> None:
    """Raise :class:`KinematicsError` naming the first bad sample and how many there are."""
    bad = unreachable | singular
    if not bad.any():
        return
    idx = np.flatnonzero(bad)
    first = int(idx[0])
    reason = "unreachable" if unreachable[first] else "singular"
    nu, ns = int(unreachable.sum()), int((singular & ~unreachable).sum())
    raise KinematicsError(
        f"{kind}: sample {first} is {reason} ({idx.size} of {plural(bad.size, 'sample')} bad: "
        f"{nu} unreachable, {ns} singular)", indices=idx, reason=reason)


_FLOAT_MAX = float(np.finfo(np.float64).max)


def _put_arms(out: np.ndarray, x: np.ndarray) -> None:
    """out[:, :3] = x.T for x (3, m), arm by arm (a transposed block copy is 2x slower)."""
    out[:, 0], out[:, 1], out[:, 2] = x[0], x[1], x[2]


def _or_nonfinite(mask: np.ndarray, x: np.ndarray) -> None:
    """mask (m,) |= some arm's value in x (3, m) is NaN or infinite."""
    fin = np.isfinite(x)
    fin[0] &= fin[1]
    fin[0] &= fin[2]
    mask |= ~fin[0]


def _safe_div_mask(den: np.ndarray, tiny: float) -> np.ndarray:
    """Boolean mask of |den| < tiny; replaces those entries in place by +-tiny (finite results)."""
    small = np.abs(den) < tiny
    if small.any():
        den[small] = np.where(den[small] < 0, -tiny, tiny)
    return small


def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


def _stack(x, y, z) -> np.ndarray:
    out = np.empty((np.shape(x)[0], 3))
    out[:, 0], out[:, 1], out[:, 2] = x, y, z
    return out


def _wrist_terms(q45: np.ndarray, r4: float, h4: float, r5: float,
                 derivs: list[np.ndarray], shift: tuple[float, float] = (0.0, 0.0)):
    """Wrist offset ``W = H - D`` (eq. 2.2) and its time derivatives up to ``len(derivs)``.

    ``q45`` (N, 2); ``derivs``: [dq45, ddq45, dddq45] prefix, each (N, 2); ``shift``: a tool's
    ``(psi, w)`` (``Geometry.tool_shift``, with ``r5`` the tool's ``rho``): q5 + psi in place of
    q5, and ``w`` [m] constant along the A5 axis.  Returns ``(terms, cos q4, sin q4)``:
    ``terms`` a list of (x, y, z) component triples, each (N,), for orders 0..len(derivs).

    Horizontal part: ``u(t) g(t)`` with ``u = r4 + r5 sin q5`` and ``g = exp(i q4)``; with
    ``a = q4'``: ``g' = i a g``, ``g'' = (i a' - a^2) g``, ``g''' = (i a'' - 3 a a' - i a^3) g``;
    the product rule gives a complex coefficient (re, im) multiplying g (:func:`_add_sideways`
    adds the terms of ``i w g``, only for a tool that has a ``w``).
    """
    psi, w = shift
    q4, q5 = q45[:, 0], q45[:, 1]
    if psi:
        q5 = q5 + psi
    c4, s4, c5, s5 = np.cos(q4), np.sin(q4), np.cos(q5), np.sin(q5)
    u = r4 + r5 * s5
    out = [(u * c4, u * s4, -h4 - r5 * c5)]

    def rot(re, im):
        return re * c4 - im * s4, re * s4 + im * c4

    if len(derivs) >= 1:
        a, b = derivs[0][:, 0], derivs[0][:, 1]
        u1 = r5 * c5 * b
        out.append((*rot(u1, u * a), r5 * s5 * b))
    if len(derivs) >= 2:
        a1, b1 = derivs[1][:, 0], derivs[1][:, 1]
        bb = b * b
        u2 = r5 * (c5 * b1 - s5 * bb)
        aa = a * a
        out.append((*rot(u2 - u * aa, 2.0 * u1 * a + u * a1), r5 * (s5 * b1 + c5 * bb)))
    if len(derivs) >= 3:
        a2, b2 = derivs[2][:, 0], derivs[2][:, 1]
        bbb = bb * b
        u3 = r5 * (c5 * (b2 - bbb) - 3.0 * s5 * b * b1)
        re = u3 - 3.0 * a * (u1 * a + u * a1)
        im = 3.0 * (u2 * a + u1 * a1) + u * (a2 - aa * a)
        out.append((*rot(re, im), r5 * (s5 * (b2 - bbb) + 3.0 * c5 * b * b1)))
    if w:
        out = _add_sideways(out, w, q45.shape[0], derivs, rot)
    return out, c4, s4


def _add_sideways(out: list, w: float, n: int, derivs: list[np.ndarray], rot) -> list:
    """``out`` (the terms of :func:`_wrist_terms`) with those of ``i w g`` added, ``w`` [m] a
    constant offset along the A5 axis, ``g = exp(i q4)``, ``a = q4'``: the coefficients of g are
    ``i w``, ``-a w``, ``-a' w - i a^2 w`` and ``(a^3 - a'') w - 3 i a a' w``."""
    zero = np.zeros(n)
    coeffs = [(zero, zero + w)]
    if len(derivs) >= 1:
        a = derivs[0][:, 0]
        coeffs.append((-w * a, zero))
    if len(derivs) >= 2:
        a1 = derivs[1][:, 0]
        coeffs.append((-w * a1, -w * a * a))
    if len(derivs) >= 3:
        a2 = derivs[2][:, 0]
        coeffs.append((w * (a * a * a - a2), -3.0 * w * a * a1))
    result = []
    for (x, y, z), (re, im) in zip(out, coeffs):
        dx, dy = rot(re, im)
        result.append((x + dx, y + dy, z))
    return result


def _wrist_motion(q45: np.ndarray, derivs: list[np.ndarray], g) -> tuple[bool, tuple | None]:
    """What the IK blocks need not compute of a wrist that stands still: ``(still, fixed)``.

    ``still``: every derivative in ``derivs`` is zero, so the wrist's derivative terms are zero
    (the formulas give +-0 there: D^(k) = H^(k) exactly).  ``fixed``: when also q45 is the same
    on every row (a constant orientation, the common case of a pick-and-place path), the offset
    W and cos q4, sin q4 as scalars, computed once from the first row (cos and sin of one
    element are bit-identical to the same element of an array); else None."""
    still = not any(d.any() for d in derivs)
    if still and q45.shape[0] and all((q45[:, k] == q45[0, k]).all() for k in range(q45.shape[1])):
        terms, c4, s4 = _wrist_terms(q45[:1], g.r4, g.h4, g.r5_tcp, [], g.tool_shift)
        return still, (tuple(float(x[0]) for x in terms[0]), float(c4[0]), float(s4[0]))
    return still, None


def _wrist_block(q45: np.ndarray, derivs: list[np.ndarray], wrist: tuple[bool, tuple | None], g):
    """:func:`_wrist_terms` of one block, given :func:`_wrist_motion`: (terms, cos q4, sin q4)
    with ``terms[k]`` None where W^(k) is zero."""
    still, fixed = wrist
    if fixed is not None:
        W0, c4, s4 = fixed
        return [W0] + [None] * len(derivs), c4, s4
    terms, c4, s4 = _wrist_terms(q45, g.r4, g.h4, g.r5_tcp, [] if still else derivs, g.tool_shift)
    return terms + [None] * (len(derivs) + 1 - len(terms)), c4, s4


# --------------------------------------------------------------------------- public helpers

def wrist_offset(q45, robot: RobotConfig) -> np.ndarray:
    """``H - D`` of eq. 2.2 for wrist joints ``q45`` (N, 2) [rad]; returns (N, 3) [m]."""
    g = robot.geometry
    q45 = _array(q45, None, 2, "q45")
    return _stack(*_wrist_terms(q45, g.r4, g.h4, g.r5_tcp, [], g.tool_shift)[0][0])


def point_e(d, q4, robot: RobotConfig) -> np.ndarray:
    """Wrist point E = D + r4 (cos q4, sin q4, 0).

    ``d`` (N, 3) [m], ``q4`` (N,) [rad] -> (N, 3) [m]."""
    d = _array(d, None, 3, "d")
    q4 = np.asarray(q4, dtype=np.float64).reshape(-1)
    if q4.shape[0] != d.shape[0]:
        raise ValueError(f"q4: expected shape ({d.shape[0]},), got {q4.shape}")
    r4 = robot.geometry.r4
    return _stack(d[:, 0] + r4 * np.cos(q4), d[:, 1] + r4 * np.sin(q4), d[:, 2])


def shaft_v5(q4, q5, robot: RobotConfig, out: np.ndarray | None = None):
    """Angle of the A5 input (inner) shaft ``v5 = coupling_a4 * q4 + gear_a5 * q5`` [rad].

    Linear, so it maps velocities, accelerations and jerks alike.  Scalars or arrays of any
    (broadcastable) shape; ``out``: an array of the result's shape to write it into (it may be
    ``q4`` or ``q5``)."""
    dr = robot.drives
    q4 = np.asarray(q4, dtype=np.float64)
    q5 = np.asarray(q5, dtype=np.float64)
    if out is None:
        return dr.coupling_a4 * q4 + dr.gear_a5 * q5
    g5 = dr.gear_a5 * q5                          # first: ``out`` may be q5 itself
    np.multiply(q4, dr.coupling_a4, out=out)
    out += g5
    return out


def axis_space(x, robot: RobotConfig) -> np.ndarray:
    """Joint-space derivative as the axis limits see it: (N, 5) -> (N, 5), columns 1..4 unchanged
    and column 5 replaced by the coupled A5 shaft ``v5`` (:func:`shaft_v5`).

    Use it for velocities, accelerations and jerks (``robot.velocity_max`` etc. of A5 are of v5);
    the position limit of A5 is of q5 itself, so check positions on ``q`` directly."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 5:
        raise ValueError(f"expected shape (N, 5), got {x.shape}")
    out = x.copy()
    out[:, 4] = shaft_v5(x[:, 3], x[:, 4], robot)
    return out


# --------------------------------------------------------------------------- inverse kinematics

#: Samples per block: the work is done block by block so that the temporaries stay in the CPU
#: cache (a loop over blocks of samples, not over samples).  The block's scratch arrays
#: (:func:`_scratch`, 27 x 3 x BLOCK floats, 5.3 MB) are kept per thread and reused.
BLOCK = 8192
#: from this many samples on, :func:`inverse` computes the second half of them in the worker
#: thread (:mod:`shared.worker`) while it computes the first
SPLIT = 4096


def inverse(tcp, q45, robot: RobotConfig, *, vel=None, dq45=None, acc=None, ddq45=None,
            jerk=None, dddq45=None, strict: bool = True,
            singular_tol: float = SINGULAR_TOL) -> IKResult:
    """Inverse kinematics of N samples.

    ``tcp`` (N, 3) [m]: TCP position H; ``q45`` (N, 2) [rad]: wrist joints q4, q5.
    Optional, in order (each needs the lower orders): ``vel`` (N, 3) [m/s] with ``dq45`` (N, 2)
    [rad/s]; ``acc`` (N, 3) [m/s^2] with ``ddq45`` [rad/s^2]; ``jerk`` (N, 3) [m/s^3] with
    ``dddq45`` [rad/s^3].  A missing wrist derivative is taken as zero.

    Per arm, with ``P = C_i - A_i``, ``rho = P . e_i``, ``z = P_z``:
    ``rho cos theta + z sin theta = K = (|P|^2 + l1^2 - l2^2) / (2 l1)``; the elbow-out root
    (larger cos theta) in closed form.  Joint rates from differentiating ``|C_i - B_i|^2 = l2^2``
    one, two and three times (``docs/kinematics.md``).  Returns an :class:`IKResult`; raises
    :class:`KinematicsError` when ``strict`` and a sample is unreachable or singular.
    """
    H = _array(tcp, None, 3, "tcp", finite=False)
    n = H.shape[0]
    Q45 = _array(q45, n, 2, "q45", finite=False)
    taskd: list[np.ndarray] = []
    wristd: list[np.ndarray] = []
    pairs = (("vel", vel, "dq45", dq45), ("acc", acc, "ddq45", ddq45),
             ("jerk", jerk, "dddq45", dddq45))
    for k, (name, x, wname, w) in enumerate(pairs):
        if x is None:
            for name2, x2, wname2, w2 in pairs[k:]:
                if w2 is not None or x2 is not None:
                    raise ValueError(f"{wname2 if x2 is None else name2} given without {name}")
            break
        taskd.append(_array(x, n, 3, name, finite=False))
        wristd.append(np.zeros((n, 2)) if w is None else _array(w, n, 2, wname, finite=False))
    order = len(taskd)

    q = np.empty((n, 5))
    q[:, 3], q[:, 4] = Q45[:, 0], Q45[:, 1]       # column by column (an inner loop of 2 is slow)
    dq_out: list = []
    for k in range(order):
        a = np.empty((n, 5))
        a[:, 3], a[:, 4] = wristd[k][:, 0], wristd[k][:, 1]
        dq_out.append(a)
    D = np.empty((n, 3))
    E = np.empty((n, 3))
    unreachable = np.zeros(n, dtype=bool)
    singular = np.zeros(n, dtype=bool)
    nonfinite = np.zeros(n, dtype=bool)
    for x in [H, Q45] + taskd + wristd:
        bad = _nonfinite_rows(x)
        if bad is not None:
            nonfinite |= bad
    g = robot.geometry
    wrist = _wrist_motion(Q45, wristd, g)

    def blocks(start: int, stop: int) -> None:
        """The IK of samples [start, stop), block by block (every value depends on its own
        sample only, so any split gives the same numbers)."""
        with np.errstate(over="ignore", invalid="ignore"):  # what overflows is reported, not warned of
            for lo in range(start, stop, BLOCK):
                sl = slice(lo, min(lo + BLOCK, stop))
                _ik_block(g, singular_tol, H[sl], Q45[sl], [t[sl] for t in taskd], [w[sl] for w in wristd],
                          wrist, q[sl], [a[sl] for a in dq_out], D[sl], E[sl], unreachable[sl], singular[sl],
                          nonfinite[sl])

    # a long trajectory: its second half in the worker thread meanwhile (shared.worker)
    half = beside(blocks, n // 2, n) if n >= SPLIT else None
    try:
        blocks(0, n if half is None else n // 2)
    except BaseException:
        settle(half)                              # the worker is done with the arrays before they go
        raise
    if half is not None:
        half.result()
    for a in [q] + dq_out:                   # joint values that overflowed (one pass an array)
        bad = _nonfinite_rows(a)
        if bad is not None:
            nonfinite |= bad
    if nonfinite.any():
        for a in [q, D, E] + dq_out:
            a[nonfinite] = 0.0
        unreachable |= nonfinite
        singular &= ~nonfinite
    if strict:
        _check("inverse kinematics", unreachable, singular)
    dq_out += [None] * (3 - order)
    return IKResult(q=q, dq=dq_out[0], ddq=dq_out[1], dddq=dq_out[2], d=D, e=E,
                    unreachable=unreachable, singular=singular, nonfinite=nonfinite)


#: the (3, m) scratch arrays of :func:`_ik_block`, one slice each of a per-thread workspace
_SCRATCH = ("rho", "tau", "R2", "K", "Q2", "c", "s", "wr", "wz", "wb1", "wx", "wy", "wb2", "tmp",
            "d_r", "d_t", "th1", "v_r", "v_z", "a_t", "th1sq", "th2", "a_r", "a_z", "j_t", "th3", "vw")
_WORKSPACE = threading.local()


def _scratch(m: int) -> SimpleNamespace:
    """Named (3, m) float64 scratch arrays for one IK block, views of a workspace kept per thread
    and reused by every call, so that the block's temporaries touch no fresh memory (~30 new
    arrays of (3, BLOCK) a block made the allocator hand back and re-fault megabytes of pages
    on every call).  Each view is C-contiguous; the contents are garbage on entry."""
    size = len(_SCRATCH) * 3 * m
    buf = getattr(_WORKSPACE, "buf", None)
    if buf is None or buf.size < size:
        buf = np.empty(len(_SCRATCH) * 3 * max(m, BLOCK))
        _WORKSPACE.buf = buf
    views = buf[:size].reshape(len(_SCRATCH), 3, m)
    return SimpleNamespace(**{name: views[k] for k, name in enumerate(_SCRATCH)})


def _ik_block(g, tol, H, Q45, taskd, wristd, wrist, q, dq_out, D, E, unreachable, singular, nonfinite) -> None:
    """IK of one block of m samples; writes into the output views (see :func:`inverse`);
    ``nonfinite`` (m,) gets the samples whose R^2 - K^2 overflowed (or-ed in; :func:`inverse`
    adds those whose joint values came out NaN or infinite).

    Arms are vectorised as (3, m) arrays in each arm's frame (e_i, t_i, ez), t_i = ez x e_i,
    computed in place in the scratch arrays of :func:`_scratch` (``w.<name>``)."""
    l1, l2, r0, r3 = g.l1, g.l2, g.r0, g.r3
    order = len(taskd)
    w = _scratch(H.shape[0])
    mul, sub = np.multiply, np.subtract
    W, c4, s4 = _wrist_block(Q45, wristd, wrist, g)
    # D and its derivatives: D^(k) = H^(k) - W^(k), components (m,) (H^(k) itself where W^(k) = 0)
    Dk = [(h[:, 0], h[:, 1], h[:, 2]) if wk is None else (h[:, 0] - wk[0], h[:, 1] - wk[1], h[:, 2] - wk[2])
          for h, wk in zip([H] + taskd, W)]
    Dx, Dy, Dz = Dk[0]
    D[:, 0], D[:, 1], D[:, 2] = Dx, Dy, Dz
    E[:, 0] = Dx + g.r4 * c4
    E[:, 1] = Dy + g.r4 * s4
    E[:, 2] = Dz
    tmp = w.tmp

    def arm_frame(vx, vy, vr, vt):
        """(vx, vy) (m,) in the world frame -> (vr, vt) (3, m) in the arm frames, into the given
        scratch arrays."""
        mul(_CA, vx, out=vr)
        vr += mul(_SA, vy, out=tmp)
        mul(_CA, vy, out=vt)
        vt -= mul(_SA, vx, out=tmp)
        return vr, vt

    def dot_w(vr, vt, vz, out):
        """w . v (3, m) for v given in the arm frames (vz (m,)), into ``out``."""
        mul(wr, vr, out=out)
        out += mul(wt, vt, out=tmp)
        out += mul(wz, vz, out=tmp)
        return out

    # ---- positions: P = C_i - A_i = D + (r3 - r0) e_i in the arm frame (rho, tau, z)
    rho, tau = arm_frame(Dx, Dy, w.rho, w.tau)
    rho += r3 - r0
    z = Dz                                    # (m,), broadcasts against (3, m)
    R2 = mul(rho, rho, out=w.R2)
    R2 += z * z
    K = mul(tau, tau, out=w.K)
    K += R2
    K += l1 * l1 - l2 * l2
    K *= 0.5 / l1
    Q2 = mul(K, K, out=w.Q2)
    sub(R2, Q2, out=Q2)                       # R^2 - K^2
    tiny_r2 = (1e-9 * l1) ** 2
    # written so that NaN fails the test (NaN < 0 is False): R^2 - K^2 >= 0 and tiny <= R^2 <= max
    unreach_arm = Q2 >= 0.0
    unreach_arm &= tiny_r2 <= R2
    unreach_arm &= R2 <= _FLOAT_MAX
    np.logical_not(unreach_arm, out=unreach_arm)
    bad = unreach_arm.any(axis=0)
    if bad.any():
        _or_nonfinite(nonfinite, Q2)          # R^2 or K^2 overflowed (inf - inf = NaN, or inf)
        # clamp K to [-R, R] so that the (meaningless) values stay finite and unit
        np.maximum(R2, tiny_r2, out=R2)
        R = np.sqrt(R2[unreach_arm])
        K[unreach_arm] = np.clip(K[unreach_arm], -R, R)
        Q2[unreach_arm] = 0.0
        unreachable[:] = bad
    Q = np.sqrt(Q2, out=Q2)
    # theta = phi + sgn * acos(K / R), phi = atan2(z, rho), sgn = -sign(z) (elbow out:
    # larger cos theta); written algebraically: R^2 cos theta = rho K + |z| Q,
    # R^2 sin theta = z K + sgn rho Q.
    sgn = np.where(z > 0.0, -1.0, 1.0)        # (m,)
    c = mul(rho, K, out=w.c)
    c += mul(np.abs(z), Q, out=tmp)
    s = mul(K, z, out=w.s)
    Q *= sgn
    Q *= rho
    s += Q
    theta = np.arctan2(s, c, out=K)           # K and Q are not needed again
    theta += g.q0
    _put_arms(q, theta)
    inv = np.reciprocal(R2, out=R2)
    c *= inv                                  # cos theta
    s *= inv                                  # sin theta

    # forearm w = C - B = P - l1 (c e + s ez) in the arm frame
    wr = mul(c, l1, out=w.wr)
    sub(rho, wr, out=wr)
    wt = tau
    wz = mul(s, l1, out=w.wz)
    sub(z, wz, out=wz)
    # w . b' with b' = l1 (-s e + c ez)
    wb1 = mul(wz, c, out=w.wb1)
    wb1 -= mul(wr, s, out=tmp)
    wb1 *= l1
    # parallel singularity: det[w_1 w_2 w_3] (world frame)
    wx = mul(_CA, wr, out=w.wx)
    wx -= mul(_SA, wt, out=tmp)
    wy = mul(_SA, wr, out=w.wy)
    wy += mul(_CA, wt, out=tmp)
    det = wx[0] * (wy[1] * wz[2] - wz[1] * wy[2])
    det += wy[0] * (wz[1] * wx[2] - wx[1] * wz[2])
    det += wz[0] * (wx[1] * wy[2] - wy[1] * wx[2])
    sing = _safe_div_mask(wb1, tol * l1 * l2).any(axis=0)
    sing |= np.abs(det) < tol * l2 ** 3
    sing &= ~unreachable
    singular[:] = sing
    if order == 0:
        return

    # w . b'' with b'' = -l1 (c e + s ez)
    wb2 = mul(wr, c, out=w.wb2)
    wb2 += mul(wz, s, out=tmp)
    wb2 *= -l1
    ls, lc = s, c                             # reuse the buffers: s and c are not needed again
    ls *= l1                                  # l1 sin theta
    lc *= l1                                  # l1 cos theta
    inv_wb1 = np.reciprocal(wb1, out=wb1)

    # first order: theta' = (w . D') / (w . b')
    dx, dy, dzv = Dk[1]
    dr, dt = arm_frame(dx, dy, w.d_r, w.d_t)
    th1 = dot_w(dr, dt, dzv, w.th1)
    th1 *= inv_wb1
    _put_arms(dq_out[0], th1)
    if order == 1:
        return
    # w' = D' - b' theta'
    v_r = mul(ls, th1, out=w.v_r)
    v_r += dr
    v_t = dt
    v_z = mul(lc, th1, out=w.v_z)
    sub(dzv, v_z, out=v_z)
    # second order: theta'' = (w . D'' - (w . b'') theta'^2 + |w'|^2) / (w . b')
    ax_, ay_, az_ = Dk[2]
    ar, at = arm_frame(ax_, ay_, w.d_r, w.a_t)     # D' in the arm frame is not needed again
    th1sq = mul(th1, th1, out=w.th1sq)
    th2 = dot_w(ar, at, az_, w.th2)
    th2 -= mul(wb2, th1sq, out=tmp)
    th2 += mul(v_r, v_r, out=tmp)
    th2 += mul(v_t, v_t, out=tmp)
    th2 += mul(v_z, v_z, out=tmp)
    th2 *= inv_wb1
    _put_arms(dq_out[1], th2)
    if order == 2:
        return
    # w'' = D'' - b' theta'' - b'' theta'^2
    a_r = mul(ls, th2, out=w.a_r)
    a_r += ar
    a_r += mul(lc, th1sq, out=tmp)
    a_z = mul(lc, th2, out=w.a_z)
    sub(az_, a_z, out=a_z)
    a_z += mul(ls, th1sq, out=tmp)
    # third order: theta''' = (w . D''' - 3 (w . b'') theta' theta'' + 3 w' . w'') / (w . b')
    #              + theta'^3
    jx, jy, jz = Dk[3]
    jr, jt = arm_frame(jx, jy, w.d_r, w.j_t)        # D'' in the arm frame is not needed again
    th3 = dot_w(jr, jt, jz, w.th3)
    vw = mul(v_r, a_r, out=w.vw)
    vw += mul(v_t, at, out=tmp)
    vw += mul(v_z, a_z, out=tmp)
    mul(th1, th2, out=tmp)
    tmp *= wb2
    vw -= tmp
    vw *= 3.0
    th3 += vw
    th3 *= inv_wb1
    th1sq *= th1
    th3 += th1sq
    _put_arms(dq_out[2], th3)


# --------------------------------------------------------------------------- forward kinematics

def forward(q, robot: RobotConfig, *, dq=None, ddq=None, strict: bool = True,
            singular_tol: float = SINGULAR_TOL) -> FKResult:
    """Forward kinematics of N samples.

    ``q`` (N, 5) [rad]; optional ``dq`` (N, 5) [rad/s] and ``ddq`` (N, 5) [rad/s^2] (``ddq``
    needs ``dq``).  D is the lower intersection of the spheres centred ``S_i = B_i - r3 e_i``
    with radius l2; velocities from ``w_i . D' = (w_i . b'_i) theta'_i`` and accelerations from
    ``w_i . D'' = w_i . B''_i - |D' - B'_i|^2`` (``w_i = D - S_i``), solved with the adjugate
    of ``[w_1 w_2 w_3]^T``; the wrist's own derivatives are added for the TCP.  Returns an
    :class:`FKResult`; raises :class:`KinematicsError` when ``strict`` and a sample is
    unreachable (no intersection) or singular (``|det[w_1 w_2 w_3]| < singular_tol * l2^3``).
    """
    Q = _array(q, None, 5, "q")
    n = Q.shape[0]
    if ddq is not None and dq is None:
        raise ValueError("ddq given without dq")
    derivs = [] if dq is None else [_array(dq, n, 5, "dq")]
    if ddq is not None:
        derivs.append(_array(ddq, n, 5, "ddq"))
    order = len(derivs)
    D, E, tcp = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    dd_out: list = [np.empty((n, 3)) for _ in range(order)]
    tcp_out: list = [np.empty((n, 3)) for _ in range(order)]
    unreachable = np.zeros(n, dtype=bool)
    singular = np.zeros(n, dtype=bool)
    g = robot.geometry
    for lo in range(0, n, BLOCK):
        sl = slice(lo, min(lo + BLOCK, n))
        _fk_block(g, singular_tol, Q[sl], [d[sl] for d in derivs], D[sl], E[sl], tcp[sl],
                  [a[sl] for a in dd_out], [a[sl] for a in tcp_out], unreachable[sl], singular[sl])
    if strict:
        _check("forward kinematics", unreachable, singular)
    dd_out += [None] * (2 - order)
    tcp_out += [None] * (2 - order)
    return FKResult(d=D, e=E, tcp=tcp, d_vel=dd_out[0], d_acc=dd_out[1], tcp_vel=tcp_out[0],
                    tcp_acc=tcp_out[1], unreachable=unreachable, singular=singular)


def _fk_block(g, tol, Q, derivs, D, E, tcp, dd_out, tcp_out, unreachable, singular) -> None:
    """FK of one block of m samples; writes into the output views (see :func:`forward`)."""
    l1, l2, r0, r3 = g.l1, g.l2, g.r0, g.r3
    theta = Q[:, :3].T - g.q0                 # (3, m)
    c, s = np.cos(theta), np.sin(theta)
    rr = (r0 - r3) + l1 * c
    Sx, Sy, Sz = _CA * rr, _SA * rr, l1 * s   # (3, m): sphere centres S_i = B_i - r3 e_i
    # circumcentre X0 of the triangle S1 S2 S3 relative to S1, and its normal n = a x b
    ax, ay, az = Sx[1] - Sx[0], Sy[1] - Sy[0], Sz[1] - Sz[0]
    bx, by, bz = Sx[2] - Sx[0], Sy[2] - Sy[0], Sz[2] - Sz[0]
    nx, ny, nz = _cross(ax, ay, az, bx, by, bz)
    nn = nx * nx + ny * ny + nz * nz
    aa = ax * ax + ay * ay + az * az
    bb = bx * bx + by * by + bz * bz
    tiny_n = (1e-12 * l1 * l1) ** 2
    degenerate = nn < tiny_n
    np.maximum(nn, tiny_n, out=nn)
    px, py, pz = aa * bx - bb * ax, aa * by - bb * ay, aa * bz - bb * az
    x0, y0, z0 = _cross(px, py, pz, nx, ny, nz)
    half = 0.5 / nn
    x0 *= half
    y0 *= half
    z0 *= half
    # X = X0 + t n with |X| = l2 (X0 is orthogonal to n)
    h2 = l2 * l2 - (x0 * x0 + y0 * y0 + z0 * z0)
    unr = (h2 < 0.0) | degenerate
    t = np.sqrt(np.maximum(h2, 0.0) / nn)
    t *= np.where(nz > 0.0, -1.0, 1.0)        # the lower solution: t n_z <= 0
    Dx = Sx[0] + x0 + t * nx
    Dy = Sy[0] + y0 + t * ny
    Dz = Sz[0] + z0 + t * nz
    unreachable[:] = unr

    # forearms w_i = C_i - B_i = D - S_i, (3, m); adjugate columns w2 x w3, w3 x w1, w1 x w2
    wx, wy, wz = Dx - Sx, Dy - Sy, Dz - Sz
    cof = [_cross(wx[1], wy[1], wz[1], wx[2], wy[2], wz[2]),
           _cross(wx[2], wy[2], wz[2], wx[0], wy[0], wz[0]),
           _cross(wx[0], wy[0], wz[0], wx[1], wy[1], wz[1])]
    det = wx[0] * cof[0][0] + wy[0] * cof[0][1] + wz[0] * cof[0][2]
    sing = _safe_div_mask(det, tol * l2 ** 3)
    sing &= ~unr
    singular[:] = sing
    inv_det = 1.0 / det

    def solve(rhs):  # M^-1 rhs = sum_i rhs_i cof_i / det, rhs (3, m)
        return [(rhs[0] * cof[0][k] + rhs[1] * cof[1][k] + rhs[2] * cof[2][k]) * inv_det
                for k in range(3)]

    q45 = Q[:, 3:]
    W, c4, s4 = _wrist_terms(q45, g.r4, g.h4, g.r5_tcp, [d[:, 3:] for d in derivs], g.tool_shift)
    D[:, 0], D[:, 1], D[:, 2] = Dx, Dy, Dz
    tcp[:, 0], tcp[:, 1], tcp[:, 2] = Dx + W[0][0], Dy + W[0][1], Dz + W[0][2]
    E[:, 0] = Dx + g.r4 * c4
    E[:, 1] = Dy + g.r4 * s4
    E[:, 2] = Dz
    if not derivs:
        return
    # b' = l1 (-s e + c ez) in world components
    bpx, bpy, bpz = -l1 * s * _CA, -l1 * s * _SA, l1 * c
    th1 = derivs[0][:, :3].T
    wb1 = wx * bpx + wy * bpy + wz * bpz
    vx, vy, vz = solve(wb1 * th1)
    dd_out[0][:, 0], dd_out[0][:, 1], dd_out[0][:, 2] = vx, vy, vz
    tcp_out[0][:, 0], tcp_out[0][:, 1], tcp_out[0][:, 2] = vx + W[1][0], vy + W[1][1], vz + W[1][2]
    if len(derivs) < 2:
        return
    th2 = derivs[1][:, :3].T
    th1sq = th1 * th1
    # B'' = b' theta'' + b'' theta'^2 with b'' = -l1 (c e + s ez)
    lcs = (l1 * c) * th1sq
    Bx = bpx * th2 - _CA * lcs
    By = bpy * th2 - _SA * lcs
    Bz = bpz * th2 - (l1 * s) * th1sq
    ux, uy, uz = vx - bpx * th1, vy - bpy * th1, vz - bpz * th1   # w' = D' - B'
    rhs = wx * Bx + wy * By + wz * Bz - (ux * ux + uy * uy + uz * uz)
    ax2, ay2, az2 = solve(rhs)
    dd_out[1][:, 0], dd_out[1][:, 1], dd_out[1][:, 2] = ax2, ay2, az2
    tcp_out[1][:, 0], tcp_out[1][:, 1], tcp_out[1][:, 2] = (ax2 + W[2][0], ay2 + W[2][1],
                                                            az2 + W[2][2])
