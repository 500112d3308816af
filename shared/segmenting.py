"""The segmenting: points + settings -> segments (thesis 3.5.1).  The segmenter stage's work,
and the timescaler's for a streamed run (its online program joins appended points to the
program where it is timed): so in shared, one implementation for both.

Validation rules (each error names the point and field):
- a path needs two points; no blend at the first or last point;
- no two arc flags in a row; an arc's middle point is neither the first nor the last point, and
  carries no blend; the three points of an arc are distinct (the first and last may coincide:
  full circle) and not collinear;
- a blend joins two lines (a PH quintic), or a line and an arc or two arcs (a G2 quintic
  Bezier: shared.geometry.G2Blend), never a reorientation;
- blends on one line or arc must not overlap (rho_a + rho_b < its length; on an arc rho is
  measured along the arc);
- ``v_blend`` and ``p`` (the thesis's relative slow-down, v_mid = (1 - p) v_entry, eq. 3.32)
  exclude each other;
- the orientation (q4 and q5 together) is defined at the first and the last point;
- two consecutive points at the same position are a reorientation: both define the orientation,
  it changes, and neither has a blend;
- ``v_blend`` and ``p`` only where there is a blend; ``v`` only where the path goes on without stopping
  (at a blend), since a line that ends at a corner or at the end stops there;
- a ``ptp`` move (a joint move from the previous point) is not at the first point, does not end
  an arc, starts and ends at rest (no blend at either end: a stop point) and has the
  orientation defined at both ends (its joints are the IK of both poses, which must be in reach).
A collinear corner with a blend is planned as a straight piece of length 2 rho with the quintic
law; a full reversal cannot be blended (error naming the point).
"""
from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from shared import geometry as geo
from shared import kinematics as kin
from shared.config import RobotConfig
from shared.errors import DeltaplanError, GeometryError, PointError, SegmentError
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
    # same[i]: points i and i + 1 at the same position (_same, for every pair at once)
    pos = np.array([(p.x, p.y, p.z) for p in pts], dtype=float)
    same = (np.linalg.norm(np.diff(pos, axis=0), axis=1) < SAME_POINT).tolist()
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
            if same[i - 1] or same[i]:
                raise PointError(b.name, f"the points of arc {a.name}-{b.name}-{c.name} must be distinct",
                                 field="arc", index=i)
    for i in range(1, n):
        a, b = pts[i - 1], pts[i]
        if a.arc and b.arc:
            raise PointError(b.name, f"two arc points in a row ({a.name}, {b.name})", field="arc", index=i)
        if same[i - 1]:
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
        _check_point(p, i)


def _check_point(p: Point, i: int) -> None:
    """The rules of one point (index ``i``) on its own: no blend at an arc point; ``v_blend``
    and ``p`` only at a blend and not both; ``v`` only where the path goes on."""
    if p.arc and p.rho > 0:
        raise PointError(p.name, "no blend at an arc point", field="rho", value=p.rho, index=i)
    if p.v_blend is not None and p.p is not None:
        raise PointError(p.name, "give v_blend (the blend's middle speed) or p (its relative slow-down), "
                         "not both", field="p", value=p.p, index=i)
    if p.p is not None and p.rho == 0:
        raise PointError(p.name, "p is the relative slow-down of a blend, but this point has no blend "
                         "(rho = 0)", field="p", value=p.p, index=i)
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


def _end_speed(p: Point, vmax: float, name: str, index: int) -> float:
    """The speed a line or arc ends at into the blend at ``p``: its ``v``, blank: ``vmax``."""
    v_end = p.v if p.v is not None else vmax
    if v_end > vmax:
        raise SegmentError(name, f"v = {v_end:g} m/s at {p.name} is above the {name.split()[0].lower()}'s "
                           f"v_max {vmax:g} m/s", value=v_end, limit=vmax, index=index)
    return v_end


def _check_start_speed(v_in: float, vmax: float, name: str, index: int) -> None:
    if v_in > vmax * (1 + 1e-12):
        raise SegmentError(name, f"starts at {v_in:g} m/s (the speed of the blend before it), above "
                           f"its v_max {vmax:g} m/s", value=v_in, limit=vmax, index=index)


def mid_speed(p: Point, v_entry: float) -> float:
    """The middle speed of the blend at ``p`` [m/s] entered at ``v_entry``: ``v_blend``; else
    ``(1 - p) v_entry`` with the thesis's relative slow-down p (eq. 3.32, p = (v0 - v_M) / v0);
    else ``v_entry`` (no slow-down)."""
    if p.v_blend is not None:
        return p.v_blend
    if p.p is not None:
        return (1.0 - p.p) * v_entry
    return v_entry


