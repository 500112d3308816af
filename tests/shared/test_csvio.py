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
    columns = [np.arange(n) * 0.001, rng.integers(-3, 9, n), wild, rng.random(n).astype(np.float32),
               rng.integers(0, 2, n).astype(bool), np.arange(n, dtype=np.uint16)]
    header = ["t", "segment", "x, quoted", "f32", "flag", "u"]
    path = tmp_path / "t.csv"
    write_table(path, header, columns)
    text = path.read_text()
    assert text == _reference(header, columns)
    back = read_table(path)
    assert back.header[2] == "x, quoted"
    assert np.array_equal(np.array([float(r[2]) for r in back.rows]), wild, equal_nan=True)


def test_string_columns_take_the_csv_writer(tmp_path):
    columns = [np.array([1.5, 2.0]), ["a,b", 'say "hi"']]
    path = tmp_path / "s.csv"
    write_table(path, ["v", "name"], columns)
    assert path.read_text() == _reference(["v", "name"], columns)
    assert read_table(path).rows[1] == ("2.0", 'say "hi"')
