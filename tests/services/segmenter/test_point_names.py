"""A point name is at most MAX_POINT_NAME characters, from a points file and from a PlanRequest
alike; the refusal names the row (or the point, cut) and never echoes a megabyte name whole."""
from dataclasses import replace

import pytest

from shared.errors import InputError, PointError
from shared.plan_messages import PlanRequest
from shared.points import MAX_POINT_NAME, parse_points
from shared.settings import PlanSettings

GOOD = "name,x,y,z\nA,0.04,-0.05,-1.46\nB,0.04,-0.05,-1.35\n"


def test_the_longest_name_passes_one_more_is_refused_naming_the_row():
    ok = parse_points(GOOD.replace("B,", "B" * MAX_POINT_NAME + ","), "p.csv")
    assert ok.points[1].name == "B" * MAX_POINT_NAME
    with pytest.raises(InputError) as info:
        parse_points(GOOD.replace("B,", "B" * (MAX_POINT_NAME + 1) + ","), "p.csv")
    assert (info.value.row, info.value.column) == (3, "name")
    assert str(info.value) == f"p.csv, row 3, column 'name': point name longer than {MAX_POINT_NAME} characters (101)"


@pytest.mark.parametrize("n", [1000, 100_000])
def test_a_huge_name_in_a_file_is_refused_in_one_short_line(n):
    with pytest.raises(InputError) as info:
        parse_points(GOOD.replace("B,", "B" * n + ","), "p.csv")
    assert len(str(info.value)) < 200 and "\n" not in str(info.value)


def test_a_huge_name_in_a_plan_request_is_refused_naming_the_point_cut():
    table = parse_points(GOOD, "p.csv")
    big = replace(table, points=(table.points[0], replace(table.points[1], name="N" * 1_000_000)))
    msg = PlanRequest.of(big, PlanSettings())
    with pytest.raises(PointError) as info:
        msg.table()
    assert info.value.field == "name" and info.value.index == 1
    assert len(str(info.value)) < 400 and "(1000000 chars)" in str(info.value)


def test_a_name_the_parser_allows_reaches_the_error_whole():
    # clients find the point of an error by its name: it must not be cut
    from shared.errors import PointError as PE
    name = "P" * 100
    assert PE(name, "bad").point == name and PE(name, "bad").context["point"] == name
