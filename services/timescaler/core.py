"""The timescaler: segments -> the TCP trajectory sampled at the PLC cycle.

Motion laws: S-curves on lines and arcs (boundary speeds from the segmenter: an arc runs from
rest to rest unless it meets a blend), the quintic law with a mid speed on blends, a
synchronised wrist S-curve on reorientations, one normalised S-curve for all five axes on joint
moves (``services.timescaler.ptp``; the TCP samples are the FK of the joint samples).  The wrist
is interpolated between the points that define it (``services.timescaler.wrist``); over a joint
move it follows the move's own profile.

Sampling with overrun carry (thesis 3.4): the samples are the continuous piecewise trajectory
evaluated at t_k = k * cycle, k = 0..K, with K = ceil(duration / cycle); the last sample, at or
just after the end, holds the final pose at rest.  So the spacing never jumps at a merge: the
"overrun" of a segment is carried into the next by construction.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from shared.config import RobotConfig
from shared.errors import PointError, RunTooLargeError, SegmentError
from shared.joint_move import JointMove
from shared.limits import PLAN_LIMITS, PlanLimits, check_count, check_duration, min_time
from shared.segmenting import LazySegmentPlan
from shared.segments import PIECES, Segment, SegmentKind, SegmentPlan
from shared.trajectory import SegmentInfo, TcpTrajectory
from shared.worker import beside, settle

from services.timescaler.bound import time_optimal_bound
from services.timescaler.ptp import ptp_law
from services.timescaler.quintic import QuinticLaw, plan_quintic
from services.timescaler.scurve import SCurve, plan_scurve, reachable_speed
from services.timescaler.wrist import WristSpan, wrist_profile

if TYPE_CHECKING:
    from shared.worker import Piece


@dataclass(frozen=True)
class TimedSegment:
    """A segment with its motion law and start time [s] on the trajectory's clock."""

    segment: Segment
    law: SCurve | QuinticLaw | None
    t_start: float
    duration: float

    @property
    def t_end(self) -> float:
        return self.t_start + self.duration


def _law(seg: Segment, robot: RobotConfig) -> tuple[SCurve | QuinticLaw | None, float]:
    law: SCurve | QuinticLaw
    if seg.kind == SegmentKind.LINE:
        law = plan_scurve(seg.length, seg.v_start, seg.v_end, seg.v_max, seg.a_max, seg.j_max, name=seg.name)
        return law, law.duration
    if seg.kind == SegmentKind.ARC:     # from rest to rest, or at the speeds of the blends it meets
        law = plan_scurve(seg.length, seg.v_start, seg.v_end, seg.v_max, seg.a_max, seg.j_max, name=seg.name)
        return law, law.duration
    if seg.kind == SegmentKind.BLEND:
        law = plan_quintic(seg.length, seg.v_start, seg.v_mid, name=seg.name)
        return law, law.duration
    if seg.kind == SegmentKind.REORIENT:
        if seg.q_from is None or seg.q_to is None:
            raise ValueError(f"reorientation {seg.name} has no q_from / q_to")
        prof = wrist_profile(seg.q_to[0] - seg.q_from[0], seg.q_to[1] - seg.q_from[1], robot, seg.name)
        return None, 0.0 if prof is None else prof.duration
    if seg.kind == SegmentKind.PTP:
        law = ptp_law(seg, robot)
        return law, law.duration
    raise ValueError(f"unknown segment kind {seg.kind!r}")


def time_segments(plan: SegmentPlan, robot: RobotConfig,
                  laws: dict[int, Any] | None = None) -> tuple[TimedSegment, ...]:
    """Motion law and start time of every segment (raises SegmentError naming an infeasible one).
    ``laws``: laws chosen beforehand by segment index (``services.timescaler.fastest``)."""
    out = []
    t = 0.0
    for seg in plan.segments:
        timed = time_segment(seg, plan, robot, t, laws)
        out.append(timed)
        t += timed.duration
    return tuple(out)


