"""The planning loop: segments -> time-scale -> check -> repair, with the check passed in.

What the user's values mean (docs/planning.md, "What the speeds and limits mean"):

* a blank ``v`` / ``v_blend`` is as fast as every limit allows (chosen by
  ``services.timescaler.fastest``);
* a given ``v``, ``v_blend``, ``--v-max`` / ``--a-max`` / ``--j-max`` or per-point limit is a cap:
  the thesis law with the given values is sampled and checked first, and only where a limit is
  broken is the tangential profile lowered (the S-curve limits of arcs and lines, blend speeds,
  the TCP waiting for the wrist); every lowered value is an :class:`Adjustment` in the trajectory
  and the report;
* ``strict`` (``--strict``): the given values are kept; when one would have been lowered the
  trajectory with the given values is returned flagged, and the check reports each such value
  as a violation (exit 3);
* ``path_limits`` (``--path-limits``): a_max / j_max bound the motion along the path, as in the
  thesis; the laws with the given values are sampled unchanged (blanks at the segmenter's values:
  the velocity limit, no slow-down) and the check bounds the whole vector by the robot's own TCP
  limits and every joint limit; nothing is lowered.

The limits always mean the whole Cartesian vector (normal parts included) and every axis,
except the along-path meaning of ``path_limits``.  The check is the kinematics stage's
(``shared.trajectory_check.check``), handed in by the caller (the in-process pipeline and the
timescaler service), so this stage imports no other stage.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from shared.config import RobotConfig
from shared.errors import SegmentError
from shared.limits import PLAN_LIMITS
from shared.report import CheckName
from shared.segments import PIECES, SegmentKind, SegmentPlan
from shared.trajectory import Adjustment, LimitsMeaning, TcpTrajectory

from services.timescaler.bound import time_optimal_bound
from services.timescaler.core import check_choice_limits, time_scale
from services.timescaler.fastest import ROOT_CAUSES, ArcSplineLaw, Check, Choice, SpeedSplineLaw, choose
from services.timescaler.scurve import SCurve

__all__ = ["Planned", "chooses_speeds", "plan_segments", "adjustments"]


@dataclass(frozen=True)
class Planned:
    """The outcome of the loop: ``plan`` the segment plan sampled (with the speeds used),
    ``task`` the trajectory (with its adjustments, limits meaning and strict flag, and the
    time-optimal bound), ``joint`` and ``report`` what ``check`` made of ``task``; ``laws`` the
    motion laws chosen by segment index that ``task`` was sampled with (``core.time_scale(plan,
    robot, laws=laws)``; empty: the thesis laws), so the same trajectory can be sampled at other
    times (``core.time_segments``, ``core.wrist_spans``, ``core.sample_times``)."""

    plan: SegmentPlan
    task: TcpTrajectory
    joint: Any
    report: Any
    laws: dict[int, Any] = field(default_factory=dict)


def chooses_speeds(plan: SegmentPlan) -> bool:
    """Whether the points file leaves a speed blank where it matters (a blend's entry or mid):
    the planning loop then chooses the speeds over the whole plan (``services.timescaler.fastest``)."""
    segs = plan.segments
    for k, seg in enumerate(segs):
        if seg.kind == SegmentKind.BLEND and not seg.fixed_speed:
            return True
        nxt = segs[k + 1] if k + 1 < len(segs) else None
        if seg.kind in PIECES and not seg.fixed_speed and nxt is not None and nxt.kind == SegmentKind.BLEND:
            return True
    return False


def plan_segments(plan: SegmentPlan, robot: RobotConfig, check: Check) -> Planned:
    """Time-scale ``plan`` so that every limit holds (see the module docstring); ``check(task,
    robot) -> (joint, report)`` is the whole-plan check.  Raises SegmentError for a plan that
    cannot be timed at all (with ``strict`` or ``path_limits``: given speeds a line cannot
    reach)."""
    settings = plan.settings
    robot = settings.axes_of(robot)       # the session's axis limits (at most the robot's)
    if settings.path_limits:
        task = replace(time_scale(plan, robot), limits=LimitsMeaning.PATH, strict=settings.strict)
        joint, report = check(task, robot)
        return Planned(plan, task, joint, report)
    free = chooses_speeds(plan)
    given = None            # (task, joint, report) of the plan with the given values and thesis laws
    if not free:
        try:
            task = time_scale(plan, robot)
            joint, report = check(task, robot)
            if report.ok or any(v.check in ROOT_CAUSES for v in report.violations):
                # kept, or out of reach / range: lowering speeds cannot repair the path itself
                return Planned(plan, task, joint, report)
            given = (task, joint, report)
        except SegmentError:
            if settings.strict:
                raise
    if given is not None and len(plan.segments) > PLAN_LIMITS.max_fastest_segments:
        return Planned(plan, *given)      # too large to optimise: its violations stand (exit 3)
    check_choice_limits(plan)             # blanks to choose in a plan too large: RunTooLargeError
    choice = choose(plan, robot, check, capped=True)
    task = choice.task if choice.task is not None else time_scale(choice.plan, robot, laws=choice.laws, bound=False)
    changes = adjustments(plan, choice, given[2] if given is not None else None)
    if changes and given is None:
        # name the limit that needed each change: the check of the plan as the segmenter made it
        try:
            why = check(time_scale(plan, robot, bound=False), robot)[1]
        except SegmentError:
            why = None
        if why is not None:
            changes = adjustments(plan, choice, why)
    if changes and settings.strict:
        if given is None:        # blanks in the file: chosen, with the given values fixed
            kept = choose(plan, robot, check, capped=False)
            base = kept.task if kept.task is not None else time_scale(kept.plan, robot, laws=kept.laws, bound=False)
            out_plan, out_laws = kept.plan, kept.laws
        else:                    # the given values and the thesis laws
            base, out_plan, out_laws = given[0], plan, {}
        task = replace(base, time_optimal_bound=time_optimal_bound(out_plan, robot), adjustments=changes,
                       strict=True)
        joint, report = check(task, robot)
        return Planned(out_plan, task, joint, report, out_laws)
    lower = time_optimal_bound(choice.plan, robot)
    task = replace(task, time_optimal_bound=lower, adjustments=changes, strict=settings.strict)
    if choice.report is not None and choice.task is not None:
        # the choice checked this very trajectory: the report with the bound and the adjustments
        # (what check would make of them; no strict refusal can be due here)
        report = replace(choice.report, time_optimal_bound=lower, adjustments=changes,
                         bound_ratio=task.duration / lower if lower else None)
        return Planned(choice.plan, task, choice.joint, report, choice.laws)
    joint, report = check(task, robot)
    return Planned(choice.plan, task, joint, report, choice.laws)


# --------------------------------------------------------------------------- the adjustments
#: a value lowered by less than this share is not an adjustment: the fastest choice keeps its
#: local checks 2e-4 inside every limit (fastest.MARGIN), which can take a given speed that the
#: whole-plan check accepts down by a few 1e-4 (0.05 -> 0.04998 m/s at a blend next to one that
#: must slow down); the trajectory uses the value, the report does not list it
NOTICE = 1e-3

_CHECK_LABEL = {CheckName.TCP_VELOCITY: ("TCP speed", "m/s"), CheckName.TCP_ACCELERATION: ("TCP acceleration", "m/s^2"),
                CheckName.TCP_JERK: ("TCP jerk", "m/s^3"), CheckName.JOINT_VELOCITY: ("velocity", "rad/s"),
                CheckName.JOINT_ACCELERATION: ("acceleration", "rad/s^2"), CheckName.JOINT_JERK: ("jerk", "rad/s^3")}
_QUANTITY = (("v", "v_max", "speed along the path", "m/s"), ("a", "a_max", "acceleration along the path", "m/s^2"),
             ("j", "j_max", "jerk along the path", "m/s^3"))


def _reasons(report: Any) -> dict[int, str]:
    """What each segment broke in the plan with the given values, e.g. ``the TCP jerk limit
    0.4 m/s^3`` (the worst violation of each segment by value / limit)."""
    if report is None:
        return {}
    worst: dict[int, tuple[float, str]] = {}
    for v in report.violations:
        if v.check not in _CHECK_LABEL or not v.limit > 0:
            continue
        label, unit = _CHECK_LABEL[v.check]
        if v.check.startswith("joint_"):
            label = f"the {'A5 shaft' if v.axis == 'a5' else v.axis.upper()} {label}"
        else:
            label = f"the {label}"
        ratio = v.value / v.limit
        if v.segment_index not in worst or ratio > worst[v.segment_index][0]:
            worst[v.segment_index] = (ratio, f"{label} limit {v.limit:.4g} {unit}")
    return {k: text for k, (_, text) in worst.items()}


def _keeps(reason: str) -> str:
    """``the TCP jerk limit 0.4 m/s^3`` -> ``the TCP jerk stays within 0.4 m/s^3``."""
    if " limit " in reason and not reason.startswith("the limits"):
        what, value = reason.rsplit(" limit ", 1)
        return f"{what} stays within {value}"
    return f"{reason} hold"


def _reason(k: int, reasons: dict[int, str], local: dict[int, str], default: str) -> str:
    """Why segment k was lowered: what it broke with the given values, else what its law broke
    by the choice's local check, else what a neighbour broke, else ``default``."""
    if k in reasons:
        return reasons[k]
    if k in local:
        return local[k]
    for j in (k + 1, k - 1):
        if j in reasons:
            return reasons[j]
    return default


def adjustments(plan: SegmentPlan, choice: Choice, given_report: Any = None) -> list[Adjustment]:
    """The given values ``choice`` lowered against ``plan`` (the segmenter's): a given ``v`` at a
    blend, a given ``v_blend``, the S-curve limits (v, a, j) of lines and arcs below the
    segment's limits, and wrist spans the TCP had to wait for; ``given_report`` (the check of
    the plan with the given values) names the limit that needed each."""
    reasons = _reasons(given_report)
    generic = "the limits of the TCP vector and the axes"
    out: list[Adjustment] = []
    segs, new = plan.segments, choice.plan.segments
    waited: set[int] = set()
    names = plan.point_names
    for inside, have, need in choice.wait:
        waited.update(inside)
        first, last = segs[inside[0]], segs[inside[-1]]
        label = first.name if len(inside) == 1 else f"{first.name} .. {last.name}"
        out.append(Adjustment(segment=first.name, segment_index=first.index, quantity="duration", given=have, used=need,
                              reason="the limits of the wrist (A4, A5 shaft)",
                              message=f"{label}: {have:.3f} -> {need:.3f} s so that the TCP arrives with the wrist "
                              f"(the wrist's own time under its A4 / A5 shaft limits)"))
    for k, (old, cur) in enumerate(zip(segs, new)):
        if old.kind in PIECES and old.fixed_speed and old.v_end > 0 and cur.v_end < old.v_end * (1 - NOTICE):
            at = names[old.point] if 0 <= old.point < len(names) else "?"
            why = _reason(k, reasons, choice.why, generic)
            out.append(Adjustment(segment=old.name, segment_index=k, quantity="v", given=old.v_end, used=cur.v_end,
                                  reason=why,
                                  message=f"{old.name}: speed v at {at} {old.v_end:.4f} -> {cur.v_end:.4f} m/s so that "
                                  f"{_keeps(why)}"))
        # a relative slow-down p: the middle speed given is (1 - p) of the entry speed used
        given_mid = old.v_mid if old.slow_down is None else (1.0 - old.slow_down) * cur.v_start
        if old.kind == SegmentKind.BLEND and old.fixed_speed and cur.v_mid < given_mid * (1 - NOTICE):
            why = _reason(k, reasons, choice.why, generic)
            out.append(Adjustment(segment=old.name, segment_index=k, quantity="v_blend", given=given_mid,
                                  used=cur.v_mid, reason=why,
                                  message=f"{old.name}: mid speed {given_mid:.4f} -> {cur.v_mid:.4f} m/s so that "
                                  f"{_keeps(why)}"))
        law = choice.laws.get(k)
        if old.kind == SegmentKind.BLEND and old.fixed_speed and isinstance(law, SpeedSplineLaw) \
                and cur.v_mid >= given_mid * (1 - NOTICE):
            why = _reason(k, reasons, choice.why, generic)
            low = float(np.min(law.spline(np.linspace(0.0, law.length, 201))))
            out.append(Adjustment(segment=old.name, segment_index=k, quantity="v_blend", given=given_mid, used=low,
                                  reason=why,
                                  message=f"{old.name}: speed through the blend below the thesis law's (mid "
                                  f"{given_mid:.4f} m/s kept, lowest {low:.4f} m/s) so that "
                                  f"{_keeps(why)}"))
        if old.kind == SegmentKind.ARC and isinstance(law, ArcSplineLaw) and k not in waited:
            # the arc's speed spline (fastest.ArcSplineLaw): its highest speed below v_max, and
            # its ramps from rest at a jerk below j_max, as an S-curve's lowered limits are said
            why = _reason(k, reasons, choice.why, generic)
            top = float(np.max(law.evaluate(np.linspace(0.0, law.duration, 2001))[1]))
            for q, lim, used, what, unit in (("v", old.v_max, top, "speed along the path", "m/s"),
                                             ("j", old.j_max, law.jerk, "jerk along the path from rest", "m/s^3")):
                if used < lim * (1 - NOTICE):
                    out.append(Adjustment(segment=old.name, segment_index=k, quantity=f"{q}_along", given=lim,
                                          used=used, reason=why,
                                          message=f"{old.name}: {what} {lim:.4g} -> {used:.4g} {unit} (a speed "
                                          f"spline along the arc) so that {_keeps(why)}"))
        if old.kind in (SegmentKind.LINE, SegmentKind.ARC) and isinstance(law, SCurve) and k not in waited:
            for q, attr, what, unit in _QUANTITY:
                lim, used = getattr(old, attr), getattr(law, attr)
                if used < lim * (1 - NOTICE) and math.isfinite(used):
                    why = _reason(k, reasons, choice.why, generic)
                    out.append(Adjustment(segment=old.name, segment_index=k, quantity=f"{q}_along", given=lim,
                                          used=used, reason=why,
                                          message=f"{old.name}: {what} {lim:.4g} -> {used:.4g} {unit} so that "
                                          f"{_keeps(why)}"))
    return out
