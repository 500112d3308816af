"""Fuzzing the planner end to end: random but valid-looking points files through
deltaplan.pipeline.plan_points (build_segments -> time_scale -> check).

Every outcome is a PlanResult (report ok, or not ok with its violations) or a documented
DeltaplanError (InputError, PointError, SegmentError, GeometryError, KinematicsError, LimitError,
RunTooLargeError), within
5 s; never another exception and never a NaN or inf in any output array or report value.  What
plans also survives the bus: the segments, task and report messages decode back into equal core
objects.  Paths are small (2-5 points, tens of cm, cycles of 2-4 ms) so a few hundred plans
take seconds; one input in ten gets an extreme value (huge or tiny coordinates, speeds and
limits, repeated, collinear or reversing points); one point in five is a joint move (ptp); one
orientation in four is a tool-axis direction (some pointing up: no wrist reaches them); one
plan in three is for a tool; a blend may have a relative slow-down p and meet an arc (a G2
blend).
"""
from __future__ import annotations

import contextlib
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st

from shared.config import load_robot
from shared.errors import (
    GeometryError,
    InputError,
    KinematicsError,
    LimitError,
    PointError,
    RunTooLargeError,
    SegmentError,
)
from shared.plan_messages import Segments
from shared.points import parse_points
from shared.registry import decode
from shared.settings import PlanSettings
from shared.tools import Tool
from shared.trajectory import TcpTrajectory

from deltaplan.pipeline import PlanResult, plan_points
from services.timescaler import core as timescaler
from tests.fuzz._support import assert_finite, check_error, fuzz, outcome

#: the shipped robot with a tool its settings may name (TCP beside the flange, axis bent 30 deg)
ROBOT = dataclasses.replace(load_robot(), tools=(Tool("gripper", (0.04, -0.015, 0.08), (0.0, math.radians(30), 0.0)),))
DOCUMENTED = (InputError, PointError, SegmentError, GeometryError, KinematicsError, LimitError,
              RunTooLargeError)
ENV = dict(robot="rl5-1450", run="20260101T000000000Z-fuzz02")

EXTREME = st.sampled_from([1e6, -1e6, 1e308, -1e308, 1e-300, 5e-324, 0.0, -0.0, 1e-9, 1e3])


def _num(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False).map(lambda x: round(x, 4))


@st.composite
def points_csv(draw) -> str:
    n = draw(st.integers(2, 5))
    rows = []
    prev = None
    for i in range(n):
        if prev is not None and draw(st.integers(0, 9)) == 0:
            x, y, z = prev                                 # same position: a reorientation
        elif i >= 2 and draw(st.integers(0, 14)) == 0:
            x, y, z = rows[i - 2][1:4]                     # back to the point before: a reversal
        else:
            x, y, z = draw(_num(-0.25, 0.25)), draw(_num(-0.25, 0.25)), draw(_num(-1.5, -1.25))
        inner = 0 < i < n - 1
        rho = draw(st.sampled_from([0.0, 0.0, 0.01, 0.03])) if inner or draw(st.integers(0, 39)) == 0 else 0.0
        arc = 1 if inner and (x, y, z) != prev and draw(st.integers(0, 4)) == 0 else 0
        orient = i in (0, n - 1) or draw(st.integers(0, 3)) == 0
        if draw(st.integers(0, 29)) == 0:
            orient = not orient
        q4 = draw(_num(-90, 90)) if orient else None
        q5 = draw(_num(-30, 30)) if orient else None
        axis = [None, None, None]
        if orient and draw(st.integers(0, 3)) == 0:         # the tool's axis instead of q4 / q5
            q4 = q5 = None
            axis = [draw(_num(-0.8, 0.8)), draw(_num(-0.8, 0.8)), draw(st.sampled_from([-1.0, -1.0, -1.0, 1.0]))]
        v = draw(st.sampled_from([None, None, 0.0, 0.05, 0.2, 1.0])) if rho or draw(st.integers(0, 19)) == 0 else None
        vb = draw(st.sampled_from([None, 0.0, 0.03, 0.1])) if rho or draw(st.integers(0, 39)) == 0 else None
        slow = draw(st.sampled_from([None, None, 0.0, 0.3, 1.0])) if rho or draw(st.integers(0, 39)) == 0 else None
        lim = [draw(st.sampled_from([None, None, None, 0.1, 1.0, 5.0])) for _ in range(3)]
        move = "ptp" if i > 0 and not arc and draw(st.integers(0, 4)) == 0 else None   # a joint move
        row = [f"P{i}", x, y, z, rho, arc, q4, q5, v, vb, slow, *lim, *axis, move]
        if draw(st.integers(0, 9)) == 0:                   # one extreme value (in the axis if given)
            row[draw(st.integers(1, len(row) - (2 if axis[0] is not None else 5)))] = draw(EXTREME)
        rows.append(row)
        prev = (row[1], row[2], row[3])
    header = "name,x,y,z,rho,arc,q4,q5,v,v_blend,p,v_max,a_max,j_max,axis_x,axis_y,axis_z,move"
    def cell(c):
        return "" if c is None else (str(c) if isinstance(c, (int, str)) else repr(float(c)))
    return "\n".join([header] + [",".join(cell(c) for c in row) for row in rows]) + "\n"