def time_segment(seg: Segment, plan: SegmentPlan | LazySegmentPlan, robot: RobotConfig, t_start: float,
                 laws: dict[int, Any] | None = None) -> TimedSegment:
    """Motion law of one segment of ``plan``, starting at ``t_start`` [s] (:func:`time_segments`
    for one; raises SegmentError naming it)."""
    try:
        if laws is not None and seg.index in laws:
            law = laws[seg.index]
            duration = law.duration
        else:
            law, duration = _law(seg, robot)
    except SegmentError as exc:
        if exc.index is not None:
            raise
        raise SegmentError(exc.segment, exc.message.split(": ", 1)[-1] + _speed_hint(seg, plan),
                           value=exc.value, limit=exc.limit, index=seg.index) from None
    return TimedSegment(seg, law, t_start, duration)


def _speed_hint(seg: Segment, plan: SegmentPlan | LazySegmentPlan) -> str:
    """What to change when a line is too short for the speeds at its ends: the speed it can
    reach, at the point that asks for more."""
    if seg.kind != SegmentKind.LINE or seg.v_start == seg.v_end or seg.length <= 0.0:
        return ""
    lo, hi = sorted((seg.v_start, seg.v_end))
    reach = reachable_speed(lo, seg.length, seg.a_max, seg.j_max, hi)
    # speeding up: into the blend at its end point; slowing down: out of the blend at its start
    at = seg if seg.v_end > seg.v_start else _before(seg, plan)
    names = plan.point_names
    where = f"point {names[at.point]}" if at is not None and 0 <= at.point < len(names) else "the point"
    return (f"; give {where} a v of at most {reach:.4g} m/s, or leave it blank (a blank speed is as "
            f"fast as the limits allow)")


def _before(seg: Segment, plan: SegmentPlan | LazySegmentPlan) -> Segment | None:
    """The segment before ``seg`` in ``plan`` (a lazy plan holds it), None for the first."""
    if isinstance(plan, LazySegmentPlan):
        return plan.segment(seg.index - 1) if seg.index > 0 else None
    return next((s for s in plan.segments if s.index == seg.index - 1), None)


def point_times(timed: tuple[TimedSegment, ...], plan: SegmentPlan) -> dict[int, float]:
    """Time [s] at which the path is at each user point (a blended corner: the blend's middle)."""
    times = {0: 0.0}
    for k, ts in enumerate(timed):
        seg = ts.segment
        nxt = timed[k + 1].segment if k + 1 < len(timed) else None
        if seg.kind == SegmentKind.BLEND:
            times[seg.point] = ts.t_start + 0.5 * ts.duration
        elif (seg.kind in PIECES and nxt is not None and nxt.kind == SegmentKind.BLEND
              and nxt.point == seg.point):
            continue
        else:
            times[seg.point] = ts.t_end
        if seg.kind == SegmentKind.REORIENT:
            times.setdefault(seg.point - 1, ts.t_start)
    return times


def wrist_spans(timed: tuple[TimedSegment, ...], plan: SegmentPlan, robot: RobotConfig) -> tuple[WristSpan, ...]:
    """The wrist motion between consecutive keyframes; over a joint move (whose two ends are
    keyframes) the move's own profile, so q4 and q5 stay on the move's line in joint space."""
    times = point_times(timed, plan)
    ptp = {ts.segment.point: ts for ts in timed if ts.segment.kind == SegmentKind.PTP}
    spans = []
    for ka, kb in zip(plan.keyframes, plan.keyframes[1:]):
        for k in (ka, kb):
            if k.point not in times:
                name = plan.point_names[k.point]
                raise PointError(name, "the orientation cannot be defined at the middle point of an arc; "
                                 "define it at the arc's end points", field="q4", index=k.point)
        move = ptp.get(kb.point)
        if move is not None and ka.point == kb.point - 1 and isinstance(move.law, SCurve):
            spans.append(WristSpan(move.t_start, move.t_end, (ka.q4, ka.q5), (kb.q4, kb.q5), move.law))
            continue
        dq4, dq5 = kb.q4 - ka.q4, kb.q5 - ka.q5
        label = f"wrist {plan.point_names[ka.point]}-{plan.point_names[kb.point]}"
        spans.append(WristSpan(times[ka.point], times[kb.point], (ka.q4, ka.q5), (kb.q4, kb.q5),
                               wrist_profile(dq4, dq5, robot, label)))
    return tuple(spans)


