"""The windowed planner: the batch plan, given out in windows of a few tenths of a second as soon
as each is ready (issue 13, "Windows"; docs/planning.md, "Windows").

:class:`WindowPlanner` is an iterator of :class:`Window`: each holds ``seconds`` of samples (the
last one fewer) of the very trajectory the batch planning loop
(``services.timescaler.planning.plan_segments``) makes of the same segment plan, bit for bit,
with its global sample offset, its own segment table, and the check of the window as a whole
plan (``check``, the kinematics stage's: IK, joint and machine values, every limit).  A window
that breaks a limit is not given out: :class:`shared.errors.WindowError` names it (exit 3); a
plan planned whole whose batch report is not ok (a limit, or a value ``--strict`` kept) is refused
so at its first window, before any is given out.

Two ways, after what the batch plan depends on:

* **Every speed given** (no blank to choose; or ``--path-limits``): each segment's motion law
  depends on the segment alone and its start time is the sum of the durations before it, so the
  planner times the segments one by one as far as the look-ahead needs and samples each window
  from them (``core.sample_range``, the batch's own sampling): nothing of the program beyond the
  look-ahead is planned.  The batch plan of such a program, when it keeps every limit, is that
  sampling (the planning loop keeps the given values); when a window breaks a limit the batch
  would lower given values over the whole plan, which the windows cannot follow: WindowError.
* **Blank speeds** (``planning.chooses_speeds``): the speeds are chosen over the whole plan (the
  blends' entry speeds by a forward-backward pass, the whole-plan check and its repair rounds,
  the fallback to the given values when they are faster), so the look-ahead is the whole plan,
  at most ``max_fastest_segments`` segments (the batch refuses more): it is planned by the
  batch loop at the first window and cut into windows.

**The look-ahead rule.**  A window ending at sample time t is given out only once the segments
are timed up to a *stop point* after t: a segment end where the TCP is at rest (an arc's
or a reorientation's end, a line's end that no blend follows, where its S-curve ends at v = 0
and a = 0) at a point that defines the wrist (a keyframe, where the wrist's rest-to-rest
S-curves meet, so the wrist is at rest too), or the program's end; and the wrist spans are known
up to it.  So from the end of every window the planned, checked trajectory itself runs to rest
along the path within every limit: a stop the PLC can finish if no more windows come
(``Window.stop``, :meth:`WindowPlanner.lookahead`).  More than ``lookahead`` segments without a
stop point after a window's end is refused (RunTooLargeError ``lookahead_segments``).
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from shared.config import RobotConfig
from shared.errors import DeltaplanError, InputError, PointError, RunTooLargeError, WindowError
from shared.joint_trajectory import JointTrajectory
from shared.limits import PLAN_LIMITS
from shared.report import Report
from shared.segmenting import LazySegmentPlan
from shared.segments import Segment, SegmentKind, SegmentPlan
from shared.trajectory import Adjustment, LimitsMeaning, SegmentInfo, TcpTrajectory

from services.timescaler import core
from services.timescaler.fastest import Check
from services.timescaler.planning import Planned, chooses_speeds, plan_segments
from services.timescaler.wrist import WristSpan, wrist_profile

__all__ = ["LOOKAHEAD_SEGMENTS", "Window", "WindowPlanner", "windows"]

#: most segments the planner times past a window's end looking for a stop point
LOOKAHEAD_SEGMENTS = 200


@dataclass(frozen=True)
class Window:
    """One window: ``index`` 0, 1, ...; ``offset`` the global index of its first sample (its
    samples are the batch plan's ``offset .. offset + samples - 1``); ``segment_offset`` the
    global index of the first entry of its segment table (``task.segment + segment_offset`` are
    the batch plan's segment indices); ``task`` its TCP samples (t on the program's clock [s];
    ``duration`` the program time it reaches: its last sample's, the program's at the end),
    ``joint`` and ``report`` the check of it as a whole plan; ``stop`` [s] the stop point the
    look-ahead reached when it was given out (the program time at or after its last sample
    where the robot is at rest); ``last`` whether it ends the program."""

    index: int
    offset: int
    segment_offset: int
    task: TcpTrajectory
    joint: JointTrajectory
    report: Report
    stop: float
    last: bool

    @property
    def samples(self) -> int:
        return self.task.samples


def _rests(seg: Segment, nxt: Segment | None, keyframe: bool) -> bool:
    """Whether the robot is at rest at the end of ``seg`` (followed by ``nxt``; ``keyframe``: its
    point defines the wrist): the program's end, or the TCP at rest at a point that defines the
    wrist."""
    if nxt is None:
        return True
    if not keyframe:
        return False
    if seg.kind in (SegmentKind.ARC, SegmentKind.REORIENT):
        return True
    return (seg.kind == SegmentKind.LINE and seg.v_end == 0.0
            and not (nxt.kind == SegmentKind.BLEND and nxt.point == seg.point))


def _info(seg: Segment, ts: core.TimedSegment) -> SegmentInfo:
    """The segment table's row (as ``core.time_scale`` makes it)."""
    return SegmentInfo(index=seg.index, name=seg.name, kind=seg.kind, t_start=ts.t_start, t_end=ts.t_end,
                       length=seg.length, v_max=seg.v_max, a_max=seg.a_max, j_max=seg.j_max, v_start=seg.v_start,
                       v_end=seg.v_end, v_mid=seg.v_mid)


class WindowPlanner:
    """Iterator of the :class:`Window` s of ``plan`` (see the module docstring): ``seconds`` [s]
    a window (rounded to whole cycles, at least one), ``check(task, robot) -> (joint, report)``
    the whole-plan check, ``lookahead`` the most segments timed past a window's end for a stop
    point.  ``plan`` a :class:`SegmentPlan`, or a :class:`~shared.segmenting.LazySegmentPlan`
    whose segments are built as the look-ahead reaches them (the same windows).  Constructing it
    plans nothing; each ``next`` plans as far as that window needs."""

    def __init__(self, plan: SegmentPlan | LazySegmentPlan, robot: RobotConfig, check: Check, seconds: float, *,
                 lookahead: int = LOOKAHEAD_SEGMENTS, whole: int = PLAN_LIMITS.max_fastest_segments) -> None:
        if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > 0):
            raise InputError(f"window: the window length must be a positive number of seconds, got {seconds!r}")
        # the TCP is the settings' tool's (shared/tools.py) and the joint limits the session's
        # (at most the robot's), as in the batch plan
        self._plan, self._check = plan, check
        self._robot = plan.settings.axes_of(robot.with_tool(plan.settings.tool))
        self.cycle = float(plan.settings.resolved("cycle"))
        #: samples of a full window
        self.size = max(1, round(seconds / self.cycle))
        self._lookahead = lookahead
        settings = plan.settings
        #: planned whole by the batch loop at the first window (blank speeds, or few segments)
        if isinstance(plan, LazySegmentPlan):
            self._count, blank = plan.count, plan.blank_speeds
        else:
            self._count, blank = len(plan.segments), chooses_speeds(plan)
        self.whole = (not settings.path_limits and blank) or self._count <= whole
        self._limits = LimitsMeaning.PATH if settings.path_limits else LimitsMeaning.VECTOR
        self._strict = bool(settings.strict) if settings.path_limits else False
        self._keyframes = plan.keyframes
        self._key = 0                       # the first keyframe at or after the last segment's point
        self._batch: Planned | None = None
        # the timing so far (every speed given): kept segments from the owner of the current
        # window's first sample on, the point times of the keyframes not yet used by a span,
        # the spans kept, the stop points ahead
        self._timed: list[core.TimedSegment] = []
        self._starts: list[float] = []
        self._next = 0                      # the next segment to time
        self._t = 0.0                       # the end of the last segment timed [s]
        self._times: dict[int, float] = {0: 0.0}
        self._span_next = 0                 # the next keyframe pair to make a span of
        self._spans: list[WristSpan] = []
        self._span_starts: list[float] = []
        self._stops: list[float] = []
        self._k0 = 0                        # the next window's first sample
        self._k_last: int | None = None     # the program's last sample, once every segment is timed
        self._index = 0
        #: segments timed so far (every speed given) or planned (blank speeds): what the look-ahead cost
        self.segments_timed = 0
        self._failed: DeltaplanError | None = None
        # a plan planned whole, sampled at other times (sample_at): its laws and spans
        self._batch_timed: tuple[core.TimedSegment, ...] | None = None
        self._batch_spans: tuple[WristSpan, ...] = ()

    @property
    def adjustments(self) -> list[Adjustment]:
        """What the batch loop lowered (a plan planned whole, once its first window is out;
        otherwise none: a timed plan keeps every given value)."""
        return list(self._batch.task.adjustments) if self._batch is not None else []

    @property
    def segment_count(self) -> int:
        """The plan's segments (a lazy plan's too, not built)."""
        return self._count

    @property
    def held(self) -> int:
        """Timed segments and wrist spans the planner holds (every speed given): the look-ahead
        only, not the program."""
        return len(self._timed) + len(self._spans)

    # ------------------------------------------------------------------ the iterator
    def __iter__(self) -> Iterator[Window]:
        return self

    def __next__(self) -> Window:
        if self._failed is not None:
            raise self._failed                  # once refused, every later window is too
        if self._k_last is not None and self._k0 > self._k_last:
            raise StopIteration
        try:
            return self._window()
        except DeltaplanError as exc:
            self._failed = exc
            raise

    def _window(self) -> Window:
        k0 = self._k0
        k1 = k0 + self.size
        if self.whole:
            stop = self._chosen(k1)
        else:
            self._drop(k0 * self.cycle)
            stop = self._ready((k1 - 1) * self.cycle)
        assert self._k_last is not None or stop is not None
        if self._k_last is not None:
            k1 = min(k1, self._k_last + 1)
        last = self._k_last is not None and k1 == self._k_last + 1
        task, offset = self._slice(k0, k1 - k0, last)
        joint, report = self._check(task, self._robot)
        if not report.ok:
            raise WindowError.of(f"window {self._index}", float(task.t[0]), float(task.t[-1]),
                                 report.violations[0], window=self._index, index_offset=offset)
        window = Window(index=self._index, offset=k0, segment_offset=offset, task=task, joint=joint, report=report,
                        stop=self._duration() if stop is None else stop, last=last)
        self._index += 1
        self._k0 = k1
        return window

    def lookahead(self, k0: int, k1: int) -> TcpTrajectory:
        """The samples k0 .. k1 - 1 of what is planned so far (from the last window's first
        sample to the last stop point reached), unchecked: e.g. the stop from the end of the
        last window given out (its last sample .. the first sample at or after ``Window.stop``)."""
        if self._k_last is None and not self._stops:
            raise IndexError("nothing is planned yet")
        k_end = self._k_last + 1 if self._k_last is not None else math.floor(self._stops[-1] / self.cycle) + 1
        if not (0 <= k0 < k1 <= k_end) or (not self.whole and self._starts[0] > k0 * self.cycle):
            raise IndexError(f"samples {k0}..{k1 - 1} are not in the look-ahead (up to sample {k_end - 1})")
        return self._slice(k0, k1 - k0, self._k_last is not None and k1 == self._k_last + 1)[0]

    # ------------------------------------------------------------------ other sample times
    def next_stop(self, tau: float) -> float:
        """The first stop point [s] at or after the program time ``tau`` (the look-ahead rule's:
        the planned trajectory at rest there; the program's end at the latest), timing segments
        as far as it needs.  ``tau`` at or after the first sample of the last window given out
        (or of the last :meth:`sample_at`)."""
        if self.whole:
            self._chosen(0)
        else:
            self._ready(tau)
        at = bisect.bisect_left(self._stops, tau)
        return self._stops[at] if at < len(self._stops) else self._duration()

    def end(self) -> float | None:
        """The program's duration [s] once every segment is timed (planned whole: at the first
        window or :meth:`next_stop` / :meth:`sample_at`), else None."""
        return self._duration() if self._k_last is not None else None

    def sample_at(self, tau: np.ndarray) -> tuple[TcpTrajectory, int]:
        """The planned trajectory at the program times ``tau`` (n,) [s], non-decreasing, on its
        clock (not the grid: ``core.sample_times``), unchecked, its ``t`` being ``tau`` and its
        ``duration`` ``tau[-1]``, with the global index of its segment table's first entry (as
        ``Window.segment_offset``); at the grid times k * cycle the numbers are the windows' bit
        for bit.  Times the segments up to a stop point after ``tau[-1]`` (the look-ahead rule)
        and forgets those before ``tau[0]``: ``tau`` never before the last call's first time or
        the last window's first sample.  Beyond the program's end the pose is held at rest."""
        tau = np.asarray(tau, dtype=float)
        if self.whole:
            self._chosen(0)
            assert self._batch is not None
            if self._batch_timed is None:
                batch = self._batch
                self._batch_timed = core.time_segments(batch.plan, self._robot, batch.laws)
                self._batch_spans = (core.wrist_spans(self._batch_timed, batch.plan, self._robot)
                                     if len(batch.plan.keyframes) > 1 else ())
            timed, spans = self._batch_timed, self._batch_spans
        else:
            self._drop(float(tau[0]))
            self._ready(float(tau[-1]))
            s0 = max(bisect.bisect_right(self._starts, float(tau[0])) - 1, 0)
            timed = tuple(self._timed[s0:])
            w0 = max(bisect.bisect_right(self._span_starts, float(tau[0])) - 1, 0)
            spans = tuple(self._spans[w0:]) if len(self._keyframes) > 1 else ()
        t, index, pos, vel, acc, jerk, q45, dq45, ddq45, dddq45 = core.sample_times(timed, spans, tau, self._robot)
        core._check_finite(t, index, timed, (("position", pos), ("velocity", vel), ("acceleration", acc),
                                             ("jerk", jerk), ("wrist angles", q45), ("wrist velocity", dq45),
                                             ("wrist acceleration", ddq45), ("wrist jerk", dddq45)))
        s0, s1 = int(index[0]), int(index[-1])
        infos = [_info(ts.segment, ts) for ts in timed[s0:s1 + 1]]
        task = TcpTrajectory(t=t, segment=(index - s0).astype(np.int64, copy=False), pos=pos, vel=vel, acc=acc,
                             jerk=jerk, q45=q45, dq45=dq45, ddq45=ddq45, dddq45=dddq45, segments=infos,
                             cycle=self.cycle, duration=float(t[-1]), limits=self._limits, strict=self._strict,
                             tool=self._plan.settings.tool, **self._plan.settings.axis_limits())
        return task, timed[0].segment.index + s0

    def _duration(self) -> float:
        if self._batch is not None:
            return self._batch.task.duration
        return self._t

    # ------------------------------------------------------------------ blank speeds: the batch
    def _chosen(self, k1: int) -> float | None:
        """The whole plan by the batch loop (at the first window); the first stop point after
        sample k1 - 1."""
        if self._batch is None:
            plan = self._plan.whole() if isinstance(self._plan, LazySegmentPlan) else self._plan
            batch = plan_segments(plan, self._robot, self._check)
            self._batch = batch
            self.segments_timed = len(batch.plan.segments)
            segs = batch.plan.segments
            self._k_last = batch.task.samples - 1
            self._stops = [batch.task.segments[k].t_end for k, seg in enumerate(segs)
                           if _rests(seg, segs[k + 1] if k + 1 < len(segs) else None, self._keyframe(seg.point))]
            if not batch.report.ok:
                # refused before any window: among the violations may be values --strict kept
                # (strict_violations), which a window's own check does not see
                v = batch.report.violations[0]
                k0 = v.sample // self.size * self.size
                k1 = min(k0 + self.size, self._k_last + 1)
                raise WindowError.of(f"window {k0 // self.size}", float(batch.task.t[k0]),
                                     float(batch.task.t[k1 - 1]), v, window=k0 // self.size)
        assert self._k_last is not None
        t_last = (min(k1, self._k_last + 1) - 1) * self.cycle
        at = bisect.bisect_right(self._stops, t_last)
        return self._stops[at] if at < len(self._stops) else None

    # ------------------------------------------------------------------ every speed given: timing
    def _ready(self, t_last: float) -> float | None:
        """Time segments until a stop point after ``t_last`` [s] is reached with the wrist spans
        known up to it (None: the program's end reached first).  After, not at: a sample at a
        segment's end belongs to the next segment (the last one starting at or before it), which
        must then be timed too."""
        past = 0
        while True:
            at = bisect.bisect_right(self._stops, t_last)
            if at < len(self._stops):
                stop = self._stops[at]
                if self._span_next + 1 >= len(self._keyframes) or (self._spans and self._spans[-1].t_end >= stop):
                    return stop
            if self._next >= self._count:
                return None
            if self._t >= t_last:
                past += 1
                if past > self._lookahead:
                    seg = self._segment(self._next)
                    raise RunTooLargeError(
                        "lookahead_segments", f"segment {seg.name}: no stop point (the TCP at rest at a point that "
                        f"defines the wrist) within {self._lookahead} segments after t = {t_last:.3f} s: the "
                        "windowed planner needs one that often", value=past, limit=self._lookahead,
                        segment=seg.name, index=seg.index)
            self._advance()

    def _advance(self) -> None:
        """Time the next segment: its law and start, the point times, the wrist spans now
        known, and whether the robot rests at its end (``core.time_segments``,
        ``core.point_times`` and ``core.wrist_spans`` one segment at a time, the same numbers)."""
        k = self._next
        seg = self._segment(k)
        nxt = self._segment(k + 1) if k + 1 < self._count else None
        ts = core.time_segment(seg, self._plan, self._robot, self._t)
        self._t += ts.duration
        self._timed.append(ts)
        self._starts.append(ts.t_start)
        self._next += 1
        self.segments_timed += 1
        times = self._times
        if seg.kind == SegmentKind.BLEND:
            times[seg.point] = ts.t_start + 0.5 * ts.duration
        elif not (seg.kind == SegmentKind.LINE and nxt is not None and nxt.kind == SegmentKind.BLEND
                  and nxt.point == seg.point):
            times[seg.point] = ts.t_end
        if seg.kind == SegmentKind.REORIENT:
            times.setdefault(seg.point - 1, ts.t_start)
        self._make_spans(nxt.point if nxt is not None else None)
        if _rests(seg, nxt, self._keyframe(seg.point)):
            self._stops.append(ts.t_end)
        if nxt is None:
            self._k_last = max(0, math.ceil(self._t / self.cycle - 1e-9))

    def _segment(self, k: int) -> Segment:
        """Segment ``k`` of the plan (a lazy plan's built now if not yet)."""
        plan = self._plan
        return plan.segment(k) if isinstance(plan, LazySegmentPlan) else plan.segments[k]

    def _keyframe(self, point: int) -> bool:
        """Whether ``point`` defines the wrist; ``point`` never below the last one asked (the
        keyframes are in path order: a pointer, not a set of the program's points)."""
        kf = self._keyframes
        while self._key < len(kf) and kf[self._key].point < point:
            self._key += 1
        return self._key < len(kf) and kf[self._key].point == point

    def _make_spans(self, next_point: int | None) -> None:
        """The wrist spans whose two keyframes' times are final (no segment still to come
        arrives at them: ``next_point`` the next segment's point, None at the end)."""
        kf, names = self._keyframes, self._plan.point_names
        while self._span_next + 1 < len(kf):
            ka, kb = kf[self._span_next], kf[self._span_next + 1]
            if next_point is not None and next_point <= kb.point:
                return
            for key in (ka, kb):
                if key.point not in self._times:
                    raise PointError(names[key.point], "the orientation cannot be defined at the middle point of "
                                     "an arc; define it at the arc's end points", field="q4", index=key.point)
            t_a, t_b = self._times[ka.point], self._times[kb.point]
            label = f"wrist {names[ka.point]}-{names[kb.point]}"
            span = WristSpan(t_a, t_b, (ka.q4, ka.q5), (kb.q4, kb.q5),
                             wrist_profile(kb.q4 - ka.q4, kb.q5 - ka.q5, self._robot, label))
            self._spans.append(span)
            self._span_starts.append(span.t_start)
            self._span_next += 1
            for p in [p for p in self._times if p < kb.point]:
                del self._times[p]

    def _drop(self, t0: float) -> None:
        """Forget the segments and spans before the ones owning time ``t0`` [s] (the last
        starting at or before it) and the stop points before it."""
        for starts, items in ((self._starts, self._timed), (self._span_starts, self._spans)):
            cut = max(bisect.bisect_right(starts, t0) - 1, 0)
            if cut:
                del starts[:cut]
                del items[:cut]
        cut = bisect.bisect_left(self._stops, t0)
        del self._stops[:cut]

    # ------------------------------------------------------------------ a window's samples
    def _slice(self, k0: int, n: int, last: bool) -> tuple[TcpTrajectory, int]:
        """The samples k0 .. k0 + n - 1 as a TcpTrajectory with its own segment table, and the
        global index of the table's first segment."""
        if self._batch is not None:
            return self._batch_slice(k0, n, last)
        t0 = k0 * self.cycle
        s0 = max(bisect.bisect_right(self._starts, t0) - 1, 0)
        timed = tuple(self._timed[s0:])
        w0 = max(bisect.bisect_right(self._span_starts, t0) - 1, 0)
        spans = tuple(self._spans[w0:]) if len(self._keyframes) > 1 else ()
        t, index, pos, vel, acc, jerk, q45, dq45, ddq45, dddq45 = core.sample_range(timed, spans, self.cycle, k0, n,
                                                                                    self._robot)
        core._check_finite(t, index, timed, (("position", pos), ("velocity", vel), ("acceleration", acc),
                                             ("jerk", jerk), ("wrist angles", q45), ("wrist velocity", dq45),
                                             ("wrist acceleration", ddq45), ("wrist jerk", dddq45)))
        used = timed[: int(index[-1]) + 1]
        infos = [_info(ts.segment, ts) for ts in used]
        task = TcpTrajectory(t=t, segment=index.astype(np.int64, copy=False), pos=pos, vel=vel, acc=acc, jerk=jerk,
                             q45=q45, dq45=dq45, ddq45=ddq45, dddq45=dddq45, segments=infos, cycle=self.cycle,
                             duration=self._t if last else float(t[-1]), limits=self._limits, strict=self._strict,
                             tool=self._plan.settings.tool,
                             **self._plan.settings.axis_limits())
        return task, timed[0].segment.index

    def _batch_slice(self, k0: int, n: int, last: bool) -> tuple[TcpTrajectory, int]:
        assert self._batch is not None
        full = self._batch.task
        sl = slice(k0, k0 + n)
        seg = full.segment[sl]
        s0, s1 = int(seg[0]), int(seg[-1])
        arrays: dict[str, Any] = {name: getattr(full, name)[sl] for name in
                                  ("t", "pos", "vel", "acc", "jerk", "q45", "dq45", "ddq45", "dddq45")}
        task = replace(full, segment=seg - s0, segments=full.segments[s0:s1 + 1], time_optimal_bound=None,
                       adjustments=[], duration=full.duration if last else float(arrays["t"][-1]), **arrays)
        return task, s0


def windows(plan: SegmentPlan | LazySegmentPlan, robot: RobotConfig, check: Check, seconds: float, *,
            lookahead: int = LOOKAHEAD_SEGMENTS, whole: int = PLAN_LIMITS.max_fastest_segments) -> Iterator[Window]:
    """The windows of ``plan`` (:class:`WindowPlanner`)."""
    return WindowPlanner(plan, robot, check, seconds, lookahead=lookahead, whole=whole)
