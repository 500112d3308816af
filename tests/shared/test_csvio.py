"""shared.csvio.write_table: the numbers-only fast path writes the text of the csv writer."""
from __future__ import annotations

import csv
import io

import numpy as np

from shared.csvio import read_table, write_table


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
