"""Online changes of a running program (issue 13, "Online changes"; docs/planning.md, "Online
changes"): the stream of windows of a points program that accepts ``append``, ``retarget``,
``stop`` and ``resume`` while it is given out.  Pure: no bus, no PLC, no clock.

:class:`OnlineProgram` hands out :class:`~services.timescaler.windows.Window` s on the STREAM's
sample counter (``offset``; ``task.t`` and ``joint.t`` are the stream's time, sample * cycle).
What :meth:`OnlineProgram.next_window` handed out is committed and never changes; a command
takes effect at the first sample not yet given (:meth:`OnlineProgram.given`), so the caller
sets the latency by asking for windows only when its buffer has room.  Every window passes the
planner's check as a whole plan, and the stream is C2 across every window and every command.

The program is a sequence of *legs*: the points given at the start, then one leg a batch of
appended points (from rest at the previous leg's last point: it joins there at rest) or a
retarget's points (from the pose where the stop came to rest).  Each leg is planned by a
:class:`~services.timescaler.windows.WindowPlanner` (both of its ways: every speed given, or
blank speeds chosen for the leg as a whole).  Without a command the stream of the first leg is
that planner's windows, the very Window objects (so the batch plan, bit for bit).

A stop re-times the leg's path by a rate r(t) (tau' = r, tau the leg's own time): samples
q(tau(t)) with velocity r q', acceleration r^2 q'' + r' q', jerk r^3 q''' + 3 r r' q'' + r'' q'
(:func:`retime`), r ramping 1 -> 0 by the quintic smoothstep over T (:func:`smoothstep`,
:func:`ramp_length`), so r, r' and r'' are continuous and zero at rest; or the planned
trajectory itself up to its next stop point, when it is at rest there sooner.  A resume ramps
the rate 0 -> 1 the same way (from a stop point at rest: at once, the plan's own start).
Ramps are sampled and checked as a whole when the command comes (a ramp the check refuses in
its first half starts after the refused sample, later it is lengthened by :data:`LENGTHEN`, up
to :data:`RAMP_TRIES` tries; a stop then falls back to the planned stop point), so a command
that cannot be kept is refused before anything changes.  A command during a ramp cuts it short
from the rate, its slope and curvature there (``_transition``).  ``hold`` gives samples at rest
while the program waits (a PLC's ring must not run dry); ``plan_append`` plans an append aside
(beside the thread that gives out windows), ``take_append`` adds it.
"""
from __future__ import annotations

import enum
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from shared.config import RobotConfig
from shared.errors import DeltaplanError, InputError, WindowError
from shared.limits import PLAN_LIMITS, STREAM_LIMITS, PlanLimits
from shared.plural import plural
from shared.points import Point, PointTable, in_base
from shared.segmenting import LazySegmentPlan
from shared.segments import SegmentPlan
from shared.settings import PlanSettings
from shared.stream_messages import CommandKind, Effect
from shared.trajectory import TcpTrajectory

from services.timescaler.fastest import Check
from services.timescaler.windows import Window, WindowPlanner

#: builds a leg's segment plan: ``shared.segmenting.lazy_segments`` (the segments built as the
#: windows' look-ahead reaches them), or ``build_segments`` (all of them at once; the same windows)
Segmenter = Callable[[PointTable, PlanSettings, RobotConfig, PlanLimits], SegmentPlan | LazySegmentPlan]

__all__ = ["LENGTHEN", "RAMP_TRIES", "CommandKind", "Effect", "OnlineProgram", "PlannedAppend", "Segmenter",
           "ramp_length", "retime", "smoothstep"]

#: max |s'(x)| and max |s''(x)| of the quintic smoothstep s = 10 x^3 - 15 x^4 + 6 x^5 on [0, 1]
#: (at x = 1/2 and x = (3 - sqrt 3) / 6)
SLOPE = 1.875
CURVE = 10.0 / math.sqrt(3.0)
#: max of s(x) s'(x) on [0, 1] (= max of (1 - s) |s'|, the rate times its slope going down or up;
#: at x = 0.6298, 1.1948: so |3 r r' q''| <= 3 PRODUCT |q''| / T)
PRODUCT = 1.1949
#: the share of each TCP limit the rate's own terms may take in the derived ramp length
SHARE = 0.5
#: a ramp the check refuses is made this much longer, at most RAMP_TRIES times
LENGTHEN = 1.3
RAMP_TRIES = 12


def smoothstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The quintic smoothstep at ``x`` (n,) in [0, 1]: s = 10 x^3 - 15 x^4 + 6 x^5, s', s'' and
    its integral from 0, S = 2.5 x^4 - 3 x^5 + x^6 (S(1) = 1/2)."""
    x2 = x * x
    s = x2 * x * (10.0 - 15.0 * x + 6.0 * x2)
    s1 = 30.0 * x2 * (1.0 - x) ** 2
    s2 = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    big = x2 * x2 * (2.5 - 3.0 * x + x2)
    return s, s1, s2, big


def ramp_length(speed: float, accel: float, a_max: float, j_max: float) -> float:
    """The rate ramp's length T [s] for a path moving at ``speed`` [m/s] with ``accel`` [m/s^2]
    (|q'|, |q''| where the ramp starts or ends) under the TCP limits ``a_max``, ``j_max``: each of
    the rate's own terms takes at most :data:`SHARE` of its limit, |r' q'| <= SLOPE v / T of
    a_max, |r'' q'| <= CURVE v / T^2 and |3 r r' q''| <= 3 PRODUCT a / T of j_max
    (docs/planning.md, "Online changes").  The check of the ramp confirms it (the path's own terms are scaled by
    r^2, r^3 <= 1; the axes' limits are the check's)."""
    return max(SLOPE * speed / (SHARE * a_max), math.sqrt(CURVE * speed / (SHARE * j_max)),
               3.0 * PRODUCT * accel / (SHARE * j_max))


def retime(task: TcpTrajectory, r: np.ndarray, r1: np.ndarray, r2: np.ndarray, t: np.ndarray) -> TcpTrajectory:
    """``task`` (sampled at its times tau, the path's clock) re-timed by the rate r = dtau/dt (n,)
    with r' [1/s] and r'' [1/s^2]: velocity r q', acceleration r^2 q'' + r' q', jerk r^3 q''' +
    3 r r' q'' + r'' q' (TCP and wrist), at the stream times ``t`` (n,) [s]."""
    rc, r1c, r2c = r[:, None], r1[:, None], r2[:, None]
    out: dict[str, Any] = {}
    for v, a, j in (("vel", "acc", "jerk"), ("dq45", "ddq45", "dddq45")):
        dq, ddq, dddq = getattr(task, v), getattr(task, a), getattr(task, j)
        out[v] = rc * dq
        out[a] = rc * rc * ddq + r1c * dq
        out[j] = rc ** 3 * dddq + 3.0 * rc * r1c * ddq + r2c * dq
    return replace(task, t=t, duration=float(t[-1]), **out)


class _Mode(enum.Enum):
    """What follows the ramps queued: the leg at rate 1 (``RUN``), at rest on it (``REST``), or
    the leg ended (``DONE``: its last sample given, or cut short by a retarget)."""

    RUN = "run"
    REST = "rest"
    DONE = "done"


@dataclass(frozen=True, eq=False)
class _Ramp:
    """Stream samples ``first .. first + task.samples - 1``, sampled and re-timed (stream ``t``);
    ``tau_end`` the leg time of its last sample; ``segment_offset`` as a Window's; ``ends``
    whether it reaches the leg's end (at rest there); ``tau`` (n,) and ``rates`` (r, r', r''),
    each (n,), what it was sampled with (a command during it starts from them)."""

    first: int
    task: TcpTrajectory
    segment_offset: int
    tau_end: float
    what: str
    ends: bool = False          # it reaches the leg's end
    tau: np.ndarray | None = None
    rates: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def last(self) -> int:
        return self.first + self.task.samples - 1


@dataclass(frozen=True)
class PlannedAppend:
    """An append planned and checked (:meth:`OnlineProgram.plan_append`), not yet added."""

    after: _Leg
    leg: _Leg
    count: int

    @property
    def points(self) -> PointTable:
        return self.leg.appended


class _Leg:
    """One leg: its plan, its planner, ``base`` the stream sample of its sample 0 (None until it
    starts), ``aligned`` while every window is the planner's own, ``done`` once its last sample is
    given (or a retarget cut it), ``first`` its first window planned ahead (an appended leg's, to
    refuse a bad one at once), ``end`` the pose its path ends at (position (3,) [m], q45 (2,) [rad]),
    ``name`` its last point's name."""

    def __init__(self, label: str, plan: SegmentPlan | LazySegmentPlan, table: PointTable, robot: RobotConfig,
                 check: Check, seconds: float, cycle: float, whole: int) -> None:
        self.label, self.plan = label, plan
        self.base: int | None = None
        self.aligned, self.done = True, False
        self.first: Window | None = None
        self.appended = table                # the points given for it (without the start point)
        self._check, self._cycle = check, cycle
        self.planner = WindowPlanner(plan, robot, self.check, seconds, whole=whole)
        last = in_base(table).points[-1]
        kf = plan.keyframes
        wrist = (kf[-1].q4, kf[-1].q5) if len(kf) > 1 else (0.0, 0.0)   # as core.sample_range: no spans, 0
        self.end = (np.array([last.x, last.y, last.z]), np.array(wrist, dtype=float))
        self.name = last.name

    def check(self, task: TcpTrajectory, robot: RobotConfig) -> tuple[Any, Any]:
        """The check of ``task`` at the stream's times (a leg after the first starts later)."""
        if self.base:
            k0 = round(float(task.t[0]) / self._cycle) + self.base
            task = replace(task, t=_times(k0, task.samples, self._cycle),
                           duration=task.duration + self.base * self._cycle)
        return self._check(task, robot)


def _times(k0: int, n: int, cycle: float) -> np.ndarray:
    """Stream times of samples k0 .. k0 + n - 1 [s], computed as ``core.sample_range`` does."""
    t = np.arange(k0, k0 + n, dtype=float)
    t *= cycle
    return t


def _refused(label: str, task: TcpTrajectory, report: Any, window: int) -> WindowError:
    return WindowError.of(label, float(task.t[0]), float(task.t[-1]), report.violations[0], window=window)


class OnlineProgram:
    """The stream of windows of ``points`` that accepts commands (module docstring).  ``settings``
    and ``robot`` as for the batch plan (appended points are planned with the same settings and
    the points file's limits line, unless theirs has one), ``check(task, robot) -> (joint,
    report)`` the whole-plan check, ``window_s`` [s] the window length.  ``segments(points,
    settings, robot, limits) -> SegmentPlan | LazySegmentPlan`` builds a leg's segments (the
    segmenter's ``lazy_segments``, so that the first window waits for the segments of its
    look-ahead only, not the program's; or ``build_segments``: the same windows), passed in by
    the caller as ``check`` is: a stage imports no other stage, docs/architecture.md).
    ``follow``: appends are accepted until :meth:`close` (False: created closed, the program is ``points``).  ``whole``:
    a leg of at most this many segments is planned whole (``WindowPlanner``'s).  Not thread
    safe: one caller asks for windows and gives the commands."""

    def __init__(self, points: PointTable, settings: PlanSettings, robot: RobotConfig, check: Check,
                 window_s: float = 0.25, *, segments: Segmenter, follow: bool = True,
                 whole: int = PLAN_LIMITS.max_fastest_segments) -> None:
        self._build = segments
        self._settings, self._robot_in, self._check_fn = settings, robot, check
        self._table = points
        self._seconds, self._whole = window_s, whole
        plan = segments(points, settings, robot, STREAM_LIMITS)
        self.cycle = float(plan.settings.resolved("cycle"))
        self._plan_settings = plan.settings
        # the robot the planner checks with: the tool's TCP, the session's axis limits
        self._robot = plan.settings.axes_of(robot.with_tool(plan.settings.tool))
        self._legs: list[_Leg] = [_Leg("the program", plan, points, robot, check, window_s, self.cycle, whole)]
        self.size = self._legs[0].planner.size
        self._closed = not follow
        self._given = 0
        self._index = 0
        self._appends = self._retargets = 0
        self._stopped = False
        # the schedule of the current leg: ramps queued, then the mode; RUN at rate 1 with tau =
        # tau0 + (k - k0) cycle (not aligned); REST at tau0 on the path, pose _pose
        self._ramps: deque[_Ramp] = deque()
        self._mode = _Mode.RUN
        self._k0, self._tau0 = 0, 0.0
        self._at_stop = False                # REST at a stop point of the plan (resume at rate 1 at once)
        # the pose of the last sample given (position [m], q45 [rad]); None before the first
        self._pose: tuple[np.ndarray, np.ndarray] | None = None
        self._tail: tuple[TcpTrajectory, int] | None = None     # its last sample, for a hold
        self._failed: DeltaplanError | None = None
        self._last_refusal: WindowError | None = None   # the check's refusal of the last ramp tried
        self._refused_at = 0                              # and its sample (in the ramp)

    # ------------------------------------------------------------------ the stream
    def given(self) -> int:
        """Samples given out so far: the first sample a command changes."""
        return self._given

    def finished(self) -> bool:
        """The program's end was given out and no more appends come (:meth:`close`, or created
        closed)."""
        return self._closed and all(leg.done for leg in self._legs)

    def close(self) -> None:
        """No more appends: the end of the last leg ends the stream."""
        self._closed = True

    @property
    def stopped(self) -> bool:
        """A stop is asked and not resumed (the robot stopping, or at rest)."""
        return self._stopped

    def next_window(self) -> Window | None:
        """The next window of the stream, or None when nothing more can be given yet (stopped and
        at rest; the end given and more appends may come; finished).  Raises WindowError /
        PointError as :class:`WindowPlanner` does; once it has, every later call does."""
        if self._failed is not None:
            raise self._failed
        try:
            return self._next()
        except DeltaplanError as exc:
            self._failed = exc
            raise

    def hold(self, samples: int | None = None) -> Window | None:
        """``samples`` (default: a window's) at rest at the pose of the last sample given, on the
        stream's counter and checked: what keeps a streaming PLC's ring above its low-water mark
        while nothing moves (stopped and at rest, or the end given and appends may come: where
        :meth:`next_window` gives None).  None when the robot is not waiting at rest (a window
        is ready or being stopped into; nothing given yet; finished).  The commands go on from
        the end of the hold (it is given out: committed)."""
        n = self.size if samples is None else samples
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InputError(f"hold: the samples must be a positive count, got {samples!r}")
        if self._failed is not None or self._tail is None or self.finished() or not self._waiting():
            return None
        tail, segment_offset = self._tail
        t = _times(self._given, n, self.cycle)
        arrays: dict[str, Any] = {name: np.repeat(getattr(tail, name)[-1:], n, axis=0) for name in ("pos", "q45")}
        for name in ("vel", "acc", "jerk", "dq45", "ddq45", "dddq45"):
            arrays[name] = np.zeros((n, 3 if name in ("vel", "acc", "jerk") else 2))
        task = replace(tail, t=t, segment=np.zeros(n, dtype=np.int64), duration=float(t[-1]), **arrays)
        joint, report = self._check_fn(task, self._robot)
        if not report.ok:
            raise _refused(f"hold window {self._index}", task, report, self._index)
        w = Window(index=self._index, offset=self._given, segment_offset=segment_offset, task=task,
                   joint=joint, report=report, stop=float(t[-1]), last=False)
        return self._out(w)

    def _waiting(self) -> bool:
        """Whether :meth:`next_window` has nothing to give with the robot at rest (no side effects)."""
        leg = self._legs[0]
        if leg.done:
            return self._stopped or len(self._legs) == 1
        if leg.base is None:
            return self._stopped
        return not self._ramps and self._mode == _Mode.REST

    def _next(self) -> Window | None:
        while self._legs[0].done and len(self._legs) > 1 and not self._stopped:
            self._legs.pop(0)
            self._reset(_Mode.RUN)
        leg = self._legs[0]
        if leg.done:
            return None
        if leg.base is None:
            if self._stopped:
                return None
            leg.base = self._given
        if self._ramps:
            return self._ramp_window(leg)
        if self._mode == _Mode.REST:
            return None
        if leg.aligned:
            return self._aligned_window(leg)
        return self._run_window(leg)

    def _reset(self, mode: _Mode) -> None:
        self._ramps.clear()
        self._mode, self._k0, self._tau0, self._at_stop = mode, 0, 0.0, False

    def _emit(self, leg: _Leg, task: TcpTrajectory, joint: Any, report: Any, segment_offset: int, stop: float,
              ends_leg: bool) -> Window:
        """Give out a window: count it, note the pose, end the leg at its end."""
        if ends_leg:
            leg.done = True
        last = ends_leg and self._closed and len(self._legs) == 1
        w = Window(index=self._index, offset=self._given, segment_offset=segment_offset, task=task, joint=joint,
                   report=report, stop=stop, last=last)
        return self._out(w)

    def _out(self, w: Window) -> Window:
        self._index += 1
        self._given = w.offset + w.samples
        self._pose = (w.task.pos[-1].copy(), w.task.q45[-1].copy())
        tail, s0 = _slice(w.task, w.samples - 1, w.samples)
        self._tail = (tail, w.segment_offset + s0)
        return w

    def _aligned_window(self, leg: _Leg) -> Window:
        """The planner's own next window, on the stream's counter (the first leg: itself)."""
        assert leg.base is not None
        if leg.first is not None:
            w, leg.first = leg.first, None
            if leg.base:                   # planned ahead before the leg's start was known: check again
                task = replace(w.task, t=_times(leg.base, w.samples, self.cycle),
                               duration=w.task.duration + leg.base * self.cycle)
                joint, report = self._check_fn(task, self._robot)
                if not report.ok:
                    raise _refused(f"window {self._index} of {leg.label}", task, report, self._index)
                w = replace(w, task=task, joint=joint, report=report)
        else:
            w = next(leg.planner)
            if leg.base:
                w = replace(w, task=replace(w.task, t=w.joint.t, duration=w.task.duration + leg.base * self.cycle))
        if w.last:
            leg.done = True
        last = w.last and self._closed and len(self._legs) == 1
        if leg.base or w.index != self._index or w.last != last:
            w = replace(w, index=self._index, offset=w.offset + leg.base, stop=w.stop + leg.base * self.cycle,
                        last=last)
        return self._out(w)

    def _run_window(self, leg: _Leg) -> Window:
        """A window at rate 1 on a grid shifted from the planner's (after a stop and resume)."""
        k = self._given
        tau = self._tau0 + (np.arange(k, k + self.size, dtype=float) - self._k0) * self.cycle
        planner = leg.planner
        stop = planner.next_stop(float(tau[-1]))
        end = planner.end()
        ends = False
        if end is not None and tau[-1] >= end - 1e-12:
            n = int(np.argmax(tau >= end - 1e-12)) + 1
            tau, ends = tau[:n], True
        raw, offset = planner.sample_at(tau)
        t = _times(k, tau.shape[0], self.cycle)
        task = replace(raw, t=t, duration=float(t[-1]))
        joint, report = self._check_fn(task, self._robot)
        if not report.ok:
            raise _refused(f"window {self._index} of {leg.label}", task, report, self._index)
        return self._emit(leg, task, joint, report, offset, float(t[-1]) + max(stop - float(tau[-1]), 0.0), ends)

    def _ramp_window(self, leg: _Leg) -> Window:
        """The next window of the ramp queued first (a slice of it, checked again)."""
        ramp = self._ramps[0]
        i0 = self._given - ramp.first
        i1 = min(i0 + self.size, ramp.task.samples)
        task, s0 = _slice(ramp.task, i0, i1)
        joint, report = self._check_fn(task, self._robot)
        if not report.ok:
            raise _refused(f"window {self._index} of {leg.label} ({ramp.what})", task, report, self._index)
        ends = False
        if i1 == ramp.task.samples:
            self._ramps.popleft()
            ends = ramp.ends or (not self._ramps and self._mode == _Mode.DONE)
        stop = self._ramps[-1].task.t[-1] if self._ramps else ramp.task.t[-1]
        return self._emit(leg, task, joint, report, ramp.segment_offset + s0, float(stop), ends)

    # ------------------------------------------------------------------ the schedule
    def _state(self) -> tuple[int, float]:
        """The first sample the commands may change (after the ramps queued) and its leg time,
        while running."""
        if self._ramps:
            k = self._ramps[-1].last + 1
        else:
            k = self._given
        leg = self._legs[0]
        assert leg.base is not None
        if leg.aligned and not self._ramps:
            return k, (k - leg.base) * self.cycle
        return k, self._tau0 + (k - self._k0) * self.cycle

    def _stop_ramp(self, leg: _Leg, k: int, tau: float) -> tuple[_Ramp, bool, int]:
        """The stop from stream sample ``k`` at leg time ``tau``: the rate ramp, or the plan to its
        next stop point when that is at rest sooner (True); and the sample where the rate leaves
        1.  A ramp the check refuses near its start (the path at a limit there: anything the
        rate adds breaks it) starts after the refused sample instead (the plan at rate 1 until
        then); refused later, it is made :data:`LENGTHEN` longer."""
        planner = leg.planner
        stop = planner.next_stop(tau)
        m_plan = max(math.ceil((stop - tau) / self.cycle - 1e-9), 0)
        here, _ = planner.sample_at(np.array([tau]))
        speed, accel = float(np.linalg.norm(here.vel[0])), float(np.linalg.norm(here.acc[0]))
        s = self._plan_settings
        n = max(2, math.ceil(ramp_length(speed, accel, s.resolved("a_max"), s.resolved("j_max")) / self.cycle))
        delay = 0
        for _ in range(RAMP_TRIES):
            if delay + n >= m_plan:
                break
            m = np.arange(delay + n + 1, dtype=float)
            x = np.clip((m - delay) / n, 0.0, 1.0)
            sm, s1, s2, big = smoothstep(x)
            length = n * self.cycle
            tau_m = tau + np.minimum(m, delay) * self.cycle + length * (x - big)
            ramp = self._ramp(planner, k, tau_m, 1.0 - sm, -s1 / length, -s2 / length ** 2,
                              f"stop ramp {length:.3f} s")
            if ramp is not None:
                return ramp, False, k + delay
            if self._refused_at - delay < 0.5 * n:
                delay = self._refused_at + 1
            else:
                n = math.ceil(n * LENGTHEN)
        m = np.arange(m_plan + 1, dtype=float)
        tau_m = np.minimum(tau + m * self.cycle, stop)
        rate = (m < m_plan).astype(float)
        zero = np.zeros_like(rate)
        ramp = self._ramp(planner, k, tau_m, rate, zero, zero, "the plan to its stop point")
        if ramp is None:        # the look-ahead rule's stop, which its windows passed: not expected
            assert self._last_refusal is not None
            raise self._last_refusal
        return ramp, True, k + m_plan

    def _resume_ramp(self, leg: _Leg, k: int, tau: float) -> _Ramp:
        """The ramp 0 -> 1 from rest at leg time ``tau``, its first sample at stream sample ``k``
        (the rest sample is k - 1)."""
        planner = leg.planner
        probe = planner.sample_at(np.array([tau]))[0]
        speed, accel = float(np.linalg.norm(probe.vel[0])), float(np.linalg.norm(probe.acc[0]))
        s = self._plan_settings
        n = max(2, math.ceil(ramp_length(speed, accel, s.resolved("a_max"), s.resolved("j_max")) / self.cycle))
        for _ in range(RAMP_TRIES):
            x = np.arange(1, n + 1, dtype=float) / n
            sm, s1, s2, big = smoothstep(x)
            length = n * self.cycle
            ramp = self._ramp(planner, k, tau + length * big, sm, s1 / length, s2 / length ** 2,
                              f"resume ramp {length:.3f} s")
            if ramp is not None:
                return ramp
            n = math.ceil(n * LENGTHEN)
        assert self._last_refusal is not None
        raise self._last_refusal

    def _ramp(self, planner: WindowPlanner, k: int, tau: np.ndarray, r: np.ndarray, r1: np.ndarray,
              r2: np.ndarray, what: str) -> _Ramp | None:
        """Sample, re-time and check a ramp; None (and the refusal kept) when the check refuses it."""
        planner.next_stop(float(tau[-1]))
        end = planner.end()
        ends = False
        if end is not None and tau[-1] >= end - 1e-12:      # the leg's end comes first: at rest there
            ends = True
            n = int(np.argmax(tau >= end - 1e-12)) + 1
            tau, r, r1, r2 = tau[:n], r[:n], r1[:n], r2[:n]
        raw, offset = planner.sample_at(tau)
        task = retime(raw, r, r1, r2, _times(k, tau.shape[0], self.cycle))
        _, report = self._check_fn(task, self._robot)
        if not report.ok:
            self._last_refusal = _refused(f"the {what} from sample {k}", task, report, self._index)
            self._refused_at = int(report.violations[0].sample)
            return None
        return _Ramp(k, task, offset, float(tau[-1]), what, ends, tau, (r, r1, r2))

    def _transition(self, planner: WindowPlanner, k: int, tau: float, state: tuple[float, float, float],
                    target: float, what: str) -> _Ramp | None:
        """A ramp from the rate ``state`` (r, r' [1/s], r'' [1/s^2]) at stream sample ``k``, leg
        time ``tau``, to the rate ``target`` (0: at rest, 1: at speed) with r' = r'' = 0 there: the
        quintic R(x), x = (t - t_k) / T, with R(0) = r, R'(0) = r' T, R''(0) = r'' T^2 (C2 with
        the ramp it cuts short), never below 0 (the path never runs backwards); tau = tau_k + T
        int_0^x R.  T by :func:`ramp_length`, lengthened while the check refuses; None if no
        length passes."""
        here, _ = planner.sample_at(np.array([tau]))
        speed, accel = float(np.linalg.norm(here.vel[0])), float(np.linalg.norm(here.acc[0]))
        s = self._plan_settings
        n = max(2, math.ceil(ramp_length(speed, accel, s.resolved("a_max"), s.resolved("j_max")) / self.cycle))
        r0, r1, r2 = state
        ends = np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]])
        for _ in range(RAMP_TRIES):
            length = n * self.cycle
            c0, c1, c2 = r0, r1 * length, 0.5 * r2 * length ** 2
            c3, c4, c5 = np.linalg.solve(ends, [target - c0 - c1 - c2, -c1 - 2 * c2, -2 * c2])
            poly = np.polynomial.Polynomial([c0, c1, c2, c3, c4, c5])
            x = np.arange(n + 1, dtype=float) / n
            rate = poly(x)
            if rate.min() >= 0.0:
                ramp = self._ramp(planner, k, tau + length * poly.integ()(x), rate, poly.deriv()(x) / length,
                                  poly.deriv(2)(x) / length ** 2, f"{what} {length:.3f} s")
                if ramp is not None:
                    return ramp
            n = math.ceil(n * LENGTHEN)
        return None

    def _cut_short(self, target: float) -> _Ramp | None:
        """The ramp in progress (the only one queued) cut short at the first sample not given by
        a transition to ``target`` (see :meth:`_transition`); None when there is none to cut or
        no transition passes."""
        if len(self._ramps) != 1:
            return None
        cur = self._ramps[0]
        i = self._given - cur.first
        if cur.tau is None or cur.rates is None or not 0 <= i < cur.task.samples:
            return None
        state = (float(cur.rates[0][i]), float(cur.rates[1][i]), float(cur.rates[2][i]))
        what = "stop ramp" if target == 0.0 else "resume ramp"
        return self._transition(self._legs[0].planner, self._given, float(cur.tau[i]), state, target, what)

    # ------------------------------------------------------------------ the commands
    def stop(self) -> Effect:
        """A path stop from the first sample not yet given (after a resume ramp in progress)."""
        k = self._ramps[-1].last + 1 if self._ramps else self._given
        if self._stopped:
            return self._effect(CommandKind.STOP, k, "stop: already stopped")
        leg = self._legs[0]
        if leg.done or leg.base is None or self._mode == _Mode.DONE:
            self._stopped = True
            if self._ramps:         # a retarget's stop in progress: its points wait for resume
                return self._effect(CommandKind.STOP, k, f"stop: stopping already, at rest at "
                                    f"{self._ramps[-1].task.t[-1]:.3f} s; the next points wait for resume")
            return self._effect(CommandKind.STOP, self._given, "stop: at rest already (the program waits "
                                f"at sample {self._given}; resume continues it)")
        ramp, planned, k, now = self._stop_now(leg)
        if now:
            self._ramps.clear()             # the resume ramp in progress, cut short
        self._ramps.append(ramp)
        self._mode, self._tau0, self._at_stop = _Mode.REST, ramp.tau_end, planned
        leg.aligned = False
        self._stopped = True
        if planned:
            return self._effect(CommandKind.STOP, k, f"stop: the planned motion to its stop point, at rest "
                                f"from sample {k} (t = {k * self.cycle:.3f} s)")
        return self._effect(CommandKind.STOP, k, f"stop: ramp to rest ({ramp.what}) from sample {k} (t = "
                            f"{k * self.cycle:.3f} s), at rest at {ramp.task.t[-1]:.3f} s")

    def _stop_now(self, leg: _Leg) -> tuple[_Ramp, bool, int, bool]:
        """The stop from the first sample not given: a resume ramp in progress cut short
        (True last), else from where the ramps queued end (:meth:`_stop_ramp`)."""
        cut = self._cut_short(0.0) if self._ramps else None
        if cut is not None:
            return cut, False, self._given, True
        k, tau = self._state()
        return (*self._stop_ramp(leg, k, tau), False)

    def resume(self) -> Effect:
        """Continue after a stop: the rate ramps 0 -> 1 from where the robot is at rest (a stop
        ramp in progress: from where it is, at once)."""
        k = self._ramps[-1].last + 1 if self._ramps else self._given
        if not self._stopped:
            return self._effect(CommandKind.RESUME, k, "resume: not stopped; nothing changes")
        leg = self._legs[0]
        if self._mode != _Mode.REST or leg.done or leg.base is None:
            self._stopped = False
            return self._effect(CommandKind.RESUME, self._given, f"resume: continues at sample {self._given}")
        if self._ramps and len(self._ramps) == 1:
            cur, i = self._ramps[0], self._given - self._ramps[0].first
            if cur.rates is not None and cur.tau is not None and 0 <= i < cur.task.samples \
                    and cur.rates[0][i] == 1.0 and cur.rates[1][i] == 0.0 and cur.rates[2][i] == 0.0:
                # the stop has not left rate 1 yet: it is called off, the plan goes on
                self._mode, self._k0, self._tau0 = _Mode.RUN, self._given, float(cur.tau[i])
                self._ramps.clear()
                self._stopped = False
                return self._effect(CommandKind.RESUME, self._given, f"resume: the stop is called off before "
                                    f"it changed a sample; the plan goes on at sample {self._given}")
            up = self._cut_short(1.0)
            if up is not None:
                self._ramps.clear()
                self._ramps.append(up)
                self._mode, self._k0, self._tau0, self._stopped = _Mode.RUN, up.last, up.tau_end, False
                if up.ends:
                    self._mode = _Mode.DONE
                return self._effect(CommandKind.RESUME, self._given, f"resume: {up.what} from sample "
                                    f"{self._given} (t = {self._given * self.cycle:.3f} s), the stop cut short, "
                                    f"at speed at {up.task.t[-1]:.3f} s")
        tau = self._tau0
        if self._at_stop:
            # at rest at a stop point: the plan's own start from rest, at rate 1
            self._mode, self._k0, self._stopped = _Mode.RUN, k - 1, False
            end = leg.planner.end()
            if end is not None and tau >= end - 1e-12:
                self._mode = _Mode.DONE
            return self._effect(CommandKind.RESUME, k, f"resume: the planned motion from its stop point at "
                                f"sample {k} (t = {k * self.cycle:.3f} s)")
        ramp = self._resume_ramp(leg, k, tau)
        self._ramps.append(ramp)
        self._mode, self._k0, self._tau0, self._stopped = _Mode.RUN, ramp.last, ramp.tau_end, False
        if ramp.ends:
            self._mode = _Mode.DONE
        return self._effect(CommandKind.RESUME, k, f"resume: {ramp.what} from sample {k} (t = "
                            f"{k * self.cycle:.3f} s), at speed at {ramp.task.t[-1]:.3f} s")

    def append(self, points: PointTable) -> Effect:
        """Points after the program's last point, joined at rest there (a leg of their own)."""
        return self.take_append(self.plan_append(points))

    def plan_append(self, points: PointTable) -> PlannedAppend:
        """What :meth:`append` adds, planned and checked without changing the program: the slow
        part of an append, which a caller may run in another thread while this one gives out
        windows (it reads only the program's last leg); :meth:`take_append` adds it."""
        if self._closed:
            raise InputError("append: the program is closed: no more points are taken")
        prev = self._legs[-1]
        leg = self._leg(points, prev.end, prev.name, f"append {self._appends + 1}")
        return PlannedAppend(prev, leg, len(points.points))

    def take_append(self, planned: PlannedAppend) -> Effect:
        """Add an append planned by :meth:`plan_append` (planned again if the program's end
        changed meanwhile)."""
        if self._closed:
            raise InputError("append: the program is closed: no more points are taken")
        prev = self._legs[-1]
        if planned.after is not prev:
            planned = PlannedAppend(prev, self._leg(planned.points, prev.end, prev.name,
                                                    f"append {self._appends + 1}"), planned.count)
        leg = planned.leg
        self._legs.append(leg)
        self._appends += 1
        n = planned.count
        k = self._given
        segments = leg.planner.segments_timed or leg.planner.segment_count
        return self._effect(CommandKind.APPEND, k, f"append: {plural(n, 'point')} after point {prev.name} "
                            f"(from rest there), {plural(segments, 'segment')}; the program now ends at "
                            f"point {leg.name}")

    def retarget(self, points: PointTable) -> Effect:
        """Replace everything not yet given: a stop on the path, then from that rest pose through
        ``points``.  Refused once a closed program's end was given out: its last window ends the
        stream, so nothing is left to replace."""
        if self.finished():
            raise InputError(f"retarget: the program's end was given out (sample {self._given - 1}): the "
                             f"stream ends there, nothing is left to replace")
        leg = self._legs[0]
        k = self._given
        ramp: _Ramp | None = None
        planned = now = False
        if leg.done or leg.base is None or self._mode == _Mode.DONE and not self._ramps:
            pose = self._rest_pose(leg)
        elif self._mode == _Mode.RUN:
            ramp, planned, k, now = self._stop_now(leg)
            pose = (ramp.task.pos[-1].copy(), ramp.task.q45[-1].copy())
        else:           # stopping or at rest: where it comes to rest
            last = self._ramps[-1].task if self._ramps else None
            pose = (last.pos[-1].copy(), last.q45[-1].copy()) if last is not None else self._rest_pose(leg)
        new = self._leg(points, pose, "rest", f"retarget {self._retargets + 1}")
        # every check passed: commit
        self._retargets += 1
        if leg.base is None:
            self._legs = [new]
            self._reset(_Mode.RUN)
        else:
            if ramp is not None:
                if now:
                    self._ramps.clear()         # the resume ramp in progress, cut short
                self._ramps.append(ramp)
                leg.aligned = False
            if not leg.done:
                self._mode = _Mode.DONE
                if not self._ramps:
                    leg.done = True
            self._legs = [leg, new]
        self._stopped = False
        rest = f"at rest at {ramp.task.t[-1]:.3f} s" if ramp is not None else "from rest"
        how = ("the planned motion to its stop point, " if planned else f"{ramp.what}, ") if ramp is not None else ""
        n = len(points.points)
        return self._effect(CommandKind.RETARGET, k, f"retarget: {how}{rest}, then {n} point"
                            f"{'s' * (n != 1)} to {new.name}, from sample {k} (t = {k * self.cycle:.3f} s)")

    def _rest_pose(self, leg: _Leg) -> tuple[np.ndarray, np.ndarray]:
        """Where the robot rests now: the last sample given, or (nothing given) the program's
        first sample."""
        if self._pose is not None:
            return self._pose
        raw, _ = leg.planner.sample_at(np.array([0.0]))
        return raw.pos[0].copy(), raw.q45[0].copy()

    def _leg(self, points: PointTable, pose: tuple[np.ndarray, np.ndarray], name: str, label: str) -> _Leg:
        """A leg from rest at ``pose`` through ``points``, checked before it is taken: whole (at
        most ``max_fastest_segments`` segments, or blank speeds: planned whole), else as far as
        its first window (the later ones as they come, as the windowed planner's)."""
        if not isinstance(points, PointTable) or not points.points:
            raise InputError(f"{label}: no points")
        pos, q45 = pose
        start = Point(name=name, x=float(pos[0]), y=float(pos[1]), z=float(pos[2]), q4=float(q45[0]),
                      q5=float(q45[1]))
        table = PointTable((start, *points.points), points.source, points.limits or self._table.limits,
                           points.frames or self._table.frames)
        try:
            plan = self._build(table, self._settings, self._robot_in, STREAM_LIMITS)
            # planned whole when it may be (checked whole before the command is taken)
            whole = max(self._whole, PLAN_LIMITS.max_fastest_segments)
            leg = _Leg(label, plan, table, self._robot_in, self._check_fn, self._seconds, self.cycle, whole)
            leg.appended = points
            leg.first = next(leg.planner)
        except DeltaplanError as exc:       # say which command (a window's times are from its own start)
            exc.message = f"{label}{' (its own times)' if isinstance(exc, WindowError) else ''}: {exc.message}"
            exc.args = (exc.message,)
            raise
        return leg

    def _effect(self, kind: CommandKind, k: int, detail: str) -> Effect:
        return Effect(kind, k, k * self.cycle, detail)


def _slice(task: TcpTrajectory, i0: int, i1: int) -> tuple[TcpTrajectory, int]:
    """Samples i0 .. i1 - 1 of ``task`` with the part of its segment table they use, and the
    index of that part's first entry in ``task``'s table."""
    seg = task.segment[i0:i1]
    arrays: dict[str, Any] = {name: getattr(task, name)[i0:i1] for name in
                              ("t", "pos", "vel", "acc", "jerk", "q45", "dq45", "ddq45", "dddq45")}
    s0, s1 = int(seg.min()), int(seg.max())
    return replace(task, segment=seg - s0, segments=task.segments[s0:s1 + 1], duration=float(arrays["t"][-1]),
                   **arrays), s0
