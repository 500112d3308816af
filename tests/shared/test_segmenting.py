"""The segmenter's rules (thesis 3.5.1), one by one, and the segments it builds."""
import math

import numpy as np
import pytest

from shared import geometry as geo
from shared.config import load_robot
from shared.errors import PointError, SegmentError
from shared.points import parse_points, read_points
from shared.segmenting import build_segments
from shared.settings import PlanSettings

from tests.conftest import example

ROBOT = load_robot()
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)
HEADER = "name,x,y,z,rho,arc,q4,q5,v,v_blend\n"


def build(rows: str, settings=THESIS):
    return build_segments(parse_points(HEADER + rows), settings, ROBOT)


def error_of(rows: str, exc=PointError):
    with pytest.raises(exc) as info:
        build(rows)
    return info.value


def test_pick_and_place_segments():
    plan = build_segments(read_points(example("pick_and_place.csv")), THESIS, ROBOT)
    assert [s.name for s in plan.segments] == ["Line A-B", "Blend at B", "Line B-C", "Blend at C", "Line C-D"]
    l1, b1, l2, b2, l3 = plan.segments
    assert (l1.v_start, l1.v_end) == (0.0, 0.05)
    assert (b1.v_start, b1.v_mid, b1.v_end) == (0.05, 0.03, 0.05)
    assert (l2.v_start, l2.v_end, l3.v_start, l3.v_end) == (0.05, 0.05, 0.05, 0.0)
    # the first line ends rho before B; the blend ends on the next line, rho after B
    B = np.array([0.0408, -0.0483, -1.35])
    np.testing.assert_allclose(l1.geometry.end, B - [0, 0, 0.04], atol=1e-15)
    n_out = np.array([-0.1 - 0.0408, 0.1 + 0.0483, 0.0])
    n_out /= np.linalg.norm(n_out)
    np.testing.assert_allclose(b1.geometry.end, B + 0.04 * n_out, atol=1e-12)
    np.testing.assert_allclose(l2.geometry.start, b1.geometry.end, atol=0)
    assert len(plan.keyframes) == 4


def test_no_blend_at_first_or_last_point():
    assert "first point" in str(error_of("A,0,0,-1.4,0.01,0,0,0,,\nB,0.1,0,-1.4,0,0,0,0,,\n"))
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.01,0,0,0,,\n")
    assert e.point == "B" and e.field == "rho" and "last point" in str(e)


def test_no_two_arc_flags_in_a_row():
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0,1,,,,\nC,0.1,0.1,-1.4,0,1,,,,\nD,0,0.1,-1.4,0,0,0,0,,\n")
    assert e.point == "C" and "two arc points" in str(e)


def test_no_blend_at_an_arc_point():
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.01,1,,,,\nC,0.1,0.1,-1.4,0,0,0,0,,\n")
    assert e.point == "B" and "arc point" in str(e)


def test_a_line_into_an_arc_is_a_g2_blend_cut_rho_along_each():
    # A-B a line along +x into the half circle B-C-D (centre (0.1, 0.05), r 0.05); blend at B
    plan = build("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.02,0,,,,\nC,0.15,0.05,-1.4,0,1,,,,\nD,0.1,0.1,-1.4,0,0,0,0,,\n")
    assert [s.name for s in plan.segments] == ["Line A-B", "Blend at B", "Arc B-C-D"]
    line, blend, arc = plan.segments
    assert isinstance(blend.geometry, geo.G2Blend)
    np.testing.assert_array_equal(line.geometry.end, [0.08, 0.0, -1.4])
    assert arc.geometry.length == pytest.approx(0.05 * math.pi - 0.02, abs=1e-15)
    assert arc.geometry.radius == pytest.approx(0.05, abs=1e-15)
    np.testing.assert_array_equal(blend.geometry.start, line.geometry.end)
    np.testing.assert_array_equal(blend.geometry.end, arc.geometry.start)
    # the arc runs from the blend's speed (v_max, v blank at B) to rest at D
    assert (line.v_end, blend.v_start, blend.v_mid, arc.v_start, arc.v_end) == (0.05, 0.05, 0.05, 0.05, 0.0)


