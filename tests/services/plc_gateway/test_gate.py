"""The gate (services/plc_gateway/gate.py) against hand-made trajectories: sums of sines whose
derivatives are known in closed form, so the truth does not come from the planner.

A smooth trajectory inside its limits passes, however it is drawn; one sample stepped beyond
what the acceleration limit allows fails and the refusal's finite-difference stencil holds the
stepped sample; lying columns, machine coordinates and a far first sample are refused by name."""
from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.config import load_robot
from shared.joint_trajectory import JointTrajectory
from shared.kinematics import axis_space
from shared.machine import to_machine

from services.plc_gateway.gate import (
    GATE_TOL,
    GateCode,
    agreement_tolerance,
    derived_slack,
    start_problem,
    trajectory_problem,
)

ROBOT = load_robot()
DT = ROBOT.cycle
LIMITS = (ROBOT.velocity_max, ROBOT.acceleration_max, ROBOT.jerk_max)


def sines(n: int, amp: np.ndarray, omega: np.ndarray, phase: np.ndarray, fill: float = 0.9) -> JointTrajectory:
    """q_j(t) = c_j + A_j sin(w_j t + p_j) on n samples, the amplitudes scaled down so that every
    axis-space derivative (A5 on its shaft) stays within ``fill`` of its limit and q within
    the middle 80 % of the box; the columns are the exact derivatives, m and dm their map."""
    lo, hi = ROBOT.position_min, ROBOT.position_max
    c = 0.5 * (lo + hi)
    amp = np.minimum(amp, 0.4 * (hi - lo))
    t = np.arange(n) * DT
    arg = omega * t[:, None] + phase

    def cols(a):
        return (c + a * np.sin(arg), a * omega * np.cos(arg), -a * omega ** 2 * np.sin(arg),
                -a * omega ** 3 * np.cos(arg))

    # the bound of each axis-space derivative, |A_j w_j^r| (the shaft: |c4 A4 w4^r| + |g5 A5 w5^r|)
    probe = np.diag(np.ones(5))
    gain = np.abs(axis_space(probe, ROBOT))               # (5, 5): row i = joint i's weight per axis
    worst = 1.0
    for r, lim in enumerate(LIMITS, start=1):
        peak = gain.T @ (amp * omega ** r)                 # (5,) per axis
        worst = max(worst, float(np.max(peak / (fill * lim))))
    q, dq, ddq, dddq = cols(amp / worst)
    m, dm = to_machine(q, ROBOT, dq)
    return JointTrajectory(t=t, segment=np.zeros(n, dtype=np.int64), q=q, dq=dq, ddq=ddq, dddq=dddq,
                           m=m, dm=dm, e=np.zeros((n, 3)))


def stepped(joint: JointTrajectory, s: int, j: int, delta_axis: float) -> JointTrajectory:
    """The attack: samples s.. of joint j moved so that axis j jumps by ``delta_axis`` between
    samples s-1 and s; the derivative columns keep their values, m follows q."""
    q = joint.q.copy()
    dq = delta_axis / ROBOT.drives.gear_a5 if j == 4 else delta_axis
    q[s:, j] += dq
    m, _ = to_machine(q, ROBOT)
    return replace(joint, q=q, m=m)


smooth = st.tuples(
    st.integers(200, 3000),
    st.lists(st.floats(0.0, 2.0), min_size=5, max_size=5),
    st.lists(st.floats(0.2, 40.0), min_size=5, max_size=5),
    st.lists(st.floats(0.0, 6.3), min_size=5, max_size=5))


def _make(params) -> JointTrajectory:
    n, amp, omega, phase = params
    return sines(n, np.array(amp), np.array(omega), np.array(phase))


@settings(max_examples=60, deadline=None)
@given(smooth)
def test_a_smooth_trajectory_inside_its_limits_passes(params):
    assert trajectory_problem(_make(params), ROBOT, DT) is None


@settings(max_examples=60, deadline=None)
@given(smooth, st.integers(0, 4), st.floats(0.05, 0.95), st.floats(2.5, 1e3), st.sampled_from([-1.0, 1.0]))
def test_any_single_sample_step_beyond_the_acceleration_limit_fails_naming_the_sample(params, j, where, size,
                                                                                        sign):
    joint = _make(params)
    n = len(joint.t)
    s = 3 + int(where * (n - 6))
    delta = sign * size * ROBOT.acceleration_max[j] * DT ** 2     # second difference: size x the limit
    err = trajectory_problem(stepped(joint, s, j, delta), ROBOT, DT)
    assert err is not None
    # the derived acceleration breaks its limit, the stated velocity no longer agrees with
    # the first difference, a big step is beyond the machine step: whichever comes first names it
    assert err.check.startswith(("derived_", "agreement_", "machine_step")), str(err)
    assert err.first <= s <= err.last, (s, str(err))
    assert re.search(rf"\bsamples? {err.first}\b", str(err)), str(err)


