"""The order of violations (root cause first) and the unreachable stretch, on their own."""
import dataclasses

import numpy as np
import pytest

from shared.checks import Cause, by_cause, cause_of, pose_problems, unreachable_stretches
from shared.config import load_robot
from shared.report import Violation

from tests.conftest import example

ROBOT = load_robot()


def _v(check, t, axis="a1"):
    return Violation(check=check, segment="S", segment_index=0, sample=0, t=t, axis=axis, value=1.0, limit=0.5,
                     message=f"{check} at {t}")


def test_causes_order_reach_work_zone_positions_then_derivatives():
    vs = [_v("joint_jerk", 0.1), _v("tcp_velocity", 0.05), _v("joint_position", 0.3), _v("workzone", 0.9, "E"),
          _v("not_evaluated", 0.2, "joints"), _v("singular", 0.0, "tcp"), _v("reach", 0.4, "tcp"),
          _v("joint_velocity", 0.1)]
    got = [(v.check, v.t) for v in by_cause(vs)]
    assert got == [("reach", 0.4), ("singular", 0.0), ("not_evaluated", 0.2), ("workzone", 0.9),
                   ("joint_position", 0.3), ("tcp_velocity", 0.05), ("joint_jerk", 0.1), ("joint_velocity", 0.1)]
    assert cause_of("tcp_jerk") is Cause.DERIVATIVE and cause_of("reach") is Cause.REACH


def test_the_stretch_takes_in_the_rate_runs_that_touch_it_and_no_others():
    n = 40
    t = np.arange(n) * 1e-3
    seg = np.zeros(n, dtype=int)
    seg[20:] = 1
    bad = np.zeros(n, dtype=bool)
    bad[15:22] = True                                       # out of reach
    vel = np.zeros(n)
    vel[11:15] = 10.0                                       # over A1's 3 rad/s, touching the stretch
    vel[22:24] = np.nan                                     # what an IK gives out of reach is not a rate
    vel[30:32] = 10.0                                       # over, but apart from it: a cause of its own
    acc = np.zeros(n)
    acc[22:26] = 25.0                                       # A2 over 20 rad/s^2 right after it
    zero = np.zeros(n)
    cols = {"joint_velocity": [vel, zero, zero, zero, zero], "joint_acceleration": [zero, acc, zero, zero, zero]}
    mask, out = unreachable_stretches(bad, cols, ROBOT, seg, t, ["Line A-B", "Line B-C"])
    assert np.flatnonzero(mask).tolist() == list(range(11, 26))
    (v,) = out
    assert (v.check, v.sample, v.segment, v.axis, v.limit) == ("not_evaluated", 11, "Line A-B", "joints", 0.0)
    assert v.value == pytest.approx(t[25] - t[11])
    assert v.message == ("A1, A2 velocity and acceleration not evaluated over the unreachable stretch "
                         "t = 0.011-0.025 s (Line A-B, Line B-C)")


def test_a_stretch_with_no_rate_over_its_limit_still_says_the_joints_are_not_evaluated():
    n = 10
    bad = np.zeros(n, dtype=bool)
    bad[3:5] = True
    zero = np.zeros(n)
    mask, (v,) = unreachable_stretches(bad, {"joint_velocity": [zero] * 5}, ROBOT, np.zeros(n, dtype=int),
                                       np.arange(n) * 1e-3, ["Line A-B"])
    assert mask.tolist() == bad.tolist()
    assert v.message.startswith("the joint values not evaluated over the unreachable stretch t = 0.003-0.004 s")


def test_pose_problems_name_each_rule():
    ok = np.array([False, True, True, True])
    e = np.array([[0, 0, -1.0], [0, 0, -1.0], [0, 0, -1.30], [0, 0, -1.0]])     # the conveyor is below -1.25
    q = np.zeros((4, 5))
    q[3, 1] = 1.3                                                            # A2 above 1.2 rad
    got = {w: m.tolist() for m, w in pose_problems(ok, e, q, ROBOT) if m.any()}
    assert got == {"the pose is out of reach": [True, False, False, False],
                   "point E enters the blocked zone 'conveyor'": [False, False, True, False],
                   "A2 leaves its position range": [False, False, False, True]}


