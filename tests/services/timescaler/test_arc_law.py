"""Arcs get a speed spline where it pays (fastest.ArcSplineLaw): a jerk ramp from rest, the
speed as a cubic B-spline of arc length optimised under every limit, the mirrored ramp to rest.

Checked against independent truth: every limit by the finite-difference checker
(tests/limits_check.py) on the sampled trajectory; continuity of speed and acceleration at the
law's merges and across the plan's segment joins by finite differences of the law and of the
samples; never slower than the arc's S-curve with its limits lowered (the law before)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from shared.config import load_robot
from shared.points import parse_points
from shared.segmenting import build_segments
from shared.settings import PlanSettings
from shared.trajectory_check import check

from deltaplan.pipeline import plan
from services.timescaler import fastest as F
from services.timescaler.scurve import SCurve
from tests.limits_check import result_problems

ROBOT = load_robot()
HEADER = "name,x,y,z,rho,arc,q4,q5,v,v_blend"
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
ROBOT_LIMITS = PlanSettings()


def _arc(r: float, full: bool) -> str:
    mid = f"{-r},0" if full else f"0,{r}"
    end = f"{r},0" if full else f"{-r},0"
    return "\n".join([HEADER, f"A,{r},0,-1.40,0,0,0,0,,", f"B,{mid},-1.40,0,1,,,,", f"C,{end},-1.40,0,0,0,0,,"])


#: (label, points, settings): a half arc and a full circle at the thesis and the robot limits
CASES = {
    "half_thesis": (_arc(0.05, False), THESIS),
    "circle_thesis": (_arc(0.05, True), THESIS),
    "half_robot": (_arc(0.1, False), ROBOT_LIMITS),
    "circle_robot": (_arc(0.05, True), ROBOT_LIMITS),
}


def _segments(text: str, settings: PlanSettings):
    return build_segments(parse_points(text, "arc.csv"), settings, ROBOT)


def _lowered_scurve(segs, k: int) -> SCurve:
    """The arc's law before the spline: the S-curve with its limits lowered until it fits."""
    seg = segs.segments[k]
    fit = F._fit_scurve(seg, F._segment_path(segs, ROBOT, k), F._limits(seg, ROBOT), 0.0, 0.0,
                        float(segs.settings.cycle))
    assert fit is not None
    return fit[1]


@pytest.fixture(scope="module")
def chosen():
    out = {}
    for name, (text, settings) in CASES.items():
        segs = _segments(text, settings)
        out[name] = (segs, F.choose(segs, ROBOT, check, capped=True))
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_arc_keeps_every_limit_by_the_independent_check(name):
    text, settings = CASES[name]
    r = plan(parse_points(text, f"{name}.csv"), ROBOT, settings)
    assert r.report.ok, [v.message for v in r.report.violations]
    problems = result_problems(r, ROBOT)
    assert not problems, problems
    assert r.report.duration >= r.task.time_optimal_bound


@pytest.mark.parametrize("name", list(CASES))
def test_arc_is_never_slower_than_the_lowered_scurve(chosen, name):
    segs, choice = chosen[name]
    arcs = [s.index for s in segs.segments if s.kind == "arc"]
    assert arcs
    for k in arcs:
        before = _lowered_scurve(segs, k)
        law = choice.laws[k]
        assert law.duration <= before.duration * (1 + 1e-12)


def test_the_half_arc_at_the_robot_limits_takes_the_spline_and_is_faster(chosen):
    """There the normal acceleration v^2 / r caps the S-curve's speed along its whole way; the
    spline rides the limit: at least 3 % faster (1.256 -> 1.198 x the bound on bench.limits)."""
    segs, choice = chosen["half_robot"]
    k = next(s.index for s in segs.segments if s.kind == "arc")
    law = choice.laws[k]
    assert isinstance(law, F.ArcSplineLaw)
    assert law.duration < 0.97 * _lowered_scurve(segs, k).duration
    # the round trip of its parameters is exact
    again = F.ArcSplineLaw.from_dict(law.to_dict())
    t = np.linspace(0.0, law.duration, 777)
    for a, b in zip(law.evaluate(t), again.evaluate(t)):
        assert np.array_equal(a, b)


def test_arc_spline_law_is_c2_at_its_merges(chosen):
    """Finite differences of the law's own position and speed give its speed and acceleration
    everywhere (a jump at a merge would show as a difference far off), and at the two merges
    (ramp -> spline -> ramp) and at rest the speed and acceleration are continuous."""
    _, choice = chosen["half_robot"]
    law = next(v for v in choice.laws.values() if isinstance(v, F.ArcSplineLaw))
    T, tau = law.duration, law.tau
    h = 1e-6
    t = np.concatenate([np.linspace(h, T - h, 4001), [tau, T - tau]])
    s_p, v_p, _, _ = law.evaluate(t + h)
    s_m, v_m, _, _ = law.evaluate(t - h)
    _, v, a, j = law.evaluate(t)
    jmax = float(np.abs(j).max())
    # central differences: error O(h^2) in smooth parts, and at most jerk * h at a jerk jump
    assert np.abs((s_p - s_m) / (2 * h) - v).max() < 1e-6 * max(1.0, float(v.max()))
    assert np.abs((v_p - v_m) / (2 * h) - a).max() < 2 * jmax * h + 1e-6
    # one-sided limits at the merges agree
    for tm in (tau, T - tau):
        lo = law.evaluate(np.array([tm - 1e-9]))
        hi = law.evaluate(np.array([tm + 1e-9]))
        assert abs(lo[1][0] - hi[1][0]) < 1e-7
        assert abs(lo[2][0] - hi[2][0]) < 1e-6 * max(1.0, law.a_e) + 2e-9 * jmax
    start = law.evaluate(np.array([0.0, T]))[:3]
    assert np.all(start[1] == 0.0) and np.all(start[2] == 0.0)
    assert start[0][0] == 0.0 and math.isclose(start[0][1], law.length, rel_tol=1e-12)


@pytest.mark.parametrize("name", list(CASES))
def test_velocity_and_acceleration_continuous_across_the_joins(name):
    """Across every segment join (rest -> arc -> rest; the reorientations at the ends) the
    sampled TCP velocity and acceleration (finite differences of the positions) change by no
    more than the jerk limit allows in a cycle: C2 at the merges."""
    text, settings = CASES[name]
    r = plan(parse_points(text, f"{name}.csv"), ROBOT, settings)
    task = r.task
    dt = float(np.diff(task.t[:2])[0])
    pos = np.asarray(task.pos)
    vel = np.diff(pos, axis=0) / dt
    acc = np.diff(pos, n=2, axis=0) / dt ** 2
    seg = np.asarray(task.segment)
    joins = np.nonzero(np.diff(seg))[0]
    assert joins.size >= 1 or len(task.segments) == 1
    j_max = max(s.j_max for s in task.segments)
    a_max = max(s.a_max for s in task.segments)
    for i in joins:
        lo, hi = max(i - 3, 0), min(i + 3, acc.shape[0] - 1)
        dv = np.linalg.norm(np.diff(vel[lo:hi + 1], axis=0), axis=1)
        da = np.linalg.norm(np.diff(acc[lo:hi], axis=0), axis=1)
        assert dv.max(initial=0.0) <= a_max * dt * (1 + 1e-6) + 1e-9
        assert da.max(initial=0.0) <= j_max * dt * (1 + 1e-6) + 1e-6
    # the trajectory starts and ends at rest
    assert np.linalg.norm(vel[0]) <= a_max * dt and np.linalg.norm(vel[-1]) <= a_max * dt
