"""shared.joint_move: the TCP motion of a straight line in joint space (FK of the joints, the jerk
through the IK), checked against finite differences of the positions; the sigma limits by hand."""
import math

import numpy as np
import pytest

from shared import kinematics as kin
from shared.config import load_robot
from shared.errors import GeometryError
from shared.joint_move import JointMove, ptp_rates
from shared.segments import geometry_from_dict, geometry_to_dict

ROBOT = load_robot()


def move(a, qa, b, qb) -> JointMove:
    ik = kin.inverse(np.array([a, b]), np.array([qa, qb]), ROBOT)
    return JointMove(ik.q[0], ik.q[1], a, b)


MOVE = move([0.1, -0.1, -1.3], [0.2, 0.1], [-0.2, 0.15, -1.45], [-0.5, -0.2])


def test_the_tcp_derivatives_are_those_of_the_fk_positions():
    """vel, acc, jerk against central differences of the FK positions (independent of the
    analytic chain), along sigma = 3 t^2 - 2 t^3 over 1 s; the ends are the two poses."""
    t = np.linspace(0.0, 1.0, 20001)
    h = t[1] - t[0]
    s, sd, sdd, sddd = 3 * t**2 - 2 * t**3, 6 * t - 6 * t**2, 6 - 12 * t, np.full_like(t, -12.0)
    (pos, vel, acc, jerk), (q45, dq45, ddq45, dddq45), bad = MOVE.motion(s, sd, sdd, sddd, ROBOT)
    assert not bad.any()
    np.testing.assert_allclose(pos[[0, -1]], [MOVE.start, MOVE.end], atol=1e-12)
    inner = slice(5, -5)
    for lower, higher, tol in ((pos, vel, 1e-8), (vel, acc, 1e-7), (acc, jerk, 1e-6)):
        fd = np.gradient(lower, h, axis=0)
        assert np.abs(fd - higher)[inner].max() < tol * max(1.0, np.abs(higher).max())
    # the wrist is on the same line in joint space
    np.testing.assert_allclose(q45, MOVE.q_start[3:] + s[:, None] * MOVE.delta[3:], atol=1e-15)
    np.testing.assert_allclose(dddq45, sddd[:, None] * MOVE.delta[3:], atol=1e-15)


def test_the_joint_samples_end_exactly_at_the_target():
    q = MOVE.joints(np.array([0.0, 0.5, 1.0]))
    assert np.array_equal(q[0], MOVE.q_start) and np.array_equal(q[2], MOVE.q_end)
    np.testing.assert_allclose(q[1], (MOVE.q_start + MOVE.q_end) / 2, atol=1e-15)


def test_the_profile_limits_are_the_tightest_axis_over_its_displacement():
    # A1 alone: 3 rad/s, 20 rad/s^2, 400 rad/s^3 over 0.3 rad
    v, a, j = ptp_rates(np.array([0.3, 0.0, 0.0, 0.0, 0.0]), ROBOT)
    assert (v, a, j) == pytest.approx((10.0, 20 / 0.3, 400 / 0.3), rel=1e-15)
    # q5 alone moves the A5 shaft 19.5 times as far: 78 rad/s of the shaft over 19.5 * 0.1 rad
    v, a, j = ptp_rates(np.array([0.0, 0.0, 0.0, 0.0, 0.1]), ROBOT)
    assert (v, a, j) == pytest.approx((78 / 1.95, 487.5 / 1.95, 9750 / 1.95), rel=1e-12)
    # q4 = -19.5 q5 leaves the shaft still: A4 alone limits
    v, a, j = ptp_rates(np.array([0.0, 0.0, 0.0, -1.95, 0.1]), ROBOT)
    assert (v, a, j) == pytest.approx((5 / 1.95, 30 / 1.95, 600 / 1.95), rel=1e-12)
    assert ptp_rates(np.zeros(5), ROBOT) == (math.inf, math.inf, math.inf)


def test_the_geometry_travels_as_its_plain_form_and_refuses_bad_fields():
    d = geometry_to_dict(MOVE)
    assert d["type"] == "joint" and len(d["q_start"]) == 5
    back = geometry_from_dict(d)
    assert back == MOVE and hash(back) == hash(MOVE) and back != JointMove(MOVE.q_end, MOVE.q_start, MOVE.end,
                                                                          MOVE.start)
    with pytest.raises(GeometryError, match="q_end must be 5 joint angles"):
        JointMove(MOVE.q_start, [0.0, 0.0], MOVE.start, MOVE.end)
    with pytest.raises(GeometryError, match="q_start must be finite"):
        JointMove([math.nan] * 5, MOVE.q_end, MOVE.start, MOVE.end)
    with pytest.raises(GeometryError, match="missing fields"):
        JointMove.from_dict({"q_start": [0.0] * 5})