def test_the_attack_of_the_issue_is_refused_on_its_acceleration():
    """q of A1 steps 2 mrad every 50 samples (2000 rad/s^2 against 20); the columns do not change."""
    joint = sines(2000, np.array([0.1, 0.1, 0.1, 0.2, 0.1]), np.array([1.0, 1.3, 0.7, 0.5, 0.9]), np.zeros(5))
    q = joint.q.copy()
    q[:, 0] += 2e-3 * (np.arange(2000) // 50)
    forged = replace(joint, q=q, m=to_machine(q, ROBOT)[0])
    err = trajectory_problem(forged, ROBOT, DT)
    assert err is not None and err.check == "derived_acceleration" and err.axis == "a1"
    assert any(k % 50 == 0 for k in range(err.first, err.last + 1))   # the worst of the steps
    assert abs(err.value) == pytest.approx(2000.0, rel=0.01)
    assert "A1 acceleration" in str(err) and "exceeds its limit 20 rad/s^2" in str(err)


def test_a_step_within_the_acceleration_limit_is_still_caught_by_the_jerk():
    joint = sines(500, np.full(5, 0.01), np.full(5, 1.0), np.zeros(5))
    delta = 0.5 * ROBOT.acceleration_max[1] * DT ** 2                  # 10 urad on A2
    err = trajectory_problem(stepped(joint, 200, 1, delta), ROBOT, DT)
    assert err is not None and err.check in ("derived_jerk", "agreement_velocity") and err.axis == "a2"
    assert err.first <= 200 <= err.last


@pytest.mark.parametrize("column, check", [("dq", "agreement_velocity"), ("ddq", "agreement_acceleration")])
def test_a_column_that_does_not_belong_to_q_is_refused(column, check):
    joint = sines(400, np.full(5, 0.2), np.full(5, 3.0), np.zeros(5), fill=0.3)
    x = getattr(joint, column).copy()
    tol = agreement_tolerance(ROBOT, DT)[check.replace("agreement", "joint")]
    x[150, 2] += 3 * tol[2]                                             # still inside the limit
    if column == "dq":
        forged = replace(joint, dq=x, dm=to_machine(joint.q, ROBOT, x)[1])
    else:
        forged = replace(joint, **{column: x})
    err = trajectory_problem(forged, ROBOT, DT)
    assert err is not None and err.code == GateCode.inconsistent.value and err.check == check, str(err)
    assert err.axis == "a3" and err.first <= 150 <= err.last
    assert "do not belong to q" in str(err)


def test_the_tolerances_are_the_documented_bounds():
    j = ROBOT.jerk_max
    tol = agreement_tolerance(ROBOT, DT)
    assert np.allclose(tol["joint_velocity"], 2 * j * DT ** 2 / 12)
    assert np.allclose(tol["joint_acceleration"], 2 * j * DT / 3)
    assert set(tol) == {"joint_velocity", "joint_acceleration"}
    slack = derived_slack(ROBOT, DT)
    assert np.allclose(slack["joint_velocity"], ROBOT.acceleration_max * DT / 2)
    assert np.allclose(slack["joint_acceleration"], j * DT / 2)
    assert GATE_TOL == 1e-6


def test_machine_coordinates_that_lie_are_refused():
    joint = sines(300, np.full(5, 0.1), np.full(5, 2.0), np.zeros(5))
    m = joint.m.copy()
    m[120:, 3] += 0.5                     # half a motor degree on A4, q untouched
    err = trajectory_problem(replace(joint, m=m), ROBOT, DT)
    assert err is not None and err.code == "inconsistent" and err.check == "machine_position"
    assert err.axis == "a4" and err.first == 120 and "machine position m4" in str(err)


def test_a_joint_outside_the_box_is_refused():
    joint = sines(300, np.full(5, 0.1), np.full(5, 2.0), np.zeros(5))
    q = joint.q + np.array([0.0, 0.0, 3.0, 0.0, 0.0])     # q3 beyond 1.2 rad, a constant offset
    err = trajectory_problem(replace(joint, q=q, m=to_machine(q, ROBOT)[0]), ROBOT, DT)
    assert err is not None and err.check == "position" and err.axis == "a3"
    assert "outside the robot's range" in str(err)


def test_the_first_sample_must_be_where_the_robot_is():
    first = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    assert start_problem(first, first + 0.04, ROBOT, 0.05) is None
    actual = first.copy()
    actual[1] -= 12.5
    err = start_problem(first, actual, ROBOT, 0.05)
    assert err is not None and err.code == "start" and err.axis == "a2"
    assert err.value == pytest.approx(12.5)
    assert "A2 is 12.5 deg away" in str(err) and "tolerance 0.05 deg" in str(err)
    bad = start_problem(first, np.full(5, np.nan), ROBOT, 0.05)
    assert bad is not None and "no valid actual position" in str(bad)