#: most samples of one trajectory (shared.limits.PlanLimits.max_samples: its Joint message fits
#: the bus; the in-process pipeline needs about 0.7 kB a sample at its peak)
MAX_SAMPLES = PLAN_LIMITS.max_samples


def check_limits(plan: SegmentPlan, limits: PlanLimits = PLAN_LIMITS) -> None:
    """RunTooLargeError before any work for a plan larger than a run may be (:mod:`shared.limits`): too
    many segments, or a path whose duration is surely above ``max_samples`` samples (lines and
    arcs at least :func:`shared.limits.min_time` of their length, from rest to rest where both
    end speeds are 0; blends at least their length over v_max; reorientations at least nothing).
    The planning loop refuses more than ``max_fastest_segments`` for its optimisation
    (:func:`check_choice_limits`)."""
    segs = plan.segments
    check_count("segments", len(segs), "max_segments", limits.max_segments, ": plan it in parts")
    rows = np.array([(s.length, s.v_max, s.a_max, s.j_max,
                      s.kind == SegmentKind.PTP or (s.kind in PIECES and s.v_start == 0 and s.v_end == 0))
                     for s in segs], dtype=float).reshape(-1, 5)
    times = min_time(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4] > 0)
    check_duration(times, [s.name for s in segs], float(plan.settings.resolved("cycle")), "segment", limits)


def check_choice_limits(plan: SegmentPlan, limits: PlanLimits = PLAN_LIMITS) -> None:
    """RunTooLargeError for more segments than the optimisation of the planning loop takes
    (``max_fastest_segments``: blank speeds to choose, or given ones to lower)."""
    check_count("segments whose speeds the planner chooses or lowers", len(plan.segments),
                "max_fastest_segments", limits.max_fastest_segments,
                ": plan it in parts, or give every speed (with --strict nothing is chosen)")


def _check_samples(timed: tuple[TimedSegment, ...], duration: float, cycle: float) -> None:
    """RunTooLargeError before sampling more than MAX_SAMPLES samples (a path of kilometres, a speed
    limit of nanometres a second or a cycle of picoseconds would exhaust the memory), naming the
    segment that passes the limit: the exact check behind :func:`check_limits`."""
    if duration / cycle < MAX_SAMPLES:  # False for NaN and inf as well
        return
    limit = MAX_SAMPLES * cycle
    ts = next((ts for ts in timed if not ts.t_end < limit), timed[-1])
    raise RunTooLargeError("max_samples", f"segment {ts.segment.name}: the trajectory would last "
                     f"{duration:.6g} s, more than {MAX_SAMPLES} samples of {cycle:g} s "
                     f"({limit:.6g} s) a run may have (max_samples); this segment takes "
                     f"{ts.duration:.6g} s", value=duration, limit=MAX_SAMPLES,
                     segment=ts.segment.name, index=ts.segment.index)


def _check_finite(t: np.ndarray, index: np.ndarray, timed: tuple[TimedSegment, ...],
                  arrays: tuple[tuple[str, np.ndarray], ...]) -> None:
    """SegmentError naming the segment of the first sample that is not finite: an overflow
    from extreme inputs (a wrist angle of 1e300 degrees) never reaches the kinematics as NaN."""
    for name, arr in arrays:
        with np.errstate(over="ignore", invalid="ignore"):
            total = arr.sum()                     # finite iff every entry is (or it overflowed)
        if np.isfinite(total) or np.isfinite(arr).all():   # one pass, no temporary, mostly
            continue
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            seg = timed[int(index[k])].segment
            raise SegmentError(seg.name, f"the sampled {name} is not finite at t = {t[k]:.6g} s: the "
                               "input's numbers are too large or too small to plan with",
                               index=seg.index)


