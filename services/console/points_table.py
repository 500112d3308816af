"""The points table of the console: the browser edits the points as a table of text cells
(what the operator typed, q4 / q5 in degrees).  :func:`table_from_rows` writes those cells as a
points CSV and parses it with the points file's own parser, so the table and a file are validated
by one implementation and a bad cell comes back with its table row and column.  Also the typed
checks of a request's table and settings, and the shipped examples."""
from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from shared import names
from shared.config import AXES
from shared.errors import InputError, shorten
from shared.frames import Frame, frame_line, merge
from shared.points import COLUMNS, LIMITS_LINE, MoveKind, PointTable, parse_points, read_points
from shared.settings import AXIS_LIMITS, PlanSettings
from shared.tools import NAME as TOOL_NAME

from services.console.json_body import ApiError, json_type

#: the table's columns, in the points file's order
FIELDS = COLUMNS
BASE_FIELDS = FIELDS[:10]
LIMIT_FIELDS = ("v_max", "a_max", "j_max")
#: the first data row of a CSV made by :func:`rows_to_csv` is line 2 (the header is line 1)
FIRST_LINE = 2
TABLE_SOURCE = "console table"

#: the longest text accepted in one table cell or setting (a point name has its own limit)
MAX_CELL = 1000
SETTINGS = ("v_max", "a_max", "j_max", "cycle", "fastest", "strict", "path_limits", "tool", *AXIS_LIMITS)
#: the switches among them (bools; ``fastest`` accepted, no effect)
SWITCHES = ("fastest", "strict", "path_limits")

def _text_or_number(value: Any, field: str) -> None:
    """A cell or setting: null, text (at most MAX_CELL characters) or a number, never a bool."""
    if value is None or (isinstance(value, (int, float)) and not isinstance(value, bool)):
        return
    if isinstance(value, str):
        if len(value) > MAX_CELL:
            raise ApiError(400, f"{field}: text longer than {MAX_CELL} characters", field=field, kind="input")
        return
    raise ApiError(400, f"{field}: must be a number or text, not {json_type(value)}", field=field, kind="input")


_CELL_TYPES = frozenset({str, int, float, type(None)})   # type(True) is bool: not in it
_COLUMNS = frozenset(FIELDS)


def _check_cell(k: str, v: Any, where: str) -> None:
    if k == "name" and not (v is None or isinstance(v, str)):
        raise ApiError(400, f"{where}: must be text, not {json_type(v)}", field=where, kind="input")
    if k == "arc" and isinstance(v, bool):
        return
    _text_or_number(v, where)


def check_rows(rows: Any) -> list[dict[str, Any]]:
    """The points table of a request, typed: a list of maps of known columns, each cell null,
    text or a number (``arc`` also a bool); :class:`ApiError` 400 naming ``points[i].column``."""
    if not isinstance(rows, list):
        raise ApiError(400, "points: must be a list of rows", field="points", kind="input")
    for i, r in enumerate(rows):
        if not isinstance(r, dict):
            raise ApiError(400, f"points[{i}]: must be a map of column to value, not {json_type(r)}",
                           field=f"points[{i}]", kind="input")
        if not r.keys() <= _COLUMNS:
            k = next(k for k in r if k not in _COLUMNS)
            where = f"points[{i}].{shorten(k)}"
            raise ApiError(400, f"{where}: unknown column (columns: {', '.join(FIELDS)})",
                           field=where, kind="input")
        for k, v in r.items():
            t = type(v)
            if t in _CELL_TYPES and (t is not str or len(v) <= MAX_CELL) and (k != "name" or t is str or v is None):
                continue                     # the common case, checked cheaply
            _check_cell(k, v, f"points[{i}].{k}")
    return rows


def check_settings(data: Any) -> dict[str, Any]:
    """The plan settings of a request, typed: a map of SETTINGS; the limits null, text or a
    number (``v_max: true`` is refused: a bool is not a number), the SWITCHES bools."""
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ApiError(400, f"settings: must be a map, not {json_type(data)}", field="settings", kind="input")
    for k, v in data.items():
        where = f"settings.{shorten(k)}"
        if k not in SETTINGS:
            raise ApiError(400, f"{where}: unknown setting (settings: {', '.join(SETTINGS)})",
                           field=where, kind="input")
        if k in SWITCHES:
            if not (v is None or isinstance(v, bool)):
                raise ApiError(400, f"{where}: must be true or false, not {json_type(v)}", field=where,
                               kind="input")
        elif k == "tool":           # a [tool.NAME] of the services' robot config (shared/tools.py)
            if not (v is None or (isinstance(v, str) and (not v.strip() or TOOL_NAME.fullmatch(v.strip())))):
                raise ApiError(400, f"{where}: must be a tool name (a letter, then letters, digits, _ or -) or "
                               f"blank, not {shorten(repr(v))}", field=where, kind="input")
        elif k in AXIS_LIMITS:     # a session's axis limits: null or one cell per axis, A1..A5
            if v is None:
                continue
            if not isinstance(v, list) or len(v) != len(AXES):
                raise ApiError(400, f"{where}: must be a list of {len(AXES)} cells (A1..A5) or null, not "
                               f"{json_type(v)}" + (f" of {len(v)}" if isinstance(v, list) else ""), field=where,
                               kind="input")
            for axis, cell in zip(AXES, v):
                _text_or_number(cell, f"{where}.{axis}")
        else:
            _text_or_number(v, where)
    return data


