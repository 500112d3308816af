"""shared.approach: the approach move from the current joints to a program's first sample is a
planned joint move that starts at the current joints and ends on the program's first sample."""
import numpy as np
import pytest

from shared.approach import CURRENT, START, approach_points
from shared.config import load_robot
from shared.errors import InputError
from shared.points import MoveKind, read_points
from shared.segments import SegmentKind
from shared.settings import PlanSettings

from deltaplan.pipeline import plan
from tests.conftest import example

ROBOT = load_robot()


@pytest.fixture(scope="module")
def program():
    pts = read_points(example("pick_and_place.csv"))
    return plan(pts, ROBOT, PlanSettings().with_file_limits(pts.limits))


def test_the_approach_starts_at_the_current_joints_and_ends_on_the_programs_first_sample(program):
    first = program.joint.q[0]
    current = first + np.array([0.2, -0.15, 0.1, 0.6, 0.1])
    table = approach_points(current, first, ROBOT)
    assert [p.name for p in table.points] == [CURRENT, START] and table.points[1].move == MoveKind.PTP
    r = plan(table, ROBOT, PlanSettings())
    assert r.report.ok and [s.kind for s in r.task.segments] == [SegmentKind.PTP]
    np.testing.assert_allclose(r.joint.q[0], current, atol=1e-9)
    np.testing.assert_allclose(r.joint.q[-1], first, atol=1e-9)
    np.testing.assert_allclose(r.task.pos[-1], program.task.pos[0], atol=1e-12)
    np.testing.assert_allclose(r.task.q45[-1], program.task.q45[0], atol=1e-15)
    assert np.abs(r.joint.dq[[0, -1]]).max() < 1e-12          # from rest to rest


def test_no_approach_at_the_target_and_bad_joints_are_refused_by_name(program):
    first = program.joint.q[0]
    assert approach_points(first + 1e-12, first, ROBOT) is None
    with pytest.raises(InputError, match="approach: the current joints must be 5 finite numbers"):
        approach_points([0.0, 0.0, np.nan, 0.0, 0.0], first, ROBOT)
    with pytest.raises(InputError, match="approach: the first joints must be 5 finite numbers"):
        approach_points(first, [0.0] * 4, ROBOT)
    with pytest.raises(InputError, match=r"approach: the current joints \[3.0, 3.0, 3.0, 0.0, 0.0\] rad are "
                       r"singular, out of reach or not the planner's \(elbow-out\) pose"):
        approach_points([3.0, 3.0, 3.0, 0.0, 0.0], first, ROBOT)
