"""The assembled timescaler: sampling at k * cycle, continuity at every merge, the path, the wrist."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from shared import kinematics as kin
from shared.config import load_robot
from shared.points import parse_points, read_points
from shared.segmenting import build_segments
from shared.settings import PlanSettings

from services.timescaler.core import time_scale, time_segments
from tests.conftest import example

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)


def plan(path, settings=THESIS):
    segs = build_segments(read_points(path), settings, ROBOT)
    return segs, time_scale(segs, ROBOT)


@pytest.fixture(scope="module")
def pick():
    return plan(example("pick_and_place.csv"))


def test_samples_are_at_k_cycle_and_end_at_rest(pick):
    _, task = pick
    k = np.arange(task.samples)
    assert np.array_equal(task.t, k * 0.001)
    assert task.t[-1] >= task.duration > task.t[-2]
    assert np.allclose(task.vel[[0, -1]], 0, atol=1e-15) and np.allclose(task.acc[[0, -1]], 0, atol=1e-12)
    np.testing.assert_allclose(task.pos[-1], [-0.15, 0.15, -1.46], atol=1e-12)
    np.testing.assert_allclose(task.pos[0], [0.0408, -0.0483, -1.46], atol=0)


def test_blend_duration_is_the_thesis_formula(pick):
    segs, task = pick
    blend = task.segments[1]
    L = segs.segments[1].length
    assert blend.t_end - blend.t_start == pytest.approx(15 * L / (7 * 0.05 + 8 * 0.03), rel=1e-12)


@pytest.mark.parametrize("name", ["pick_and_place.csv", "cuboid_small.csv", "cuboid_large.csv",
                                  "arc_and_wrist.csv"])
def test_c2_no_jump_in_velocity_or_acceleration(name):
    path = example(name)
    segs, task = plan(path, THESIS if "arc" not in path else PlanSettings(v_max=0.1, a_max=0.5, j_max=2.0))
    dt = task.cycle
    amax = np.linalg.norm(task.acc, axis=1).max()
    jmax = np.linalg.norm(task.jerk, axis=1).max()
    dv = np.linalg.norm(np.diff(task.vel, axis=0), axis=1)
    da = np.linalg.norm(np.diff(task.acc, axis=0), axis=1)
    assert dv.max() <= amax * dt * (1 + 1e-6) + 1e-12
    assert da.max() <= jmax * dt * (1 + 1e-6) + 1e-12
    # positions advance by the velocity: no spacing jump at a merge (overrun carried)
    dp = np.linalg.norm(np.diff(task.pos, axis=0), axis=1)
    vmid = 0.5 * (np.linalg.norm(task.vel[1:], axis=1) + np.linalg.norm(task.vel[:-1], axis=1))
    assert np.abs(dp - vmid * dt).max() <= amax * dt ** 2


def test_samples_lie_on_the_ideal_path(pick):
    segs, task = pick
    for k, seg in enumerate(segs.segments):
        p = task.pos[task.segment == k]
        if seg.kind == "line":
            a, b = seg.geometry.start, seg.geometry.end
            n = (b - a) / np.linalg.norm(b - a)
            off = np.linalg.norm(np.cross(p - a, n), axis=1)
            assert off.max() < 1e-12
        else:  # a PH blend: against a dense evaluation of its own Bezier form, no Newton inverse
            P = seg.geometry.control_points  # (6, 3) Bezier control points
            g = np.linspace(0, 1, 200001)[:, None]
            bern = np.hstack([math.comb(5, i) * g ** i * (1 - g) ** (5 - i) for i in range(6)])
            dense = bern @ P
            d, _ = cKDTree(dense).query(p)  # nearest of 200001 curve points, < 0.5 um apart
            assert d.max() < 1e-6


def test_joint_angles_reproduce_the_tcp(pick):
    _, task = pick
    ik = kin.inverse(task.pos, task.q45, ROBOT)
    fk = kin.forward(ik.q, ROBOT)
    assert np.abs(fk.tcp - task.pos).max() < 1e-9


def test_wrist_reorientation_in_place_and_synchronised():
    segs, task = plan(example("arc_and_wrist.csv"), PlanSettings(v_max=0.1, a_max=0.5, j_max=2.0))
    k = [s.kind for s in segs.segments].index("reorient")
    sel = task.segment == k
    assert np.ptp(task.pos[sel], axis=0).max() == 0.0
    q = task.q45[sel]
    frac4 = (q[:, 0] - math.radians(45)) / math.radians(45)
    frac5 = (q[:, 1] - math.radians(10)) / math.radians(-25)
    np.testing.assert_allclose(frac4, frac5, atol=1e-12)
    # keyframes reached: D2 at the end of the reorientation, F at the end
    info = task.segments[k]
    i = int(np.searchsorted(task.t, info.t_end))
    np.testing.assert_allclose(task.q45[-1], [0, 0], atol=1e-12)
    assert abs(task.q45[i, 0] - math.radians(90)) < 1e-6


def test_infeasible_line_names_the_segment():
    from shared.errors import SegmentError
    rows = ("name,x,y,z,rho,q4,q5,v,v_blend\nA,0,0,-1.4,0,0,0,,\nB,0.002,0,-1.4,0.001,,,0.05,\n"
            "C,0.002,0.1,-1.4,0,0,0,,\n")
    segs = build_segments(parse_points(rows), THESIS, ROBOT)
    with pytest.raises(SegmentError) as info:
        time_segments(segs, ROBOT)
    assert info.value.segment == "Line A-B" and "too short" in str(info.value)


@pytest.mark.parametrize("rows, segment, point", [
    # speeding up on a 5 mm line into the blend at B: B's v is too high
    ("A,0,0,-1.4,0,0,0,,\nB,0,0,-1.395,0.001,,,0.05,\nC,0.1,0,-1.395,0,0,0,,\n", "Line A-B", "B"),
    # slowing down on a 5 mm line out of the blend at B into the stop at C
    ("A,0.1,0,-1.395,0,0,0,,\nB,0,0,-1.395,0.001,,,0.05,\nC,0,0,-1.4,0,0,0,,\n", "Line B-C", "B"),
])
def test_a_line_too_short_for_its_speeds_says_which_point_to_slow_and_how_much(rows, segment, point):
    """The hint's speed is the one the line reaches: with it at that point the plan works."""
    from shared.errors import SegmentError

    from services.timescaler.scurve import reachable_speed
    text = "name,x,y,z,rho,q4,q5,v,v_blend\n" + rows
    with pytest.raises(SegmentError) as info:
        time_segments(build_segments(parse_points(text), THESIS, ROBOT), ROBOT)
    msg = str(info.value)
    assert info.value.segment == segment and f"give point {point} a v of at most " in msg
    assert msg.endswith("or leave it blank (a blank speed is as fast as the limits allow)")
    reach = float(msg.split("a v of at most ")[1].split(" m/s")[0])
    line = next(s for s in build_segments(parse_points(text.replace("0.05", "")), THESIS, ROBOT).segments
                if s.name == segment)
    assert reach == pytest.approx(reachable_speed(0.0, line.length, 0.2, 0.4, 0.05), rel=1e-3)
    fixed = text.replace("0.05", f"{reach * 0.999:.6f}")
    assert time_segments(build_segments(parse_points(fixed), THESIS, ROBOT), ROBOT)


