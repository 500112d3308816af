"""The segmenter: points + settings -> segments (thesis 3.5.1).

Validation rules (each error names the point and field):
- a path needs two points; no blend at the first or last point;
- no two arc flags in a row; an arc's middle point is neither the first nor the last point, and
  carries no blend; the three points of an arc are distinct (the first and last may coincide:
  full circle) and not collinear;
- a blend needs a line on both sides (not next to an arc or a reorientation);
- blends on one line must not overlap (rho_a + rho_b < line length);
- the orientation (q4 and q5 together) is defined at the first and the last point;
- two consecutive points at the same position are a reorientation: both define the orientation,
  it changes, and neither has a blend;
- ``v_blend`` only where there is a blend; ``v`` only where the path goes on without stopping
  (at a blend), since a line that ends at a corner or at the end stops there;
- a ``ptp`` move (a joint move from the previous point) is not at the first point, does not end
  an arc, starts and ends at rest (no blend at either end: a stop point) and has the
  orientation defined at both ends (its joints are the IK of both poses, which must be in reach).
A collinear corner with a blend is planned as a straight piece of length 2 rho with the quintic
law; a full reversal cannot be blended (error naming the point).
"""
from __future__ import annotations

import math

import numpy as np

from shared import geometry as geo
from shared import kinematics as kin
from shared.config import RobotConfig
from shared.errors import GeometryError, PointError, SegmentError
from shared.joint_move import JointMove
from shared.limits import PLAN_LIMITS, PlanLimits, check_duration, check_points, leaves_speeds_blank, min_time
from shared.points import MoveKind, Point, PointTable, check_robot_limits, in_base, orient
from shared.segments import Keyframe, Segment, SegmentKind, SegmentPlan
from shared.settings import PlanSettings

SAME_POINT = 1e-9        # m: two points closer than this are the same position
STRAIGHT_ANGLE = 1e-9    # rad: a corner turning less than this is collinear
REVERSAL_ANGLE = 1e-6    # rad: a corner turning more than pi minus this is a reversal


def _same(a: Point, b: Point) -> bool:
    return float(np.linalg.norm(a.position - b.position)) < SAME_POINT


def validate(points: PointTable) -> None:
    """Check the rules of thesis 3.5.1 (and ours); raise :class:`PointError` on the first breach."""
    pts = points.points
    n = len(pts)
    if n < 2:
        raise PointError(pts[0].name if pts else "?", "a path needs at least two points", index=0)
    first, last = pts[0], pts[-1]
    for p, where in ((first, "first"), (last, "last")):
        if p.rho > 0:
            raise PointError(p.name, f"no blend at the {where} point: there is no line to blend with",
                             field="rho", value=p.rho, index=0 if p is first else n - 1)
        if p.arc:
            raise PointError(p.name, f"the {where} point cannot be the middle point of an arc",
                             field="arc", index=0 if p is first else n - 1)
        if not p.has_orientation:
            raise PointError(p.name, f"the wrist orientation (q4, q5) must be defined at the {where} point",
                             field="q4", index=0 if p is first else n - 1)
    for i in range(1, n - 1):
        if pts[i].arc:
            a, b, c = pts[i - 1], pts[i], pts[i + 1]
            if _same(a, b) or _same(b, c):
                raise PointError(b.name, f"the points of arc {a.name}-{b.name}-{c.name} must be distinct",
                                 field="arc", index=i)
    for i in range(1, n):
        a, b = pts[i - 1], pts[i]
        if a.arc and b.arc:
            raise PointError(b.name, f"two arc points in a row ({a.name}, {b.name})", field="arc", index=i)
        if _same(a, b):
            if a.arc or b.arc:
                raise PointError(b.name, "an arc point cannot be a reorientation (same position as "
                                 f"{a.name})", field="arc", index=i)
            wa, wb = a.orientation, b.orientation
            if wa is None or wb is None:
                raise PointError(b.name, f"same position as {a.name} (a reorientation): define q4 and q5 "
                                 "at both points", field="q4", index=i)
            if math.isclose(wa[0], wb[0], abs_tol=1e-12) and math.isclose(wa[1], wb[1], abs_tol=1e-12):
                raise PointError(b.name, f"repeats point {a.name} (same position and orientation)", index=i)
            for p, k in ((a, i - 1), (b, i)):
                if p.rho > 0:
                    raise PointError(p.name, "no blend at a reorientation", field="rho", value=p.rho, index=k)
    if first.move == MoveKind.PTP:
        raise PointError(first.name, "the first point has no move to it: a ptp move goes from the point "
                         "before", field="move", value="ptp", index=0)
    for i in range(1, n):
        a, b = pts[i - 1], pts[i]
        if b.move != MoveKind.PTP:
            continue
        if a.arc:
            raise PointError(b.name, f"ends the arc through {a.name}: it cannot be a ptp move as well",
                             field="move", value="ptp", index=i)
        for p, k in ((a, i - 1), (b, i)):
            if p.rho > 0:
                raise PointError(p.name, "no blend at either end of a ptp move (a joint move starts and ends "
                                 "at rest)", field="rho", value=p.rho, index=k)
            if not p.has_orientation:
                raise PointError(p.name, "a ptp move needs the wrist orientation (q4, q5) at both its ends",
                                 field="q4", index=k)
    for i, p in enumerate(pts):
        if p.arc and p.rho > 0:
            raise PointError(p.name, "no blend at an arc point", field="rho", value=p.rho, index=i)
        if p.rho > 0 and (pts[i - 1].arc or pts[i + 1].arc):
            raise PointError(p.name, "a blend needs a line on both sides, not an arc", field="rho",
                             value=p.rho, index=i)
        if p.v_blend is not None and p.rho == 0:
            raise PointError(p.name, "v_blend is the speed in the middle of a blend, but this point has "
                             "no blend (rho = 0)", field="v_blend", value=p.v_blend, index=i)
        if p.v is not None and p.v != 0 and p.rho == 0:
            raise PointError(p.name, "the path stops here (no blend), so v must be blank or 0",
                             field="v", value=p.v, index=i)


