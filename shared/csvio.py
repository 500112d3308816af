"""CSV tables in and out, with errors that name the row and column.

A table is read whole into strings (header + rows); columns are taken out as float arrays by
name.  Row numbers in errors are 1-based line numbers of the file (the header is line 1), so a
user can jump to them in an editor.  Lines starting with ``#`` and blank lines are skipped.
"""
from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from shared.errors import InputError, shorten


@dataclass(frozen=True)
class Table:
    """A CSV file as text: ``header`` (column names), ``rows`` (strings), ``lines`` (file line of each
    row), ``comments`` (file line and text of each ``#`` line, the ``#`` included)."""

    path: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    lines: tuple[int, ...]
    comments: tuple[tuple[int, str], ...] = ()

    def has(self, column: str) -> bool:
        return column in self.header

    def require(self, *columns: str) -> None:
        missing = [c for c in columns if c not in self.header]
        if missing:
            raise InputError(f"missing column {missing[0]!r} (have {shorten(', '.join(self.header))})",
                             path=self.path, row=1, column=missing[0])

    def text(self, column: str) -> list[str]:
        j = self.header.index(column)
        return [r[j] for r in self.rows]

    def cell_float(self, i: int, column: str) -> float | None:
        """The number in row ``i`` (0-based data row) of ``column``; None for a blank cell or a
        column the table does not have.  Text or a non-finite number is an InputError."""
        if column not in self.header:
            return None
        cell = self.rows[i][self.header.index(column)].strip()
        if cell == "":
            return None
        try:
            value = float(cell)
        except ValueError:
            raise InputError(f"{shorten(cell)!r} is not a number", path=self.path, row=self.lines[i],
                             column=column, value=cell) from None
        if not math.isfinite(value):
            raise InputError(f"{shorten(cell)!r} is not a finite number", path=self.path,
                             row=self.lines[i], column=column, value=cell)
        return value

    def floats(self, column: str, *, blank: float | None = None) -> np.ndarray:
        """Column as float64, shape (N,).  A blank cell gives ``blank`` (or an error when None)."""
        out = np.empty(len(self.rows))
        for i in range(len(self.rows)):
            value = self.cell_float(i, column)
            if value is None:
                if blank is None:
                    raise InputError("empty cell where a number belongs", path=self.path,
                                     row=self.lines[i], column=column)
                value = blank
            out[i] = value
        return out


def parse_table(text: str, path: str = "<input>") -> Table:
    """Parse CSV text.  The first non-comment line is the header."""
    reader = csv.reader(io.StringIO(text))
    header: tuple[str, ...] | None = None
    rows: list[tuple[str, ...]] = []
    lines: list[int] = []
    comments: list[tuple[int, str]] = []
    try:
        for record in reader:
            line = reader.line_num
            if record and record[0].lstrip().startswith("#"):
                comments.append((line, ",".join(record).strip()))
                continue
            if not record or all(c.strip() == "" for c in record):
                continue
            if header is None:
                header = tuple(c.strip() for c in record)
                if len(set(header)) != len(header):
                    dup = next(c for c in header if header.count(c) > 1)
                    raise InputError(f"duplicate column {shorten(dup)!r}", path=path, row=line, column=dup)
                continue
            if len(record) != len(header):
                raise InputError(f"has {len(record)} cells, the header has {len(header)}",
                                 path=path, row=line)
            rows.append(tuple(record))
            lines.append(line)
    except csv.Error as exc:
        raise InputError(f"not valid CSV: {exc}", path=path, row=reader.line_num) from None
    if header is None:
        raise InputError("empty file: no header line", path=path)
    return Table(path, header, tuple(rows), tuple(lines), tuple(comments))


def read_table(path: str | Path) -> Table:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {getattr(exc, 'strerror', None) or exc}", path=str(p)) from None
    return parse_table(text, str(p))


def write_table(path: str | Path, header: list[str], columns: Sequence[np.ndarray | list[str]]) -> None:
    """Write columns (each shape (N,)) under ``header``.  Floats are written with repr precision
    (round-trip exact); string columns as they are."""
    Path(path).write_text(table_text(header, columns))


def table_text(header: list[str], columns: Sequence[np.ndarray | list[str]], *, with_header: bool = True) -> str:
    """The text :func:`write_table` writes (without the header line unless ``with_header``): the
    rows of consecutive pieces of a table, each with its own call, concatenate to the text of the
    whole table."""
    n = len(columns[0]) if columns else 0
    if columns and all(isinstance(c, np.ndarray) and c.ndim == 1 and c.dtype.kind in "fiub"
                       for c in columns):
        # numbers only (no cell to quote): one %-format a row, %r of a float being its repr, a
        # column of one value (bit for bit: a still wrist, -0.0 is not 0.0) written into the
        # format once: the same text as the csv writer's below in half the time (a plan's
        # 380,000 cells)
        if any(len(c) != n for c in columns):
            raise ValueError("columns of unequal length")
        head = io.StringIO()
        if with_header:
            csv.writer(head, lineterminator="\n").writerow(header)
        cells, varying = [], []
        for a in cast(Sequence[np.ndarray], columns):  # all arrays: checked above
            if n and a.dtype.kind == "f" and a.dtype.itemsize == 8 and \
                    bool((a.view(np.int64) == a.view(np.int64)[0]).all()):
                cells.append(repr(float(a[0])))
            else:
                cells.append("%r" if a.dtype.kind == "f" else "%s")
                varying.append(a.tolist())
        row = ",".join(cells) + "\n"
        lines = [head.getvalue()] + ([row % r for r in zip(*varying)] if varying else [row] * n)
        return "".join(lines)
    cols = []
    for c in columns:
        if isinstance(c, np.ndarray) and c.dtype.kind == "f":
            cols.append([repr(float(x)) for x in c.tolist()])
        elif isinstance(c, np.ndarray):
            cols.append([str(x) for x in c.tolist()])
        else:
            cols.append([str(x) for x in c])
        if len(cols[-1]) != n:
            raise ValueError("columns of unequal length")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if with_header:
        w.writerow(header)
    w.writerows(zip(*cols))
    return buf.getvalue()
