"""The time-optimal bound: closed forms, the constraints along its profile, grid convergence, a
lower bound of every feasible plan and of TOPP-RA on the same path, the report fields."""
import math

import numpy as np
import pytest

from shared.config import load_robot
from shared.plan_files import summary
from shared.report import Report
from shared.settings import PlanSettings

from deltaplan.pipeline import plan_points
from services.segmenter.core import build_segments
from services.segmenter.points import parse_points, read_points
from services.timescaler import bound as B

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
EXAMPLES = ("examples/pick_and_place.csv", "examples/cuboid_small.csv", "examples/cuboid_large.csv")
#: the robot's own TCP limits, given (the examples' limits lines are the thesis's)
ROBOT_LIMITS = PlanSettings(ROBOT.tcp.velocity, ROBOT.tcp.acceleration, ROBOT.tcp.jerk)


def points(rows: list[str]):
    return parse_points("\n".join(["name,x,y,z,rho,arc,q4,q5,v,v_blend"] + rows), "test.csv")


def segs(rows, settings=THESIS):
    return build_segments(points(rows), settings, ROBOT)


@pytest.mark.parametrize("length,expect", [
    (0.1, 0.1 / 0.05 + 0.05 / 0.2),          # reaches v_max: L / v + v / a
    (0.005, 2.0 * math.sqrt(0.005 / 0.2)),    # triangle: 2 sqrt(L / a)
])
def test_straight_line_is_the_bang_bang_closed_form(length, expect):
    plan = segs(["A,0,0,-1.40,0,0,0,0,,", f"B,{length},0,-1.40,0,0,0,0,,"])
    assert B.time_optimal_bound(plan, ROBOT) == pytest.approx(expect, rel=1e-9)


def test_corners_without_blend_and_arcs_are_rest_points():
    plan = segs(["A,0,0,-1.40,0,0,0,0,,", "B,0.1,0,-1.40,0,0,,,,", "C,0.1,0.1,-1.40,0.02,0,,,,",
                 "D,0,0.1,-1.40,0,0,,,,", "E,-0.05,0.05,-1.40,0,1,,,,", "F,0,0,-1.40,0,0,0,0,,"])
    kinds = [[plan.segments[k].kind for k in c] for c in B.chains(plan)]
    assert kinds == [["line"], ["line", "blend", "line"], ["arc"]]
    b = B.bound_details(plan, ROBOT)
    assert b.duration == pytest.approx(sum(t for _, t in b.chains))
    # the first chain is one line at rest at both ends: the closed form
    assert b.chains[0][1] == pytest.approx(0.1 / 0.05 + 0.05 / 0.2, rel=1e-9)
    for _s, x in b.profiles:
        assert x[0] == 0.0 and x[-1] == 0.0


def test_reorientation_adds_the_wrist_rest_to_rest_time():
    plan = segs(["A,0,0,-1.40,0,0,0,0,,", "B,0,0,-1.40,0,0,90,0,,"])
    (idx, t), = B.bound_details(plan, ROBOT).chains
    dq4 = math.radians(90)
    v = ROBOT.velocity_max[3] / dq4
    a = ROBOT.acceleration_max[3] / dq4
    a5v, a5a = ROBOT.velocity_max[4] / dq4, ROBOT.acceleration_max[4] / dq4    # shaft v5 = q4 + 19.5 q5
    assert t == pytest.approx(B.rest_to_rest_time(1.0, min(v, a5v), min(a, a5a)))


@pytest.mark.parametrize("settings", [THESIS, ROBOT_LIMITS], ids=["thesis", "robot"])
def test_the_profile_keeps_every_limit_at_its_grid_points(settings):
    plan = build_segments(read_points("examples/pick_and_place.csv"), settings, ROBOT)
    b = B.bound_details(plan, ROBOT)
    (idx, _), = b.chains
    s, x = b.profiles[0]
    path = B.chain_path(plan, ROBOT, idx, s=s)
    vmax = np.array([plan.segments[k].v_max for k in path.segment])
    amax = np.array([plan.segments[k].a_max for k in path.segment])
    u = np.diff(x) / (2.0 * np.diff(s))            # constant sddot between grid points
    sd = np.sqrt(x)
    assert np.all(sd <= vmax * (1 + 1e-9))
    assert np.all(np.abs(path.qs) * sd[:, None] <= np.asarray(ROBOT.velocity_max) * (1 + 1e-9))
    # the acceleration bounds hold at the left point of each step (TOPP-RA's collocation)
    tcp = np.sqrt(u ** 2 + (path.kappa[:-1] * x[:-1]) ** 2)
    assert np.all(tcp <= amax[:-1] * (1 + 1e-9))
    q2 = path.qs[:-1] * u[:, None] + path.qss[:-1] * x[:-1, None]
    assert np.all(np.abs(q2) <= np.asarray(ROBOT.acceleration_max) * (1 + 1e-9) + 1e-9)


