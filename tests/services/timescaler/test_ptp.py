"""Joint moves (``ptp``): one normalised S-curve for all five axes.  Its duration against ruckig
(an independent time-optimal planner) for the axis that sets it; the planned moves arrive
together and keep every axis limit by finite differences of the samples; the TCP limits
stretch the profile only where they bind."""
import math

import numpy as np
import pytest
import ruckig
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import kinematics as kin
from shared.config import load_robot
from shared.joint_move import JointMove
from shared.points import parse_points, read_points
from shared.segments import SegmentKind
from shared.settings import PlanSettings

from deltaplan.pipeline import plan
from services.timescaler.ptp import MARGIN, ptp_profile
from tests.conftest import example
from tests.limits_check import limit_problems

ROBOT = load_robot()
LIMITS = [(a.velocity, a.acceleration, a.jerk) for a in ROBOT.axes]   # A5: of the shaft


def ruckig_time(d: float, v: float, a: float, j: float) -> float:
    """ruckig's time-optimal rest-to-rest duration for a single axis moving d under v, a, j."""
    otg, inp, tr = ruckig.Ruckig(1), ruckig.InputParameter(1), ruckig.Trajectory(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [d], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    assert otg.calculate(inp, tr) == ruckig.Result.Working
    return tr.duration


def axis_times(dq: np.ndarray) -> list[float]:
    """Each moving axis's own time-optimal duration (ruckig), in axis space (the A5 shaft)."""
    shaft = ROBOT.drives.coupling_a4 * dq[3] + ROBOT.drives.gear_a5 * dq[4]
    return [ruckig_time(abs(d), *lim) for d, lim in zip([*dq[:4], shaft], LIMITS) if abs(d) > 1e-12]


def profile(dq) -> float:
    q0 = np.array([0.1, 0.2, 0.3, 0.0, 0.0])
    return ptp_profile(JointMove(q0, q0 + np.asarray(dq, dtype=float), [0, 0, -1.3], [0, 0, -1.3]),
                       ROBOT, "m").duration


@pytest.mark.parametrize("dq", [
    [0.8, 0, 0, 0, 0],           # A1 alone, long: cruises at 3 rad/s
    [0, 0.02, 0, 0, 0],          # A2 alone, short: never reaches a_max
    [0, 0, 0, 2.5, 0],           # A4 alone
    [0, 0, 0, 0, 0.4],           # q5 alone: the A5 shaft moves 19.5 times as far
    [0.5, -0.3, 0.2, 0, 0],      # arms only: A1 sets it (the arms share the limits' ratios)
])
def test_the_duration_is_the_slowest_axis_own_time_optimum(dq):
    times = axis_times(np.array(dq, dtype=float))
    assert profile(dq) == pytest.approx(max(times), rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=5, max_size=5).filter(lambda d: max(map(abs, d)) > 1e-3))
def test_no_axis_could_arrive_sooner_alone_and_every_axis_keeps_its_limits(dq):
    """Phase-synchronised: never faster than the slowest axis alone, and on this robot's limits
    (the same jerk / acceleration ratio on every axis) within 1 % of it; its profile is the
    time-optimal one for the tightest of each limit over the axes, so each axis is within its
    own (the one that sets a limit at it)."""
    dq = np.array(dq)
    law = ptp_profile(JointMove(np.zeros(5), dq, [0, 0, -1.3], [0, 0, -1.3]), ROBOT, "m")
    slowest = max(axis_times(dq))
    assert slowest * (1 - 1e-9) <= law.duration <= slowest * 1.01
    t = np.linspace(0.0, law.duration, 4001)
    _, sd, sdd, sddd = law.evaluate(t)
    shaft = ROBOT.drives.coupling_a4 * dq[3] + ROBOT.drives.gear_a5 * dq[4]
    for d, (v, a, j) in zip([*dq[:4], shaft], LIMITS):
        assert np.abs(sd * d).max() <= v * (1 + 1e-12)
        assert np.abs(sdd * d).max() <= a * (1 + 1e-12)
        assert np.abs(sddd * d).max() <= j * (1 + 1e-12)


# --------------------------------------------------------------------------- planned joint moves

def ptp_segments(result):
    return [s for s in result.task.segments if s.kind == SegmentKind.PTP]