def _limits(p: Point, settings: PlanSettings) -> tuple[float, float, float]:
    return (p.v_max if p.v_max is not None else settings.resolved("v_max"),
            p.a_max if p.a_max is not None else settings.resolved("a_max"),
            p.j_max if p.j_max is not None else settings.resolved("j_max"))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def check_limits(points: PointTable, settings: PlanSettings, limits: PlanLimits = PLAN_LIMITS) -> None:
    """RunTooLargeError before any work for a request larger than a run may be (:mod:`shared.limits`):
    too many points, or a path whose duration is surely above ``max_samples`` samples.  The
    bound, per leg between two points (the leg's limits: the arriving point's overrides, else
    ``settings``, resolved): a line from rest to rest (no blend at either end) at least
    :func:`shared.limits.min_time` of its length; a line with a blend at an end at least its
    length less the blend radii over v_max; an arc (its middle point and the next) from rest to
    rest over at least its two chords; blends and reorientations at least nothing.  Call after
    :func:`validate`; the points are finite (``check_values``).  Points in a work-object frame
    are taken in the base frame (:func:`shared.points.in_base`; a no-op for a table without)."""
    pts = in_base(points).points
    check_points(len(pts), leaves_speeds_blank(pts), limits)
    n = len(pts)
    if n < 2:
        return
    pos = np.array([(p.x, p.y, p.z) for p in pts])
    rho = np.array([p.rho for p in pts])
    arc = np.array([p.arc for p in pts])
    lim = np.array([_limits(p, settings) for p in pts])            # (n, 3): v, a, j
    with np.errstate(over="ignore", invalid="ignore"):
        leg = np.linalg.norm(np.diff(pos, axis=0), axis=1)          # (n-1,) leg k: point k -> k+1
    rho_in = rho[:-1].copy()
    rho_in[0] = 0.0                                                # no blend at the first point
    length = leg - rho_in - rho[1:]
    stops = (rho_in == 0) & (rho[1:] == 0)
    lv = lim[1:]                                                   # a leg takes its end's limits
    # an arc: leg k arrives at its middle point k+1, leg k+1 leaves it; both chords, the limits
    # of the arc's end point k+2, from rest to rest; its second leg then counts nothing
    first = np.flatnonzero(arc[1:-1]) if n > 2 else np.array([], dtype=int)
    first = first[first + 1 < n - 1]
    length[first] = leg[first] + leg[first + 1]
    stops[first] = True
    lv[first] = lim[first + 2]
    length[first + 1] = 0.0
    times = min_time(length, lv[:, 0], lv[:, 1], lv[:, 2], stops)
    check_duration(times, [p.name for p in pts[1:]], float(settings.resolved("cycle")), "point", limits,
                   first_index=1)


