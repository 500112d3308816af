import math
import re

import pytest

from shared.errors import InputError
from shared.points import COLUMNS, parse_points, read_points

from tests.conftest import EXAMPLES, example

HEADER = "name,x,y,z,rho,arc,q4,q5,v,v_blend\n"


def test_pick_and_place_file_reads_in_radians():
    pts = read_points(example("pick_and_place.csv"))
    assert [p.name for p in pts.points] == ["A", "B", "C", "D"]
    b = pts.points[1]
    assert (b.x, b.y, b.z, b.rho, b.v, b.v_blend) == (0.0408, -0.0483, -1.35, 0.04, 0.05, 0.03)
    assert b.q4 == pytest.approx(math.radians(-49.8))
    assert pts.points[0].v is None and b.row == 5
    assert (pts.limits.v_max, pts.limits.a_max, pts.limits.j_max, pts.limits.row) == (0.05, 0.2, 0.4, 2)


@pytest.mark.parametrize("body, column, fragment", [
    ("A,0,0,x,0,0,0,0,,\n", "z", "not a number"),
    ("A,0,0,,0,0,0,0,,\n", "z", "empty cell"),
    ("A,0,0,-1.4,-0.1,0,0,0,,\n", "rho", "negative"),
    ("A,0,0,-1.4,0,2,0,0,,\n", "arc", "0 or 1"),
    ("A,0,0,-1.4,0,0,10,,,\n", "q5", "both or neither"),
    ("A,0,0,-1.4,0,0,0,0,-1,\n", "v", "non-negative"),
    ("A,0,0,-1.4,0,0,0,0,nan,\n", "v", "finite"),
])
def test_bad_cells_name_row_and_column(body, column, fragment):
    with pytest.raises(InputError) as info:
        parse_points(HEADER + body, "p.csv")
    msg = str(info.value)
    assert "row 2" in msg and repr(column) in msg and fragment in msg


def test_missing_and_unknown_columns():
    with pytest.raises(InputError, match="missing column 'z'"):
        parse_points("name,x,y\nA,0,0\n")
    with pytest.raises(InputError, match="unknown column 'speed'"):
        parse_points("x,y,z,speed\n0,0,-1.4,1\n")
    with pytest.raises(InputError, match="no points"):
        parse_points(HEADER)
    with pytest.raises(InputError, match="has 3 cells"):
        parse_points(HEADER + "A,0,0\n")


def test_comments_and_default_names():
    pts = parse_points("# c\nx,y,z\n# mid\n0,0,-1.4\n0.1,0,-1.4\n")
    assert [p.name for p in pts.points] == ["P1", "P2"]
    assert pts.points[1].row == 5


def test_a_plan_request_carries_the_points_and_settings_records_themselves():
    import msgpack

    from shared.codec import DecodeError
    from shared.plan_messages import PlanRequest
    from shared.settings import PlanSettings
    env = {"run": "20260101T000000000Z-pts001", "robot": "rl5-1450", "source": "test"}
    table = read_points(EXAMPLES / "pick_and_place.csv")
    settings = PlanSettings(v_max=0.05, cycle=0.002, strict=True)
    msg = PlanRequest.from_msgpack(PlanRequest.of(table, settings, **env).to_msgpack())
    # the limits line is no part of a request: a client folds it into the settings
    assert msg.table().points == table.points and msg.table().source == table.source
    assert msg.settings == settings and msg.table().points[1].q4 == table.points[1].q4
    raw = msgpack.unpackb(msg.to_msgpack())
    assert list(raw["points"][0]) == [*COLUMNS, "row"]  # the file's columns are the record's fields
    raw["settings"]["v_max"] = -1.0                      # a forged request: refused at decode
    with pytest.raises(DecodeError) as info:
        PlanRequest.from_msgpack(msgpack.packb(raw))
    assert info.value.field == "settings.v_max" and "--v-max must be a positive number" in str(info.value)


def test_the_relative_slow_down_p_column():
    head = "name,x,y,z,rho,arc,q4,q5,v,v_blend,p\n"
    pts = parse_points(head + "A,0,0,-1.4,0,0,0,0,,,\nB,0.1,0,-1.4,0.02,0,,,,,0.25\nC,0.1,0.1,-1.4,0,0,0,0,,,\n")
    assert [p.p for p in pts.points] == [None, 0.25, None]
    for bad in ("1.5", "-0.1"):
        with pytest.raises(InputError) as info:
            parse_points(head + f"A,0,0,-1.4,0,0,0,0,,,{bad}\n", "p.csv")
        assert "row 2" in str(info.value) and "'p'" in str(info.value) and "[0, 1]" in str(info.value)


def test_a_request_point_with_p_out_of_range_names_the_point_and_one_without_p_decodes():
    import dataclasses

    import msgpack

    from shared.errors import PointError
    from shared.plan_messages import PlanRequest
    from shared.points import PointTable, check_values
    from shared.settings import PlanSettings
    table = read_points(EXAMPLES / "pick_and_place.csv")
    bad = PointTable(tuple(dataclasses.replace(p, p=2.0) if p.name == "B" else p for p in table.points))
    with pytest.raises(PointError) as info:
        check_values(bad)
    assert info.value.point == "B" and info.value.field == "p"
    env = {"run": "20260101T000000000Z-pts002", "robot": "rl5-1450", "source": "test"}
    raw = msgpack.unpackb(PlanRequest.of(table, PlanSettings(), **env).to_msgpack())
    for point in raw["points"]:
        del point["p"]                   # a sender of before the p field: p is blank
    assert [p.p for p in PlanRequest.from_msgpack(msgpack.packb(raw)).table().points] == [None] * 4