def _blend_fields(b: Point, j: int, blend: geo.PathPrimitive, v_end: float, vmax: float, amax: float,
                  jmax: float, index: int) -> dict[str, Any]:
    """The fields of the blend segment at point ``b`` (index ``j``), entered at ``v_end``."""
    bname = f"Blend at {b.name}"
    v_mid = mid_speed(b, v_end)
    if v_mid > vmax * (1 + 1e-12):
        raise SegmentError(bname, f"v_blend = {v_mid:g} m/s is above v_max {vmax:g} m/s",
                           value=v_mid, limit=vmax, index=index)
    if v_end + v_mid <= 0:
        raise SegmentError(bname, "entry speed and mid speed are both 0: the blend would take "
                           "forever; give v or v_blend", value=0.0, index=index)
    return dict(kind=SegmentKind.BLEND, name=bname, geometry=blend, point=j, v_start=v_end, v_end=v_end,
                v_mid=v_mid, v_max=vmax, a_max=amax, j_max=jmax,
                fixed_speed=b.v_blend is not None or b.p is not None,
                slow_down=b.p if b.v_blend is None else None)


def _arc_piece(pts: tuple[Point, ...], k: int) -> geo.Arc:
    """The arc from point k through k + 1 to k + 2, cut by the blends at its ends (rho along
    the arc); PointError naming the point for bad geometry or blends that do not fit."""
    a, b, c = pts[k], pts[k + 1], pts[k + 2]
    try:
        arc = geo.Arc.through(a.position, b.position, c.position)
    except GeometryError as exc:
        raise PointError(b.name, f"arc {a.name}-{b.name}-{c.name}: {exc}", field="arc", index=k + 1) from None
    rho_a = a.rho if k > 0 else 0.0
    rho_c = c.rho if k + 2 < len(pts) - 1 else 0.0
    if rho_a == 0 and rho_c == 0:
        return arc
    if rho_a + rho_c >= arc.length - SAME_POINT:
        if rho_a > 0 and rho_c > 0:
            msg = (f"the blends at {a.name} and {c.name} overlap on arc {a.name}-{b.name}-{c.name}: "
                   f"{rho_a:g} + {rho_c:g} m >= {arc.length:.6g} m along the arc; make the radii smaller")
        else:
            msg = (f"blend radius {max(rho_a, rho_c):g} m reaches past the end of arc {a.name}-{b.name}-{c.name} "
                   f"({arc.length:.6g} m along the arc)")
        bad, i = (c, k + 2) if rho_c > 0 else (a, k)
        raise PointError(bad.name, msg, field="rho", value=bad.rho, index=i)
    return arc.part(rho_a, arc.length - rho_c)


def _cut_piece(pts: tuple[Point, ...], k: int) -> geo.Line | geo.Arc:
    """The piece leaving point k (a line to k + 1, or the arc through k + 1 when it is an arc
    point) cut by the blends at its ends: the same numbers as the segment built for it."""
    if pts[k + 1].arc:
        return _arc_piece(pts, k)
    a, b = pts[k], pts[k + 1]
    length = float(np.linalg.norm(b.position - a.position))
    if a.rho + b.rho >= length - SAME_POINT:
        if a.rho > 0 and b.rho > 0:
            msg = (f"the blends at {a.name} and {b.name} overlap on line {a.name}-{b.name}: "
                   f"{a.rho:g} + {b.rho:g} m >= {length:.6g} m; make the radii smaller")
        else:
            msg = f"blend radius {a.rho:g} m reaches past the end of line {a.name}-{b.name} ({length:.6g} m)"
        raise PointError(a.name, msg, field="rho", value=a.rho, index=k)
    n = _unit(b.position - a.position)
    return geo.Line(a.position + a.rho * n, b.position - b.rho * n)


def _g2_blend(arriving: geo.Line | geo.Arc, leaving: geo.Line | geo.Arc, b: Point, j: int) -> geo.G2Blend:
    try:
        return geo.G2Blend.joining(arriving, leaving, b.position, b.rho)
    except GeometryError as exc:
        raise PointError(b.name, f"blend: {exc}", field="rho", value=b.rho, index=j) from None


