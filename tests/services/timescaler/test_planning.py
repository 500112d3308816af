"""The planning loop (services.timescaler.planning): the check is passed in, the timescaler's
core imports no other stage, the adjustments travel in the Task and the Report and are refused
when malformed."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import msgpack
import numpy as np
import pytest

from shared.codec import pack
from shared.config import load_robot
from shared.plan_messages import Task
from shared.points import parse_points, read_points
from shared.report import Report
from shared.segmenting import build_segments
from shared.settings import PlanSettings
from shared.trajectory import LimitsMeaning
from shared.trajectory_check import check

from services.timescaler.planning import plan_segments
from tests.conftest import REPO, example

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
ARC = "name,x,y,z,rho,arc,q4,q5\nA,0.05,0,-1.4,0,0,0,0\nB,0,0.05,-1.4,0,1,,\nC,-0.05,0,-1.4,0,0,0,0\n"


def test_the_timescaler_core_imports_no_other_stage():
    code = ("import sys; import services.timescaler.planning, services.timescaler.fastest, "
            "services.timescaler.core, services.timescaler.bound; "
            "print(sorted(m for m in sys.modules if m.startswith('services.') "
            "and not m.startswith('services.timescaler')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


class CountingCheck:
    """The kinematics stage's check, counting its calls (the real one does the work)."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, task, robot):
        self.calls += 1
        return check(task, robot)


def test_the_loop_uses_the_check_it_is_given():
    thesis = CountingCheck()
    planned = plan_segments(build_segments(read_points(example("pick_and_place.csv")), THESIS, ROBOT), ROBOT,
                            thesis)
    assert thesis.calls == 1 and planned.report.ok          # the given values keep every limit
    arc = CountingCheck()
    planned = plan_segments(build_segments(parse_points(ARC), THESIS, ROBOT), ROBOT, arc)
    assert arc.calls >= 2 and planned.report.ok and planned.report.adjustments
    # the report is what the check makes of the trajectory handed on (as the kinematics service)
    again = check(planned.task, ROBOT)[1]
    assert again.to_dict() == planned.report.to_dict()


def test_adjustments_and_limits_travel_in_task_and_report():
    planned = plan_segments(build_segments(parse_points(ARC), THESIS, ROBOT), ROBOT, check)
    back = Task.from_msgpack(planned.task.with_envelope(robot=ROBOT.name).to_msgpack())
    assert back.adjustments == planned.task.adjustments and back.limits is LimitsMeaning.VECTOR and not back.strict
    rep = Report.from_msgpack(planned.report.to_msgpack())
    assert rep.adjustments == planned.report.adjustments and rep.adjustments
    path = plan_segments(build_segments(parse_points(ARC), replace(THESIS, path_limits=True), ROBOT), ROBOT, check)
    assert Task.from_msgpack(path.task.with_envelope(robot=ROBOT.name).to_msgpack()).limits == "path"
    # a Task / Report without them (they have defaults) reads as no adjustments, the vector meaning
    for msg, cls in ((planned.task.with_envelope(robot=ROBOT.name), Task), (planned.report, Report)):
        raw = msgpack.unpackb(msg.to_msgpack())
        del raw["adjustments"], raw["limits"]
        old = cls.from_msgpack(pack(raw))
        assert old.adjustments == [] and old.limits is LimitsMeaning.VECTOR


def test_the_limits_meaning_is_an_enum_with_the_wire_strings():
    assert [str(m) for m in LimitsMeaning] == ["vector", "path"]
    assert LimitsMeaning("path") is LimitsMeaning.PATH
    planned = plan_segments(build_segments(parse_points(ARC), THESIS, ROBOT), ROBOT, check)
    raw = msgpack.unpackb(planned.report.to_msgpack())
    assert type(raw["limits"]) is str and raw["limits"] == "vector"
    assert planned.report.to_dict()["limits"] == "vector"
    with pytest.raises(TypeError, match=r"limits: expected one of \[.vector., .path.\], got .both."):
        replace(planned.task, limits="both")


# ------------------------------------------------------------------ blends with arcs (issue 16, item 4)
LINE_ARC = ("name,x,y,z,rho,arc,q4,q5,v,v_blend,p\nA,-0.05,0,-1.4,0,0,0,0,,,\nB,0.1,0,-1.4,0.03,0,,,,,\n"
            "C,0.15,0.05,-1.42,0,1,,,,,\nD,0.1,0.1,-1.44,0,0,20,5,,,\n")
ARC_LINE = ("name,x,y,z,rho,arc,q4,q5,v,v_blend,p\nA,0.1,0.1,-1.4,0,0,0,0,,,\nB,0.15,0.05,-1.4,0,1,,,,,\n"
            "C,0.1,0,-1.4,0.02,0,,,0.08,,0.25\nD,0.1,-0.1,-1.35,0,0,0,0,,,\n")
