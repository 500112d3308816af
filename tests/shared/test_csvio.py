"""shared.csvio.write_table: the numbers-only fast path writes the text of the csv writer."""
from __future__ import annotations

import csv
import io

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.csvio import float_reprs, read_table, table_text, write_table


def _reference(header, columns) -> str:
    """The text written by the csv module with repr of every float, str of everything else."""
    cols = [[repr(float(x)) if isinstance(c, np.ndarray) and c.dtype.kind == "f" else str(x)
             for x in (c.tolist() if isinstance(c, np.ndarray) else c)] for c in columns]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(zip(*cols))
    return buf.getvalue()


def test_numeric_columns_are_written_as_the_csv_writer_writes_them(tmp_path):
    rng = np.random.default_rng(7)
    n = 500
    wild = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
    wild[:8] = [0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, 1e16, 0.1]
    signed_zeros = np.where(np.arange(n) % 2, 0.0, -0.0)      # equal, but not the same text
    columns = [np.arange(n) * 0.001, rng.integers(-3, 9, n), wild, rng.random(n).astype(np.float32),
               rng.integers(0, 2, n).astype(bool), np.arange(n, dtype=np.uint16),
               np.full(n, -0.8691739674931762), signed_zeros, np.full(n, np.nan)]
    header = ["t", "segment", "x, quoted", "f32", "flag", "u", "q4", "dq4", "gap"]
    path = tmp_path / "t.csv"
    write_table(path, header, columns)
    text = path.read_text()
    assert text == _reference(header, columns)
    back = read_table(path)
    assert back.header[2] == "x, quoted"
    assert np.array_equal(np.array([float(r[2]) for r in back.rows]), wild, equal_nan=True)


def test_finite_float_blocks_between_integer_columns_are_the_csv_writer_s_text():
    # every float finite: each run of float columns goes through orjson (float_rows)
    rng = np.random.default_rng(11)
    n = 2000
    wild = rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n)
    wild[:6] = [0.0, -0.0, 5e-324, 1e16, 1e-05, 0.0001]
    columns = [np.arange(n) * 0.001, rng.integers(-3, 9, n), wild, -wild, rng.random(n) * 1e-4,
               rng.integers(0, 2, n).astype(bool), np.full(n, -0.8691739674931762)]
    header = ["t", "segment", "x", "y", "small", "flag", "q"]
    assert table_text(header, columns) == _reference(header, columns)
    assert table_text(header, [c[:0] for c in columns]) == _reference(header, [c[:0] for c in columns])


def test_a_table_of_constant_columns(tmp_path):
    columns = [np.full(3, 0.1), np.full(3, -0.0), np.zeros(3, dtype=int)]
    path = tmp_path / "c.csv"
    write_table(path, ["a", "b", "c"], columns)
    assert path.read_text() == _reference(["a", "b", "c"], columns) == "a,b,c\n" + "0.1,-0.0,0\n" * 3
    write_table(path, ["a"], [np.zeros(0)])
    assert path.read_text() == "a\n"


def test_string_columns_take_the_csv_writer(tmp_path):
    columns = [np.array([1.5, 2.0]), ["a,b", 'say "hi"']]
    path = tmp_path / "s.csv"
    write_table(path, ["v", "name"], columns)
    assert path.read_text() == _reference(["v", "name"], columns)
    assert read_table(path).rows[1] == ("2.0", 'say "hi"')


# float_reprs: repr's text from orjson's digits -----------------------------------------------

_EDGES = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 2.225073858507201e-308, 1e-05, -1e-05,
          9.999999999999999e-05, 0.0001, 0.00010000000000000002, 1.23e-05, 3.4e-09, 1e-100,
          9999999999999998.0, 1e16, 1.0000000000000002e16, 1e15, 123456789012345678.0, 1.7976931348623157e308,
          0.1, 1 / 3, 2 / 3, 1.0, -1.0, 100.0, 1e22, 1e23, 4.35, 0.3]


def test_float_reprs_of_the_edges_are_python_s_repr():
    a = np.array(_EDGES)
    assert float_reprs(a) == [repr(x) for x in _EDGES]
    assert float_reprs(a[::-3]) == [repr(x) for x in _EDGES[::-3]]       # a strided view
    assert float_reprs(np.array([], dtype=np.float64)) == []
    assert float_reprs(np.array([np.nan, np.inf, -np.inf, 1e-05])) == ["nan", "inf", "-inf", "1e-05"]
    assert float_reprs(np.array([0.1], dtype=np.float32)) == [repr(float(np.float32(0.1)))]


@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=200))
@settings(max_examples=300, deadline=None)
def test_float_reprs_is_repr_for_any_finite_float(xs):
    assert float_reprs(np.array(xs, dtype=np.float64)) == [repr(x) for x in xs]


def test_float_reprs_is_repr_for_a_million_random_bit_patterns():
    bits = np.random.default_rng(7).integers(0, 2**64, 1_000_000, dtype=np.uint64, endpoint=False)
    a = bits.view(np.float64)
    a = a[np.isfinite(a)]
    assert float_reprs(a) == [repr(x) for x in a.tolist()]


def test_float_reprs_is_repr_round_the_switches_to_scientific():
    # repr: scientific below 1e-4 and from 1e16; 2000 floats round each switch (and 1e-5, 1e-10:
    # the exponent's second digit), either sign
    k = np.arange(-1000, 1000)
    near = np.concatenate([v * (1 + k * 2.2e-16) for v in (1e-4, 1e-5, 1e-10, 1e16)])
    near = np.concatenate([near, -near])
    assert float_reprs(near) == [repr(x) for x in near.tolist()]