# --------------------------------------------------------------------------- the move column

def test_the_move_column_reads_lin_circ_ptp_and_agrees_with_the_arc_flag():
    from shared.points import MoveKind, Point
    pts = parse_points("name,x,y,z,arc,move\nA,0,0,-1.4,0,\nB,0.1,0,-1.4,0, PTP \nC,0,0.1,-1.4,1,\n"
                       "D,0,0.2,-1.4,0,circ\nE,0,0.3,-1.4,0,lin\n").points
    assert [p.move for p in pts] == [MoveKind.LIN, MoveKind.PTP, MoveKind.CIRC, MoveKind.CIRC, MoveKind.LIN]
    assert [p.arc for p in pts] == [False, False, True, True, False]
    # a record made either way is the same record (the arc flag is move circ)
    assert Point(name="C", x=0, y=0, z=0, arc=True) == Point(name="C", x=0, y=0, z=0, move=MoveKind.CIRC)
    assert Point(name="C", x=0, y=0, z=0, move="ptp").move is MoveKind.PTP
    # in a PlanRequest the move is its word, decoded as the member
    from shared.plan_messages import PlanRequest
    from shared.points import PointTable
    from shared.settings import PlanSettings
    req = PlanRequest.of(PointTable(pts), PlanSettings(), run="20260101T000000000Z-pts002", robot="rl5-1450",
                         source="test")
    assert PlanRequest.from_msgpack(req.to_msgpack()).table().points == pts


@pytest.mark.parametrize("cells, fragment", [
    ("0,jog", "move must be one of lin, circ, ptp (blank: lin), got 'jog'"),
    ("1,ptp", "the arc flag makes this point the middle of an arc (move circ), not a ptp move"),
    ("1,lin", "the arc flag makes this point the middle of an arc (move circ), not a lin move"),
])
def test_a_bad_move_cell_names_its_row_and_column(cells, fragment):
    with pytest.raises(InputError) as info:
        parse_points(f"name,x,y,z,arc,move\nA,0,0,-1.4,0,\nB,0.1,0,-1.4,{cells}\n", "m.csv")
    assert str(info.value) == f"m.csv, row 3, column 'move': {fragment}"


def test_a_message_point_with_the_arc_flag_and_a_ptp_move_is_refused_naming_it():
    from shared.errors import PointError
    from shared.points import Point, PointTable, check_values
    bad = PointTable((Point(name="A", x=0, y=0, z=-1.4), Point(name="B", x=0, y=0, z=-1.4, arc=True, move="ptp")))
    with pytest.raises(PointError, match="point B, field move: the arc flag makes this point"):
        check_values(bad)


def test_the_columns_describe_move_as_a_choice_of_its_words():
    from shared.points import columns
    move = [c for c in columns() if c["name"] == "move"]
    assert move == [{"name": "move", "unit": "", "optional": True, "kind": "choice", "limit": False,
                     "choices": ["lin", "circ", "ptp"]}]
    assert COLUMNS[-4:] == ("move", "axis_x", "axis_y", "axis_z")   # the tool axis after the move


# --------------------------------------------------------------------------- tool-axis columns

def test_tool_axis_columns_read_and_are_turned_by_the_points_frame():
    from shared.points import in_base
    table = parse_points("# frame: plate origin=0,0,-1.3 rpy=0,0,90\n"
                         "name,x,y,z,q4,q5,frame,axis_x,axis_y,axis_z\n"
                         "A,0,0,-1.3,0,0,,,,\n"
                         "B,0.1,0,0,,,plate,1,0,-1\n")
    b = table.points[1]
    assert (b.axis_x, b.axis_y, b.axis_z) == (1.0, 0.0, -1.0) and b.orientation is None
    moved = in_base(table).points[1]
    assert (moved.axis_x, moved.axis_y, moved.axis_z) == pytest.approx((0.0, 1.0, -1.0), abs=1e-15)
    assert (moved.x, moved.y, moved.z) == pytest.approx((0.0, 0.1, -1.3), abs=1e-15)


@pytest.mark.parametrize("header, cells, column, words", [
    ("axis_x,axis_y", "1,0", "axis_z", "give all three or none"),
    ("q4,q5,axis_x,axis_y,axis_z", "0,0,1,0,0", "axis_x", "either as q4, q5 or as the tool axis"),
    ("axis_x,axis_y,axis_z", "0,0,0", "axis_x", "(0, 0, 0) is not a direction"),
])
def test_bad_tool_axis_cells_name_row_and_column(header, cells, column, words):
    with pytest.raises(InputError, match=rf"row 2, column '{column}': .*{re.escape(words)}"):
        parse_points(f"x,y,z,{header}\n0,0,-1.3,{cells}\n", "p.csv")


def test_the_axis_rules_hold_for_points_of_a_message():
    from shared.errors import PointError
    from shared.points import Point, PointTable, check_values
    with pytest.raises(PointError, match=r"point B, field axis_z: .*give all three or none"):
        check_values(PointTable((Point(name="B", x=0.0, y=0.0, z=-1.3, axis_x=1.0, axis_y=0.0),)))
    with pytest.raises(PointError, match=r"point B, field axis_x: .*either as q4, q5 or as the tool axis"):
        check_values(PointTable((Point(name="B", x=0.0, y=0.0, z=-1.3, q4=0.0, q5=0.0, axis_x=1.0, axis_y=0.0,
                                       axis_z=0.0),)))
