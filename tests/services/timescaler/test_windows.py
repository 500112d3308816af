"""The windowed planner (services.timescaler.windows): the windows, concatenated, are the batch
plan bit for bit (every example; generated tables; a program longer than the batch optimises),
and their highest peaks are its peaks; every window is checked like a whole plan and refused by
name when it breaks a limit; from every window's end the look-ahead runs to rest within the
limits; the first window of a long program plans only its look-ahead, and the planner's memory
does not grow with the program."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared.config import load_robot
from shared.errors import DeltaplanError, InputError, PointError, RunTooLargeError, SegmentError, WindowError
from shared.points import parse_points, read_points
from shared.segmenting import build_segments
from shared.settings import PlanSettings
from shared.trajectory_check import check

from bench.windows import repeat_plan
from deltaplan.pipeline import plan as batch_plan
from services.timescaler import core
from services.timescaler.planning import plan_segments
from services.timescaler.windows import Window, WindowPlanner
from tests.conftest import REPO

ROBOT = load_robot()
EXAMPLES = sorted((Path(REPO) / "examples").glob("*.csv"))
TCP = ("t", "pos", "vel", "acc", "jerk", "q45", "dq45", "ddq45", "dddq45")
JOINT = ("q", "dq", "ddq", "dddq", "m", "dm", "e")
#: a pick and place there and back (A, D at rest and defining the wrist, the corners blended),
#: every speed given: 4.016 s a lap
LAP = """# limits: v_max=0.5 a_max=5 j_max=50
name,x,y,z,rho,arc,q4,q5,v,v_blend
A,0.04,-0.05,-1.46,0,0,-20,0,,
B,0.04,-0.05,-1.35,0.03,0,,,0.15,0.1
C,-0.1,0.1,-1.35,0.03,0,,,0.15,0.1
D,-0.15,0.15,-1.46,0,0,30,5,,
C2,-0.1,0.1,-1.35,0.03,0,,,0.15,0.1
B2,0.04,-0.05,-1.35,0.03,0,,,0.15,0.1
A,0.04,-0.05,-1.46,0,0,-20,0,,
"""


def _segments(points):
    return build_segments(points, PlanSettings().with_file_limits(points.limits), ROBOT)


def _assert_batch(ws: list[Window], task, joint, size: int, report=None) -> None:
    """The windows, concatenated, are ``task`` / ``joint`` bit for bit, in windows of ``size``
    samples (the last one fewer), contiguous, the last one flagged; with ``report`` (the batch's)
    the highest of the windows' peaks is each of its peaks."""
    assert [w.index for w in ws] == list(range(len(ws)))
    assert [w.offset for w in ws] == [i * size for i in range(len(ws))]
    assert all(w.samples == size for w in ws[:-1]) and 1 <= ws[-1].samples <= size
    assert [w.last for w in ws] == [False] * (len(ws) - 1) + [True]
    for name in TCP:
        got = np.concatenate([getattr(w.task, name) for w in ws])
        assert got.shape == getattr(task, name).shape and np.array_equal(got, getattr(task, name)), name
    seg = np.concatenate([w.task.segment + w.segment_offset for w in ws])
    assert np.array_equal(seg, task.segment)
    names = [s.name for s in task.segments]
    assert all(w.task.segments[int(k)].name == names[int(k) + w.segment_offset]
               for w in ws for k in w.task.segment[[0, -1]])
    for name in JOINT:
        got = np.concatenate([getattr(w.joint, name) for w in ws])
        assert np.array_equal(got, getattr(joint, name)), name
    assert all(w.report.ok for w in ws)
    assert ws[-1].task.duration == task.duration
    if report is not None:                      # report.json's form of the peaks
        # the batch's peak is the first sample of the highest ratio: of the windows' peaks, the
        # first with the highest ratio (two samples may share a ratio with values an ulp apart)
        peaks = [w.report.to_dict()["peaks"] for w in ws]
        for key, peak in report.to_dict()["peaks"].items():
            # a peak is the first sample of the highest value / limit (shared.checks): so is the
            # first window's of the highest ratio (two samples 1 ulp apart may share a ratio)
            best = max((p[key] for p in peaks), key=lambda q: q["ratio"])
            assert best == peak, key


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_the_windows_of_every_example_are_its_batch_plan_bit_for_bit(path):
    points = read_points(path)
    batch = batch_plan(points, ROBOT, PlanSettings().with_file_limits(points.limits))
    wp = WindowPlanner(_segments(points), ROBOT, check, 0.5)
    ws = list(wp)
    _assert_batch(ws, batch.task, batch.joint, 500, batch.report)


@pytest.mark.parametrize("name", ["pick_and_place.csv", "cuboid_small.csv"])
def test_timed_windows_of_the_examples_that_keep_their_speeds_are_the_batch_plan(name):
    """Timed segment by segment (``whole=0``): the batch keeps the given speeds of these."""
    points = read_points(Path(REPO) / "examples" / name)
    batch = batch_plan(points, ROBOT, PlanSettings().with_file_limits(points.limits))
    wp = WindowPlanner(_segments(points), ROBOT, check, 0.37, whole=0)
    assert not wp.whole
    _assert_batch(list(wp), batch.task, batch.joint, 370, batch.report)


def test_a_program_longer_than_the_batch_optimises_is_timed_in_windows_bit_for_bit():
    """More than max_fastest_segments segments, every speed given: the batch keeps them (it
    optimises no plan so large) and the timed windows are it."""
    plan = repeat_plan(_segments(parse_points(LAP)), 11)
    assert len(plan.segments) > 100
    batch = plan_segments(plan, ROBOT, check)
    assert batch.report.ok and not batch.task.adjustments
    wp = WindowPlanner(plan, ROBOT, check, 0.25)
    assert not wp.whole
    _assert_batch(list(wp), batch.task, batch.joint, 250, batch.report)


def _num(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False).map(lambda x: round(x, 3))


@st.composite
def given_speeds(draw) -> str:
    """A small points table with every speed that matters given (no blank to choose)."""
    n = draw(st.integers(2, 6))
    rows = []
    for i in range(n):
        inner = 0 < i < n - 1
        rho = draw(st.sampled_from([0.0, 0.02, 0.03])) if inner else 0.0
        arc = 1 if inner and rho == 0.0 and draw(st.integers(0, 3)) == 0 else 0
        orient = i in (0, n - 1) or draw(st.booleans())
        q4 = draw(_num(-60, 60)) if orient else ""
        q5 = draw(_num(-20, 20)) if orient else ""
        v = draw(_num(0.05, 0.4)) if rho else ""
        vb = draw(_num(0.05, 0.4)) if rho else ""
        rows.append(f"P{i},{draw(_num(-0.15, 0.15))},{draw(_num(-0.15, 0.15))},{draw(_num(-1.47, -1.33))},"
                    f"{rho},{arc},{q4},{q5},{v},{vb}")
    return "# limits: v_max=0.5 a_max=5 j_max=50\nname,x,y,z,rho,arc,q4,q5,v,v_blend\n" + "\n".join(rows) + "\n"


@settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(given_speeds(), st.sampled_from([0.013, 0.1, 0.37]))
def test_timed_windows_are_the_batch_plan_where_it_keeps_the_given_speeds(text, seconds):
    """Generated tables, timed segment by segment: where the plan with the given speeds keeps
    every limit the batch is it and the windows are it bit for bit; where it breaks one (the batch
    lowers speeds over the whole plan) a window is refused by name; a segment that cannot be timed
    or a keyframe that cannot be placed is the batch's own error (unless a window before it breaks a
    limit first)."""
    try:
        plan = _segments(parse_points(text))
    except DeltaplanError:
        return                                      # not a plan at all: the segmenter's refusal
    cycle = float(plan.settings.resolved("cycle"))
    size = max(1, round(seconds / cycle))
    try:
        given_task = core.time_scale(plan, ROBOT, bound=False)
    except (SegmentError, PointError) as exc:
        # the batch's own error (a line too short for its speeds, a keyframe at an arc's middle),
        # or a window before it breaking a limit first
        with pytest.raises((type(exc), WindowError)) as got:
            list(WindowPlanner(plan, ROBOT, check, seconds, whole=0))
        if isinstance(got.value, WindowError):
            assert not isinstance(exc, SegmentError) or got.value.index < exc.index
        else:
            assert str(got.value) == str(exc)
        return
    given_joint, given_report = check(given_task, ROBOT)
    wp = WindowPlanner(plan, ROBOT, check, seconds, whole=0)
    if given_report.ok:
        batch = plan_segments(plan, ROBOT, check)
        _assert_batch(list(wp), batch.task, batch.joint, size)
        return
    with pytest.raises(WindowError) as err:
        list(wp)
    e = err.value
    # the first window refused holds the first sample over a limit: none before it
    assert any(v.check == e.check and v.segment == e.segment for v in given_report.violations), str(e)
    assert e.t_start <= min(v.t for v in given_report.violations) + 1e-12
    assert e.exit_code == 3 and "\n" not in str(e) and str(e).startswith(f"window {e.window} (t = ")


def test_a_window_that_breaks_a_limit_is_refused_with_its_name():
    """arc_and_wrist with its given speeds breaks the TCP jerk in the arc (the batch lowers the
    arc's jerk over the whole plan): timed windows refuse window 1, naming the limit."""
    points = read_points(Path(REPO) / "examples" / "arc_and_wrist.csv")
    wp = WindowPlanner(_segments(points), ROBOT, check, 0.5, whole=0)
    first = next(wp)
    assert first.report.ok
    with pytest.raises(WindowError) as err:
        next(wp)
    e = err.value
    assert (e.window, e.check, e.segment, e.index) == (1, "tcp_jerk", "Arc B-C-D", 1)
    assert e.value > e.limit == 10.0 and 0.5 <= e.t_start <= e.t_end < 1.0
    assert str(e).startswith("window 1 (t = 0.500-0.999 s): TCP jerk 10.0995 m/s^3 exceeds 10 m/s^3 in Arc B-C-D")
    assert e.exit_code == 3 and e.to_dict()["code"] == "limits"
    with pytest.raises(WindowError) as again:                # no window after a refused one
        next(wp)
    assert again.value is e


def test_from_every_window_end_the_look_ahead_runs_to_rest_within_the_limits():
    """The stop each window was given out with: the samples from its last one to its stop point,
    checked like a whole plan, and approaching rest as a jerk-limited stop must: |a| <= j (S - t)
    and |v| <= j (S - t)^2 / 2 for the TCP (j its jerk limit) and the A4 wrist angle (the A4
    jerk limit), at rest at the program's end."""
    plan = repeat_plan(_segments(parse_points(LAP)), 3)
    wp = WindowPlanner(plan, ROBOT, check, 0.5, whole=0)
    j_tcp = plan.segments[0].j_max
    j4 = ROBOT.axes[3].jerk
    stops = set()
    for w in wp:
        end = w.offset + w.samples - 1
        stops.add(round(w.stop, 6))
        if w.last:
            assert w.stop == w.task.duration <= w.task.t[-1]
            assert np.all(w.task.vel[-1] == 0.0) and np.all(w.task.acc[-1] == 0.0) and np.all(w.task.dq45[-1] == 0.0)
            continue
        assert w.stop > w.task.t[-1]
        stop = wp.lookahead(end, math.floor(w.stop / wp.cycle + 1e-9) + 1)
        _, rep = check(stop, ROBOT)
        assert rep.ok, rep.violations[:1]
        left = w.stop - stop.t
        assert np.all(np.linalg.norm(stop.acc, axis=1) <= j_tcp * left * (1 + 1e-9) + 1e-12)
        assert np.all(np.linalg.norm(stop.vel, axis=1) <= 0.5 * j_tcp * left ** 2 * (1 + 1e-9) + 1e-12)
        assert np.all(np.abs(stop.dq45[:, 0]) <= 0.5 * j4 * left ** 2 * (1 + 1e-9) + 1e-12)
    assert len(stops) >= 6                   # at D and A every lap: the look-ahead stays short


def test_the_first_window_of_a_long_program_plans_only_its_look_ahead():
    """2000 points (333 laps, 3330 segments, 22 min): the first window times one lap and
    the planner holds no more than two laps' segments however far it goes."""
    lap = _segments(parse_points(LAP))
    plan = repeat_plan(lap, 333)
    assert len(plan.point_names) == 1999 and len(plan.segments) == 333 * len(lap.segments)
    wp = WindowPlanner(plan, ROBOT, check, 0.5)
    w = next(wp)
    assert w.samples == 500 and w.report.ok
    assert wp.segments_timed <= len(lap.segments)
    for _ in range(20):
        next(wp)
        assert wp.held <= 2 * len(lap.segments) + 4
    assert wp.segments_timed <= 6 * len(lap.segments)


def test_a_look_ahead_without_a_stop_point_is_refused_naming_the_segment():
    points = read_points(Path(REPO) / "examples" / "cuboid_small.csv")
    wp = WindowPlanner(_segments(points), ROBOT, check, 0.5, whole=0, lookahead=3)
    with pytest.raises(RunTooLargeError) as err:
        next(wp)
    e = err.value
    assert e.limit_name == "lookahead_segments" and e.limit == 3
    assert str(e).startswith("segment ") and "no stop point" in str(e)


@pytest.mark.parametrize("seconds", [0, -0.5, math.nan, math.inf, "1"])
def test_a_window_length_that_is_not_a_positive_number_is_refused(seconds):
    plan = _segments(read_points(Path(REPO) / "examples" / "pick_and_place.csv"))
    with pytest.raises(InputError, match="window length"):
        WindowPlanner(plan, ROBOT, check, seconds)


def test_a_plan_planned_whole_that_the_batch_refuses_is_refused_before_any_window():
    """--strict keeps arc_and_wrist's given arc speed, which breaks the TCP jerk: the batch's
    strict violation (which no window's own check sees) refuses it at the first window."""
    points = read_points(Path(REPO) / "examples" / "arc_and_wrist.csv")
    plan = build_segments(points, PlanSettings(strict=True).with_file_limits(points.limits), ROBOT)
    wp = WindowPlanner(plan, ROBOT, check, 0.5)
    with pytest.raises(WindowError) as err:
        next(wp)
    e = err.value
    assert (e.window, e.check, e.segment) == (1, "strict", "Arc B-C-D")
    assert "--strict keeps the given value" in str(e)
    with pytest.raises(WindowError) as again:                # and stays refused
        next(wp)
    assert again.value is e


def test_a_window_ending_exactly_at_a_stop_point_samples_it_as_the_batch_does():
    """A cycle dividing the time of the stop at D exactly, and a window whose last sample is
    that instant: the sample belongs to the segment after the stop (the last starting at or
    before it), so the look-ahead must reach past it (with the stop at D itself the window's
    last jerk was the arriving line's, not the batch's)."""
    points = parse_points(LAP)
    timed = core.time_segments(_segments(points), ROBOT)
    at_d = next(ts.t_end for ts in timed if ts.segment.name == "Line C-D")
    k = next(k for k in range(2000, 3000) if k * (at_d / k) == at_d)
    cycle = at_d / k
    plan = build_segments(points, PlanSettings(cycle=cycle).with_file_limits(points.limits), ROBOT)
    batch = plan_segments(plan, ROBOT, check)
    wp = WindowPlanner(plan, ROBOT, check, (k + 1) * cycle, whole=0)
    ws = list(wp)
    assert ws[0].task.t[-1] == at_d and ws[0].stop > at_d
    _assert_batch(ws, batch.task, batch.joint, k + 1)


def test_the_memory_the_planner_allocates_does_not_grow_with_the_program():
    """tracemalloc over the first 12 windows of 30 and of 1000 laps (2 min and 67 min, 10,000
    segments): the same peak, the look-ahead's (the segment plans made before, the IK's
    workspace by a first window); one int a point of the program would add 170 kB."""
    import tracemalloc

    lap = _segments(parse_points(LAP))
    next(WindowPlanner(lap, ROBOT, check, 0.5, whole=0))
    peaks = []
    for laps in (30, 1000):
        plan = repeat_plan(lap, laps)
        tracemalloc.start()
        wp = WindowPlanner(plan, ROBOT, check, 0.5)
        for _ in range(12):
            next(wp)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[1] <= 1.05 * peaks[0] + 20_000, peaks


@pytest.mark.parametrize("whole", [0, 100])
def test_sample_at_the_grid_times_is_the_windows_bit_for_bit(whole):
    """``WindowPlanner.sample_at``: a second planner sampled at each window's grid times gives
    that window's numbers and segments (the online changes sample the same trajectory off the
    grid); ``next_stop`` is a stop point at or after the time asked, ``end`` the duration."""
    plan = _segments(parse_points(LAP))
    ws = list(WindowPlanner(plan, ROBOT, check, 0.25, whole=whole))
    other = WindowPlanner(plan, ROBOT, check, 0.25, whole=whole)
    for w in ws:
        stop = other.next_stop(float(w.task.t[0]))
        assert stop >= w.task.t[0]
        task, offset = other.sample_at(np.arange(w.offset, w.offset + w.samples, dtype=float) * other.cycle)
        for name in TCP:
            assert np.array_equal(getattr(task, name), getattr(w.task, name)), name
        assert np.array_equal(task.segment + offset, w.task.segment + w.segment_offset)
    assert other.end() == ws[-1].task.duration
    assert other.next_stop(ws[-1].task.duration) == ws[-1].task.duration