# =========================================================================== points table

def _cell(value: Any) -> str:
    """A table cell as CSV text: None -> blank, booleans -> 1 / 0, decimal comma -> point."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, (int, float)):
        return repr(value) if isinstance(value, float) else str(value)
    text = str(value).strip()
    if "," in text and "." not in text and text.count(",") == 1:
        text = text.replace(",", ".")  # 0,05 typed with a decimal comma
    return text


def rows_to_csv(rows: Iterable[dict[str, Any]]) -> str:
    """The points CSV of table rows (dicts keyed by column; missing = blank).  The columns after
    the first ten (the limit overrides, ``frame``, ``move``) are written only when some row uses them, the
    limit columns together."""
    rows = check_rows(list(rows))
    used = {c for c in FIELDS[len(BASE_FIELDS):] if any(_cell(r.get(c)) for r in rows)}
    if used & set(LIMIT_FIELDS):
        used |= set(LIMIT_FIELDS)
    header = list(BASE_FIELDS) + [c for c in FIELDS[len(BASE_FIELDS):] if c in used]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        cells = []
        for c in header:
            v = r.get(c)
            if c == "arc":
                v = "1" if v in (True, 1, "1", "true", "yes") else "0"
            cells.append(_cell(v))
        w.writerow(cells)
    return buf.getvalue()


def table_from_rows(rows: Any) -> PointTable:
    """Validate table rows (JSON: a list of row maps) as a points file would be
    (:class:`InputError` with ``row`` = CSV line; table row index = ``row - FIRST_LINE``)."""
    check_rows(rows)
    if not rows:
        raise InputError("the table has no points: add at least two")
    for i, r in enumerate(rows):
        name = _cell(r.get("name")) if isinstance(r, dict) else ""
        if name.startswith("#"):
            raise InputError("a name must not start with '#' (the points file reads that as a comment)",
                             row=i + FIRST_LINE, column="name", value=name)
    return parse_points(rows_to_csv(rows), TABLE_SOURCE)


def _num_text(x: float | None, digits: int = 10) -> str:
    if x is None:
        return ""
    text = f"{x:.{digits}g}"
    return "0" if text == "-0" else text


def rows_from_table(table: PointTable) -> list[dict[str, Any]]:
    """Table rows (text cells, q4 / q5 in degrees, arc as bool, ``move`` blank but for a
    ``ptp`` move: ``circ`` is the arc flag) of a points table."""
    out = []
    for p in table.points:
        out.append({
            "name": p.name, "x": _num_text(p.x), "y": _num_text(p.y), "z": _num_text(p.z),
            "rho": _num_text(p.rho) if p.rho else "0", "arc": bool(p.arc),
            "q4": _num_text(None if p.q4 is None else math.degrees(p.q4)),
            "q5": _num_text(None if p.q5 is None else math.degrees(p.q5)),
            "v": _num_text(p.v), "v_blend": _num_text(p.v_blend), "p": _num_text(p.p), "v_max": _num_text(p.v_max),
            "a_max": _num_text(p.a_max), "j_max": _num_text(p.j_max), "frame": p.frame or "",
            "move": "ptp" if p.move == MoveKind.PTP else ""})
    return out


def parse_csv(text: str, filename: str = "points.csv") -> list[dict[str, Any]]:
    """Rows of an imported points file (:class:`InputError` naming the file's line and column)."""
    return parse_csv_file(text, filename)["points"]


#: the shipped examples (examples/*.csv next to the packages; absent in an installed wheel)
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def limits_comment(settings: PlanSettings) -> str:
    """The ``# limits:`` line of the TCP limits given in ``settings`` ("" when none is), for an
    exported points file that plans as the console would."""
    given = [f"{k}={getattr(settings, k)!r}" for k in LIMIT_FIELDS if getattr(settings, k) is not None]
    return f"# limits: {' '.join(given)}\n" if given else ""


def limits_json(table: PointTable) -> dict[str, str] | None:
    """The points file's limits line as the settings fields show it (text, blank = the robot's);
    None when the file has none."""
    lim = table.limits
    if lim is None:
        return None
    return {k: _num_text(getattr(lim, k)) for k in LIMIT_FIELDS}


#: the longest frames text a request may carry [characters]: MAX_FRAMES lines of a few hundred
MAX_FRAMES_TEXT = 32_768


def frames_from_json(value: Any) -> tuple[Frame, ...]:
    """The work-object frames of a request's ``frames`` field: text, one frame a line as a points
    file's frame line without its ``# frame:`` (``NAME origin=X,Y,Z rpy=RX,RY,RZ``: m, deg; the
    prefix is accepted too), blank lines skipped; None or "" none.  ApiError 400 for a non-text
    value or one over MAX_FRAMES_TEXT; InputError naming the line (``row``) for a bad frame, a
    name defined twice or more than MAX_FRAMES."""
    if value is None or value == "":
        return ()
    if not isinstance(value, str):
        raise ApiError(400, f"frames: must be text, not {json_type(value)}", field="frames", kind="input")
    if len(value) > MAX_FRAMES_TEXT:
        raise ApiError(400, f"frames: over {MAX_FRAMES_TEXT} characters", field="frames", kind="input")
    found: list[Frame] = []
    for row, line in enumerate(value.splitlines(), start=1):
        text = line.strip()
        if not text:
            continue
        frame = frame_line(text if text.startswith("#") else f"# frame: {text}", path="frames", row=row)
        if frame is None:
            raise InputError("not a frame line (NAME origin=X,Y,Z rpy=RX,RY,RZ)", path="frames", row=row)
        found.append(frame)
    try:
        return merge(found)
    except InputError as exc:
        raise InputError(str(exc), path="frames") from None


def frames_text(table: PointTable) -> str:
    """The table's frames as the console's frames field shows them, one a line (the inverse of
    :func:`frames_from_json`, to the precision of a points file's frame line)."""
    return "\n".join(f.line().removeprefix("# frame: ") for f in table.frames)


def frames_comment(frames: tuple[Frame, ...]) -> str:
    """The ``# frame:`` lines of ``frames`` for an exported points file ("" for none)."""
    return "".join(f.line() + "\n" for f in frames)


def parse_csv_file(text: Any, filename: str = "points.csv") -> dict[str, Any]:
    """``{"points": rows, "settings": limits_json, "frames": frames_text}`` of an imported points
    file."""
    if not isinstance(text, str):
        raise ApiError(400, "csv: must be the text of the file")
    if text.startswith("\ufeff"):
        text = text[1:]
    table = parse_points(text, filename or "points.csv")
    return {"points": rows_from_table(table), "settings": limits_json(table), "frames": frames_text(table)}


def list_examples(root: Path = EXAMPLES) -> list[dict[str, str]]:
    """The shipped examples: name (the file's stem) and title (its first comment line)."""
    out = []
    for path in sorted(root.glob("*.csv")) if root.is_dir() else []:
        first = next((ln.lstrip("# ").strip() for ln in path.read_text().splitlines() if ln.startswith("#")
                      and not LIMITS_LINE.match(ln)), "")
        out.append({"name": path.stem, "title": first})
    return out


def example_json(name: str, root: Path = EXAMPLES) -> dict[str, Any]:
    """One shipped example as the table and the settings fields load it: ``{"name", "points",
    "settings", "frames"}``; its limits line fills the limit fields (blank: the robot's), its
    frame lines the frames field."""
    path = root / f"{name}.csv"
    if not names.is_valid_name(name) or not path.is_file():
        raise ApiError(404, f"no example {shorten(name)!r}: choose one of "
                            f"{', '.join(e['name'] for e in list_examples(root)) or 'none (no examples folder)'}")
    table = read_points(path)
    return {"name": name, "points": rows_from_table(table),
            "settings": limits_json(table) or dict.fromkeys(LIMIT_FIELDS, ""), "frames": frames_text(table)}


def _setting_number(raw: Any, name: str) -> float | None:
    """A setting's cell: blank -> None, else a positive number (InputError naming ``name``)."""
    text = _cell(raw)
    if text == "":
        return None
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{shorten(text)!r} is not a number", column=name, value=text) from None
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"must be a positive number, got {text}", column=name, value=text)
    return value