@pytest.mark.parametrize("settings", [THESIS, ROBOT_LIMITS], ids=["thesis", "robot"])
def test_the_grid_error_is_small(settings, monkeypatch):
    plan = build_segments(read_points("examples/cuboid_small.csv"), settings, ROBOT)
    coarse = B.time_optimal_bound(plan, ROBOT)
    monkeypatch.setattr(B, "SPACING", {k: v / 4 for k, v in B.SPACING.items()})
    monkeypatch.setattr(B, "MIN_INTERVALS", {k: v * 4 for k, v in B.MIN_INTERVALS.items()})
    fine = B.time_optimal_bound(plan, ROBOT)
    assert abs(coarse - fine) <= 5e-4 * fine


@pytest.mark.parametrize("path", EXAMPLES)
def test_the_bound_is_below_the_plans_with_user_speeds_and_fastest(path):
    r = plan_points(read_points(path), ROBOT, THESIS)
    f = plan_points(read_points(path), ROBOT, PlanSettings(0.05, 0.2, 0.4, fastest=True))
    for res in (r, f):
        assert res.report.ok
        assert res.task.time_optimal_bound < res.report.duration
        assert res.report.time_optimal_bound == res.task.time_optimal_bound
        assert res.report.bound_ratio == pytest.approx(res.report.duration / res.task.time_optimal_bound)


def toppra_duration(plan, gridpoints: int = 2001) -> float:
    """TOPP-RA on the same joint path (axis space, A5 on the shaft) with the same joint velocity
    and acceleration limits, chain by chain from rest to rest (the benchmark's own setup)."""
    pytest.importorskip("toppra")
    from bench.toppra_compare import toppra_duration as run
    return run(plan, ROBOT, gridpoints=gridpoints)


@pytest.mark.parametrize("path", EXAMPLES[:2])
def test_the_bound_is_below_toppra_on_the_same_joint_path(path):
    plan = build_segments(read_points(path), PlanSettings(), ROBOT)
    ours = B.time_optimal_bound(plan, ROBOT, tcp=False)
    theirs = toppra_duration(plan)
    assert theirs >= ours * (1.0 - 1e-3)           # grid error of both discretisations
    assert theirs <= ours * 1.02                   # and the same problem: close


def test_report_carries_the_bound_through_its_plain_form():
    r = plan_points(read_points("examples/pick_and_place.csv"), ROBOT, THESIS)
    d = r.report.to_dict()
    assert d["time_optimal_bound"] == r.task.time_optimal_bound and d["bound_ratio"] > 1
    back = Report.from_dict(d)
    assert back.time_optimal_bound == r.report.time_optimal_bound and back.bound_ratio == r.report.bound_ratio
    older = {k: v for k, v in d.items() if k not in ("time_optimal_bound", "bound_ratio")}
    assert Report.from_dict(older).time_optimal_bound is None
    assert any("time-optimal bound" in line and "duration / bound" in line for line in summary(r.report))


def test_the_bound_is_below_toppra_and_the_plan_on_random_paths():
    """Random 3-5 point paths at the robot's limits (joint-limited): our bound with the joint
    limits only is below TOPP-RA's on the same joint path, and the full bound below the
    --fastest plan."""
    pytest.importorskip("hypothesis")
    from hypothesis import HealthCheck, assume, given, settings
    from hypothesis import strategies as st

    from shared.errors import DeltaplanError

    @settings(max_examples=4, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(st.lists(st.tuples(st.floats(-0.15, 0.15), st.floats(-0.15, 0.15), st.floats(-1.45, -1.3)),
                    min_size=3, max_size=5), st.floats(0.1, 0.4))
    def check(xyz, frac):
        p = np.array(xyz)
        rows = []
        for i in range(len(p)):
            rho = 0.0
            if 0 < i < len(p) - 1:
                rho = frac * min(np.linalg.norm(p[i] - p[i - 1]), np.linalg.norm(p[i + 1] - p[i])) * 0.9
            q = "0,0" if i in (0, len(p) - 1) else ","
            rows.append(f"P{i},{p[i, 0]:.6f},{p[i, 1]:.6f},{p[i, 2]:.6f},{rho:.6f},0,{q},,")
        try:
            plan = build_segments(points(rows), PlanSettings(fastest=True), ROBOT)
        except DeltaplanError:
            assume(False)
        ours = B.time_optimal_bound(plan, ROBOT, tcp=False)
        assert toppra_duration(plan, gridpoints=801) >= ours * (1.0 - 1e-3)
        r = plan_points(points(rows), ROBOT, PlanSettings(fastest=True))
        assert r.report.ok
        assert r.task.time_optimal_bound <= r.report.duration

    check()