def test_reachable_speed_is_the_speed_an_s_curve_reaches_in_the_length():
    from services.timescaler.scurve import _part_dist, reachable_speed
    assert reachable_speed(0.0, 1.0, 0.2, 0.4, 0.05) == 0.05        # room enough: the cap
    v = reachable_speed(0.0, 0.001, 0.2, 0.4, 0.05)
    assert 0.0 < v < 0.05 and _part_dist(0.0, v, 0.2, 0.4) == pytest.approx(0.001, rel=1e-9)
    v = reachable_speed(0.02, 0.001, 0.2, 0.4, 0.05)                 # from a moving start
    assert 0.02 < v < 0.05 and _part_dist(0.02, v, 0.2, 0.4) == pytest.approx(0.001, rel=1e-9)


# --------------------------------------------------------------------------- the bound beside the samples

@pytest.mark.parametrize("example", ["pick_and_place", "cuboid_small", "arc_and_wrist"])
def test_the_bound_computed_beside_the_samples_is_the_bound_computed_alone(example, monkeypatch):
    """time_scale computes the time-optimal bound in a worker thread while it samples: the same
    number bit for bit as the bound computed on its own, and the same samples as without it."""
    from shared import worker
    monkeypatch.setattr(worker, "ENABLED", True)          # whatever the machine's load
    from services.timescaler.bound import time_optimal_bound
    segs, task = plan(f"examples/{example}.csv", PlanSettings())
    alone = time_optimal_bound(segs, ROBOT)
    assert task.time_optimal_bound is not None and task.time_optimal_bound == alone
    bare = time_scale(segs, ROBOT, bound=False)
    assert bare.time_optimal_bound is None
    for name in ("t", "segment", "pos", "vel", "acc", "jerk", "q45", "dq45", "ddq45", "dddq45"):
        assert np.array_equal(getattr(task, name), getattr(bare, name)), name