def test_arc_arc_and_arc_line_blends():
    plan = build_segments(read_points(example("line_arc_blends.csv")), PlanSettings(), ROBOT)
    kinds = [(s.kind.value, type(s.geometry).__name__) for s in plan.segments]
    assert kinds == [("line", "Line"), ("blend", "G2Blend"), ("arc", "Arc"), ("blend", "G2Blend"),
                     ("arc", "Arc"), ("blend", "G2Blend"), ("line", "Line")]
    segs = plan.segments
    for a, b in zip(segs, segs[1:]):      # each blend starts at its arriving piece's end, exactly
        np.testing.assert_array_equal(a.geometry.end, b.geometry.start)
    # F: v = 0.1, p = 0.3: the blend's middle at (1 - p) v (thesis 3.32)
    assert segs[5].v_mid == pytest.approx(0.07, rel=1e-15) and segs[5].fixed_speed


def test_an_arc_too_short_for_its_blends_names_the_point():
    # the half circle B-C-D is 0.157 m long: blends of 0.09 m at both ends overlap on it
    rows = ("A,-0.1,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.09,0,,,,\nC,0.15,0.05,-1.4,0,1,,,,\n"
            "D,0.1,0.1,-1.4,0.09,0,,,,\nE,0,0.1,-1.4,0,0,0,0,,\n")
    e = error_of(rows)
    assert e.point == "D" and e.field == "rho" and "overlap on arc B-C-D" in str(e)
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.2,0,,,,\nC,0.15,0.05,-1.4,0,1,,,,\nD,0.1,0.1,-1.4,0,0,0,0,,\n")
    assert e.point == "B" and e.field == "rho"
    assert "\n" not in str(e)


def test_p_and_v_blend_exclude_each_other():
    head = "name,x,y,z,rho,arc,q4,q5,v,v_blend,p\n"
    rows = "A,0,0,-1.4,0,0,0,0,,,\nB,0.1,0,-1.4,0.02,0,,,,0.03,0.2\nC,0.1,0.1,-1.4,0,0,0,0,,,\n"
    with pytest.raises(PointError) as info:
        build_segments(parse_points(head + rows), THESIS, ROBOT)
    assert info.value.point == "B" and info.value.field == "p" and "not both" in str(info.value)
    rows = "A,0,0,-1.4,0,0,0,0,,,0.2\nB,0.1,0,-1.4,0,0,0,0,,,\n"
    with pytest.raises(PointError) as info:
        build_segments(parse_points(head + rows), THESIS, ROBOT)
    assert info.value.point == "A" and info.value.field == "p"


def test_p_slows_a_line_line_blend_relative_to_its_entry():
    head = "name,x,y,z,rho,arc,q4,q5,v,v_blend,p\n"
    rows = "A,0,0,-1.4,0,0,0,0,,,\nB,0.1,0,-1.4,0.02,0,,,0.04,,0.25\nC,0.1,0.1,-1.4,0,0,0,0,,,\n"
    blend = build_segments(parse_points(head + rows), THESIS, ROBOT).segments[1]
    assert (blend.v_start, blend.v_mid) == (0.04, 0.75 * 0.04)


def test_orientation_at_first_and_last_point():
    e = error_of("A,0,0,-1.4,0,0,,,,\nB,0.1,0,-1.4,0,0,0,0,,\n")
    assert e.point == "A" and "orientation" in str(e)
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0,0,,,,\n")
    assert e.point == "B"


def test_no_blend_at_a_reorientation():
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.01,0,0,0,,\n"
                 "B2,0.1,0,-1.4,0,0,30,0,,\nC,0.1,0.1,-1.4,0,0,0,0,,\n")
    assert e.point == "B" and "reorientation" in str(e)


def test_reorientation_needs_a_change_and_both_orientations():
    assert "repeats point" in str(error_of("A,0,0,-1.4,0,0,0,0,,\nB,0,0,-1.4,0,0,0,0,,\n"))
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0,0,,,,\nB2,0.1,0,-1.4,0,0,30,0,,\nC,0.2,0,-1.4,0,0,0,0,,\n")
    assert e.point == "B2" and "both points" in str(e)


def test_arc_points_distinct():
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0,1,,,,\nC,0.1,0,-1.4,0,0,0,0,,\n")
    assert e.point == "B"


def test_collinear_arc_points_are_named():
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0,1,,,,\nC,0.2,0,-1.4,0,0,0,0,,\n")
    assert e.point == "B" and "arc A-B-C" in str(e)


