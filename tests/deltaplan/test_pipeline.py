"""PlanResult.plan is the plan that was sampled: it carries the speeds the planning loop chose
for the blanks (not the segmenter's, which leave blank speeds at the limit and blend middles at
no slow-down), and the summary prints them."""
from __future__ import annotations

import msgpack
import numpy as np
import pytest

from shared.codec import pack
from shared.config import load_robot
from shared.plan_files import summary
from shared.points import parse_points
from shared.report import Report
from shared.segmenting import build_segments
from shared.settings import PlanSettings
from shared.trajectory_check import check

from deltaplan.pipeline import plan_points
from services.timescaler.core import time_scale
from services.timescaler.fastest import choose

ROBOT = load_robot()
# the thesis pick-and-place with the speeds left blank (README: "--fastest, speeds blank")
BLANK = """name,x,y,z,rho,arc,q4,q5,v,v_blend
A,0.0408,-0.0483,-1.46,0,0,-49.8,0,,
B,0.0408,-0.0483,-1.35,0.04,0,-49.8,0,,
C,-0.1,0.1,-1.35,0.05,0,-49.8,0,,
D,-0.15,0.15,-1.46,0,0,-49.8,0,,
"""
FAST = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4, cycle=0.002, fastest=True)


@pytest.fixture(scope="module")
def fastest():
    return plan_points(parse_points(BLANK), ROBOT, FAST)


def _speeds(plan):
    return [(s.v_start, s.v_end, s.v_mid) for s in plan.segments]


def test_fastest_plan_carries_the_chosen_speeds(fastest):
    before = build_segments(parse_points(BLANK), FAST, ROBOT)
    assert _speeds(fastest.plan) != _speeds(before)        # the pass did choose other speeds
    blends = [s for s in fastest.plan.segments if s.kind == "blend"]
    assert any(s.v_mid < 0.9 * s.v_max for s in blends)     # a chosen dip (B: 0.040 m/s)
    # the speeds in the plan are the ones the trajectory moves at: |v| at each segment's start
    speed = np.linalg.norm(fastest.task.vel, axis=1)
    cycle = fastest.task.cycle
    for seg, info in zip(fastest.plan.segments, fastest.task.segments):
        k = int(round(info.t_start / cycle))
        assert abs(speed[min(k, len(speed) - 1)] - seg.v_start) <= FAST.a_max * cycle + 1e-9, seg.name
        if seg.kind == "blend":
            k = int(round((info.t_start + info.t_end) / 2 / cycle))
            assert abs(speed[k] - seg.v_mid) < 0.05 * seg.v_max, seg.name
    # and the trajectory is the one time_scale makes of the choice (no divergence)
    choice = choose(before, ROBOT, check, capped=True)
    direct = time_scale(choice.plan, ROBOT, laws=choice.laws)
    assert np.array_equal(direct.pos, fastest.task.pos) and direct.duration == fastest.task.duration
    assert direct.time_optimal_bound == fastest.task.time_optimal_bound
    assert fastest.report.ok


def test_summary_prints_the_speeds_used(fastest):
    lines = summary(fastest.report)
    for seg in fastest.plan.segments:
        line = next(x for x in lines if x.startswith(f"  {seg.index:3d} {seg.name}"))
        assert f"v {seg.v_start:.4f} -> {seg.v_end:.4f}" in line, line
        assert (f"mid {seg.v_mid:.4f}" in line) == (seg.kind == "blend"), line
    # the report carries them: the same lines after the round trip of the Report message
    again = Report.from_msgpack(fastest.report.with_envelope(robot="rl5-1450").to_msgpack())
    assert summary(again) == lines
    # a report of an earlier version (no speeds) still reads, and prints no speeds
    old = msgpack.unpackb(fastest.report.to_msgpack())
    for row in old["segments"]:
        for k in ("v_start", "v_end", "v_mid"):
            del row[k]
    assert not any(" m/s" in x and " v " in x for x in summary(Report.from_msgpack(pack(old))))


def test_with_path_limits_the_plan_is_the_segmenters():
    """--path-limits keeps the thesis's meaning of the blanks too: the velocity limit, no slow-down."""
    settings = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4, cycle=0.002, path_limits=True)
    res = plan_points(parse_points(BLANK), ROBOT, settings)
    assert res.plan == build_segments(parse_points(BLANK), settings, ROBOT)