def settings_from_json(data: Any) -> PlanSettings:
    """PlanSettings of ``{"v_max", "a_max", "j_max", "cycle", "strict", "path_limits", "tool",
    "axis_v_max", "axis_a_max", "axis_j_max"}``; blank / null = the robot's value (``tool``: the
    default tool); numbers may come as text (decimal comma allowed).  ``cycle`` in s; an axis
    limit a list of five cells (A1..A5, rad/s, rad/s^2, rad/s^3; a bad one is named
    ``axis_v_max.a2``).  ``fastest`` is accepted and has no effect (blank speeds are always as
    fast as allowed)."""
    data = check_settings(data)
    values: dict[str, Any] = {}
    for name in ("v_max", "a_max", "j_max", "cycle"):
        values[name] = _setting_number(data.get(name), name)
    for name in AXIS_LIMITS:            # a blank axis: the robot's; every axis blank: null
        cells = data.get(name)
        axes = [_setting_number(c, f"{name}.{axis}") for axis, c in zip(AXES, cells)] if cells else []
        values[name] = axes if any(a is not None for a in axes) else None
    return PlanSettings(**values, fastest=bool(data.get("fastest", False)), strict=bool(data.get("strict", False)),
                        path_limits=bool(data.get("path_limits", False)),
                        tool=(data.get("tool") or "").strip() or None)
