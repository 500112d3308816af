"""plan_problem: the gateway's last gate before the PLC, in process (no bus, no PLC)."""
from dataclasses import replace

import numpy as np
import pytest

from shared.config import TcpLimits, load_robot
from shared.points import read_points
from shared.settings import PlanSettings

from deltaplan.pipeline import plan_points
from services.plc_gateway.cache import RunEntry, plan_problem
from tests.conftest import DATA, example

ROBOT = load_robot()
POINTS = read_points(example("pick_and_place.csv"))


@pytest.fixture(scope="module")
def good():
    res = plan_points(POINTS, ROBOT, PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4))
    assert res.report.ok
    return res


@pytest.fixture(scope="module")
def too_fast():
    """Joint limits broken: planned for a robot whose TCP limits are raised (the same joints), as
    limits above the robot's own are refused; --strict keeps the given values (without it the
    planner lowers them until every limit holds)."""
    fast = replace(ROBOT, tcp=TcpLimits(velocity=3.0, acceleration=60.0, jerk=3000.0))
    res = plan_points(POINTS, fast, PlanSettings(v_max=3.0, a_max=60.0, j_max=3000.0, strict=True))
    assert not res.report.ok
    return res


@pytest.fixture(scope="module")
def out_of_reach():
    """B out of reach: infeasible whatever the planner does about speeds."""
    res = plan_points(read_points(str(DATA / "out_of_reach.csv")), ROBOT, PlanSettings())
    assert not res.report.ok and res.report.violations[0].check == "reach"
    return res


def test_a_feasible_plan_passes(good):
    assert plan_problem(RunEntry("r", joint=good.joint, report=good.report), ROBOT) is None


def test_a_report_with_violations_is_refused(too_fast, out_of_reach):
    code, line = plan_problem(RunEntry("r", joint=too_fast.joint, report=too_fast.report), ROBOT)
    assert code == "limits" and line.startswith("the plan breaks")
    code, line = plan_problem(RunEntry("r", joint=out_of_reach.joint, report=out_of_reach.report), ROBOT)
    assert code == "limits" and "out of the robot's reach" in line   # the root cause, first


def test_a_forged_ok_report_does_not_let_a_too_fast_trajectory_through(too_fast):
    forged = replace(too_fast.report, ok=True, violations=(), violation_count=0)
    code, line = plan_problem(RunEntry("r", joint=too_fast.joint, report=forged), ROBOT)
    assert code == "limits" and "although the report says ok" in line
    assert line.startswith("A") and " exceeds its limit " in line


def test_machine_coordinates_that_are_not_the_joints_are_refused(good):
    m = good.joint.m.copy()
    m[1234, 2] += 1e-3                       # a thousandth of a degree on A3
    code, line = plan_problem(RunEntry("r", joint=replace(good.joint, m=m), report=good.report), ROBOT)
    assert code == "inconsistent" and "machine position m3" in line and "sample 1234" in line
    dm = good.joint.dm.copy()
    dm[7, 4] += 1e-3
    code, line = plan_problem(RunEntry("r", joint=replace(good.joint, dm=dm), report=good.report), ROBOT)
    assert code == "inconsistent" and "machine velocity m5" in line and "sample 7" in line


def test_the_gate_is_looser_than_the_stage_by_rounding_only(good):
    """A1 moving at its velocity limit times (1 + GATE_TOL / 2) passes; at (1 + 10 GATE_TOL), not.
    The trajectory is consistent (q a ramp, dq its slope), so only the limit decides."""
    from shared.machine import to_machine

    from services.plc_gateway.gate import GATE_TOL
    lim = ROBOT.velocity_max[0]
    n = 200
    t = np.arange(n) * ROBOT.cycle
    for factor, refused in ((1 + GATE_TOL / 2, False), (1 + 10 * GATE_TOL, True)):
        q = np.zeros((n, 5))
        q[:, 0] = -0.1 + lim * factor * t
        dq = np.zeros((n, 5))
        dq[:, 0] = lim * factor
        m, dm = to_machine(q, ROBOT, dq)
        joint = replace(good.joint, t=t, segment=np.zeros(n, dtype=np.int64), q=q, dq=dq, ddq=np.zeros((n, 5)),
                        dddq=np.zeros((n, 5)), m=m, dm=dm, e=np.zeros((n, 3)))
        report = replace(good.report, samples=n)
        problem = plan_problem(RunEntry("r", joint=joint, report=report), ROBOT)
        assert (problem is not None) == refused, problem
        if refused:
            assert problem[0] == "limits" and "A1 velocity" in problem[1], problem