def test_a_sampling_error_comes_first_and_leaves_the_worker_free(monkeypatch):
    """A plan whose sampling fails raises the sampling's error (not the bound's), after the
    bound beside it has finished; the next plan gets its bound from the same worker."""
    from shared import worker
    from shared.errors import SegmentError

    from services.timescaler.bound import time_optimal_bound
    monkeypatch.setattr(worker, "ENABLED", True)
    rows = ("name,x,y,z,rho,q4,q5,v,v_blend\nA,0,0,-1.4,0,0,0,,\nB,0.002,0,-1.4,0.001,,,0.05,\n"
            "C,0.002,0.1,-1.4,0,0,0,,\n")
    bad = build_segments(parse_points(rows), THESIS, ROBOT)
    for _ in range(3):
        with pytest.raises(SegmentError) as info:
            time_scale(bad, ROBOT)
        assert info.value.segment == "Line A-B"
    assert worker._POOL is not None
    probe = worker._POOL[1].submit(lambda: "idle")
    assert probe.result(timeout=60) == "idle"          # nothing left queued or running
    segs, task = plan("examples/pick_and_place.csv")
    assert task.time_optimal_bound == time_optimal_bound(segs, ROBOT)


def test_time_scale_called_from_the_worker_computes_its_bound_inline(monkeypatch):
    """The single worker never waits for itself: time_scale run inside it (any caller on that
    thread) computes the bound there, with the same result."""
    from shared import worker
    monkeypatch.setattr(worker, "ENABLED", True)
    segs, task = plan("examples/pick_and_place.csv")
    fut = worker.beside(time_scale, segs, ROBOT)
    assert fut is not None
    inner = fut.result(timeout=120)                   # a deadlock fails here instead of hanging
    assert inner.time_optimal_bound == task.time_optimal_bound
    assert np.array_equal(inner.pos, task.pos)


def test_a_forked_child_plans_with_a_worker_of_its_own(monkeypatch):
    """A child forked after the parent's worker exists inherits no thread: its time_scale makes
    a worker of its own and gets the same bound (a stale pool would wait forever)."""
    import multiprocessing

    from shared import worker
    monkeypatch.setattr(worker, "ENABLED", True)          # inherited by the child
    segs, task = plan("examples/pick_and_place.csv")   # the parent's worker now exists
    assert worker._POOL is not None
    ctx = multiprocessing.get_context("fork")
    parent_end, child_end = ctx.Pipe()

    def child():
        child_end.send(time_scale(segs, ROBOT).time_optimal_bound)

    proc = ctx.Process(target=child)
    proc.start()
    try:
        assert parent_end.poll(120), "the forked child did not answer"
        assert parent_end.recv() == task.time_optimal_bound
    finally:
        proc.join(60)
        if proc.is_alive():
            proc.kill()
    assert proc.exitcode == 0


# ------------------------------------------------------------------ blends with arcs (issue 16, item 4)
def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: v turned by angle [rad] about the unit axis."""
    return (v * math.cos(angle) + np.cross(axis, v) * math.sin(angle)
            + axis * float(axis @ v) * (1 - math.cos(angle)))


def _arc_points(start: np.ndarray, tangent: np.ndarray, normal: np.ndarray, radius: float, sweep: float):
    """Via and end point of the arc from ``start`` along ``tangent`` about ``normal``, and its end tangent."""
    u = -np.cross(normal, tangent)                       # centre -> start
    centre = start - radius * u
    via = centre + radius * (math.cos(sweep / 2) * u + math.sin(sweep / 2) * tangent)
    end = centre + radius * (math.cos(sweep) * u + math.sin(sweep) * tangent)
    return via, end, math.cos(sweep) * tangent - math.sin(sweep) * u


@st.composite
def arc_programs(draw):
    """A line into an arc (blend), the arc into a second arc (blend), that arc into a line
    (blend): any radii 3..10 cm, sweeps, corner angles and tilts of the arcs' planes."""
    rows, k = [], 0
    pos = np.array([-0.05, -0.05, -1.40])
    tangent = np.array([1.0, 0.0, 0.0])

    def row(p, rho=0.0, arc=0, wrist=False):
        nonlocal k
        k += 1
        q = "0,0" if wrist else ","
        rows.append(f"P{k},{float(p[0])!r},{float(p[1])!r},{float(p[2])!r},{float(rho)!r},{arc},{q},,")

    start = pos - 0.1 * tangent
    row(start, wrist=True)
    arcs = []
    turn_in = draw(st.floats(-2.0, 2.0))
    for _ in range(2):
        tilt = draw(st.floats(0.0, 0.8))
        normal = _rotate(np.array([0.0, 0.0, 1.0]), tangent, tilt)
        normal -= (normal @ tangent) * tangent
        normal /= np.linalg.norm(normal)
        radius, sweep = draw(st.floats(0.03, 0.1)), draw(st.floats(1.2, 2.5))
        arcs.append(radius * sweep)
        via, end, t_end = _arc_points(pos, tangent, normal, radius, sweep)
        # the point where this arc starts ends the piece before it (the line, or the first arc):
        # its radius fits both (at most 0.3 of each, so two blends never meet on an arc)
        rho = draw(st.floats(0.15, 0.3)) * min(arcs)
        row(pos, rho)
        row(via, arc=1)
        pos, tangent = end, _rotate(t_end, normal, draw(st.floats(-1.5, 1.5)))
    row(pos, draw(st.floats(0.15, 0.3)) * arcs[-1])
    row(pos + 0.1 * _rotate(tangent, np.array([0.0, 0.0, 1.0]), turn_in), wrist=True)
    return HEADER_ARCS + "\n".join(rows) + "\n"