def _owner(starts: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Index (N,) of the last interval starting at or before each t (clipped to the intervals;
    ``starts`` sorted), computed in place."""
    index = np.searchsorted(starts, t, side="right")
    index -= 1
    return np.clip(index, 0, len(starts) - 1, out=index)


def time_scale(plan: SegmentPlan, robot: RobotConfig, *, laws: dict[int, Any] | None = None,
               bound: bool = True) -> TcpTrajectory:
    """Time-scale and sample a segment plan at the settings' cycle with the segmenter's speeds
    and the thesis laws, or with ``laws`` chosen beforehand by segment index (the planning loop,
    ``services.timescaler.planning``, chooses them); ``bound`` attaches the time-optimal bound
    (``services.timescaler.bound``).  A plan larger than a run may be is refused first
    (:func:`check_limits`).  The bound is computed in a worker thread while the samples are
    made (:func:`shared.worker.beside`): the same numbers; an error of the sampling comes first, as before."""
    check_limits(plan)
    robot = robot.with_tool(plan.settings.tool)     # the TCP is the tool's (shared/tools.py)
    cycle = float(plan.settings.resolved("cycle"))
    pending = beside(time_optimal_bound, plan, robot) if bound else None
    try:
        return _sample(plan, robot, laws, cycle, bound, pending)
    finally:
        settle(pending)


def _sample(plan: SegmentPlan, robot: RobotConfig, laws: dict[int, Any] | None, cycle: float,
            bound: bool, pending: Piece | None) -> TcpTrajectory:
    """The sampling of :func:`time_scale`; ``pending``: the bound being computed beside it (None:
    computed here, after the samples, when ``bound``)."""
    timed = time_segments(plan, robot, laws)
    spans = wrist_spans(timed, plan, robot)
    duration = timed[-1].t_end if timed else 0.0
    _check_samples(timed, duration, cycle)
    k_last = max(0, math.ceil(duration / cycle - 1e-9))
    t, index, pos, vel, acc, jerk, q45, dq45, ddq45, dddq45 = sample_range(timed, spans, cycle, 0, k_last + 1, robot)
    _check_finite(t, index, timed, (("position", pos), ("velocity", vel), ("acceleration", acc),
                                    ("jerk", jerk), ("wrist angles", q45), ("wrist velocity", dq45),
                                    ("wrist acceleration", ddq45), ("wrist jerk", dddq45)))
    infos = [SegmentInfo(index=ts.segment.index, name=ts.segment.name, kind=ts.segment.kind, t_start=ts.t_start,
                         t_end=ts.t_end, length=ts.segment.length, v_max=ts.segment.v_max, a_max=ts.segment.a_max,
                         j_max=ts.segment.j_max, v_start=ts.segment.v_start, v_end=ts.segment.v_end,
                         v_mid=ts.segment.v_mid)
             for ts in timed]
    lower = pending.result() if pending is not None else time_optimal_bound(plan, robot) if bound else None
    return TcpTrajectory(t=t, segment=index.astype(np.int64, copy=False), pos=pos, vel=vel, acc=acc, jerk=jerk,
                         q45=q45, dq45=dq45, ddq45=ddq45, dddq45=dddq45, segments=infos, cycle=cycle,
                         duration=duration, time_optimal_bound=lower, tool=plan.settings.tool,
                         **plan.settings.axis_limits())


def sample_range(timed: tuple[TimedSegment, ...], spans: tuple[WristSpan, ...], cycle: float, k0: int,
                 n: int, robot: RobotConfig) -> tuple[np.ndarray, ...]:
    """The ``n`` samples t_k = k * cycle, k = k0 .. k0 + n - 1, of the piecewise trajectory of
    ``timed`` and the wrist ``spans``: (t (n,), segment (n,) int index into ``timed``, pos, vel,
    acc, jerk (n, 3), q45, dq45, ddq45, dddq45 (n, 2)).  Each sample belongs to the last segment
    (and span) starting at or before it, clipped to the ones given; so ``timed`` / ``spans`` may
    be any run of the whole plan's that starts at or before t_k0 and reaches past the last
    sample (or to the end): the numbers are those of the whole plan's samples (the windowed
    planner, ``services.timescaler.windows``, samples its windows so).  No spans: the wrist
    stays at 0.  ``robot``: the kinematics of a joint move's TCP (its FK)."""
    # in place where possible: every fresh array of N samples costs its pages' faults
    t = np.arange(k0, k0 + n, dtype=float)
    t *= cycle
    return sample_times(timed, spans, t, robot)