def test_the_machine_map_made_beside_the_checks_is_the_map_of_the_joints(monkeypatch):
    """check computes the machine map in the worker thread while the limit checks run: m and dm
    are the machine map of the returned joints bit for bit, and check run from the worker
    itself (inline, no worker of its own) returns the same joints and report."""
    from shared import machine, worker
    from shared.points import read_points
    from shared.segmenting import build_segments
    from shared.settings import PlanSettings
    from shared.trajectory_check import check

    from services.timescaler.core import time_scale
    monkeypatch.setattr(worker, "ENABLED", True)          # whatever the machine's load
    segs = build_segments(read_points(example("pick_and_place.csv")),
                          PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4), ROBOT)
    task = time_scale(segs, ROBOT)
    joint, report = check(task, ROBOT)
    m, dm = machine.to_machine(joint.q, ROBOT, dq=joint.dq)
    assert np.array_equal(joint.m, m) and np.array_equal(joint.dm, dm)
    fut = worker.beside(check, task, ROBOT)
    assert fut is not None
    joint2, report2 = fut.result(timeout=120)
    for name in ("q", "dq", "ddq", "dddq", "m", "dm", "e"):
        assert np.array_equal(getattr(joint2, name), getattr(joint, name)), name
    assert dataclasses.replace(report2, stamp_ns=report.stamp_ns) == report      # made at another time


def test_the_joint_bands_are_the_robot_files_limits():
    """Typed from shared/robots/rl5_1450.toml: A5's rates of the shaft, its position of q5."""
    from shared.checks import joint_limit_band
    lo, hi = joint_limit_band(ROBOT, "joint_position")
    assert lo.tolist() == [-1.0, -1.0, -1.0, -6.283185307179586, -1.5707963267948966]
    assert hi.tolist() == [1.2, 1.2, 1.2, 6.283185307179586, 1.5707963267948966]
    for check, limits in (("joint_velocity", [3, 3, 3, 5, 78]), ("joint_acceleration", [20, 20, 20, 30, 487.5]),
                          ("joint_jerk", [400, 400, 400, 600, 9750])):
        lo, hi = joint_limit_band(ROBOT, check)
        assert hi.tolist() == limits and lo.tolist() == [-x for x in limits]
    with pytest.raises(ValueError, match="tcp_jerk"):
        joint_limit_band(ROBOT, "tcp_jerk")


def test_the_tcp_limit_table_is_what_the_check_compares():
    """Each segment's v / a / j; with --path-limits a and j of the robot (10, 200); and a TCP
    violation's limit is its segment's entry."""
    from shared.points import read_points
    from shared.settings import PlanSettings
    from shared.trajectory_check import tcp_limit_table

    from deltaplan.pipeline import plan_points
    points = read_points(example("arc_and_wrist.csv"))
    for path_limits, a, j in ((False, 0.5, 2.0), (True, 10.0, 200.0)):
        result = plan_points(points, ROBOT, PlanSettings(v_max=0.1, a_max=0.5, j_max=2.0, strict=True,
                                                         path_limits=path_limits))
        table = tcp_limit_table(result.task, ROBOT)
        assert table.shape == (len(result.task.segments), 3)
        assert table[:, 0].tolist() == [s.v_max for s in result.task.segments]
        assert set(table[:, 1]) == {a} and set(table[:, 2]) == {j}
        column = {"tcp_velocity": 0, "tcp_acceleration": 1, "tcp_jerk": 2}
        tcp = [v for v in result.report.violations if v.check in column]
        assert tcp or path_limits
        for v in tcp:
            assert v.limit == table[v.segment_index, column[v.check]]
