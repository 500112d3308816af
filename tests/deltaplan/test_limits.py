"""Plans keep every limit by construction (issue 17, items 1, 2, 3, 7, 8).

At the thesis limits (0.05 m/s, 0.2 m/s^2, 0.4 m/s^3) arcs, a full circle, blends whose speeds
are blank, a blend whose given v_blend is too fast and a wrist-heavy move plan with exit 0, and
their samples keep every limit by an independent finite-difference check of the TCP vector and
the axes (tests/limits_check.py); with --strict the same inputs exit 3 naming each value the
planner would have lowered; the thesis trajectories are the thesis laws' bit for bit; with
--path-limits an arc has exactly the thesis's along-path S-curve and only the robot's own limits
refuse it; where the wrist sets the pace the TCP waits, near the time-optimal bound.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from shared.config import load_robot
from shared.points import parse_points, read_points
from shared.segmenting import build_segments
from shared.settings import PlanSettings

from bench.thesis import blank_speeds
from deltaplan.cli import main
from deltaplan.pipeline import plan
from services.timescaler.core import time_scale
from services.timescaler.scurve import plan_scurve
from tests.conftest import EXAMPLES, example
from tests.limits_check import limit_problems, result_problems

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
HEADER = "name,x,y,z,rho,arc,q4,q5,v,v_blend"
LIMITS = ["--v-max", "0.05", "--a-max", "0.2", "--j-max", "0.4"]

#: a 3-point half arc of 50 mm radius, a full circle of 50 mm radius, the thesis pick-and-place
#: with every speed blank, with v given and v_blend blank, and with a given v_blend too fast for
#: blend B, the small cuboid with every speed blank, a wrist-heavy move (2 mm while the wrist
#: turns 180 deg and q5 30 deg)
CASES = {
    "arc": "\n".join([HEADER, "A,0.05,0,-1.40,0,0,0,0,,", "B,0,0.05,-1.40,0,1,,,,", "C,-0.05,0,-1.40,0,0,0,0,,"]),
    "circle": "\n".join([HEADER, "A,0.05,0,-1.40,0,0,0,0,,", "B,-0.05,0,-1.40,0,1,,,,", "C,0.05,0,-1.40,0,0,0,0,,"]),
    "blank_blends": blank_speeds((EXAMPLES / "pick_and_place.csv").read_text()),
    "blank_v_blend": (EXAMPLES / "pick_and_place.csv").read_text().replace("0.05,0.03\n", "0.05,\n"),
    "fast_v_blend": (EXAMPLES / "pick_and_place.csv").read_text().replace("0.05,0.03\n", "0.05,0.05\n"),
    "blank_cuboid": blank_speeds((EXAMPLES / "cuboid_small.csv").read_text()),
    "wrist": "\n".join([HEADER, "A,0,0,-1.40,0,0,0,0,,", "B,0.002,0,-1.40,0,0,180,30,,"]),
}
#: the cases with a given value the planner must lower, and the words naming it
LOWERED = {
    "arc": ("Arc A-B-C", "jerk along the path 0.4 ->"),
    "circle": ("Arc A-B-C", "jerk along the path 0.4 ->"),
    "fast_v_blend": ("Blend at B", "mid speed 0.0500 ->"),
    "wrist": ("Line A-B", "so that the TCP arrives with the wrist"),
}


@pytest.fixture(scope="module")
def planned():
    return {name: plan(parse_points(text, f"{name}.csv"), ROBOT, THESIS) for name, text in CASES.items()}


@pytest.mark.parametrize("name", list(CASES))
def test_every_limit_kept_at_the_thesis_limits(planned, name):
    r = planned[name]
    assert r.report.ok, [v.message for v in r.report.violations]
    problems = result_problems(r, ROBOT)
    assert not problems, problems
    assert r.report.limits == "vector"
    # never faster than the lower bound, and what was lowered is said where it was needed
    assert r.report.duration >= r.task.time_optimal_bound
    if name in LOWERED:
        segment, words = LOWERED[name]
        assert any(a.segment == segment and words in a.message for a in r.report.adjustments), \
            [a.message for a in r.report.adjustments]
    else:
        assert r.report.adjustments == []


def test_the_independent_check_finds_what_the_thesis_laws_break():
    """The checker can fail: the arc with the thesis law at the thesis limits (--strict keeps
    it) breaks the TCP jerk by its normal part, and the finite differences see it."""
    r = plan(parse_points(CASES["arc"], "arc.csv"), ROBOT, PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4,
                                                                        strict=True))
    assert not r.report.ok
    problems = result_problems(r, ROBOT)
    assert any(p.startswith("TCP jerk 0.47") for p in problems), problems
    # and the wrist of the wrist-heavy move kept at the line's time breaks A4
    w = plan(parse_points(CASES["wrist"], "w.csv"), ROBOT, PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4,
                                                                        strict=True))
    assert any(p.startswith("A4 acceleration") for p in result_problems(w, ROBOT))


@pytest.mark.parametrize("name", list(LOWERED))
def test_strict_exits_3_naming_each_lowered_value(tmp_path, capsys, name):
    src = tmp_path / f"{name}.csv"
    src.write_text(CASES[name])
    rc = main(["plan", str(src), "-o", str(tmp_path / "out"), *LIMITS, "--strict"])
    assert rc == 3
    out = capsys.readouterr().out
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    strict = [v for v in report["violations"] if v["check"] == "strict"]
    segment, words = LOWERED[name]
    assert strict and all(v["value"] != v["limit"] for v in strict)      # given, and what keeps the limits
    assert any(v["segment"] == segment and words in v["message"] for v in strict), strict
    assert len(strict) == len(report["adjustments"])              # each lowered value, once
    assert f"would lower (--strict): {segment}" in out
    # without --strict the same file plans
    assert main(["plan", str(src), "-o", str(tmp_path / "ok"), *LIMITS]) == 0


@pytest.mark.parametrize("name", ["blank_blends", "blank_v_blend", "blank_cuboid"])
def test_strict_keeps_blank_speeds_free(tmp_path, name):
    """--strict keeps the given values; the blanks are as fast as allowed with or without it."""
    src = tmp_path / f"{name}.csv"
    src.write_text(CASES[name])
    assert main(["plan", str(src), "-o", str(tmp_path / "out"), *LIMITS, "--strict"]) == 0


@pytest.mark.parametrize("name, duration", [("pick_and_place.csv", 10.3014),
                                            ("cuboid_small.csv", 22.767),
                                            ("cuboid_large.csv", 23.397)])
def test_thesis_trajectories_are_the_thesis_laws_bit_for_bit(name, duration):
    """Nothing needs lowering at the thesis speeds and limits: the plan is the thesis laws'
    trajectory (time_scale of the segmenter's plan) array for array."""
    path = example(name)
    r = plan(read_points(path), ROBOT, THESIS)
    thesis = time_scale(build_segments(read_points(path), THESIS, ROBOT), ROBOT)
    assert r.report.ok and r.report.adjustments == []
    for name in ("t", "segment", "pos", "vel", "acc", "jerk", "q45", "dq45", "ddq45", "dddq45"):
        assert np.array_equal(getattr(r.task, name), getattr(thesis, name)), name
    assert r.task.duration == thesis.duration
    assert abs(r.task.duration - duration) < (5e-5 if duration == 10.3014 else 1e-3)   # as printed
    assert not result_problems(r, ROBOT)


def test_path_limits_arc_has_the_thesis_along_path_profile():
    """--path-limits: the arc at the thesis limits runs exactly the 7-phase S-curve with those
    limits along the path (its TCP jerk 0.477 m/s^3 includes the normal part the thesis
    neglected) and is within the robot's own limits, so it plans."""
    settings = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4, path_limits=True)
    r = plan(parse_points(CASES["arc"], "arc.csv"), ROBOT, settings)
    assert r.report.ok and r.report.limits == "path" and r.report.adjustments == []
    seg = r.plan.segments[0]
    law = plan_scurve(seg.length, 0.0, 0.0, 0.05, 0.2, 0.4)
    assert law.t_j1 > 0 and law.t_v > 0                  # the 7 phases: jerk phases and a cruise
    s, sd, sdd, _ = law.evaluate(np.clip(r.task.t, 0.0, law.duration))
    speed = np.linalg.norm(r.task.vel, axis=1)
    np.testing.assert_allclose(speed, sd, atol=1e-12)
    pos, d1, _, _ = seg.geometry.evaluate(s)
    np.testing.assert_allclose(r.task.pos, pos, atol=1e-12)
    tangential = np.einsum("ij,ij->i", r.task.acc, d1)
    np.testing.assert_allclose(tangential, sdd, atol=1e-12)
    assert r.report.peaks["tcp_jerk"].value > 0.4     # the vector is not bounded by 0.4 ...
    assert r.report.peaks["tcp_jerk"].limit == ROBOT.tcp.jerk      # ... but by the robot's own
    problems = limit_problems(r.task.t, r.task.pos, r.joint.q, ROBOT, v_max=0.05, a_max=ROBOT.tcp.acceleration,
                              j_max=ROBOT.tcp.jerk)
    assert not problems, problems


