"""The trajectory and report types are the messages (shared.trajectory, shared.joint_trajectory,
shared.report): their construction checks hold in process as on decoding, and the enums keep
the wire strings."""
from __future__ import annotations

import re
from dataclasses import replace

import msgpack
import numpy as np
import pytest

from shared.config import load_robot
from shared.joint_trajectory import JointTrajectory
from shared.plan_messages import Joint, Task
from shared.plan_messages import Report as ReportMessage
from shared.points import read_points
from shared.registry import decode
from shared.report import CheckName, Report, Violation
from shared.settings import PlanSettings
from shared.trajectory import Adjustment, LimitsMeaning, SegmentInfo, TcpTrajectory

from deltaplan.pipeline import plan_points
from tests.conftest import REPO

ROBOT = load_robot()


@pytest.fixture(scope="module")
def planned():
    return plan_points(read_points(REPO / "examples" / "pick_and_place.csv"), ROBOT,
                       PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4))


def test_one_declaration_each():
    assert Task is TcpTrajectory and Joint is JointTrajectory and ReportMessage is Report
    assert (Task.SCHEMA, Joint.SCHEMA, Report.SCHEMA) == ("deltaplan.Task/2", "deltaplan.Joint/1",
                                                           "deltaplan.Report/2")
    assert not (REPO / "services" / "timescaler" / "wire.py").exists()
    assert not (REPO / "services" / "kinematics" / "wire.py").exists()


@pytest.mark.parametrize("change, words", [
    (dict(cycle=0.0), "Task.cycle: must be positive, got 0.0"),
    (dict(cycle=-1e-3), "Task.cycle: must be positive"),
    (dict(duration=-1.0), "Task.duration: must be non-negative, got -1.0"),
    (dict(time_optimal_bound=-0.5), "Task.time_optimal_bound: must be non-negative"),
    (dict(segments=[]), "Task.segment: indices 0..4 are not all in the segment table of 0"),
    (dict(limits="both"), "limits: expected one of"),
    (dict(strict=1), "strict: expected bool"),
])
def test_a_bad_trajectory_is_refused_in_process_naming_the_field(planned, change, words):
    with pytest.raises(TypeError, match=re.escape(words)):
        replace(planned.task, **change)


def test_the_records_check_their_own_fields(planned):
    row = planned.task.segments[0]
    with pytest.raises(TypeError, match="SegmentInfo.index: must be non-negative, got -1"):
        replace(row, index=-1)
    adj = Adjustment(segment="A", segment_index=0, quantity="v", given=1.0, used=0.5, reason="r", message="m")
    with pytest.raises(TypeError, match="Adjustment.segment_index: must be non-negative"):
        replace(adj, segment_index=-2)
    v = Violation(check="tcp_jerk", segment="A", segment_index=0, sample=3, t=0.1, axis="tcp", value=2.0,
                  limit=1.0, message="m")
    assert v.check is CheckName.TCP_JERK                       # the string becomes the member
    with pytest.raises(TypeError, match="Violation.check: expected one of"):
        replace(v, check="vibes")
    with pytest.raises(TypeError, match="Violation.sample: must be non-negative"):
        replace(v, sample=-1)
    with pytest.raises(TypeError, match="Report.bound_ratio: must be positive or None"):
        replace(planned.report, bound_ratio=-1.0)
    assert isinstance(row, SegmentInfo) and row.to_dict() == row.to_plain()


def test_the_planner_makes_the_types_and_the_bus_carries_them_bit_for_bit(planned):
    for msg in (planned.task, planned.joint, planned.report):
        back = decode(msg.with_envelope(robot=ROBOT.name, run="r1").to_msgpack())
        assert type(back) is type(msg) and back == msg.with_envelope(robot=ROBOT.name, run="r1")
    assert planned.report.robot == ROBOT.name and planned.task.limits is LimitsMeaning.VECTOR
    assert np.array_equal(decode(planned.joint.with_envelope(robot=ROBOT.name).to_msgpack()).m, planned.joint.m)


def test_every_check_the_planner_names_is_a_check_name_and_travels_as_its_string():
    bad = plan_points(read_points(REPO / "tests" / "data" / "out_of_reach.csv"), ROBOT, PlanSettings())
    assert bad.report.violations and all(isinstance(v.check, CheckName) for v in bad.report.violations)
    raw = msgpack.unpackb(bad.report.to_msgpack())
    assert all(type(v["check"]) is str for v in raw["violations"])
    assert [v["check"] for v in bad.report.to_dict()["violations"]] == [str(v.check) for v in bad.report.violations]
    assert {str(c) for c in CheckName} == {"reach", "singular", "not_evaluated", "workzone", "joint_position",
                                           "joint_velocity", "joint_acceleration", "joint_jerk", "tcp_velocity",
                                           "tcp_acceleration", "tcp_jerk", "strict"}
    doc = (REPO / "docs" / "messages.md").read_text()
    assert all(f"`{c}`" in doc for c in CheckName)              # docs/messages.md lists each one