def _joint_move(a: Point, b: Point, j: int, robot: RobotConfig) -> JointMove:
    """The joint move from point a to point b (index j): the joints of both poses by the IK;
    PointError naming the point out of reach or singular."""
    wa, wb = a.orientation, b.orientation
    assert wa is not None and wb is not None  # validate: both ends define the orientation
    ik = kin.inverse(np.array([a.position, b.position]), np.array([wa, wb]), robot, strict=False)
    for k, (p, idx) in enumerate(((a, j - 1), (b, j))):
        if not ik.ok[k]:
            what = "out of the robot's reach" if ik.unreachable[k] else "singular"
            raise PointError(p.name, f"the pose of this end of ptp move {a.name}-{b.name} is {what}", field="x",
                             value=p.x, index=idx)
    return JointMove(ik.q[0], ik.q[1], a.position, b.position)


def build_segments(points: PointTable, settings: PlanSettings, robot: RobotConfig,
                   limits: PlanLimits = PLAN_LIMITS) -> SegmentPlan:
    """Validate the points, check the limits of a run (:func:`check_limits` with ``limits``,
    before any work) and build the segments (lines, arcs, blends, reorientations).

    Speeds: a line ends at its point's ``v`` (blank: the line's v_max) when a blend follows,
    else at rest; a blend keeps its entry speed at both ends and passes its middle at
    ``v_blend`` (blank: the entry speed, no slow-down); arcs run from rest to rest.
    """
    # a limit not given takes the points file's limits line, then the robot's; above the
    # robot's is refused
    settings = settings.with_file_limits(points.limits).resolve(robot)
    robot = robot.with_tool(settings.tool)     # the points are the TCP of this tool (shared/tools.py)
    points = in_base(points)                   # work-object frames: every position in the base frame
    points = orient(points, robot)             # tool-axis directions: q4 / q5
    check_robot_limits(points, robot)          # and a point's, or the file's limits line
    check_points(len(points), leaves_speeds_blank(points.points), limits)
    validate(points)
    check_limits(points, settings, limits)
    pts = points.points
    n = len(pts)
    segs: list[Segment] = []

    def add(**kw) -> None:
        segs.append(Segment(index=len(segs), **kw))

    cur = pts[0].position
    v_in = 0.0
    j = 1
    while j < n:
        a, b = pts[j - 1], pts[j]
        if b.move == MoveKind.PTP:
            vmax, amax, jmax = _limits(b, settings)
            add(kind=SegmentKind.PTP, name=f"PTP {a.name}-{b.name}", geometry=_joint_move(a, b, j, robot),
                point=j, v_start=0.0, v_end=0.0, v_mid=0.0, v_max=vmax, a_max=amax, j_max=jmax)
            cur, v_in = b.position, 0.0
            j += 1
            continue
        if _same(a, b):
            vmax, amax, jmax = _limits(b, settings)
            add(kind=SegmentKind.REORIENT, name=f"Reorientation at {b.name}", geometry=None, point=j,
                v_start=0.0, v_end=0.0, v_mid=0.0, v_max=vmax, a_max=amax, j_max=jmax,
                position=tuple(float(x) for x in b.position), q_from=(a.q4, a.q5), q_to=(b.q4, b.q5))
            j += 1
            continue
        if b.arc:
            c = pts[j + 1]
            try:
                arc = geo.Arc.through(cur, b.position, c.position)
            except GeometryError as exc:
                raise PointError(b.name, f"arc {a.name}-{b.name}-{c.name}: {exc}", field="arc", index=j) from None
            vmax, amax, jmax = _limits(c, settings)
            add(kind=SegmentKind.ARC, name=f"Arc {a.name}-{b.name}-{c.name}", geometry=arc, point=j + 1,
                v_start=0.0, v_end=0.0, v_mid=0.0, v_max=vmax, a_max=amax, j_max=jmax)
            cur, v_in = c.position, 0.0
            j += 2
            continue
        # a line a -> b, shortened by the blends at its ends
        length = float(np.linalg.norm(b.position - a.position))
        rho_a = a.rho if j - 1 > 0 else 0.0
        if rho_a + b.rho >= length - SAME_POINT and b.rho + rho_a > 0:
            if rho_a > 0 and b.rho > 0:
                msg = (f"the blends at {a.name} and {b.name} overlap on line {a.name}-{b.name}: "
                       f"{rho_a:g} + {b.rho:g} m >= {length:.6g} m; make the radii smaller")
            else:
                msg = (f"blend radius {max(rho_a, b.rho):g} m reaches past the end of line "
                       f"{a.name}-{b.name} ({length:.6g} m)")
            bad, k = (b, j) if b.rho > 0 else (a, j - 1)
            raise PointError(bad.name, msg, field="rho", value=bad.rho, index=k)
        n_in = _unit(b.position - a.position)
        end = b.position - b.rho * n_in
        vmax, amax, jmax = _limits(b, settings)
        name = f"Line {a.name}-{b.name}"
        if b.rho > 0:
            v_end = b.v if b.v is not None else vmax
            if v_end > vmax:
                raise SegmentError(name, f"v = {v_end:g} m/s at {b.name} is above the line's v_max "
                                   f"{vmax:g} m/s", value=v_end, limit=vmax, index=len(segs))
        else:
            v_end = 0.0
        if v_in > vmax * (1 + 1e-12):
            raise SegmentError(name, f"starts at {v_in:g} m/s (the speed of the blend before it), above "
                               f"its v_max {vmax:g} m/s", value=v_in, limit=vmax, index=len(segs))
        try:
            line = geo.Line(cur, end)
        except GeometryError as exc:
            raise PointError(b.name, f"line {a.name}-{b.name}: {exc}", index=j) from None
        add(kind=SegmentKind.LINE, name=name, geometry=line, point=j, v_start=v_in, v_end=v_end,
            v_mid=0.0, v_max=vmax, a_max=amax, j_max=jmax, fixed_speed=b.v is not None or b.rho == 0)
        if b.rho > 0:
            c = pts[j + 1]
            n_out = _unit(c.position - b.position)
            turn = math.atan2(float(np.linalg.norm(geo.cross3(n_in, n_out))), float(n_in @ n_out))
            bname = f"Blend at {b.name}"
            if turn > math.pi - REVERSAL_ANGLE:
                raise PointError(b.name, "the path turns back on itself here; a blend cannot reverse: set "
                                 "rho to 0 to stop and go back", field="rho", value=b.rho, index=j)
            blend: geo.Line | geo.PHBlend
            if turn < STRAIGHT_ANGLE:
                try:
                    blend = geo.Line(end, b.position + b.rho * n_out)
                except GeometryError as exc:
                    raise PointError(b.name, f"blend: {exc}", field="rho", value=b.rho, index=j) from None
            else:
                try:
                    blend = geo.PHBlend.at_corner(b.position, n_in, n_out, b.rho)
                except GeometryError as exc:
                    raise PointError(b.name, f"blend: {exc}", field="rho", value=b.rho, index=j) from None
            v_mid = b.v_blend if b.v_blend is not None else v_end
            if v_mid > vmax * (1 + 1e-12):
                raise SegmentError(bname, f"v_blend = {v_mid:g} m/s is above v_max {vmax:g} m/s",
                                   value=v_mid, limit=vmax, index=len(segs))
            if v_end + v_mid <= 0:
                raise SegmentError(bname, "entry speed and mid speed are both 0: the blend would take "
                                   "forever; give v or v_blend", value=0.0, index=len(segs))
            add(kind=SegmentKind.BLEND, name=bname, geometry=blend, point=j, v_start=v_end, v_end=v_end,
                v_mid=v_mid, v_max=vmax, a_max=amax, j_max=jmax, fixed_speed=b.v_blend is not None)
            cur, v_in = b.position + b.rho * n_out, v_end
        else:
            cur, v_in = b.position, 0.0
        j += 1
    keyframes = tuple(Keyframe(point=i, q4=w[0], q5=w[1]) for i, p in enumerate(pts)
                      if (w := p.orientation) is not None)
    return SegmentPlan(tuple(segs), keyframes, settings, tuple(p.name for p in pts))