ARC_ARC = ("name,x,y,z,rho,arc,q4,q5,v,v_blend,p\nA,0,0,-1.4,0,0,0,0,,,\nB,0.04,0.04,-1.4,0,1,,,,,\n"
           "C,0.08,0,-1.4,0.015,0,,,,,\nD,0.12,0.01,-1.38,0,1,,,,,\nE,0.15,0,-1.4,0,0,0,0,,,\n")


@pytest.mark.parametrize("rows", [LINE_ARC, ARC_LINE, ARC_ARC], ids=["line-arc", "arc-line", "arc-arc"])
def test_blends_with_arcs_are_c2_across_every_merge_and_keep_every_limit(rows):
    """The planned samples alone (finite differences of the positions, not the planner's
    derivative columns) keep the TCP speed, acceleration and jerk and every axis limit: a jump
    of velocity or acceleration at a merge would show as a third difference of order
    jump / cycle, far above the jerk limit (the check can fail:
    test_the_finite_difference_check_sees_an_acceleration_jump)."""
    from deltaplan.pipeline import plan
    from tests.limits_check import result_problems
    points = parse_points(rows)
    result = plan(points, ROBOT, PlanSettings(v_max=0.15, a_max=1.0, j_max=10.0))
    kinds = [s.kind.value for s in result.plan.segments]
    assert "blend" in kinds and "arc" in kinds
    assert result.report.ok, [v.message for v in result.report.violations]
    assert not result_problems(result, ROBOT)
    task = result.task
    # the arc next to a blend runs at speed at that end: the merge is not a stop
    for k, seg in enumerate(result.plan.segments):
        if seg.kind == "blend":
            t0 = task.segments[k].t_start
            i = int(np.searchsorted(task.t, t0))
            assert np.linalg.norm(task.vel[i]) > 0.2 * seg.v_start > 0


def test_the_finite_difference_check_sees_an_acceleration_jump():
    """A path that turns from a line onto a circle of 5 cm at 0.1 m/s without a curvature
    transition jumps in acceleration by v^2 / r = 0.2 m/s^2: the third differences at 1 ms see
    200 m/s^3, far above a jerk limit of 10."""
    from tests.limits_check import limit_problems
    dt, v, r = 1e-3, 0.1, 0.05
    t = np.arange(0, 0.4, dt)
    s = v * t
    on_line = s < 0.02
    theta = (s - 0.02) / r
    pos = np.where(on_line[:, None], np.column_stack([s, 0 * s, 0 * s - 1.4]),
                   np.column_stack([0.02 + r * np.sin(theta), r * (1 - np.cos(theta)), 0 * s - 1.4]))
    problems = limit_problems(t, pos, None, ROBOT, v_max=0.15, a_max=1.0, j_max=10.0)
    assert any("jerk" in p for p in problems) and not any("speed" in p for p in problems)


def test_a_relative_slow_down_follows_the_entry_speed_the_planner_chooses():
    """p = 0.4 (thesis 3.32): the blend's middle at (1 - p) of its entry speed, whatever entry the
    planner chooses for the blank v; where a limit needs less, the lowering is an adjustment from
    (1 - p) v_entry."""
    from deltaplan.pipeline import plan
    rows = ("name,x,y,z,rho,arc,q4,q5,v,v_blend,p\nA,0,0,-1.4,0,0,0,0,,,\nB,0.1,0,-1.4,0.02,0,,,,,0.4\n"
            "C,0.1,0.1,-1.4,0,0,0,0,,,\n")
    easy = plan(parse_points(rows), ROBOT, PlanSettings(v_max=0.1, a_max=1.0, j_max=10.0))
    blend = easy.plan.segments[1]
    assert easy.report.ok and blend.v_start == pytest.approx(0.1) and blend.v_mid == pytest.approx(0.06, rel=1e-12)
    fast = plan(parse_points(rows), ROBOT, PlanSettings(v_max=0.5, a_max=1.0, j_max=10.0))
    blend = fast.plan.segments[1]
    assert fast.report.ok and blend.v_start < 0.3                 # the corner needs a lower entry
    assert blend.v_mid <= 0.6 * blend.v_start * (1 + 1e-12)
    lowered = [a for a in fast.task.adjustments if a.quantity == "v_blend"]
    assert all(a.given == pytest.approx(0.6 * blend.v_start, rel=1e-12) for a in lowered)


