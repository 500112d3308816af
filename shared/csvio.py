"""CSV tables in and out, with errors that name the row and column.

A table is read whole into strings (header + rows); columns are taken out as float arrays by
name.  Row numbers in errors are 1-based line numbers of the file (the header is line 1), so a
user can jump to them in an editor.  Lines starting with ``#`` and blank lines are skipped.
"""
from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import orjson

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


_SMALL = re.compile(r"0\.0000(0*)(\d+)")   # orjson's 0.0000123 (below 1e-4); a literal start: fast
_EXP1 = re.compile(r"e-(\d)(?!\d)")        # orjson's e-9


def _scientific(m: re.Match[str]) -> str:
    """``0.0000123`` -> ``1.23e-05`` (the sign stays in front); in ``10.00001`` no change."""
    at = m.start()
    if at and m.string[at - 1] in "0123456789":
        return m.group(0)
    zeros, digits = m.groups()
    return f"{digits[0]}{'.' + digits[1:] if len(digits) > 1 else ''}e-{len(zeros) + 5:02d}"


def float_rows(block: np.ndarray) -> list[str]:
    """The rows of ``block`` (shape (N, K), floats) as text, each ``",".join(repr(float(x)) for x
    in row)``: Python's shortest round-trip repr, the same text, 10 times faster.  orjson writes
    the same shortest digits (the closest shortest decimal, as Python's dtoa) in a format that
    differs from repr in two places only: below 1e-4 it stays positional (``0.0000123``, repr
    ``1.23e-05``) and its negative exponents have one digit (``3.4e-9``, repr ``3.4e-09``);
    both are rewritten here.  A block with a value not finite (orjson: ``null``) goes through
    repr."""
    block = np.ascontiguousarray(block, dtype=np.float64)
    if block.ndim != 2:
        raise ValueError(f"float_rows takes a block of shape (N, K), not {block.shape}")
    if not len(block):
        return []
    if not bool(np.isfinite(block).all()):
        return [",".join(map(repr, row)) for row in block.tolist()]
    text = orjson.dumps(block, option=orjson.OPT_SERIALIZE_NUMPY).decode()[2:-2]
    return _SMALL.sub(_scientific, _EXP1.sub(r"e-0\1", text)).split("],[")


def float_reprs(a: np.ndarray) -> list[str]:
    """``[repr(float(x)) for x in a]`` (shape (N,)), as :func:`float_rows`."""
    return float_rows(np.asarray(a).reshape(-1, 1))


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
        # numbers only (no cell to quote): the floats' reprs by rows of orjson's text
        # (float_rows), the same text as the csv writer's below in a fifth of the time (a
        # plan's 380,000 cells)
        if any(len(c) != n for c in columns):
            raise ValueError("columns of unequal length")
        head = io.StringIO()
        if with_header:
            csv.writer(head, lineterminator="\n").writerow(header)
        if not n:
            return head.getvalue()
        # each run of float columns one block of row texts (float_rows), the others str()
        pieces: list[list[str]] = []
        run: list[np.ndarray] = []
        for a in [*cast(Sequence[np.ndarray], columns), None]:  # all arrays: checked above
            if a is not None and a.dtype.kind == "f":
                run.append(a)
                continue
            if run:
                pieces.append(float_rows(np.column_stack(run)))
                run = []
            if a is not None:
                pieces.append([str(x) for x in a.tolist()])
        rows = pieces[0] if len(pieces) == 1 else list(map(",".join, zip(*pieces)))
        return head.getvalue() + "\n".join(rows) + "\n"
    cols = []
    for c in columns:
        if isinstance(c, np.ndarray) and c.dtype.kind == "f":
            cols.append(float_reprs(c))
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
