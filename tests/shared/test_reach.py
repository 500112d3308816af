"""reach_fix: the point to move and how far, against the geometry worked out by hand."""
import math

import pytest

from shared.config import load_robot
from shared.points import parse_points
from shared.reach import ReachFix, reach_fix
from shared.settings import PlanSettings

from deltaplan.pipeline import plan_points
from tests.conftest import example

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)


def test_a_point_below_the_conveyor_is_moved_up_by_its_depth():
    # E is h4 + r5 cos q5 above the TCP (q5 = 0) and may not go below the conveyor's top at
    # z_E = -1.25 m: the TCP's z at least -1.25 - h4 - r5
    table = parse_points("name,x,y,z,q4,q5\nA,0,0,-1.40,0,0\nB,0,0,-1.55,0,0\n")
    res = plan_points(table, ROBOT, THESIS)
    assert res.report.violations[0].check == "workzone"
    fix = reach_fix(table, res.task, res.report, ROBOT)
    edge = -1.25 - ROBOT.geometry.h4 - ROBOT.geometry.r5_tcp * math.cos(0.0)
    assert (fix.point, fix.axis, fix.direction, fix.on_point) == ("B", "z", 1, True)
    assert fix.distance == pytest.approx(edge - (-1.55), abs=2e-5) and fix.bound == pytest.approx(edge, abs=2e-5)
    assert fix.hint() == (f"move point B: its z is {edge + 1.55:.3f} m below the reachable zone (z at least "
                          f"{edge:.3f} m there; beyond it point E enters the blocked zone 'conveyor')")


def test_a_feasible_plan_and_a_rate_limit_have_no_fix():
    table = parse_points("name,x,y,z,q4,q5\nA,0,0,-1.40,0,0\nB,0.1,0,-1.40,0,0\n")
    res = plan_points(table, ROBOT, THESIS)
    assert res.report.ok and reach_fix(table, res.task, res.report, ROBOT) is None
    # the pick-and-place at the robot's own limits: joint rates over their limits (today), no reach
    from shared.points import read_points
    table = read_points(example("pick_and_place.csv"))
    fast = plan_points(table, ROBOT, PlanSettings(v_max=1.5, a_max=10, j_max=200))
    assert all(v.check.startswith(("joint_jerk", "joint_acc", "joint_vel", "tcp_")) for v in fast.report.violations)
    assert reach_fix(table, fast.task, fast.report, ROBOT) is None


def test_the_hint_for_a_path_that_leaves_between_points_names_the_pose():
    fix = ReachFix("B", 1, "x", -1, 0.12, 0.43, "the pose is out of reach", False, (0.55, 0.0, -1.3))
    assert fix.hint() == ("move point B or its neighbours: the path near it, at (0.5500, 0.0000, -1.3000) m, has "
                          "its x 0.120 m beyond the reachable zone on the +x side (x at most 0.430 m there; beyond "
                          "it the pose is out of reach)")