SETTINGS = st.builds(
    PlanSettings,
    v_max=st.sampled_from([None, 0.05, 0.5, 1.5]), a_max=st.sampled_from([None, 1.0, 10.0]),
    j_max=st.sampled_from([None, 20.0, 200.0]), cycle=st.sampled_from([0.002, 0.004]),
    fastest=st.booleans(), tool=st.sampled_from([None, None, "gripper"]))


def _check_result(res: PlanResult) -> None:
    assert_finite(res.plan, "plan")
    assert_finite(res.task, "task")
    assert_finite(res.joint, "joint")
    assert_finite(res.report, "report")
    n = res.task.samples
    assert n >= 1 and res.joint.q.shape == (n, 5) and res.task.t.shape == (n,)
    assert np.all(np.diff(res.task.t) > 0)
    assert res.report.ok == (res.report.violation_count == 0) == (not res.report.violations)
    # through the bus: the stage adapters take back what the stages produced
    plan = Segments.from_msgpack(Segments.of(res.plan).with_envelope(**ENV).to_msgpack()).segment_plan()
    assert plan == res.plan
    task = decode(res.task.with_envelope(**ENV).to_msgpack())
    assert isinstance(task, TcpTrajectory)
    assert task.samples == n and np.array_equal(task.pos, res.task.pos) and task.segments == res.task.segments
    report = decode(res.report.with_envelope(**ENV).to_msgpack())
    assert report == res.report.with_envelope(**ENV)


@contextlib.contextmanager
def _max_samples(n: int):
    """A lower sample cap while fuzzing: a plan of minutes (a point 1000 m away, a speed limit
    of 1e-9 m/s) meets the cap's SegmentError at once instead of sampling for seconds."""
    old, timescaler.MAX_SAMPLES = timescaler.MAX_SAMPLES, n
    try:
        yield
    finally:
        timescaler.MAX_SAMPLES = old


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # overflow on extreme inputs, then refused
@fuzz(300)
@given(points_csv(), SETTINGS)
def test_plans_of_random_points_files_are_results_or_documented_errors(text, settings):
    points, err = outcome(lambda: parse_points(text, "fuzz.csv"), (InputError,))
    if err is not None:
        check_error(err)
        event("InputError (file)")
        return
    with _max_samples(50_000):
        res, err = outcome(lambda: plan_points(points, ROBOT, settings), DOCUMENTED, seconds=5.0)
    event("planned" if err is None else type(err).__name__)
    if err is not None:
        check_error(err)
        return
    event("report ok" if res.report.ok else "report with violations")
    if any(s.kind == "ptp" for s in res.task.segments):
        event("planned with a joint move")
    if res.task.tool is not None:
        event("planned with a tool")
    if any(type(s.geometry).__name__ == "G2Blend" for s in res.plan.segments):
        event("planned with a blend beside an arc")
    _check_result(res)