def arrivals(result, seg, tol: float = 1e-9) -> tuple[list[int], list[int]]:
    """The sample at which each moving axis leaves its start and the one at which it reaches
    its end (for good), over the segment's samples and the one after them."""
    q = result.joint.q
    idx = np.flatnonzero(result.task.segment == seg.index)
    lo, hi = int(idx[0]) - 1, min(int(idx[-1]) + 1, q.shape[0] - 1)
    span = q[lo:hi + 1]
    dq = span[-1] - span[0]
    left, came = [], []
    for i in np.flatnonzero(np.abs(dq) > 1e-6):
        off = np.abs(span[:, i] - span[0, i]) > tol * abs(dq[i])
        near = np.abs(span[:, i] - span[-1, i]) > tol * abs(dq[i])
        left.append(int(np.argmax(off)))
        came.append(int(np.flatnonzero(near)[-1]) + 1)
    return left, came


@pytest.fixture(scope="module")
def transfers():
    pts = read_points(example("pick_and_place_ptp.csv"))
    return plan(pts, ROBOT, PlanSettings().with_file_limits(pts.limits))


def test_the_ptp_transfers_arrive_together_and_keep_every_axis_limit(transfers):
    """Every moving axis (A1-A4; q5 stays) leaves and arrives at the same sample (within one cycle), and the
    samples keep every axis and TCP limit by their finite differences (tests.limits_check,
    independent of the planner's derivatives)."""
    r = transfers
    assert r.report.ok and len(ptp_segments(r)) == 2
    for seg in ptp_segments(r):
        left, came = arrivals(r, seg)
        assert len(left) == 4 and max(left) - min(left) <= 1 and max(came) - min(came) <= 1
    task = r.task
    lim = {k: np.array([getattr(s, k) for s in task.segments])[task.segment] for k in ("v_max", "a_max", "j_max")}
    assert limit_problems(task.t, task.pos, r.joint.q, ROBOT, **lim) == []


def wrist_turn_points(turn_deg: float, limits: str = "") -> str:
    """A joint move that turns q4 alone by turn_deg (the TCP positions: the FK of the joints)."""
    qa = kin.inverse(np.array([[0.0, 0.0, -1.3]]), np.array([[0.0, 0.0]]), ROBOT).q[0]
    qb = qa + [0, 0, 0, math.radians(turn_deg), 0]
    a, b = kin.forward(np.array([qa, qb]), ROBOT).tcp
    row = ",".join
    return (limits + "name,x,y,z,q4,q5,move\n" + row(["A", *(repr(float(x)) for x in a), "0", "0", ""]) + "\n"
            + row(["B", *(repr(float(x)) for x in b), repr(turn_deg), "0", "ptp"]) + "\n")


def test_a_wrist_turn_takes_the_a4_optimum_and_the_tcp_limits_stretch_it_only_when_they_bind():
    free = plan(parse_points(wrist_turn_points(120.0)), ROBOT, PlanSettings())
    (seg,) = ptp_segments(free)
    assert free.report.ok
    assert seg.t_end - seg.t_start == pytest.approx(ruckig_time(math.radians(120.0), *LIMITS[3]), rel=1e-9)
    # the same move at a TCP speed limit below its peak: slowed down to it, no further
    peak = float(np.linalg.norm(free.task.vel, axis=1).max())
    capped = plan(parse_points(wrist_turn_points(120.0)), ROBOT, PlanSettings(v_max=peak / 2))
    (slow,) = ptp_segments(capped)
    speed = float(np.linalg.norm(capped.task.vel, axis=1).max())
    assert capped.report.ok and slow.t_end - slow.t_start > 1.9 * (seg.t_end - seg.t_start)
    assert peak / 2 * (1 - 3 * MARGIN) <= speed <= peak / 2


def test_the_duration_bound_of_a_joint_move_is_below_its_duration(transfers):
    """shared.limits.min_time of the chord from rest to rest at the segment's TCP limits (the
    bound that refuses a run too long before any work) is below the move's planned duration."""
    from shared.limits import min_time
    for seg in ptp_segments(transfers):
        bound = min_time(np.array([seg.length]), np.array([seg.v_max]), np.array([seg.a_max]),
                         np.array([seg.j_max]), np.array([True]))[0]
        assert 0.0 < bound < seg.t_end - seg.t_start
