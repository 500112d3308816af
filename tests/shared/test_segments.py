"""shared.segments: the segment kinds are one enum, and a segment's kind is always a member."""
from __future__ import annotations

import msgpack
import pytest

from shared.config import load_robot
from shared.points import parse_points
from shared.segments import KINDS, Segment, SegmentKind, SegmentPlan
from shared.settings import PlanSettings

from services.segmenter.core import build_segments

ROWS = """name,x,y,z,rho,arc,q4,q5
A,0,0,-1.4,0,0,0,0
B,0.1,0,-1.4,0.02,0,,
C,0.1,0.1,-1.4,0,0,,
D,0.05,0.15,-1.4,0,1,,
E,0,0.1,-1.4,0,0,0,0
F,0,0.1,-1.4,0,0,30,10
"""


def test_the_kinds_are_the_four_wire_strings():
    assert [k.value for k in SegmentKind] == ["line", "arc", "blend", "reorient"] == list(KINDS)
    assert SegmentKind.LINE == "line" and f"{SegmentKind.BLEND}" == "blend"


def test_a_segment_made_with_a_string_kind_holds_the_member_and_refuses_an_unknown_one():
    kw = dict(index=0, name="s", geometry=None, point=0, v_start=0.0, v_end=0.0, v_mid=0.0,
              v_max=1.0, a_max=1.0, j_max=1.0)
    assert Segment(kind="reorient", **kw).kind is SegmentKind.REORIENT
    with pytest.raises(ValueError, match="'spline' is not a valid SegmentKind"):
        Segment(kind="spline", **kw)


def test_a_plan_through_its_plain_form_keeps_the_kinds_and_sends_plain_strings():
    plan = build_segments(parse_points(ROWS, "k.csv"), PlanSettings(), load_robot())
    kinds = [s.kind for s in plan.segments]
    assert set(kinds) == set(SegmentKind)  # this path has one of each
    plain = msgpack.unpackb(msgpack.packb(plan.to_dict()))
    assert [s["kind"] for s in plain["segments"]] == [k.value for k in kinds]
    assert all(type(s["kind"]) is str for s in plan.to_dict()["segments"])
    back = SegmentPlan.from_dict(plain)
    assert [s.kind for s in back.segments] == kinds and all(type(s.kind) is SegmentKind for s in back.segments)
