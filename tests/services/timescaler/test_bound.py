"""The time-optimal bound: closed forms, the constraints along its profile, grid convergence, a
lower bound of every feasible plan and of TOPP-RA's trajectory (checked between its gridpoints
and slowed to keep the limits) on the same path, the report fields."""
import math

import msgpack
import numpy as np
import pytest

from shared.codec import pack
from shared.config import load_robot
from shared.plan_files import summary
from shared.points import parse_points, read_points
from shared.report import Report
from shared.segmenting import build_segments
from shared.settings import PlanSettings

from deltaplan.pipeline import plan_points
from services.timescaler import bound as B
from tests.conftest import example

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
THESIS_EXAMPLES = ("pick_and_place.csv", "cuboid_small.csv", "cuboid_large.csv")
#: the robot's own TCP limits, given (the examples' limits lines are the thesis's)
ROBOT_LIMITS = PlanSettings(v_max=ROBOT.tcp.velocity, a_max=ROBOT.tcp.acceleration, j_max=ROBOT.tcp.jerk)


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
    plan = build_segments(read_points(example("pick_and_place.csv")), settings, ROBOT)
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
    # each step's u keeps the acceleration bounds, with the state of its left end, at one of its
    # two ends (the relaxation that makes the grid a lower bound)
    acc = np.asarray(ROBOT.acceleration_max)

    def keeps(end):
        tcp = np.sqrt(u ** 2 + (path.kappa[end] * x[:-1]) ** 2) <= amax[end] * (1 + 1e-9)
        q2 = path.qs[end] * u[:, None] + path.qss[end] * x[:-1, None]
        return tcp & np.all(np.abs(q2) <= acc * (1 + 1e-9) + 1e-9, axis=1)

    left, right = keeps(slice(None, -1)), keeps(slice(1, None))
    assert np.all(left | right)
    assert left.mean() > 0.5                       # mostly the left end, as TOPP-RA's collocation


@pytest.mark.parametrize("settings", [THESIS, ROBOT_LIMITS], ids=["thesis", "robot"])
def test_the_grid_error_is_small(settings, monkeypatch):
    plan = build_segments(read_points(example("cuboid_small.csv")), settings, ROBOT)
    coarse = B.time_optimal_bound(plan, ROBOT)
    monkeypatch.setattr(B, "SPACING", {k: v / 4 for k, v in B.SPACING.items()})
    monkeypatch.setattr(B, "MIN_INTERVALS", {k: v * 4 for k, v in B.MIN_INTERVALS.items()})
    fine = B.time_optimal_bound(plan, ROBOT)
    # the grid relaxes the path (each step may use either end's bounds): a lower bound that
    # rises toward the continuous optimum as the grid refines
    assert coarse <= fine * (1.0 + 1e-9)
    assert fine - coarse <= 2.5e-3 * fine


@pytest.mark.parametrize("name", THESIS_EXAMPLES)
def test_the_bound_is_below_the_plans_with_user_speeds_and_fastest(name):
    path = example(name)
    r = plan_points(read_points(path), ROBOT, THESIS)
    f = plan_points(read_points(path), ROBOT, PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4, fastest=True))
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


def feasible_toppra_duration(plan, gridpoints: int = 3201, per: int = 20) -> tuple[float, float]:
    """TOPP-RA's raw duration and the duration of its trajectory slowed until it keeps the joint
    limits everywhere: its profile (constant sddot between its gridpoints, as it parametrises)
    sampled ``per`` times an interval on the exact path (our IK derivatives), then scaled in
    time by r = max(|q'| / qd_max, sqrt(|q''| / qdd_max)), which divides velocities by r and
    accelerations by r^2.  A trajectory that keeps the limits: no lower bound may exceed it."""
    pytest.importorskip("toppra")
    import toppra
    from toppra import algorithm, constraint
    from toppra.interpolator import AbstractGeometricPath
    toppra.setup_logging("WARNING")
    v, a = np.asarray(ROBOT.velocity_max), np.asarray(ROBOT.acceleration_max)
    raw = feasible = 0.0
    for idx in B.chains(plan):
        if plan.segments[idx[0]].kind == "reorient":
            return math.nan, math.nan
        length = sum(plan.segments[k].length for k in idx)

        class Path(AbstractGeometricPath):
            def __init__(self, idx, length):
                self.idx, self.length = idx, length

            def __call__(self, ss, order=0):
                ss = np.clip(np.atleast_1d(np.asarray(ss, float)), 0.0, self.length)
                cp = B.chain_path(plan, ROBOT, self.idx, s=ss)
                return [B.joint_positions(cp, ROBOT), cp.qs, cp.qss][order]

            dof = 5

            @property
            def path_interval(self):
                return np.array([0.0, self.length])

        grid = np.linspace(0.0, length, gridpoints)
        inst = algorithm.TOPPRA([constraint.JointVelocityConstraint(np.vstack([-v, v]).T),
                                 constraint.JointAccelerationConstraint(np.vstack([-a, a]).T)],
                                Path(idx, length), gridpoints=grid, parametrizer="ParametrizeConstAccel")
        _, sd, _ = inst.compute_parameterization(0, 0)
        x = sd ** 2
        ds = np.diff(grid)
        u = np.diff(x) / (2.0 * ds)
        t = np.linspace(0.0, 1.0, per, endpoint=False)
        s_d = (grid[:-1, None] + t * ds[:, None]).ravel()
        x_d = (x[:-1, None] + t * np.diff(x)[:, None]).ravel()
        u_d = np.repeat(u, per)
        cp = B.chain_path(plan, ROBOT, idx, s=s_d)
        qd = np.abs(cp.qs) * np.sqrt(np.maximum(x_d, 0.0))[:, None] / v
        qdd = np.abs(cp.qs * u_d[:, None] + cp.qss * x_d[:, None]) / a
        r = max(1.0, qd.max(), math.sqrt(qdd.max()))
        t_chain = float(np.sum(2.0 * ds / (np.sqrt(x[:-1]) + np.sqrt(x[1:]))))
        raw += t_chain
        feasible += t_chain * r
    return raw, feasible


