"""The planning loop (services.timescaler.planning): the check is passed in, the timescaler's
core imports no other stage, the adjustments travel in the Task and the Report and are refused
when malformed."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import msgpack
import pytest

from shared.codec import pack
from shared.config import load_robot
from shared.plan_messages import Task
from shared.points import parse_points, read_points
from shared.report import Report
from shared.settings import PlanSettings
from shared.trajectory import LimitsMeaning
from shared.trajectory_check import check

from services.segmenter.core import build_segments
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