def test_full_circle_when_first_and_last_coincide():
    plan = build("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0,1,,,,\nA,0,0,-1.4,0,0,0,0,,\n")
    arc = plan.segments[0].geometry
    assert plan.segments[0].kind == "arc"
    assert arc.length == pytest.approx(math.pi * 0.1, rel=1e-12)


def test_overlapping_blends_are_named():
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.06,0,,,,\nC,0.1,0.1,-1.4,0.05,0,,,,\nD,0.2,0.1,-1.4,0,0,0,0,,\n")
    assert e.point == "C" and "overlap" in str(e) and "line B-C" in str(e)


def test_blend_longer_than_its_line():
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.03,0,-1.4,0.05,0,,,,\nC,0.03,0.2,-1.4,0,0,0,0,,\n")
    assert e.point == "B" and "reaches past" in str(e)


def test_collinear_corner_is_a_straight_blend():
    plan = build("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.02,0,,,0.05,0.03\nC,0.2,0,-1.4,0,0,0,0,,\n")
    blend = plan.segments[1]
    assert blend.kind == "blend" and blend.length == pytest.approx(0.04, abs=1e-15)


def test_full_reversal_is_refused():
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.02,0,,,,\nC,0.0,0,-1.4,0,0,0,0,,\n")
    assert e.point == "B" and "turns back" in str(e)


def test_speed_rules():
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0,0,,,,0.02\nC,0.1,0.1,-1.4,0,0,0,0,,\n")
    assert e.field == "v_blend"
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0,0,,,0.03,\nC,0.1,0.1,-1.4,0,0,0,0,,\n")
    assert e.field == "v" and "stops" in str(e)
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.02,0,,,0.08,\nC,0.1,0.1,-1.4,0,0,0,0,,\n", SegmentError)
    assert e.segment == "Line A-B" and e.limit == 0.05
    e = error_of("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.02,0,,,0,0\nC,0.1,0.1,-1.4,0,0,0,0,,\n", SegmentError)
    assert e.segment == "Blend at B"


def test_blank_speeds_take_the_limit_and_no_slow_down():
    plan = build("A,0,0,-1.4,0,0,0,0,,\nB,0.1,0,-1.4,0.02,0,,,,\nC,0.1,0.1,-1.4,0,0,0,0,,\n")
    line, blend, _ = plan.segments
    assert line.v_end == 0.05 and blend.v_mid == 0.05


def test_per_point_limit_overrides():
    rows = "name,x,y,z,rho,q4,q5,v_max,a_max\nA,0,0,-1.4,0,0,0,,\nB,0.1,0,-1.4,0,0,0,0.02,0.1\n"
    plan = build_segments(parse_points(rows), THESIS, ROBOT)
    assert (plan.segments[0].v_max, plan.segments[0].a_max, plan.segments[0].j_max) == (0.02, 0.1, 0.4)


def test_segment_plan_round_trips_exactly():
    plan = build_segments(read_points(example("arc_and_wrist.csv")), PlanSettings(v_max=0.1, a_max=0.5, j_max=2),
                          ROBOT)
    again = type(plan).from_dict(plan.to_dict())
    assert again.to_dict() == plan.to_dict()
    s = np.linspace(0, plan.segments[1].length, 7)
    for a, b in zip(plan.segments, again.segments):
        if a.geometry is not None:
            s = np.linspace(0, a.length, 7)
            for x, y in zip(a.geometry.evaluate(s), b.geometry.evaluate(s)):
                assert np.array_equal(x, y)


# --------------------------------------------------------------------------- joint moves (ptp)

PTP_HEADER = "name,x,y,z,rho,arc,q4,q5,v,v_blend,move\n"


def build_ptp(rows: str, settings=THESIS):
    return build_segments(parse_points(PTP_HEADER + rows), settings, ROBOT)