HEADER_ARCS = "name,x,y,z,rho,arc,q4,q5,v,v_blend\n"


@settings(max_examples=8, deadline=None)
@given(rows=arc_programs())
def test_blends_with_arcs_are_continuous_in_velocity_and_acceleration(rows):
    """Finite differences of the sampled positions alone (not the derivative columns), at every
    merge: the step of the second difference across the merge is no larger than the steps just
    before and after it (the jerk times the cycle); a jump of acceleration there, v^2 times a
    jump of curvature (0.025..0.08 m/s^2 for the arcs' 10..33 1/m at 0.05 m/s), would stand out
    (test_the_merge_check_sees_a_curvature_jump).  Every blend starts and ends on its neighbours."""
    segs = build_segments(parse_points(rows), THESIS, ROBOT)
    kinds = [s.kind.value for s in segs.segments]
    assert kinds.count("blend") == 3 and kinds.count("arc") == 2
    for a, b in zip(segs.segments, segs.segments[1:]):
        assert np.linalg.norm(a.geometry.end - b.geometry.start) < 1e-9
    task = time_scale(segs, ROBOT, bound=False)
    _assert_smooth_merges(task.t, task.pos, [s.t_start for s in task.segments[1:]])


def _assert_smooth_merges(t: np.ndarray, pos: np.ndarray, merges: list[float]) -> None:
    """A jump of velocity or acceleration at a merge time is a step of the second difference of
    at least the acceleration jump (of a velocity jump: that over the cycle)."""
    dt = float(t[1] - t[0])
    acc = np.diff(pos, n=2, axis=0) / dt ** 2
    step = np.linalg.norm(np.diff(acc, axis=0), axis=1)       # step[j]: samples j .. j + 3
    noise = 16 * np.finfo(float).eps * float(np.abs(pos).max()) / dt ** 2
    for tm in merges:
        i = int(np.searchsorted(t, tm))                        # first sample at or after the merge
        if i < 12 or i + 8 > step.shape[0]:
            continue
        across = step[i - 3:i].max()
        around = max(step[i - 9:i - 3].max(), step[i:i + 6].max())
        assert across <= 1.5 * around + noise, (tm, across, around)


def test_the_merge_check_sees_a_curvature_jump():
    """A line onto a circle of 5 cm at 0.05 m/s without a transition: the acceleration jumps by
    v^2 / r = 0.05 m/s^2 at the merge, and the check says so."""
    dt, v, r = 1e-3, 0.05, 0.05
    t = np.arange(0, 0.4, dt)
    s = v * t
    theta = (s - 0.01) / r
    pos = np.where((s < 0.01)[:, None], np.column_stack([s, 0 * s, 0 * s - 1.4]),
                   np.column_stack([0.01 + r * np.sin(theta), r * (1 - np.cos(theta)), 0 * s - 1.4]))
    with pytest.raises(AssertionError):
        _assert_smooth_merges(t, pos, [0.2])


def test_sample_times_at_the_grid_is_sample_range_and_between_it_is_the_same_curve():
    """``core.sample_times``: at t = k * cycle the numbers of ``sample_range`` bit for bit; at the
    midpoints the positions are the curve's (central differences of the half-step samples give
    the velocity at the grid to O(j h^2))."""
    from services.timescaler import core
    segs = build_segments(read_points(example("pick_and_place.csv")), THESIS, ROBOT)
    timed = core.time_segments(segs, ROBOT)
    spans = core.wrist_spans(timed, segs, ROBOT)
    n = math.ceil(timed[-1].t_end / 0.001) + 1
    grid = core.sample_range(timed, spans, 0.001, 0, n, ROBOT)
    again = core.sample_times(timed, spans, np.arange(n, dtype=float) * 0.001, ROBOT)
    for a, b in zip(grid, again):
        assert np.array_equal(a, b)
    h = 1e-4
    t = np.arange(1, n - 1, dtype=float) * 0.001
    plus = core.sample_times(timed, spans, t + h / 2, ROBOT)
    minus = core.sample_times(timed, spans, t - h / 2, ROBOT)
    np.testing.assert_allclose((plus[2] - minus[2]) / h, grid[3][1:-1], atol=0.4 * h * h / 6 * 10)
    np.testing.assert_allclose((plus[6] - minus[6]) / h, grid[7][1:-1], atol=1e-6)
