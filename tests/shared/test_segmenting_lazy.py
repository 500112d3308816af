"""The lazy segmenting (shared.segmenting.lazy_segments): the same segments as build_segments,
built one by one and forgotten behind; every check of the points up front, a segment's own
errors when it is reached; the count and the blank speeds from the points."""
import pytest

from shared.config import load_robot
from shared.errors import PointError, SegmentError, WindowError
from shared.limits import STREAM_LIMITS
from shared.points import parse_points, read_points
from shared.segmenting import build_segments, lazy_segments
from shared.settings import PlanSettings
from shared.trajectory_check import check

from services.timescaler.planning import chooses_speeds
from services.timescaler.windows import WindowPlanner
from tests.conftest import EXAMPLES

ROBOT = load_robot()
HEAD = "# limits: v_max=0.5 a_max=5 j_max=50\nname,x,y,z,rho,arc,q4,q5,v,v_blend\n"
#: 30 corners blended at 0.02 m, every speed given, then a blend too wide for its line
ZIGZAG = "".join(f"P{i},{0.05 * (i % 2):.2f},{0.01 * i:.2f},-1.40,{0.02 if 0 < i < 30 else 0},0,"
                 f"{'0,0' if i in (0, 30) else ','},{'0.1,0.1' if 0 < i < 30 else ','}\n" for i in range(31))


def _settings(points):
    return PlanSettings().with_file_limits(points.limits)


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.csv")))
def test_the_segments_of_build_segments(name):
    points = read_points(EXAMPLES / name)
    whole = build_segments(points, _settings(points), ROBOT, STREAM_LIMITS)
    lazy = lazy_segments(points, _settings(points), ROBOT, STREAM_LIMITS)
    assert lazy.count == len(whole.segments)
    assert (lazy.keyframes, lazy.settings, lazy.point_names) == (whole.keyframes, whole.settings, whole.point_names)
    assert lazy.blank_speeds == chooses_speeds(whole)
    assert lazy.built == 0                              # nothing built before it is asked
    for k, seg in enumerate(whole.segments):
        assert lazy.segment(k).to_dict() == seg.to_dict()
        assert lazy.built == k + 1 and lazy.held <= 3
    assert lazy.whole().to_dict() == whole.to_dict()


def test_forgets_the_segments_behind():
    points = parse_points(HEAD + ZIGZAG.replace("P29,0.05,0.29,-1.40,0.02", "P29,0.05,0.29,-1.40,0.01"))
    lazy = lazy_segments(points, _settings(points), ROBOT)
    assert lazy.count == 30 + 29                        # 30 lines, 29 blends
    lazy.segment(10)
    assert lazy.held == 3 and lazy.segment(8).index == 8
    with pytest.raises(IndexError):
        lazy.segment(7)
    with pytest.raises(IndexError):
        lazy.segment(lazy.count)


def test_a_segment_error_when_it_is_reached():
    # the last line (P29 -> P30, 0.051 m) is too short for the blend at P29 and the one at P28:
    # up front nothing sees it; the segment says so when it is built, as build_segments does
    bad = ZIGZAG.replace("P29,0.05,0.29,-1.40,0.02", "P29,0.05,0.29,-1.40,0.04")
    points = parse_points(HEAD + bad)
    with pytest.raises(PointError) as whole:
        build_segments(points, _settings(points), ROBOT)
    lazy = lazy_segments(points, _settings(points), ROBOT)
    for k in range(50):
        lazy.segment(k)
    with pytest.raises(PointError) as late:
        for k in range(50, lazy.count):
            lazy.segment(k)
    assert str(late.value) == str(whole.value) and late.value.point in ("P28", "P29")
    with pytest.raises(PointError):                    # and again at every later call
        lazy.segment(lazy.built)


def test_a_speed_above_v_max_when_it_is_reached():
    bad = ZIGZAG.replace("P20,0.00,0.20,-1.40,0.02,0,,,0.1,0.1", "P20,0.00,0.20,-1.40,0.02,0,,,0.9,0.1")
    assert bad != ZIGZAG
    points = parse_points(HEAD + bad)
    lazy = lazy_segments(points, _settings(points), ROBOT)
    with pytest.raises(SegmentError) as late:
        for k in range(lazy.count):
            lazy.segment(k)
    with pytest.raises(SegmentError) as whole:
        build_segments(points, _settings(points), ROBOT)
    assert str(late.value) == str(whole.value) and "P20" in str(late.value)


def test_the_points_rules_up_front():
    # a malformed point far down (v_blend without a blend) is refused before any segment
    bad = ZIGZAG.replace("P30,0.00,0.30,-1.40,0,0,0,0,,", "P30,0.00,0.30,-1.40,0,0,0,0,,0.1")
    assert bad != ZIGZAG
    points = parse_points(HEAD + bad)
    with pytest.raises(PointError) as exc:
        lazy_segments(points, _settings(points), ROBOT)
    assert exc.value.point == "P30" and exc.value.field == "v_blend"


def test_a_stop_out_of_reach_up_front():
    # the path stops at Q (rho 0, the wrist given) 2 m below the base: out of reach; the lazy
    # segmenting refuses it by name before anything moves, build_segments leaves it to the check
    text = HEAD + ZIGZAG.replace("P30,0.00,0.30,-1.40,0,0,0,0,,", "P30,0.00,0.30,-1.40,0,0,,,,\n"
                                 "Q,0.00,0.30,-3.40,0,0,0,0,,")
    points = parse_points(text)
    with pytest.raises(PointError) as exc:
        lazy_segments(points, _settings(points), ROBOT)
    assert exc.value.point == "Q" and exc.value.index == 31
    assert "the pose at the end of line P30-Q (the path stops here" in str(exc.value)
    assert "out of the robot's reach" in str(exc.value)
    plan = build_segments(points, _settings(points), ROBOT)
    assert len(plan.segments) == 31 + 29


def test_a_blended_corner_out_of_reach_is_the_checks():
    # a blended corner is not on the path: its point alone says nothing, up front; the windows'
    # check refuses the samples (here the zone below the robot, before the reach)
    text = HEAD + "A,0,0,-1.40,0,0,0,0,,\nB,0,0,-2.6,0.02,0,,,0.1,0.1\nC,0.05,0,-1.40,0,0,0,0,,\n"
    points = parse_points(text)
    lazy = lazy_segments(points, _settings(points), ROBOT)
    assert lazy.count == 3
    with pytest.raises(WindowError):
        list(WindowPlanner(lazy, ROBOT, check, 0.25, whole=0))