def test_a_ptp_move_is_a_joint_segment_between_the_iks_of_its_two_poses():
    from shared import kinematics as kin
    from shared.joint_move import JointMove
    from shared.segments import SegmentKind
    plan = build_ptp("A,0.1,0,-1.4,0,0,0,0,,,\nB,0.1,0,-1.3,0,0,0,0,,,\nC,-0.1,0.1,-1.3,0,0,30,5,,,ptp\n"
                     "D,-0.1,0.1,-1.4,0,0,30,5,,,\n")
    assert [(s.kind, s.name) for s in plan.segments] == [
        (SegmentKind.LINE, "Line A-B"), (SegmentKind.PTP, "PTP B-C"), (SegmentKind.LINE, "Line C-D")]
    ptp = plan.segments[1]
    assert isinstance(ptp.geometry, JointMove) and (ptp.v_start, ptp.v_end, ptp.point) == (0.0, 0.0, 2)
    assert (ptp.v_max, ptp.a_max, ptp.j_max) == (0.05, 0.2, 0.4)   # the TCP limits as for any move
    fk = kin.forward(np.array([ptp.geometry.q_start, ptp.geometry.q_end]), ROBOT).tcp
    np.testing.assert_allclose(fk, [[0.1, 0, -1.3], [-0.1, 0.1, -1.3]], atol=1e-12)
    np.testing.assert_allclose(ptp.geometry.q_end[3:], np.radians([30, 5]), atol=0)
    # the lines around it stop at its ends
    assert plan.segments[0].v_end == 0.0 and plan.segments[2].v_start == 0.0


@pytest.mark.parametrize("rows, point, field, words", [
    ("A,0.1,0,-1.4,0,0,0,0,,,ptp\nB,0.1,0,-1.3,0,0,0,0,,,\n", "A", "move", "the first point has no move to it"),
    ("A,0.1,0,-1.4,0,0,0,0,,,\nB,0.1,0,-1.3,0,0,,,,,ptp\nC,0,0,-1.3,0,0,0,0,,,\n", "B", "q4",
     "a ptp move needs the wrist orientation (q4, q5) at both its ends"),
    ("A,0.1,0,-1.4,0,0,0,0,,,\nB,0.1,0,-1.3,0.02,0,0,0,,,\nC,0,0,-1.3,0,0,0,0,,,ptp\n", "B", "rho",
     "no blend at either end of a ptp move"),
    ("A,0.1,0,-1.4,0,0,0,0,,,\nB,0.1,0.05,-1.3,0,1,,,,,\nC,0,0,-1.3,0,0,0,0,,,ptp\n", "C", "move",
     "ends the arc through B"),
    ("A,0.1,0,-1.4,0,0,0,0,,,\nB,0.1,0,-0.6,0,0,0,0,,,ptp\n", "B", "x", "is out of the robot's reach"),
])
def test_a_ptp_move_that_breaks_a_rule_is_refused_naming_the_point(rows, point, field, words):
    with pytest.raises(PointError) as info:
        build_ptp(rows)
    assert (info.value.point, info.value.field) == (point, field) and words in str(info.value)


def test_a_ptp_move_next_to_an_arc_is_not_blended_it_stops_there():
    """A blend joins lines and arcs, never a joint move (its TCP path is not known before the
    joints are): a radius where an arc meets a ptp move, at either end of the arc, is refused
    naming the point; with rho 0 the arc runs from rest to rest and the move starts and ends
    there."""
    from shared.segments import SegmentKind
    arc_then_ptp = ("A,0.1,0,-1.4,0,0,0,0,,,\nB,0.15,0.05,-1.4,0,1,,,,,\nC,0.1,0.1,-1.4,{rho},0,0,0,,,\n"
                    "D,0,0.1,-1.3,0,0,0,0,,,ptp\n")
    ptp_then_arc = ("A,0,0,-1.3,0,0,0,0,,,\nB,0.1,0,-1.4,{rho},0,0,0,,,ptp\nC,0.15,0.05,-1.4,0,1,,,,,\n"
                    "D,0.1,0.1,-1.4,0,0,0,0,,,\n")
    for rows, point in ((arc_then_ptp, "C"), (ptp_then_arc, "B")):
        with pytest.raises(PointError) as info:
            build_ptp(rows.format(rho=0.02))
        assert (info.value.point, info.value.field) == (point, "rho")
        assert "no blend at either end of a ptp move" in str(info.value)
        plan = build_ptp(rows.format(rho=0))
        kinds = [s.kind for s in plan.segments]
        assert set(kinds) == {SegmentKind.ARC, SegmentKind.PTP}
        arc = plan.segments[kinds.index(SegmentKind.ARC)]
        assert (arc.v_start, arc.v_end) == (0.0, 0.0)
        assert not any(s.kind == SegmentKind.BLEND for s in plan.segments)
