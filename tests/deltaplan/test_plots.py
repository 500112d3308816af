"""The --plot figures read back as matplotlib objects (not pixels): the dashed limit lines sit
at the limits the checks hold (the robot file's numbers, each segment's own), and a report's
violations are dots at their (t, value) with a label, counted in every title."""
import dataclasses
import json

import numpy as np
import pytest

from shared.config import load_robot
from shared.points import read_points
from shared.report import CheckName, Violation
from shared.settings import PlanSettings
from shared.trajectory_check import check

from deltaplan import plots
from deltaplan.cli import main
from deltaplan.pipeline import plan_points
from tests.conftest import example

ROBOT = load_robot()
#: the robot file's limits (shared/robots/rl5_1450.toml), typed here by hand: velocity,
#: acceleration, jerk of a1..a4 and the A5 shaft, and the position ranges of q1..q5
RATES = {"joint_velocity": [3, 3, 3, 5, 78], "joint_acceleration": [20, 20, 20, 30, 487.5],
         "joint_jerk": [400, 400, 400, 600, 9750]}
POSITIONS = [(-1, 1.2)] * 3 + [(-2 * np.pi, 2 * np.pi), (-np.pi / 2, np.pi / 2)]


def _plan(name, **settings):
    points = read_points(example(name))
    return plan_points(points, ROBOT, PlanSettings(**settings).with_file_limits(points.limits))


@pytest.fixture(scope="module")
def pick():
    return _plan("pick_and_place.csv")            # its limits line: v 0.05, a 0.2, j 0.4


@pytest.fixture(scope="module")
def strict():
    """--strict keeps the arc's jerk along the path: the TCP jerk breaks 2 m/s^3."""
    return _plan("arc_and_wrist.csv", v_max=0.1, a_max=0.5, j_max=2.0, strict=True)


@pytest.fixture(scope="module")
def slow_axes():
    """The arc-and-wrist plan checked against the robot with the a1 and A5 shaft velocity limits
    at 80 % of the plan's peaks: a joint_velocity violation on each (A5's of its shaft)."""
    result = _plan("arc_and_wrist.csv", v_max=0.1, a_max=0.5, j_max=2.0)
    axes = list(ROBOT.axes)
    for i, name in ((0, "a1"), (4, "a5")):
        peak = result.report.peaks[f"{name}_velocity"].value
        assert peak > 0
        axes[i] = dataclasses.replace(axes[i], velocity=0.8 * peak)
    robot = dataclasses.replace(ROBOT, axes=tuple(axes))
    joint, report = check(result.task, robot)
    return result.task, joint, report, robot


def _gid(ax, gid):
    return [line for line in ax.lines if line.get_gid() == gid]


def _step_at(line, t):
    """The value of a ``steps-post`` line at the times t."""
    x, y = line.get_xdata(), line.get_ydata()
    return y[np.clip(np.searchsorted(x, t, side="right") - 1, 0, len(y) - 1)]


def test_the_tcp_rows_draw_each_segments_limits_as_dashed_steps(pick, strict):
    fig = plots.tcp_figure(pick.task, pick.report, ROBOT)
    rows = fig.axes
    assert [ax.get_ylabel() for ax in rows] == ["TCP speed [m/s]", "TCP acceleration [m/s^2]",
                                                "TCP jerk [m/s^3]"]
    for ax, limit in zip(rows, (0.05, 0.2, 0.4)):               # the file's limits line
        (line,) = _gid(ax, "limit")
        assert line.get_linestyle() == "--"
        assert np.array_equal(_step_at(line, pick.task.t), np.full(pick.task.samples, limit))
    assert fig.get_suptitle().startswith("TCP speed") and "violation" not in fig.get_suptitle()
    # the arc of the strict plan has its own limits: the steps follow the segments
    fig = plots.tcp_figure(strict.task, strict.report, ROBOT)
    (line,) = _gid(fig.axes[2], "limit")
    want = np.array([s.j_max for s in strict.task.segments])[strict.task.segment]
    assert np.array_equal(_step_at(line, strict.task.t), want)


def test_with_path_limits_the_tcp_acceleration_and_jerk_steps_are_the_robots(pick):
    result = _plan("pick_and_place.csv", path_limits=True)
    fig = plots.tcp_figure(result.task, result.report, ROBOT)
    got = [set(_gid(ax, "limit")[0].get_ydata()) for ax in fig.axes]
    assert got == [{0.05}, {10.0}, {200.0}]                   # the robot file's TCP limits


