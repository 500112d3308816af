"""The time-optimal bound: the least time along the planned path under the velocity and
acceleration limits (TCP and joints) with no jerk limit.

The path is cut into *chains*: runs of segments the plan passes without stopping (lines and
blends between two rest points; an arc alone, since arcs run from rest to rest; a reorientation
in place alone).  On each chain the path is sampled on a grid in arc length s and the classic
phase-plane problem in x = sdot^2, u = sddot is solved by a forward-backward pass:

* TCP: speed sdot <= v_max (x <= v_max^2); acceleration |d1 u + d2 x| <= a_max, i.e.
  u^2 + kappa^2 x^2 <= a_max^2 (d1 is the unit tangent, d2 = kappa n the curvature vector), which
  holds the normal acceleration v^2 kappa too;
* joints (axis space, A5 on the coupled shaft): q' = q_s sdot, q'' = q_s u + q_ss x with q_s, q_ss
  from the analytic IK (``shared.kinematics.inverse`` with vel = d1, acc = d2: the derivatives
  with respect to s), so |q_s| sqrt(x) <= qd_max and |q_s u + q_ss x| <= qdd_max per axis.

Velocity limits and the acceleration limits at u's feasibility boundary give the maximum
velocity curve MVC(s) (vectorised); the forward pass integrates x_{i+1} = min(MVC_{i+1}, x_i +
2 ds max(u_max(s_i, x_i), u_max(s_{i+1}, x_i))) from rest, the backward pass takes the largest
x_i with x_i - 2 ds max(u_dec(s_i, x_i), u_dec(s_{i+1}, x_i)) <= x_{i+1} to rest, and the time
is that of constant u on each step.  A step may take the bounds of EITHER end (the right end's
only while x_i is below its MVC): every step of a continuous profile that keeps the limits is
then admissible wherever each bound varies monotonically across the step (up to the change of
x within the step, second order in ds), so the bound is a lower bound that rises toward the
optimum as the grid refines.  The left end's bounds alone (TOPP-RA's collocation) err either
way by O(ds): on a 1.2 mm blend radius at the robot's limits, 0.4 % ABOVE a trajectory that
keeps the limits (docs/fastest.md).  Curved segments get a spacing of at most
``CURVED_SPACING / kappa_max``.

A joint move (``ptp``) is a chain of its own and adds the rest-to-rest time of its slowest axis
under the axes' velocity and acceleration limits.  A reorientation adds the rest-to-rest time
of its wrist move under the A4 / A5-shaft
velocity and acceleration limits (bang-bang, no jerk limit).

The wrist along a chain: where the orientation changes between two keyframes while the TCP
travels, the bound takes q4, q5 linear in arc length between the keyframes (the plan times the
wrist by the clock, a stretched S-curve; with a constant wrist, as in the thesis examples and
the Adept cycle, the two coincide).

The passes are a Python loop over the grid (the recursion is sequential), kept cheap: the joint
rows that cannot bind at a grid point (|q_s| a_max + |q_ss| MVC <= qdd_max) are dropped before
the loop, so on a TCP-limited path the loop is one square root per point.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared import kinematics as kin
from shared.config import RobotConfig
from shared.joint_move import ptp_rates
from shared.segments import PIECES, SegmentKind, SegmentPlan, meets_blend

__all__ = ["ChainPath", "Bound", "chains", "chain_path", "time_optimal_bound", "bound_details",
           "forward_backward", "rest_to_rest_time", "grid_counts", "joint_positions"]

#: grid spacing [m] by segment kind (and the least number of intervals per segment)
SPACING = {"line": 1.0e-3, "blend": 2.0e-4, "arc": 5.0e-4}
MIN_INTERVALS = {"line": 16, "blend": 64, "arc": 64}
MAX_INTERVALS = 20000
#: on a curved segment the spacing is at most this fraction of the least radius of curvature
#: (the joint derivatives turn on the scale of the radius: a 1.2 mm blend radius at 0.2 mm
#: spacing left a grid error of 0.5 %)
CURVED_SPACING = 0.05


@dataclass(frozen=True)
class ChainPath:
    """A chain sampled on a grid: s (N,) arc length from the chain start [m]; segment (N,) plan
    index; pos, d1, d2, d3 (N, 3) position and derivatives w.r.t. s; kappa (N,) curvature;
    q45 (N, 2) wrist [rad]; qs, qss, qsss (N, 5) joint derivatives w.r.t. s in axis space (qsss
    None unless asked); ok (N,) IK neither unreachable nor singular."""

    segments: tuple[int, ...]
    s: np.ndarray
    segment: np.ndarray
    pos: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    d3: np.ndarray
    kappa: np.ndarray
    q45: np.ndarray
    qs: np.ndarray
    qss: np.ndarray
    qsss: np.ndarray | None
    ok: np.ndarray


@dataclass(frozen=True)
class Bound:
    """The bound and how it was reached: ``duration`` [s]; per chain the segment indices and
    the time; ``points`` grid points in all; per chain the grid ``s`` and the optimal ``x`` =
    sdot^2 (for plots and tests)."""

    duration: float
    chains: tuple[tuple[tuple[int, ...], float], ...]
    points: int
    profiles: tuple[tuple[np.ndarray, np.ndarray], ...]


def chains(plan: SegmentPlan) -> list[tuple[int, ...]]:
    """Segment indices grouped into rest-to-rest chains, in path order.  A reorientation or a
    joint move is a chain of its own, and so is an arc that meets no blend; a line (or an arc) that ends at rest
    (no blend after it, or a user speed 0 at the blend) closes its chain."""
    out: list[list[int]] = []
    cur: list[int] = []
    for k, seg in enumerate(plan.segments):
        if seg.kind in (SegmentKind.REORIENT, SegmentKind.PTP) or (
                seg.kind == SegmentKind.ARC and not meets_blend(plan.segments, k)):
            if cur:
                out.append(cur)
                cur = []
            out.append([seg.index])
            continue
        if seg.kind in PIECES and cur and plan.segments[cur[-1]].kind in PIECES:
            out.append(cur)      # cannot happen for a valid plan: two pieces meet only at rest
            cur = []
        cur.append(seg.index)
        if seg.kind in PIECES and seg.v_end == 0.0:
            out.append(cur)
            cur = []
    if cur:
        out.append(cur)
    return [tuple(c) for c in out]


def grid_counts(plan: SegmentPlan, indices: tuple[int, ...]) -> list[int]:
    """Grid intervals per segment of a chain."""
    out = []
    for k in indices:
        seg = plan.segments[k]
        n = 0
        if seg.kind in SPACING:
            spacing = SPACING[seg.kind]
            kappa = seg.geometry.max_curvature
            if kappa > 0.0:
                spacing = min(spacing, CURVED_SPACING / kappa)
            n = math.ceil(seg.length / spacing)
        out.append(int(min(max(n, MIN_INTERVALS.get(seg.kind, 0)), MAX_INTERVALS)))
    return out


def _segment_arc_starts(plan: SegmentPlan) -> np.ndarray:
    """Arc length [m] along the whole path at the start of every segment."""
    lengths = np.array([s.length for s in plan.segments])
    return np.concatenate([[0.0], np.cumsum(lengths)])[:-1]


def _keyframe_s(plan: SegmentPlan) -> dict[int, float]:
    """Arc length of every user point along the path (a blended corner: the blend's middle)."""
    starts = _segment_arc_starts(plan)
    pos = {0: 0.0}
    segs = plan.segments
    for k, seg in enumerate(segs):
        nxt = segs[k + 1] if k + 1 < len(segs) else None
        if seg.kind == SegmentKind.BLEND:
            pos[seg.point] = starts[k] + 0.5 * seg.length
        elif (seg.kind in PIECES and nxt is not None and nxt.kind == SegmentKind.BLEND
              and nxt.point == seg.point):
            continue
        elif seg.kind == SegmentKind.REORIENT:
            pos.setdefault(seg.point - 1, starts[k])
            pos[seg.point] = starts[k]
        else:
            pos[seg.point] = starts[k] + seg.length
    return pos


def _chain_points(plan: SegmentPlan, indices: tuple[int, ...]) -> tuple[int, int]:
    first, last = plan.segments[indices[0]], plan.segments[indices[-1]]
    start = first.point - (2 if first.kind == SegmentKind.ARC else 1)
    return start, last.point


def _wrist_on_grid(plan: SegmentPlan, indices: tuple[int, ...], s_glob: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q45 (N, 2) and dq45/ds (N, 2) on a chain's grid: linear in arc length between the
    keyframes that bracket the chain."""
    n = s_glob.shape[0]
    q = np.zeros((n, 2))
    dq = np.zeros((n, 2))
    kf = plan.keyframes
    if not kf:
        return q, dq
    if all(k.q4 == kf[0].q4 and k.q5 == kf[0].q5 for k in kf):
        q[:] = (kf[0].q4, kf[0].q5)            # the wrist never moves
        return q, dq
    where = _keyframe_s(plan)
    a, b = _chain_points(plan, indices)
    inside = [k for k in kf if a <= k.point <= b]
    before = [k for k in kf if k.point < a]
    after = [k for k in kf if k.point > b]
    use = ([before[-1]] if before and (not inside or inside[0].point > a) else []) + inside \
        + ([after[0]] if after and (not inside or inside[-1].point < b) else [])
    if len(use) == 1:
        q[:] = (use[0].q4, use[0].q5)
        return q, dq
    ss = np.array([where.get(k.point, 0.0) for k in use])
    qq = np.array([[k.q4, k.q5] for k in use])
    for i in range(len(use) - 1):
        s0, s1 = ss[i], ss[i + 1]
        sel = (s_glob >= s0) & (s_glob <= s1) if i == 0 else (s_glob > s0) & (s_glob <= s1)
        if s1 > s0:
            slope = (qq[i + 1] - qq[i]) / (s1 - s0)
            q[sel] = qq[i] + (s_glob[sel] - s0)[:, None] * slope
            dq[sel] = slope
        else:
            q[sel] = qq[i + 1]
    q[s_glob < ss[0]] = qq[0]
    q[s_glob > ss[-1]] = qq[-1]
    return q, dq


def chain_path(plan: SegmentPlan, robot: RobotConfig, indices: tuple[int, ...],
               counts: list[int] | None = None, jerk: bool = False,
               s: np.ndarray | None = None, wrist_still: bool = False) -> ChainPath:
    """Sample a chain (lines, blends, or one arc) with the IK derivatives with respect to s: on
    its arc-length grid (``counts`` intervals per segment, default :func:`grid_counts`), or at
    the given chain arc lengths ``s`` (sorted; a junction belongs to the earlier segment).
    ``wrist_still``: the derivatives with the wrist's own motion left out (dq45/ds = 0; the
    wrist at its interpolated angles): the arms' share of the TCP's motion alone."""
    starts = _segment_arc_starts(plan)
    lengths = np.array([plan.segments[k].length for k in indices])
    ends = np.cumsum(lengths)
    if s is None:
        counts = grid_counts(plan, indices) if counts is None else counts
        parts = [np.linspace(0.0, L, n + 1)[(1 if j else 0):] + (ends[j] - L)
                 for j, (L, n) in enumerate(zip(lengths, counts))]
        s = np.concatenate(parts)
        which = np.concatenate([np.full(p.shape[0], j) for j, p in enumerate(parts)])
    else:
        s = np.asarray(s, dtype=float)
        which = np.clip(np.searchsorted(ends, s, side="left"), 0, len(indices) - 1)
    n = s.shape[0]
    pos, d1, d2, d3 = (np.empty((n, 3)) for _ in range(4))
    if n and (which[1:] >= which[:-1]).all():     # sorted (always on the grid): a slice a segment
        edges = np.searchsorted(which, np.arange(len(indices) + 1))
        parts = [slice(int(edges[j]), int(edges[j + 1])) for j in range(len(indices))]
    else:
        parts = [which == j for j in range(len(indices))]
    for j, k in enumerate(indices):
        sel = parts[j]
        if isinstance(sel, slice) and sel.start == sel.stop or not isinstance(sel, slice) and not sel.any():
            continue
        local = s[sel] - (ends[j] - lengths[j])
        pos[sel], d1[sel], d2[sel], d3[sel] = plan.segments[k].geometry.evaluate(local)
    q45, dq45 = _wrist_on_grid(plan, indices, s + starts[indices[0]])
    zeros = np.zeros_like(q45)
    if wrist_still:
        dq45 = zeros
    ik = kin.inverse(pos, q45, robot, vel=d1, dq45=dq45, acc=d2, ddq45=zeros,
                     jerk=d3 if jerk else None, dddq45=zeros if jerk else None, strict=False)
    qs = kin.axis_space(ik.dq, robot)
    qss = kin.axis_space(ik.ddq, robot)
    qsss = kin.axis_space(ik.dddq, robot) if jerk else None
    seg_index = np.asarray(indices)[which]
    kappa = np.sqrt(d2[:, 0] * d2[:, 0] + d2[:, 1] * d2[:, 1] + d2[:, 2] * d2[:, 2])   # = norm(d2, axis=1)
    return ChainPath(tuple(indices), s, seg_index, pos, d1, d2, d3, kappa, q45,
                     qs, qss, qsss, ik.ok)


def joint_positions(path: ChainPath, robot: RobotConfig) -> np.ndarray:
    """Joint positions in axis space (N, 5) along a sampled chain (column 5 the A5 shaft)."""
    ik = kin.inverse(path.pos, path.q45, robot, strict=False)
    return kin.axis_space(ik.q, robot)


def rest_to_rest_time(distance: float, v: float, a: float) -> float:
    """Least time of a rest-to-rest move of ``distance`` under |v| <= v, |a| <= a (no jerk)."""
    if distance <= 0.0:
        return 0.0
    if distance >= v * v / a:
        return distance / v + v / a
    return 2.0 * math.sqrt(distance / a)


def _reorient_time(seg, robot: RobotConfig) -> float:
    dq4 = seg.q_to[0] - seg.q_from[0]
    dq5 = seg.q_to[1] - seg.q_from[1]
    dv5 = float(kin.shaft_v5(dq4, dq5, robot))
    v, a = math.inf, math.inf
    for d, i in ((abs(dq4), 3), (abs(dv5), 4)):
        if d > 0:
            v = min(v, robot.velocity_max[i] / d)
            a = min(a, robot.acceleration_max[i] / d)
    if not math.isfinite(v):
        return 0.0
    return rest_to_rest_time(1.0, v, a)


def _ptp_time(seg, robot: RobotConfig) -> float:
    """A joint move's least time under the axes' velocity and acceleration limits alone (its
    normalised profile without the jerk limit and the TCP's)."""
    v, a, _ = ptp_rates(seg.geometry.delta, robot)
    return rest_to_rest_time(1.0, v, a) if math.isfinite(v) else 0.0


def _row_min(a: np.ndarray) -> np.ndarray:
    """``a.min(axis=1)`` of an (N, k) array with few columns, as k - 1 elementwise minima of its
    columns (the same values; a reduction over a short trailing axis is slow in numpy)."""
    out = a[:, 0].copy()
    for k in range(1, a.shape[1]):
        np.minimum(out, a[:, k], out=out)
    return out


def _rows(path: ChainPath, v_max: np.ndarray, a_max: np.ndarray, robot: RobotConfig,
          tcp: bool, joints: bool) -> tuple[np.ndarray, list, tuple[np.ndarray, np.ndarray] | None]:
    """The MVC (N,) and, per grid point, the joint acceleration rows that can bind there:
    (p, q) pairs meaning p - q x >= u >= -p - q x; also as dense (N, 5) arrays (p = inf where a
    row cannot bind), or None when no row binds anywhere."""
    n = path.s.shape[0]
    xcap = np.full(n, np.inf)
    if tcp:
        xcap = np.minimum(xcap, v_max ** 2)
        with np.errstate(divide="ignore"):
            xcap = np.minimum(xcap, np.where(path.kappa > 0, a_max / path.kappa, np.inf))
    qs, qss = np.abs(path.qs), path.qss
    vel_lim = np.asarray(robot.velocity_max, dtype=float)
    acc_lim = np.asarray(robot.acceleration_max, dtype=float)
    ok = path.ok
    if joints:
        with np.errstate(divide="ignore"):
            xv = _row_min(np.where(qs > 0, (vel_lim / np.where(qs > 0, qs, 1.0)) ** 2, np.inf))
            xa = np.where(np.abs(qss) > 0, acc_lim / np.where(np.abs(qss) > 0, np.abs(qss), 1.0), np.inf)
        # a pure q_ss row (q_s ~ 0) bounds x directly
        tiny = qs < 1e-9 * (1.0 + np.abs(qss))
        xa = _row_min(np.where(tiny, xa, np.inf))
        xcap = np.where(ok, np.minimum(xcap, np.minimum(xv, xa)), xcap)
    if not np.isfinite(xcap).all():
        # no velocity limit at all (joints only on a straight line with q_s = 0): leave it open
        xcap = np.where(np.isfinite(xcap), xcap, 1e12)
    # joint acceleration rows: p - q x >= u >= -p - q x per axis
    amax_t = a_max if tcp else np.full(n, np.inf)
    sel = np.zeros((n, 5), dtype=bool)
    if joints:
        sel = ok[:, None] & (qs >= 1e-9 * (1.0 + np.abs(qss)))
        bound = qs * np.where(np.isfinite(amax_t), amax_t, 1e30)[:, None] + np.abs(qss) * xcap[:, None]
        sel &= bound > acc_lim                      # rows that can bind somewhere below the cap
    with np.errstate(divide="ignore", invalid="ignore"):
        P = np.where(sel, acc_lim / np.where(sel, qs, 1.0), 0.0)
        Q = np.where(sel, qss / np.where(sel, path.qs, 1.0), 0.0)

    rows: list = [None] * n
    if not sel.any():
        return xcap, rows, None
    # acceleration feasibility: the u interval [max_k(-P_k - Q_k x), min_j(P_j - Q_j x)] is
    # empty beyond x = (P_j + P_k) / (Q_j - Q_k) for Q_j > Q_k (closed form over the pairs)
    Pn = np.where(sel, P, np.inf)
    Qn = np.where(sel, Q, 0.0)
    dq_ = Qn[:, :, None] - Qn[:, None, :]
    pair = sel[:, :, None] & sel[:, None, :] & (dq_ > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lim_pair = np.where(pair, (Pn[:, :, None] + Pn[:, None, :]) / np.where(pair, dq_, 1.0), np.inf)
    xcap = np.minimum(xcap, lim_pair.reshape(n, -1).min(axis=1))
    if tcp:
        # with the TCP term |u| <= sqrt(a^2 - kappa^2 x^2): on a line (kappa = 0) it is |u| <= a,
        # again linear (closed form); on a curve bisect x where the interval empties
        at = amax_t[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            up_lim = np.where(sel & (Qn > 0), (Pn + at) / np.where(Qn > 0, Qn, 1.0), np.inf)
            lo_lim = np.where(sel & (Qn < 0), (Pn + at) / np.where(Qn < 0, -Qn, 1.0), np.inf)
        flat = path.kappa == 0.0
        xcap = np.where(flat, np.minimum(xcap, _row_min(np.minimum(up_lim, lo_lim))), xcap)

        def feasible(x: np.ndarray, m: np.ndarray) -> np.ndarray:
            up = np.sqrt(np.maximum(amax_t[m] ** 2 - (path.kappa[m] * x) ** 2, 0.0))
            upj = (Pn[m] - Qn[m] * x[:, None]).min(axis=1)
            loj = np.where(sel[m], -Pn[m] - Qn[m] * x[:, None], -np.inf).max(axis=1)
            return np.maximum(-up, loj) <= np.minimum(up, upj)

        m = np.flatnonzero(sel.any(axis=1) & ~flat)
        good = feasible(xcap[m], m)
        m = m[~good]
        if m.size:
            lo_x, hi_x = np.zeros(m.size), xcap[m].copy()
            for _ in range(50):
                mid = 0.5 * (lo_x + hi_x)
                f = feasible(mid, m)
                lo_x = np.where(f, mid, lo_x)
                hi_x = np.where(f, hi_x, mid)
            xcap[m] = lo_x
    Pl, Ql = Pn.tolist(), Qn.tolist()
    for i in np.flatnonzero(sel.any(axis=1)).tolist():
        rows[i] = tuple(zip(Pl[i], Ql[i]))          # unused rows: p = inf, never the minimum
    return xcap, rows, (Pn, Qn)


def _u_max_vec(x: np.ndarray, aa: np.ndarray, kk: np.ndarray, P: np.ndarray | None,
               Q: np.ndarray | None, sign: float) -> np.ndarray:
    """Vectorised u_max (sign +1: min(sqrt(a^2 - kappa^2 x^2), p - q x)) or the deceleration
    magnitude (sign -1: min(sqrt(...), p + q x)) at states x (N,)."""
    r = aa - kk * x * x
    u = np.sqrt(np.maximum(r, 0.0))
    if P is not None:
        assert Q is not None  # P and Q come together
        u = np.minimum(u, _row_min(P - sign * Q * x[:, None]))
    return u


def _shifted(fn, x: np.ndarray, aa: np.ndarray, kk: np.ndarray, P: np.ndarray | None,
             Q: np.ndarray | None, sign: float, xcap: np.ndarray) -> np.ndarray:
    """``fn`` (:func:`_u_max_vec`) with the bounds of the right end of every interval (grid
    points 1..N-1) at the states ``x`` (N - 1,) of its left end; -inf where x is above the
    right end's cap (its acceleration interval may be empty there)."""
    u = fn(x, aa[1:], kk[1:], None if P is None else P[1:], None if Q is None else Q[1:], sign)
    return np.where(x <= xcap[1:], u, -np.inf)


def forward_backward(s: np.ndarray, xcap: np.ndarray, a_tcp: np.ndarray, kappa: np.ndarray,
                     rows: list, x0: float = 0.0, x1: float = 0.0,
                     PQ: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, float]:
    """The phase-plane passes on one chain: x = sdot^2 on the grid and the time [s].

    ``a_tcp`` (N,) TCP acceleration limit (inf: none), ``kappa`` (N,) curvature, ``rows`` per
    point None or (p, q) pairs (u <= p - q x and u >= -p - q x); ``PQ`` the same rows as dense
    (N, m) arrays (unused rows p = inf) for the vectorised look-ahead; starts at x0, ends at x1.
    ``xcap`` (N,) the MVC.  Each step takes the bounds of either end at its left state (the
    relaxation of the module docstring).

    The loop steps only where the profile leaves the MVC: runs of grid points where riding the
    MVC is forward (backward) reachable are copied in one numpy operation."""
    n = s.shape[0]
    dsa = np.diff(s)
    aa_a = np.where(np.isfinite(a_tcp), a_tcp, 1e30) ** 2
    kk_a = kappa ** 2
    P, Q = PQ if PQ is not None else (None, None)
    # riding the cap: cap[i+1] <= cap[i] + 2 ds max(u_max(i, cap[i]), u_max(i+1, cap[i])),
    # the larger of the step's two ends (the right end's only while cap[i] <= cap[i+1])
    uf = _u_max_vec(xcap, aa_a, kk_a, P, Q, +1.0)
    uf = np.maximum(uf[:-1], _shifted(_u_max_vec, xcap[:-1], aa_a, kk_a, P, Q, +1.0, xcap))
    stop_f = np.flatnonzero(~(xcap[1:] <= xcap[:-1] + 2.0 * dsa * uf))  # steps leaving the cap
    cap = xcap.tolist()
    ds = dsa.tolist()
    aa = aa_a.tolist()
    kk = kk_a.tolist()
    sqrt = math.sqrt
    x = xcap.copy()
    x[0] = min(x0, cap[0])

    def acc_at(i: int, xv: float) -> float:
        r = aa[i] - kk[i] * xv * xv
        u = sqrt(r) if r > 0.0 else 0.0
        rw = rows[i]
        if rw is not None:
            for p, q in rw:
                v = p - q * xv
                if v < u:
                    u = v
        return u

    xl = x.tolist()
    i = 0
    while i < n - 1:
        xi = xl[i]
        if xi >= cap[i]:
            # on the cap: jump to the next step that cannot ride it
            k = int(np.searchsorted(stop_f, i))
            if k >= stop_f.size:
                break                              # rides the cap to the end (x is cap there)
            j = int(stop_f[k])
            i = j
            xi = xl[i]
        u = acc_at(i, xi)
        if xi <= cap[i + 1]:
            u = max(u, acc_at(i + 1, xi))      # the interval's right end (see the docstring)
        nx = xi + 2.0 * ds[i] * u
        c = cap[i + 1]
        nx = nx if nx < c else c
        xl[i + 1] = nx if nx > 0.0 else 0.0
        i += 1
    xl[n - 1] = min(xl[n - 1], x1)
    fwd = np.asarray(xl)
    # backward, with the deceleration bound of either end of the step (the relaxation):
    # x_i is the largest x <= x_i with x - 2 ds max(dec(i, x), dec(i + 1, x)) <= x_{i+1}.  Where the forward
    # profile satisfies it and x_{i+1} was not lowered, nothing changes.
    dec = np.maximum(_u_max_vec(fwd, aa_a, kk_a, P, Q, -1.0)[:-1],
                     _shifted(_u_max_vec, fwd[:-1], aa_a, kk_a, P, Q, -1.0, xcap))
    viol = np.flatnonzero(fwd[:-1] - 2.0 * dsa * dec > fwd[1:])

    def dec_at(i: int, xv: float) -> float:
        r = aa[i] - kk[i] * xv * xv
        u = sqrt(r) if r > 0.0 else 0.0
        rw = rows[i]
        if rw is not None:
            for p, q in rw:
                v = p + q * xv
                if v < u:
                    u = v
        return u                               # < 0: the path must speed up here

    def root_at(k: int, xn: float, h2: float, hi: float) -> float:
        # the largest x <= hi with x - h2 dec(k, x) <= xn; dec is a minimum of pieces, so
        # x - h2 dec is the maximum of x - h2 piece: take the least root over the pieces
        xv = hi
        r2 = aa[k]
        if r2 < 1e59:
            c = 1.0 + h2 * h2 * kk[k]
            disc = xn * xn - c * (xn * xn - h2 * h2 * r2)
            root = (xn + sqrt(disc)) / c if disc > 0.0 else xn
            if root < xv:
                xv = root
        rw = rows[k]
        if rw is not None:
            for p, q in rw:
                den = 1.0 - h2 * q
                if den > 0.0:
                    root = (xn + h2 * p) / den
                    if root < xv:
                        xv = root
        return xv

    i = n - 2
    lowered = True
    while i >= 0:
        if not lowered:
            k = int(np.searchsorted(viol, i, side="right")) - 1
            if k < 0:
                break
            i = int(viol[k])
        xn = xl[i + 1]
        h2 = 2.0 * ds[i]
        hi = xl[i]
        d = dec_at(i, hi)
        if hi <= cap[i + 1]:
            d = max(d, dec_at(i + 1, hi))
        if hi - h2 * d <= xn:
            lowered = False
        else:
            # the largest x <= hi with x - h2 max(dec(i, x), dec(i + 1, x)) <= xn: the larger
            # of the two ends' largest roots
            xv = max(root_at(i, xn, h2, hi), root_at(i + 1, xn, h2, min(hi, cap[i + 1])))
            xl[i] = xv if xv > 0.0 else 0.0
            lowered = True
        i -= 1
    xa = np.asarray(xl)
    return xa, float(_interval_times(xa, dsa, aa_a, kk_a, P, Q, xcap).sum())


def _interval_times(x: np.ndarray, ds: np.ndarray, aa: np.ndarray, kk: np.ndarray,
                    P: np.ndarray | None, Q: np.ndarray | None, xcap: np.ndarray) -> np.ndarray:
    """Time of every grid interval: from the slower end speed change at the larger of the two
    ends' acceleration bounds at the left state (the passes' own step), then the rest at the faster end speed; exact for
    a constant bound (a line), and never more than the constant-acceleration time
    2 ds / (sqrt x_i + sqrt x_i+1), which over-counts an interval where the profile reaches its
    cap part way."""
    x0, x1 = x[:-1], x[1:]
    r0, r1 = np.sqrt(np.maximum(x0, 0.0)), np.sqrt(np.maximum(x1, 0.0))
    up = x1 >= x0
    p0 = None if P is None else P[:-1]
    q0 = None if Q is None else Q[:-1]
    acc = np.maximum(_u_max_vec(x0, aa[:-1], kk[:-1], p0, q0, +1.0),
                     _shifted(_u_max_vec, x0, aa, kk, P, Q, +1.0, xcap))
    dec = np.maximum(_u_max_vec(x0, aa[:-1], kk[:-1], p0, q0, -1.0),
                     _shifted(_u_max_vec, x0, aa, kk, P, Q, -1.0, xcap))
    a = np.where(up, acc, dec)
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.abs(x1 - x0) / (2.0 * a)
        fast = np.maximum(r0, r1)
        t_exact = np.abs(r1 - r0) / a + np.maximum(ds - need, 0.0) / fast
        den = r0 + r1
        t_lin = np.where(den > 0, 2.0 * ds / np.where(den > 0, den, 1.0), np.inf)
    good = (a > 0) & np.isfinite(t_exact) & (need <= ds * (1.0 + 1e-9)) & (fast > 0)
    return np.where(good, np.minimum(t_exact, t_lin), t_lin)


def bound_details(plan: SegmentPlan, robot: RobotConfig, *, tcp: bool = True, joints: bool = True) -> Bound:
    """The bound with its per-chain times and profiles (see the module docstring)."""
    total = 0.0
    per_chain, profiles = [], []
    points = 0
    seg_v = np.array([s.v_max for s in plan.segments])
    seg_a = np.array([s.a_max for s in plan.segments])
    for idx in chains(plan):
        first = plan.segments[idx[0]]
        if first.kind in (SegmentKind.REORIENT, SegmentKind.PTP):
            t = (_reorient_time(first, robot) if first.kind == SegmentKind.REORIENT else _ptp_time(first, robot)) \
                if joints else 0.0
            per_chain.append((idx, t))
            profiles.append((np.zeros(1), np.zeros(1)))
            total += t
            continue
        path = chain_path(plan, robot, idx)
        vmax = seg_v[path.segment]
        amax = seg_a[path.segment]
        xcap, rows, pq = _rows(path, vmax, amax, robot, tcp, joints)
        a_tcp = amax if tcp else np.full(amax.shape, np.inf)
        kappa = path.kappa if tcp else np.zeros_like(path.kappa)
        x0 = x1 = 0.0
        if first.kind == SegmentKind.LINE and first.v_start > 0:      # cannot happen: chains start at rest
            x0 = first.v_start ** 2
        x, t = forward_backward(path.s, xcap, a_tcp, kappa, rows, x0, x1, pq)
        per_chain.append((idx, t))
        profiles.append((path.s, x))
        points += path.s.shape[0]
        total += t
    return Bound(total, tuple(per_chain), points, tuple(profiles))


def time_optimal_bound(plan: SegmentPlan, robot: RobotConfig, *, tcp: bool = True, joints: bool = True) -> float:
    """Least time [s] along the plan's path under the TCP and joint velocity and acceleration
    limits, no jerk limit, resting where the plan must rest."""
    return bound_details(plan, robot, tcp=tcp, joints=joints).duration