def check_limits(points: PointTable, settings: PlanSettings, limits: PlanLimits = PLAN_LIMITS) -> None:
    """RunTooLargeError before any work for a request larger than a run may be (:mod:`shared.limits`):
    too many points, or a path whose duration is surely above ``max_samples`` samples.  The
    bound, per leg between two points (the leg's limits: the arriving point's overrides, else
    ``settings``, resolved): a line from rest to rest (no blend at either end) at least
    :func:`shared.limits.min_time` of its length; a line with a blend at an end at least its
    length less the blend radii over v_max; an arc (its middle point and the next) over at least
    its two chords less the blend radii at its ends (from rest to rest where it has none);
    blends and reorientations at least nothing.  Call after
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
    # cut by the blends at its ends (rho along the arc, so the chords less the radii stay below)
    arc_in, arc_out = rho_in[first], rho[first + 2]
    length[first] = np.maximum(leg[first] + leg[first + 1] - arc_in - arc_out, 0.0)
    stops[first] = (arc_in == 0) & (arc_out == 0)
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


def _prepare(points: PointTable, settings: PlanSettings, robot: RobotConfig,
             limits: PlanLimits) -> tuple[PlanSettings, RobotConfig, tuple[Point, ...]]:
    """What every point needs before a segment is built (the whole program, up front): the
    settings resolved (a limit not given takes the points file's limits line, then the robot's;
    above the robot's is refused), the robot of the tool and the session's axes, the points in
    the base frame with their tool-axis directions as q4 / q5, the robot's limits at every
    point, the rules of :func:`validate` and the limits of a run (:func:`check_limits`)."""
    settings = settings.with_file_limits(points.limits).resolve(robot)
    robot = robot.with_tool(settings.tool)     # the points are the TCP of this tool (shared/tools.py)
    robot = settings.axes_of(robot)            # the session's axis limits (at most the robot's)
    points = in_base(points)                   # work-object frames: every position in the base frame
    points = orient(points, robot)             # tool-axis directions: q4 / q5
    check_robot_limits(points, robot)          # and a point's, or the file's limits line
    check_points(len(points), leaves_speeds_blank(points.points), limits)
    validate(points)
    check_limits(points, settings, limits)
    return settings, robot, points.points


def _keyframes(pts: tuple[Point, ...]) -> tuple[Keyframe, ...]:
    return tuple(Keyframe(point=i, q4=w[0], q5=w[1]) for i, p in enumerate(pts) if (w := p.orientation) is not None)


def build_segments(points: PointTable, settings: PlanSettings, robot: RobotConfig,
                   limits: PlanLimits = PLAN_LIMITS) -> SegmentPlan:
    """Validate the points, check the limits of a run (:func:`check_limits` with ``limits``,
    before any work) and build the segments (lines, arcs, blends, reorientations).

    Speeds: a line ends at its point's ``v`` (blank: the line's v_max) when a blend follows,
    else at rest; a blend keeps its entry speed at both ends and passes its middle at
    ``v_blend`` (blank: the entry speed, no slow-down); arcs run from rest to rest.
    """
    settings, robot, pts = _prepare(points, settings, robot, limits)
    return SegmentPlan(tuple(_segments(pts, settings, robot)), _keyframes(pts), settings,
                       tuple(p.name for p in pts))


class LazySegmentPlan:
    """The segment plan of a program built as far as it is asked for (a streamed run: the
    windowed planner asks only as far as its look-ahead; docs/planning.md, "Windows"): what
    :func:`lazy_segments` checked up front, and the segments one by one.  ``settings``,
    ``keyframes`` and ``point_names`` are the :class:`SegmentPlan`'s; ``count`` its number of
    segments (:func:`segment_count`); ``blank_speeds`` whether the planner chooses the speeds
    (``services.timescaler.planning.chooses_speeds`` of the plan, from the points:
    :func:`shared.limits.leaves_speeds_blank`).  :meth:`segment` gives segment k, equal to
    ``build_segments(...).segments[k]``, building those before it not yet built and
    forgetting all but the two before it (the memory is a few segments, not the program's);
    :meth:`whole` the whole plan.  Not thread safe."""

    def __init__(self, settings: PlanSettings, robot: RobotConfig, pts: tuple[Point, ...]) -> None:
        self.settings = settings
        self.keyframes = _keyframes(pts)
        self.point_names = tuple(p.name for p in pts)
        self.count = segment_count(pts)
        self.blank_speeds = leaves_speeds_blank(pts)
        self._robot, self._pts = robot, pts
        self._source = _segments(pts, settings, robot)
        self._held: dict[int, Segment] = {}
        self._built = 0                     # segments built so far
        self._failed: DeltaplanError | None = None

    @property
    def built(self) -> int:
        """Segments built so far (what the look-ahead cost)."""
        return self._built

    @property
    def held(self) -> int:
        """Segments held now (at most three: the one asked last and the two before it)."""
        return len(self._held)

    def segment(self, k: int) -> Segment:
        """Segment ``k`` (0 <= k < count; never more than two before the last asked: IndexError),
        built now if it is not yet; SegmentError / PointError for the first one that cannot be
        built (and again at every later call)."""
        if not 0 <= k < self.count:
            raise IndexError(f"segment {k} of {self.count}")
        if k in self._held:
            return self._held[k]
        if k < self._built:
            raise IndexError(f"segment {k} is forgotten (segments from {min(self._held, default=self._built)} "
                             "are held)")
        if self._failed is not None:
            raise self._failed
        try:
            while self._built <= k:
                seg = next(self._source, None)
                if seg is None:             # segment_count and the segments disagree: a bug
                    raise RuntimeError(f"the points made {self._built} segments, not {self.count}")
                self._held[seg.index] = seg
                self._built += 1
        except DeltaplanError as exc:
            self._failed = exc
            raise
        for old in [i for i in self._held if i < k - 2]:
            del self._held[old]
        return self._held[k]

    def whole(self) -> SegmentPlan:
        """Every segment, built anew from the points (the plan :func:`build_segments` makes)."""
        return SegmentPlan(tuple(_segments(self._pts, self.settings, self._robot)), self.keyframes, self.settings,
                           self.point_names)


def lazy_segments(points: PointTable, settings: PlanSettings, robot: RobotConfig,
                  limits: PlanLimits = PLAN_LIMITS) -> LazySegmentPlan:
    """:func:`build_segments` with the segments built as they are asked for: every check of
    the points up front (the settings and the robot's limits, the rules of :func:`validate`, the
    limits of a run: before anything moves), the geometry and the speeds of each segment (a
    blend's fit, a v above v_max, a ptp end out of reach) when the planner's look-ahead reaches
    it (a stop point before it, at the latest)."""
    settings, robot, pts = _prepare(points, settings, robot, limits)
    check_reach(pts, robot)
    return LazySegmentPlan(settings, robot, pts)


def check_reach(pts: tuple[Point, ...], robot: RobotConfig) -> None:
    """PointError naming the first point the path stops at (rho = 0; not an arc's middle point)
    with its wrist given whose pose is out of the robot's reach or singular: the trajectory is at
    that pose there, so its check would refuse it; one IK of all of them at once, before
    anything moves (``robot`` the tool's and the session's, :func:`_prepare`'s; ``pts`` in the
    base frame)."""
    at = [i for i, p in enumerate(pts) if p.rho == 0 and not p.arc and p.orientation is not None]
    if not at:
        return
    pos = np.array([pts[i].position for i in at])
    q45 = np.array([pts[i].orientation for i in at], dtype=float)
    ik = kin.inverse(pos, q45, robot, strict=False)
    bad = np.flatnonzero(~np.asarray(ik.ok))
    if bad.size:
        k = int(bad[0])
        i = at[k]
        p = pts[i]
        what = "out of the robot's reach" if ik.unreachable[k] else "singular"
        raise PointError(p.name, f"the pose at the end of {_move_to(pts, i)} (the path stops here, the wrist as "
                         f"given) is {what}", field="x", value=p.x, index=i)


def _move_to(pts: tuple[Point, ...], i: int) -> str:
    """The move that ends at point ``i`` as a segment names it (lowercase), for messages."""
    p = pts[i]
    if i == 0:
        return f"nothing: the start point {p.name}"
    a = pts[i - 1]
    if i >= 2 and a.arc:
        return f"arc {pts[i - 2].name}-{a.name}-{p.name}"
    if p.move == MoveKind.PTP:
        return f"ptp move {a.name}-{p.name}"
    if _same(a, p):
        return f"the reorientation at {p.name}"
    return f"line {a.name}-{p.name}"


def segment_count(pts: tuple[Point, ...]) -> int:
    """How many segments :func:`build_segments` makes of the valid points ``pts``, without
    building them: one a leg between two points, less one an arc (it takes two legs), and one
    more a blend (a point with rho > 0; :func:`validate` keeps blends off the ends, the arcs'
    middle points, reorientations and ptp moves)."""
    return len(pts) - 1 - sum(1 for p in pts if p.arc) + sum(1 for p in pts if p.rho > 0)


def _segments(pts: tuple[Point, ...], settings: PlanSettings, robot: RobotConfig) -> Iterator[Segment]:
    """The segments of the valid points ``pts`` (:func:`_prepare`'s) in path order, each built
    when it is asked for (SegmentError / PointError for the first one that cannot be)."""
    n = len(pts)
    count = 0

    def make(**kw: Any) -> Segment:
        nonlocal count
        seg = Segment(index=count, **kw)
        count += 1
        return seg

    cur = pts[0].position
    v_in = 0.0
    j = 1
    while j < n:
        a, b = pts[j - 1], pts[j]
        if b.move == MoveKind.PTP:
            vmax, amax, jmax = _limits(b, settings)
            yield make(kind=SegmentKind.PTP, name=f"PTP {a.name}-{b.name}", geometry=_joint_move(a, b, j, robot),
                point=j, v_start=0.0, v_end=0.0, v_mid=0.0, v_max=vmax, a_max=amax, j_max=jmax)
            cur, v_in = b.position, 0.0
            j += 1
            continue
        if _same(a, b):
            vmax, amax, jmax = _limits(b, settings)
            yield make(kind=SegmentKind.REORIENT, name=f"Reorientation at {b.name}", geometry=None, point=j,
                v_start=0.0, v_end=0.0, v_mid=0.0, v_max=vmax, a_max=amax, j_max=jmax,
                position=tuple(float(x) for x in b.position), q_from=(a.q4, a.q5), q_to=(b.q4, b.q5))
            j += 1
            continue
        if b.arc:
            c = pts[j + 1]
            arc = _arc_piece(pts, j - 1)
            vmax, amax, jmax = _limits(c, settings)
            name = f"Arc {a.name}-{b.name}-{c.name}"
            if (a.rho == 0 or j - 1 == 0) and c.rho == 0:     # from rest to rest
                yield make(kind=SegmentKind.ARC, name=name, geometry=arc, point=j + 1,
                    v_start=0.0, v_end=0.0, v_mid=0.0, v_max=vmax, a_max=amax, j_max=jmax)
                cur, v_in = c.position, 0.0
                j += 2
                continue
            v_end = _end_speed(c, vmax, name, count) if c.rho > 0 else 0.0
            _check_start_speed(v_in, vmax, name, count)
            yield make(kind=SegmentKind.ARC, name=name, geometry=arc, point=j + 1, v_start=v_in, v_end=v_end,
                v_mid=0.0, v_max=vmax, a_max=amax, j_max=jmax, fixed_speed=c.v is not None or c.rho == 0)
            if c.rho > 0:
                nxt = _cut_piece(pts, j + 1)
                g2 = _g2_blend(arc, nxt, c, j + 1)
                yield make(**_blend_fields(c, j + 1, g2, v_end, vmax, amax, jmax, count))
                cur, v_in = nxt.start, v_end
            else:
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
        v_end = _end_speed(b, vmax, name, count) if b.rho > 0 else 0.0
        _check_start_speed(v_in, vmax, name, count)
        try:
            line = geo.Line(cur, end)
        except GeometryError as exc:
            raise PointError(b.name, f"line {a.name}-{b.name}: {exc}", index=j) from None
        yield make(kind=SegmentKind.LINE, name=name, geometry=line, point=j, v_start=v_in, v_end=v_end,
            v_mid=0.0, v_max=vmax, a_max=amax, j_max=jmax, fixed_speed=b.v is not None or b.rho == 0)
        if b.rho > 0 and pts[j + 1].arc:                  # a line into an arc: the G2 blend
            nxt = _cut_piece(pts, j)
            blend_g2 = _g2_blend(line, nxt, b, j)
            yield make(**_blend_fields(b, j, blend_g2, v_end, vmax, amax, jmax, count))
            cur, v_in = nxt.start, v_end
        elif b.rho > 0:
            c = pts[j + 1]
            n_out = _unit(c.position - b.position)
            turn = math.atan2(float(np.linalg.norm(geo.cross3(n_in, n_out))), float(n_in @ n_out))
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
            yield make(**_blend_fields(b, j, blend, v_end, vmax, amax, jmax, count))
            cur, v_in = b.position + b.rho * n_out, v_end
        else:
            cur, v_in = b.position, 0.0
        j += 1