def test_every_axis_is_drawn_against_its_checked_limits(strict):
    """joints.png draws each axis as a fraction of its band: the dashed lines at -1 and +1 are
    the robot file's limits of every axis (A5's rates of the shaft v5 = q4' + 19.5 q5')."""
    joint = strict.joint
    fig = plots.joints_figure(joint, strict.report, ROBOT)
    rows = fig.axes
    assert len(rows) == 4
    shaft = {"joint_velocity": joint.dq, "joint_acceleration": joint.ddq, "joint_jerk": joint.dddq}
    for ax, (check_name, _field, _label) in zip(rows, plots.JOINT_ROWS):
        (line,) = _gid(ax, "limit")
        assert line.get_linestyle() == "--"
        assert np.array_equal(line.get_ydata(), [-1, -1, np.nan, 1, 1], equal_nan=True)
        curves = [line for line in ax.lines if line.get_gid() is None]
        assert len(curves) == 5
        for i, curve in enumerate(curves):
            y = curve.get_ydata()
            if check_name == "joint_position":
                lo, hi = POSITIONS[i]
                assert np.allclose(lo + (y + 1) / 2 * (hi - lo), joint.q[:, i], rtol=0, atol=1e-12)
            else:
                x = shaft[check_name]
                value = x[:, i] if i < 4 else x[:, 3] + 19.5 * x[:, 4]
                assert np.allclose(y * RATES[check_name][i], value, rtol=1e-12, atol=1e-12)
    words = [t.get_text() for ax in rows for t in ax.texts if t.get_gid() == "limits"]
    assert words[1] == "limits: a1, a2, a3 \u00b13; a4 \u00b15; a5 shaft \u00b178 rad/s"
    assert words[3] == "limits: a1, a2, a3 \u00b1400; a4 \u00b1600; a5 shaft \u00b19750 rad/s^3"


def test_a_joint_violation_is_a_dot_on_its_curve_at_its_t_and_value(slow_axes):
    task, joint, report, robot = slow_axes
    found = [v for v in report.violations if v.check is CheckName.JOINT_VELOCITY]
    assert {v.axis for v in found} == {"a1", "a5"} and not report.ok
    fig = plots.joints_figure(joint, report, robot)
    velocity = fig.axes[1]
    (dots,) = _gid(velocity, "violations")
    limit = {"a1": robot.axes[0].velocity, "a5": robot.axes[4].velocity}
    assert list(dots.get_xdata()) == [v.t for v in found]
    assert np.allclose(dots.get_ydata(), [v.value / limit[v.axis] for v in found], rtol=1e-12)
    curves = [line for line in velocity.lines if line.get_gid() is None]
    for v, y in zip(found, dots.get_ydata()):                 # on the drawn curve: A5's of the shaft
        assert curves[int(v.axis[1]) - 1].get_ydata()[v.sample] == pytest.approx(y, rel=1e-12)
    labels = [t.get_text() for t in velocity.texts if t.get_gid() == "violation-label"]
    assert len(labels) == min(len(found), plots.LABELS)
    assert labels[0] == plots.violation_label(found[0]) and labels[0].startswith(found[0].axis + " ")
    n = report.violation_count
    for f in (fig, plots.tcp_figure(task, report, robot), plots.path_figure(task, report)):
        assert f.get_suptitle().endswith(f": {n} violations")
    assert not _gid(fig.axes[0], "violations") and not _gid(fig.axes[2], "violations")


def test_a_tcp_violation_is_a_dot_at_its_t_and_value(strict):
    report = strict.report
    jerk = [v for v in report.violations if v.check is CheckName.TCP_JERK]
    assert jerk and all(v.value > v.limit == 2.0 for v in jerk)
    fig = plots.tcp_figure(strict.task, report, ROBOT)
    (dots,) = _gid(fig.axes[2], "violations")
    assert list(zip(dots.get_xdata(), dots.get_ydata())) == [(v.t, v.value) for v in jerk]
    (limit,) = _gid(fig.axes[2], "limit")
    assert list(_step_at(limit, np.array([v.t for v in jerk]))) == [v.limit for v in jerk]
    assert not _gid(fig.axes[0], "violations") and not _gid(fig.axes[1], "violations")
    assert fig.get_suptitle().endswith(f": {report.violation_count} violations")
    # the strict ones have no curve: labelled on the path, every violation's sample an x there
    path = plots.path_figure(strict.task, report)
    assert {t.get_text().strip() for t in path.axes[0].texts} == {"strict"}


def _v(check, axis, value, limit):
    return Violation(check=CheckName(check), segment="Line A-B", segment_index=0, sample=3, t=0.003,
                     axis=axis, value=value, limit=limit, message="m")


@pytest.mark.parametrize("violation, panel, label", [
    (_v("joint_velocity", "a2", 3.41, 3.0), ("joints", "joint_velocity", 1), "a2 3.41 > 3"),
    (_v("joint_jerk", "a5", -9800.0, 9750.0), ("joints", "joint_jerk", 4), "a5 -9.8e+03 < -9.75e+03"),
    (_v("joint_position", "a1", -1.05, -1.0), ("joints", "joint_position", 0), "a1 -1.05 < -1"),
    (_v("tcp_velocity", "tcp", 0.121, 0.1), ("tcp", "tcp_velocity", None), "0.121 > 0.1"),
    (_v("workzone", "E in conveyor", 0.002, 0.0), ("path", None, None), "E in conveyor"),
    (_v("not_evaluated", "a3", 1.0, 0.0), ("path", None, None), "not evaluated"),
])
def test_each_check_has_its_panel_and_a_short_label(violation, panel, label):
    assert plots.panel_of(violation) == panel
    assert plots.violation_label(violation) == label


def test_a_refused_plan_still_writes_its_figures(tmp_path, capsys):
    """exit 3, no machine.csv, and the three figures of the plan that breaks the limits."""
    rc = main(["plan", example("arc_and_wrist.csv"), "-o", str(tmp_path), "--v-max", "0.1", "--a-max", "0.5",
               "--j-max", "2", "--strict", "--plot"])
    assert rc == 3
    assert not (tmp_path / "machine.csv").exists()
    for name in ("path.png", "tcp.png", "joints.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "report.json").read_text())["ok"] is False
    assert "joints.png" in capsys.readouterr().out