def test_path_limits_refused_only_by_the_robots_own_limits(tmp_path, capsys):
    """A 5 mm arc at 1 m/s along the path: its normal acceleration v^2 / r breaks the robot's
    own TCP limit, the only one that refuses it (exit 3, the violation's limit is the robot's)."""
    src = tmp_path / "small_arc.csv"
    src.write_text("\n".join([HEADER, "A,0.005,0,-1.40,0,0,0,0,,", "B,0,0.005,-1.40,0,1,,,,",
                              "C,-0.005,0,-1.40,0,0,0,0,,"]))
    rc = main(["plan", str(src), "-o", str(tmp_path / "out"), "--v-max", "1", "--a-max", "10",
               "--j-max", "200", "--path-limits"])
    assert rc == 3
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["limits"] == "path"
    tcp = [v for v in report["violations"] if v["axis"] == "tcp"]
    assert tcp and {v["limit"] for v in tcp if v["check"] == "tcp_acceleration"} == {ROBOT.tcp.acceleration}
    assert "limits: --path-limits" in capsys.readouterr().out
    # without --path-limits the planner lowers the arc's profile instead and it plans
    assert main(["plan", str(src), "-o", str(tmp_path / "vec"), "--v-max", "1", "--a-max", "10",
                 "--j-max", "200"]) == 0


WRIST_FAST = "\n".join([HEADER, "A,0,0,-1.40,0,0,0,0,,", "B,0.02,0,-1.40,0,0,180,0,,"])


def test_the_tcp_waits_for_the_wrist_near_the_bound():
    """A 20 mm line at the robot's own limits while the wrist turns 180 deg: the line alone takes
    0.15 s, the wrist 0.84 s; the TCP slows so both arrive together, within 1.10 x the
    time-optimal bound, every limit kept."""
    r = plan(parse_points(WRIST_FAST, "w.csv"), ROBOT, PlanSettings())
    assert r.report.ok, [v.message for v in r.report.violations]
    assert not result_problems(r, ROBOT)
    assert r.report.duration <= 1.10 * r.task.time_optimal_bound
    wait = [a for a in r.report.adjustments if a.quantity == "duration"]
    assert len(wait) == 1 and wait[0].used == pytest.approx(r.report.duration, rel=1e-3)