def _distance_to_segment(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    t = np.clip((q - a) @ (b - a) / float((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(q - (a + t[:, None] * (b - a)), axis=1)


def _distance_to_circle_arc(q: np.ndarray, p0, p1, p2) -> np.ndarray:
    """Distance of q (N, 3) to the arc p0 -> p1 -> p2, from a dense polyline of the circle through
    the three points (its own construction: centre from the perpendicular bisectors)."""
    p0, p1, p2 = (np.asarray(p, dtype=float) for p in (p0, p1, p2))
    n = np.cross(p1 - p0, p2 - p0)
    n /= np.linalg.norm(n)
    # centre c in the plane with |c - p0| = |c - p1| = |c - p2|
    m = np.array([p1 - p0, p2 - p0, n])
    rhs = np.array([(p1 @ p1 - p0 @ p0) / 2, (p2 @ p2 - p0 @ p0) / 2, n @ p0])
    c = np.linalg.solve(m, rhs)
    u = (p0 - c) / np.linalg.norm(p0 - c)
    v = np.cross(n, u)
    sweep = np.arctan2((p2 - c) @ v, (p2 - c) @ u) % (2 * np.pi)
    theta = np.linspace(0.0, sweep, 20001)
    pts = c + np.linalg.norm(p0 - c) * (np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * v)
    from scipy.spatial import cKDTree
    return cKDTree(pts).query(q)[0]


def test_the_line_arc_example_leaves_the_path_by_less_than_each_blend_radius_and_is_c2():
    """examples/line_arc_blends.csv planned: every sample of a blend is within that point's rho of
    the uncut path (the lines and the circles through the given points, rebuilt here), the
    samples next to every merge have no jump of velocity or acceleration (finite differences of
    the positions: a step of the second difference no larger than the jerk limit times the cycle,
    where a curvature jump of 1 / r would make v^2 / r), and the blends meet the circles'
    curvature 1 / 0.05 m."""
    from deltaplan.pipeline import plan
    points = read_points(example("line_arc_blends.csv"))
    res = plan(points, ROBOT, PlanSettings().with_file_limits(points.limits))
    assert res.report.ok
    pts = [p.position for p in points.points]
    t, pos, dt = res.task.t, res.task.pos, res.task.cycle
    pieces = {1: ("line", 0, 1), 3: ("arc", 1, 3), 5: ("arc", 3, 5)}   # the piece arriving at each blend
    for seg, info in zip(res.plan.segments, res.task.segments):
        if seg.kind != "blend":
            continue
        j = seg.point
        inside = pos[(t >= info.t_start) & (t <= info.t_end)]
        arriving = pieces[j]
        d_in = (_distance_to_segment(inside, pts[arriving[1]], pts[arriving[2]]) if arriving[0] == "line"
                else _distance_to_circle_arc(inside, pts[j - 2], pts[j - 1], pts[j]))
        d_out = (_distance_to_circle_arc(inside, pts[j], pts[j + 1], pts[j + 2]) if points.points[j + 1].arc
                 else _distance_to_segment(inside, pts[j], pts[j + 1]))
        assert inside.shape[0] > 10
        assert float(np.minimum(d_in, d_out).max()) <= points.points[j].rho
        ends = seg.geometry.curvature(np.array([0.0, seg.geometry.length]))
        want = [0.0 if not points.points[j - 1].arc else 20.0, 20.0 if points.points[j + 1].arc else 0.0]
        np.testing.assert_allclose(ends, want, atol=1e-6)
    acc = np.diff(pos, n=2, axis=0) / dt ** 2
    step = np.linalg.norm(np.diff(acc, axis=0), axis=1)
    j_max = PlanSettings().with_file_limits(points.limits).j_max
    for info in res.task.segments[1:]:
        i = int(np.searchsorted(t, info.t_start))
        assert float(step[i - 4:i + 2].max()) <= j_max * dt * (1 + 1e-6), info.name
    assert float(np.linalg.norm(np.diff(pos, axis=0), axis=1).max()) / dt <= 0.2 * (1 + 1e-9)


@pytest.mark.parametrize("name", ["pick_and_place.csv", "cuboid_small.csv", "adept_cycle.csv"])
def test_the_laws_the_loop_keeps_sample_its_trajectory_again_bit_for_bit(name):
    """``Planned.laws``: the plan's segments timed with them and sampled at the grid are the
    loop's own trajectory (what the online changes sample at other times)."""
    from services.timescaler import core
    robot = load_robot()
    pts = read_points(example(name))
    settings = PlanSettings().with_file_limits(pts.limits)
    planned = plan_segments(build_segments(pts, settings, robot), settings.resolve(robot).axes_of(robot), check)
    timed = core.time_segments(planned.plan, robot, planned.laws)
    spans = core.wrist_spans(timed, planned.plan, robot) if len(planned.plan.keyframes) > 1 else ()
    out = core.sample_range(timed, spans, planned.task.cycle, 0, planned.task.samples, robot)
    for name_, got in zip(("t", "segment", "pos", "vel", "acc", "jerk", "q45", "dq45", "ddq45", "dddq45"), out):
        assert np.array_equal(got, getattr(planned.task, name_)), name_
