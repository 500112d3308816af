"""The plan's files and its summary lines (shared/plan_files.py)."""
from __future__ import annotations

import dataclasses
import json

from shared.config import load_robot
from shared.envelope import encode
from shared.plan_files import peaks_line, summary, write_plan
from shared.points import read_points
from shared.registry import decode
from shared.report import Peak, Report
from shared.settings import PlanSettings

from deltaplan.pipeline import plan
from tests.conftest import example

ROBOT = load_robot()
RESULT = plan(read_points(example("pick_and_place.csv")), ROBOT, PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4))


def test_the_peaks_line_gives_the_tcp_peaks_and_the_arms_share():
    p = RESULT.report.peaks
    line = peaks_line(RESULT.report)
    assert line == (f"peaks: TCP {p['tcp_velocity'].value:.4g} m/s, {p['tcp_acceleration'].value:.4g} m/s^2, "
                    f"{p['tcp_jerk'].value:.4g} m/s^3; arm joints at "
                    f"{max(p[f'a{i}_velocity'].ratio for i in (1, 2, 3)) * 100:.1f} % of their velocity limit")
    assert abs(p["tcp_velocity"].value - 0.05) < 1e-6          # the thesis's v_max is reached on the lines
    assert line in summary(RESULT.report)


def test_a_report_with_only_some_peaks_gets_a_summary_of_those():
    """A Report from the bus need not carry every quantity: the summary names what it has (it
    used to raise KeyError on a forged report missing one)."""
    only = dataclasses.replace(RESULT.report, peaks={"tcp_jerk": Peak(value=0.3, limit=0.4, ratio=0.75, t=1.0)})
    assert peaks_line(only) == "peaks: TCP 0.3 m/s^3"
    arms = dataclasses.replace(RESULT.report, peaks={"a2_velocity": Peak(value=1.0, limit=4.0, ratio=0.25, t=1.0)})
    assert peaks_line(arms) == "peaks: arm joints at 25.0 % of their velocity limit"
    none = dataclasses.replace(RESULT.report, peaks={})
    assert peaks_line(none) is None
    assert not any(line.startswith("peaks") for line in summary(none))


def test_report_json_keeps_the_peaks_map_form(tmp_path):
    write_plan(tmp_path, RESULT.task, RESULT.joint, RESULT.report)
    peaks = json.loads((tmp_path / "report.json").read_text())["peaks"]
    assert set(peaks) == set(RESULT.report.peaks)
    assert peaks["tcp_velocity"] == {"value": RESULT.report.peaks["tcp_velocity"].value,
                                     "limit": RESULT.report.peaks["tcp_velocity"].limit,
                                     "ratio": RESULT.report.peaks["tcp_velocity"].ratio,
                                     "t": RESULT.report.peaks["tcp_velocity"].t}



def test_the_wire_form_decodes_to_the_same_typed_peaks():
    again = decode(encode(RESULT.report))
    assert isinstance(again, Report)
    assert again.peaks == RESULT.report.peaks
    assert all(isinstance(p, Peak) for p in again.peaks.values())
