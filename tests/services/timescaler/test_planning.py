"""The planning loop (services.timescaler.planning): the check is passed in, the timescaler's
core imports no other stage, the adjustments travel in the Task and the Report and are refused
when malformed."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import pytest

from shared.codec import DecodeError
from shared.config import load_robot
from shared.errors import InputError
from shared.points import parse_points, read_points
from shared.report import Report
from shared.settings import PlanSettings

from services.kinematics.core import check
from services.kinematics.wire import report_from_message, report_message
from services.segmenter.core import build_segments
from services.timescaler.planning import plan_segments
from services.timescaler.wire import task_from_message, task_message
from tests.conftest import REPO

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
    planned = plan_segments(build_segments(read_points("examples/pick_and_place.csv"), THESIS, ROBOT), ROBOT,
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
    msg = task_message(planned.task)
    back = task_from_message(msg)
    assert back.adjustments == planned.task.adjustments and back.limits == "vector" and not back.strict
    rep = report_from_message(report_message(planned.report).with_envelope(robot=ROBOT.name))
    assert rep.adjustments == planned.report.adjustments
    path = plan_segments(build_segments(parse_points(ARC), replace(THESIS, path_limits=True), ROBOT), ROBOT, check)
    assert task_from_message(task_message(path.task)).limits == "path"
    # an older Task / Report without them reads as no adjustments, the vector meaning
    old = planned.report.to_dict()
    del old["adjustments"], old["limits"]
    assert Report.from_dict(old).adjustments == () and Report.from_dict(old).limits == "vector"


@pytest.mark.parametrize("extra, words", [
    ({"adjustments": "x"}, "extra.adjustments: must be a list"),
    ({"adjustments": [{"segment": "A"}]}, "adjustment: missing field"),
    ({"adjustments": [{"segment": "A", "segment_index": 0, "quantity": "v", "given": "fast", "used": 1.0,
                       "reason": "r", "message": "m"}]}, "adjustment: bad given"),
    ({"limits": "sideways"}, "extra.limits: must be one of vector, path"),
    ({"strict": 1}, "extra.strict: must be a bool"),
])
def test_a_malformed_task_extra_is_refused(extra, words):
    planned = plan_segments(build_segments(parse_points(ARC), THESIS, ROBOT), ROBOT, check)
    msg = task_message(planned.task)
    bad = replace(msg, extra={**msg.extra, **extra})
    with pytest.raises(DecodeError, match=words):
        task_from_message(bad)


def test_a_malformed_report_limits_is_refused():
    planned = plan_segments(build_segments(parse_points(ARC), THESIS, ROBOT), ROBOT, check)
    with pytest.raises(InputError, match="report: bad limits"):
        Report.from_dict({**planned.report.to_dict(), "limits": "both"})
    with pytest.raises(InputError, match="adjustment: bad segment_index"):
        Report.from_dict({**planned.report.to_dict(),
                          "adjustments": [{**planned.report.adjustments[0].to_dict(), "segment_index": -1}]})