def sample_times(timed: tuple[TimedSegment, ...], spans: tuple[WristSpan, ...], t: np.ndarray,
                 robot: RobotConfig) -> tuple[np.ndarray, ...]:
    """The samples of :func:`sample_range` at any non-decreasing times ``t`` (n,) [s] on the
    trajectory's clock instead of the grid k * cycle (the online changes,
    ``services.timescaler.online``, re-time the path by a rate and sample it at tau(t)): the
    same tuple, with ``t`` itself first (not copied).  On the grid it is :func:`sample_range`,
    which calls it."""
    n = t.shape[0]
    starts = np.array([ts.t_start for ts in timed])
    # a zero-duration segment owns no sample: searchsorted picks the last segment starting at or before t
    index = _owner(starts, t)
    # every sample is written below (the segments' slices cover [0, n)): no zero fill needed
    pos, vel, acc, jerk = (np.empty((n, 3)) for _ in range(4))
    # t rises, so each segment's samples are one contiguous slice [edges[k], edges[k + 1])
    edges = np.searchsorted(index, np.arange(len(timed) + 1))
    for k, ts in enumerate(timed):
        sl = slice(int(edges[k]), int(edges[k + 1]))
        if sl.start == sl.stop:
            continue
        seg = ts.segment
        if seg.kind == SegmentKind.REORIENT:
            pos[sl] = seg.position
            vel[sl] = acc[sl] = jerk[sl] = 0.0
            continue
        local = np.clip(t[sl] - ts.t_start, 0.0, ts.duration)
        assert ts.law is not None  # only a reorientation has no law
        s, sd, sdd, sddd = ts.law.evaluate(local)
        if isinstance(seg.geometry, JointMove):
            # the FK of the joint samples (the wrist's own samples come from its span, the
            # move's profile: the same numbers as the move's q4, q5)
            tcp, _, _ = seg.geometry.motion(s, sd, sdd, sddd, robot)
            for o, x in zip((pos, vel, acc, jerk), tcp):
                o[sl] = x
            continue
        seg.geometry.motion(s, sd, sdd, sddd, out=(pos[sl], vel[sl], acc[sl], jerk[sl]))
    # likewise the spans cover every sample when there are any
    q45, dq45, ddq45, dddq45 = (np.empty((n, 2)) if spans else np.zeros((n, 2)) for _ in range(4))
    if spans:
        bounds = np.array([sp.t_start for sp in spans])
        which = _owner(bounds, t)
        span_edges = np.searchsorted(which, np.arange(len(spans) + 1))
        for k, sp in enumerate(spans):
            sl = slice(int(span_edges[k]), int(span_edges[k + 1]))
            if sl.start != sl.stop:
                sp.evaluate(t[sl], out=(q45[sl], dq45[sl], ddq45[sl], dddq45[sl]))
    return t, index, pos, vel, acc, jerk, q45, dq45, ddq45, dddq45
