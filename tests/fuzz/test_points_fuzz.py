"""Fuzzing the points file parser (shared.points on shared.csvio).

Every input either parses into a PointTable whose every number is finite and within its
column's rules, or raises InputError with a one-line message; nothing else, within 2 s.
Structured inputs are valid-looking points files with mutated cells, rows and framing; raw
inputs are random text (parse_points) and random bytes (read_points, through a file).
"""
from __future__ import annotations

import os
import random
import tempfile

from hypothesis import event, given
from hypothesis import strategies as st

from shared.errors import InputError
from shared.points import AXIS, COLUMNS, MoveKind, PointTable, parse_points, read_points

from tests.fuzz._support import assert_finite, check_error, fuzz, outcome

_TMP = tempfile.mkdtemp(prefix="deltaplan-fuzz-points-")

# --------------------------------------------------------------------------- strategies

GOOD = ["0", "1", "0.05", "-1.4", "1e-3", ".5", "5.", "+0.1", " 0.2 ", "-49.8", "0.0408", "-0.0483",
        "-1.35", "0.04", "2", "-3", "0.125", "1E-2", "90", "-90"]
NASTY = [
    "", " ", "abc", "1e400", "-1e400", "1e308", "-1e308", "1e-320", "5e-324", "nan", "NaN", "-nan",
    "inf", "-inf", "Infinity", "-0", "-0.0", "+-1", "1e", "0x10", "1_000", "1,5", "١٢", "½", "𝟙",
    "\u00a0", "\u00a01\u00a0", "\x00", "1\x00", '"1"', '"1,2"', 'a"b', '""', "#1", "\ufeff1",
    "9" * 400, "1" + "0" * 5000, "0." + "0" * 5000 + "1", "é", "\ud800", "0.5", "-1", "1\n2", "\r",
]
# one sampled_from (cheap to draw): mostly good numbers, a third nasty ones; a few random texts
CELL = st.one_of(st.sampled_from(GOOD * 2 + NASTY), st.sampled_from(GOOD * 2 + NASTY),
                 st.sampled_from(GOOD * 2 + NASTY), st.text(max_size=6))
NAME = st.sampled_from(["A", "B", "P 1", "", " ", '"q"', "#c", "名前", "a,b", '"a,b"', "x" * 300])


def _line(cells: list[str]) -> str:
    return ",".join(cells)


def _valid_table(rng: random.Random) -> tuple[list[str], list[list[str]]]:
    """A valid points table from a seed: a random column subset and order, 1-6 rows."""
    optional = [c for c in COLUMNS if c not in ("x", "y", "z")]
    cols = ["x", "y", "z"] + rng.sample(optional, rng.randint(0, len(optional)))
    rng.shuffle(cols)
    rows = []
    for i in range(rng.randint(1, 6)):
        value = {
            "name": f"P{i}", "x": repr(round(rng.uniform(-0.3, 0.3), 4)),
            "y": repr(round(rng.uniform(-0.3, 0.3), 4)), "z": repr(round(rng.uniform(-1.5, -1.2), 4)),
            "rho": rng.choice(["0", "0.02", ""]), "arc": rng.choice(["0", "1", ""]),
            "q4": rng.choice(["0", "-49.8", "90", ""]), "q5": rng.choice(["0", "10", "-15", ""]),
            "v": rng.choice(["", "0.05", "0"]), "v_blend": rng.choice(["", "0.03"]),
            "p": rng.choice(["", "0", "0.3", "1"]),
            "v_max": rng.choice(["", "0.5"]), "a_max": rng.choice(["", "2"]), "j_max": rng.choice(["", "40"]),
            "move": rng.choice(["", "lin", "ptp", " PTP", "circ"]), "frame": rng.choice(["", "base", "fixture"]),
        }
        if value["arc"] == "1" and "arc" in cols and value["move"] not in ("", "circ"):
            value["move"] = ""           # the arc flag is move circ
        if ("q4" in cols) != ("q5" in cols) or value["q4"] == "" or value["q5"] == "":
            value["q4"] = value["q5"] = ""
        # a tool-axis direction: all three columns or none, and not beside q4 / q5
        axis = rng.choice([("", "", ""), ("0", "0", "-1"), ("0.3", "-0.2", "-1"), ("1", "0", "0")])
        if not all(c in cols for c in AXIS) or value["q4"] != "":
            axis = ("", "", "")
        value.update(zip(AXIS, axis))
        rows.append([value[c] for c in cols])
    return cols, rows