#: a blend of 1.2 mm least radius (kappa 810 1/m) at the robot's limits: the grid of 0.2 mm
#: with the left end's bounds alone gave 0.36286 s, above a trajectory that keeps the limits
#: (TOPP-RA at 12801 points, checked between its points and slowed: 0.36142 s)
SHARP_BLEND = ([(0.0, 0.0, -1.375), (-0.078125, 0.12890625, -1.4375), (-0.07421875, 0.125, -1.390625)], 0.1875)


def random_path_rows(xyz, frac):
    p = np.array(xyz)
    rows = []
    for i in range(len(p)):
        rho = 0.0
        if 0 < i < len(p) - 1:
            rho = frac * min(np.linalg.norm(p[i] - p[i - 1]), np.linalg.norm(p[i + 1] - p[i])) * 0.9
        q = "0,0" if i in (0, len(p) - 1) else ","
        rows.append(f"P{i},{p[i, 0]:.6f},{p[i, 1]:.6f},{p[i, 2]:.6f},{rho:.6f},0,{q},,")
    return rows


def test_the_bound_is_below_a_checked_toppra_trajectory_on_a_sharp_blend(monkeypatch):
    plan = build_segments(points(random_path_rows(*SHARP_BLEND)), PlanSettings(fastest=True), ROBOT)
    ours = B.time_optimal_bound(plan, ROBOT, tcp=False)
    _, feasible = feasible_toppra_duration(plan, gridpoints=3201)
    assert ours <= feasible                        # 0.36074 s <= 0.36180 s
    assert feasible <= ours * 1.005                # and close
    # the grid refined 16 times: the bound rises toward the continuous optimum, still below
    monkeypatch.setattr(B, "SPACING", {k: v / 16 for k, v in B.SPACING.items()})
    monkeypatch.setattr(B, "MIN_INTERVALS", {k: v * 16 for k, v in B.MIN_INTERVALS.items()})
    fine = B.time_optimal_bound(plan, ROBOT, tcp=False)
    assert ours <= fine <= feasible


@pytest.mark.parametrize("name", THESIS_EXAMPLES[:2])
def test_the_bound_is_below_toppra_on_the_same_joint_path(name):
    path = example(name)
    plan = build_segments(read_points(path), PlanSettings(), ROBOT)
    ours = B.time_optimal_bound(plan, ROBOT, tcp=False)
    theirs = toppra_duration(plan)
    assert theirs >= ours * (1.0 - 1e-3)           # grid error of both discretisations
    assert theirs <= ours * 1.02                   # and the same problem: close


def test_report_carries_the_bound_through_the_wire():
    r = plan_points(read_points(example("pick_and_place.csv")), ROBOT, THESIS)
    d = r.report.to_dict()
    assert d["time_optimal_bound"] == r.task.time_optimal_bound and d["bound_ratio"] > 1
    back = Report.from_msgpack(r.report.to_msgpack())
    assert back.time_optimal_bound == r.report.time_optimal_bound and back.bound_ratio == r.report.bound_ratio
    raw = msgpack.unpackb(r.report.to_msgpack())
    older = {k: v for k, v in raw.items() if k not in ("time_optimal_bound", "bound_ratio")}
    assert Report.from_msgpack(pack(older)).time_optimal_bound is None
    assert any("time-optimal bound" in line and "duration / bound" in line for line in summary(r.report))


def test_the_bound_is_below_toppra_and_the_plan_on_random_paths():
    """Random 3-5 point paths at the robot's limits (joint-limited), and the sharp blend that
    once broke it: our bound with the joint limits only is below TOPP-RA's trajectory on the same
    joint path, checked between its gridpoints and slowed to keep the limits, and the full bound
    below the --fastest plan."""
    pytest.importorskip("hypothesis")
    from hypothesis import HealthCheck, assume, example, given, settings
    from hypothesis import strategies as st

    from shared.errors import DeltaplanError

    @settings(max_examples=4, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(st.lists(st.tuples(st.floats(-0.15, 0.15), st.floats(-0.15, 0.15), st.floats(-1.45, -1.3)),
                    min_size=3, max_size=5), st.floats(0.1, 0.4))
    @example(*SHARP_BLEND)
    def check(xyz, frac):
        rows = random_path_rows(xyz, frac)
        try:
            plan = build_segments(points(rows), PlanSettings(fastest=True), ROBOT)
        except DeltaplanError:
            assume(False)
        ours = B.time_optimal_bound(plan, ROBOT, tcp=False)
        # below a TOPP-RA trajectory checked between its gridpoints and slowed to keep the limits
        # (TOPP-RA's raw duration is no reference: at 801 points its profile breaks the
        # acceleration limits between them by up to 1.7 %)
        raw, feasible = feasible_toppra_duration(plan, gridpoints=1601)
        assert ours <= feasible
        assert raw <= ours * 1.02                  # the same problem: close
        r = plan_points(points(rows), ROBOT, PlanSettings(fastest=True))
        assert r.report.ok
        assert r.task.time_optimal_bound <= r.report.duration

    check()
