"""Plan settings (shared.settings): a session's axis limits, at most the robot's, bound the plan."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from shared.codec import NonFiniteError
from shared.config import load_robot
from shared.errors import InputError, LimitError
from shared.points import read_points
from shared.settings import AXIS_LIMITS, PlanSettings
from shared.trajectory_check import check

from tests.conftest import example

ROBOT = load_robot()
FAST = dict(v_max=0.5, a_max=2.0, j_max=20.0)


@pytest.mark.parametrize("values", [[1.0, 1.0, 0.0, 1.0, 1.0], [1.0, -2.0, 1.0, 1.0, 1.0], [1.0, True, 1.0, 1.0, 1.0],
                                    "fast", 3.0])
def test_an_axis_limit_is_a_list_of_positive_numbers_or_nulls(values):
    with pytest.raises(InputError) as info:
        PlanSettings(axis_a_max=values)
    assert info.value.column == "axis_a_max" and "a list of positive numbers or nulls (A1..A5" in str(info.value)
    assert PlanSettings(axis_a_max=[1, None, 2, None, None]).axis_a_max == [1.0, None, 2.0, None, None]
    with pytest.raises(NonFiniteError):                  # the records' rule names the NaN or inf
        PlanSettings(axis_a_max=[1.0, 1.0, float("inf"), 1.0, 1.0])


@pytest.mark.parametrize("count", [4, 6])
def test_an_axis_limit_gives_one_value_per_axis_of_the_robot(count):
    settings = PlanSettings(axis_v_max=[1.0] * count)
    with pytest.raises(InputError) as info:
        settings.resolve(ROBOT)
    assert info.value.column == "axis_v_max"
    assert f"the 5 axes A1..A5 (null: the robot's), got {count}" in str(info.value)


def test_an_axis_limit_above_the_robots_is_a_limit_error_naming_the_axis_and_the_robot_file():
    above = ROBOT.axes[1].velocity * 1.5
    settings = PlanSettings(axis_v_max=[None, above, None, None, None])
    for refuse in (lambda: settings.check_robot(ROBOT, label=str), lambda: settings.resolve(ROBOT),
                   lambda: settings.axes_of(ROBOT)):
        with pytest.raises(LimitError) as info:
            refuse()
        e = info.value
        assert (e.field, e.value, e.limit, e.robot_field) == ("axis_v_max", above, ROBOT.axes[1].velocity,
                                                              "axes.a2.velocity")
        assert str(e) == (f"axis_v_max A2 {above:g} rad/s is above the robot's limit {ROBOT.axes[1].velocity:g} rad/s "
                          "(axes.a2.velocity in rl5_1450.toml)")
    # the robot's own value is allowed
    own = [a.jerk for a in ROBOT.axes]
    assert PlanSettings(axis_j_max=own).axes_of(ROBOT).axes == ROBOT.axes


def test_axes_of_lowers_only_the_axes_given():
    assert PlanSettings().axes_of(ROBOT) is ROBOT
    got = PlanSettings(axis_v_max=[0.5, None, None, None, 10.0], axis_a_max=[None, 2.0, None, None, None],
                       axis_j_max=[None, None, 30.0, None, None]).axes_of(ROBOT)
    assert [(a.velocity, a.acceleration, a.jerk) for a in got.axes] == [
        (0.5, ROBOT.axes[0].acceleration, ROBOT.axes[0].jerk), (ROBOT.axes[1].velocity, 2.0, ROBOT.axes[1].jerk),
        (ROBOT.axes[2].velocity, ROBOT.axes[2].acceleration, 30.0),
        (ROBOT.axes[3].velocity, ROBOT.axes[3].acceleration, ROBOT.axes[3].jerk),
        (10.0, ROBOT.axes[4].acceleration, ROBOT.axes[4].jerk)]
    assert [a.position for a in got.axes] == [a.position for a in ROBOT.axes]
    assert (got.tcp, got.geometry, got.name) == (ROBOT.tcp, ROBOT.geometry, ROBOT.name)


def test_a_plan_keeps_a_sessions_lower_axis_limits_and_the_kinematics_check_holds_it_to_them():
    """pick_and_place at 0.5 m/s drives the arm joints to ~0.74 rad/s; with the session's 0.4
    rad/s the planner slows down so every arm joint stays below it, the Task carries the limits,
    and the kinematics check of the faster plan against them reports the joint velocity."""
    from deltaplan.pipeline import plan
    points = read_points(example("pick_and_place.csv"))
    base = plan(points, ROBOT, PlanSettings(**FAST))
    assert base.report.ok and float(np.abs(base.joint.dq[:, :3]).max()) > 0.6
    low = [0.4, 0.4, 0.4, None, None]
    slow = plan(points, ROBOT, PlanSettings(**FAST, axis_v_max=low))
    assert slow.report.ok and slow.task.axis_v_max == low
    assert float(np.abs(slow.joint.dq[:, :3]).max()) <= 0.4 * (1 + 1e-9)
    assert slow.task.duration > base.task.duration
    # the faster plan, checked against the session's limits: violations of joint_velocity
    _, report = check(replace(base.task, axis_v_max=low), ROBOT)
    assert not report.ok and {v.check for v in report.violations} == {"joint_velocity"}
    assert all(v.limit == 0.4 for v in report.violations)
    # a task asking for more than the robot's is refused, never checked against it
    with pytest.raises(LimitError):
        check(replace(base.task, axis_a_max=[100.0] * 5), ROBOT)


def test_the_axis_limits_cross_the_bus_in_the_request_the_segments_and_the_task():
    from shared.plan_messages import PlanRequest, Segments
    from shared.registry import decode

    from deltaplan.pipeline import plan
    env = dict(run="20260101T000000000Z-axes01", robot="rl5-1450", source="test")
    points = read_points(example("pick_and_place.csv"))
    settings = PlanSettings(**FAST, axis_v_max=[0.4, 0.4, 0.4, None, None], axis_j_max=[None] * 4 + [5000.0])
    req = PlanRequest.from_msgpack(PlanRequest.of(points, settings, **env).to_msgpack())
    assert req.settings == settings
    res = plan(points, ROBOT, settings)
    back = Segments.from_msgpack(Segments.of(res.plan).with_envelope(**env).to_msgpack()).segment_plan()
    assert all(getattr(back.settings, n) == getattr(settings, n) for n in AXIS_LIMITS)
    task = decode(res.task.with_envelope(**env).to_msgpack())
    assert (task.axis_v_max, task.axis_a_max, task.axis_j_max) == (settings.axis_v_max, None, settings.axis_j_max)