HEADER_MUTATIONS = [lambda h: h + ["speed"], lambda h: h + [h[0]], lambda h: h[1:],
                    lambda h: [f" {c} " for c in h], lambda h: [c.upper() for c in h], lambda h: h + [""],
                    lambda h: ['"' + h[0] + '"'] + h[1:], lambda h: [h[0] + "\n"] + h[1:]]


@st.composite
def points_files(draw) -> str:
    """Text of a valid-looking points file (built from a drawn seed, so generation is cheap),
    then 0-4 drawn mutations of cells, rows, the header and the framing."""
    cols, rows = _valid_table(random.Random(draw(st.integers(0, 2**32 - 1))))
    header = list(cols)
    extra_lines: list[tuple[int, str]] = []
    for _ in range(draw(st.integers(0, 4))):
        op = draw(st.sampled_from(["cell", "cell", "cell", "extra", "missing", "line", "header"]))
        r = draw(st.integers(0, len(rows) - 1))
        if op == "cell" and rows[r]:
            rows[r][draw(st.integers(0, len(rows[r]) - 1))] = draw(CELL)
        elif op == "extra":
            rows[r].append(draw(CELL))
        elif op == "missing" and rows[r]:
            rows[r].pop()
        elif op == "line":
            extra_lines.append((r, draw(st.sampled_from(["", "# comment", "  ", ",,,", "#", '"unclosed', "\x00"]))))
        else:
            header = draw(st.sampled_from(HEADER_MUTATIONS))(header)
    lines = [",".join(r) for r in rows]
    for r, line in reversed(extra_lines):
        lines.insert(r, line)
    lines = draw(st.sampled_from([["# points"], []])) + [",".join(header)] + lines
    if draw(st.integers(0, 9)) == 0:
        lines = lines[:1]                                  # a header and no rows
    eol = draw(st.sampled_from(["\n", "\r\n", "\r", "\n\n"]))
    text = eol.join(lines) + draw(st.sampled_from(["", eol]))
    text = draw(st.sampled_from(["", "", "", "\ufeff", "\n", " "])) + text
    if draw(st.integers(0, 19)) == 0:
        text += "," * draw(st.sampled_from([1000, 131_072, 200_000]))   # a very long line
    return text


# --------------------------------------------------------------------------- property

def _check(table: PointTable | None, err: BaseException | None) -> None:
    event("parsed" if err is None else "InputError")
    if err is not None:
        check_error(err)
        assert err.row is None or err.row >= 1
        return
    assert isinstance(table, PointTable) and len(table) >= 1
    assert_finite(table, "points")
    for p in table.points:
        assert isinstance(p.name, str) and p.name
        assert p.rho >= 0 and isinstance(p.arc, bool)
        assert (p.q4 is None) == (p.q5 is None)
        assert isinstance(p.move, MoveKind) and p.arc == (p.move == MoveKind.CIRC)
        axis = [p.axis_x, p.axis_y, p.axis_z]      # a tool axis: all three, no q4 / q5, not zero
        assert axis == [None] * 3 or (None not in axis and p.q4 is None and any(axis))
        for v in (p.v, p.v_blend):
            assert v is None or v >= 0
        assert p.p is None or 0 <= p.p <= 1
        for v in (p.v_max, p.a_max, p.j_max):
            assert v is None or v > 0
        assert p.row >= 2


def _parse_text(text: str) -> None:
    _check(*outcome(lambda: parse_points(text, "fuzz.csv"), (InputError,)))


def _read_bytes(data: bytes) -> None:
    path = os.path.join(_TMP, "points.csv")
    with open(path, "wb") as fh:
        fh.write(data)
    _check(*outcome(lambda: read_points(path), (InputError,)))


@fuzz(1500)
@given(points_files())
def test_structured_points_files_parse_or_raise_input_error(text):
    _parse_text(text)


@fuzz(500)
@given(points_files(), st.sampled_from(["utf-8", "utf-8-sig", "utf-16", "latin-1"]))
def test_structured_points_files_from_disk(text, encoding):
    _read_bytes(text.encode(encoding, errors="surrogatepass" if encoding.startswith("utf-8") else "replace"))


@fuzz(800)
@given(st.text(alphabet=st.sampled_from(list("0123456789.,-+eE\n\r\"# xyzna\ufeff\x00")) | st.characters(),
               max_size=300))
def test_random_text_parses_or_raises_input_error(text):
    header = "name,x,y,z,rho,arc,q4,q5,v,v_blend\n"
    _parse_text(text)
    _parse_text(header + text)


@fuzz(500)
@given(st.binary(max_size=300))
def test_random_bytes_read_or_raise_input_error(data):
    _read_bytes(data)
    _read_bytes(b"x,y,z\n" + data)
