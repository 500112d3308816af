"""shared.segments: the segment kinds are one enum, and a segment's kind is always a member."""
from __future__ import annotations

import msgpack
import pytest

from shared.codec import DecodeError, NonFiniteError
from shared.config import load_robot
from shared.errors import InputError
from shared.plan_messages import Segments
from shared.points import parse_points
from shared.segmenting import build_segments
from shared.segments import KINDS, Segment, SegmentKind, SegmentPlan
from shared.settings import PlanSettings

ROWS = """name,x,y,z,rho,arc,q4,q5,move
A,0,0,-1.4,0,0,0,0,
B,0.1,0,-1.4,0.02,0,,,
C,0.1,0.1,-1.4,0,0,,,
D,0.05,0.15,-1.4,0,1,,,
E,0,0.1,-1.4,0,0,0,0,
F,0,0.1,-1.4,0,0,30,10,
G,0.1,0,-1.35,0,0,0,0,ptp
"""


def test_the_kinds_are_the_five_wire_strings():
    assert [k.value for k in SegmentKind] == ["line", "arc", "blend", "reorient", "ptp"] == list(KINDS)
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


# --------------------------------------------------------------------------- the Segments message

ENV = {"run": "20260101T000000000Z-segs01", "robot": "rl5-1450", "source": "test"}


def _plan():
    return build_segments(parse_points(ROWS, "k.csv"), PlanSettings(), load_robot())


def _wire(plan):
    return msgpack.unpackb(Segments.of(plan, **ENV).to_msgpack())


def test_a_plan_travels_typed_and_comes_back_equal():
    plan = _plan()
    msg = Segments.from_msgpack(Segments.of(plan, **ENV).to_msgpack())
    assert [type(s.geometry).__name__ for s in msg.segments] == [
        "LineGeometry", "PHBlendGeometry", "LineGeometry", "ArcGeometry", "NoneType", "JointGeometry"]
    assert msg.segment_plan() == plan
    raw = _wire(plan)
    # each segment's map is the segment's plain form, its geometry the primitive's own to_dict
    assert raw["segments"] == [msgpack.unpackb(msgpack.packb(s.to_dict())) for s in plan.segments]
    assert raw["segments"][1]["geometry"] == plan.segments[1].geometry.to_dict()
    assert raw["segments"][-1]["geometry"] == plan.segments[-1].geometry.to_dict()
    assert raw["keyframes"] == [{"point": k.point, "q4": k.q4, "q5": k.q5} for k in plan.keyframes]


@pytest.mark.parametrize("where, value, error, field", [
    (("segments", 1, "geometry", "type"), "spline", DecodeError, "segments[1].geometry.type"),
    (("segments", 1, "geometry"), {"corner": [0.0, 0.0, 0.0]}, DecodeError, "segments[1].geometry.type"),
    (("segments", 0, "kind"), "zzz", DecodeError, "segments[0].kind"),
    (("segments", 0, "v_start"), float("nan"), NonFiniteError, "segments[0].v_start"),
    (("segments", 3, "geometry", "center", 1), float("inf"), NonFiniteError, "segments[3].geometry.center[1]"),
    (("keyframes", 0, "q4"), "x", DecodeError, "keyframes[0].q4"),
    (("settings", "cycle"), -1.0, DecodeError, "settings.cycle"),
])
def test_a_forged_segments_message_is_refused_at_decode_naming_the_field(where, value, error, field):
    raw = _wire(_plan())
    node = raw
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = value
    with pytest.raises(error) as info:
        Segments.from_msgpack(msgpack.packb(raw))
    assert info.value.field == field


@pytest.mark.parametrize("where, value, words", [
    (("segments", 4, "q_from"), None, "segment 4: a reorientation needs position, q_from and q_to"),
    (("segments", 0, "geometry"), None, "segment 0: a line needs its geometry"),
    (("segments", 1, "index"), 7, "segment plan: segment 1 has index 7"),
    (("keyframes", 0, "point"), 99, "keyframe 0: point 99 is not one of the 7 points"),
    (("segments", 2, "q_to"), [0.1], "q_to must be a list of 2"),
    (("segments", 5, "kind"), "line", "segment 5: a line cannot have a joint geometry"),
    (("segments", 0, "kind"), "ptp", "segment 0: a ptp needs a joint geometry"),
])
def test_a_well_typed_plan_that_breaks_a_rule_is_refused_naming_the_segment(where, value, words):
    raw = _wire(_plan())
    node = raw
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = value
    msg = Segments.from_msgpack(msgpack.packb(raw))
    with pytest.raises(InputError, match=words):
        msg.segment_plan()


def test_the_segments_message_keeps_every_setting_and_the_tool():
    """The timescaler service reads the settings back from the Segments message: all of them,
    the tool too (it selects the tool and writes it into the Task)."""
    import dataclasses

    from shared.tools import Tool
    robot = dataclasses.replace(load_robot(), tools=(Tool("probe", (0.0, 0.0, 0.1)),))
    plan = build_segments(parse_points(ROWS, "k.csv"), PlanSettings(strict=True, path_limits=True, tool="probe"),
                          robot)
    back = Segments.from_msgpack(Segments.of(plan, **ENV).to_msgpack()).segment_plan()
    assert back.settings == plan.settings and back.settings.tool == "probe"
