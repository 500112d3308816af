"""The console's JSON API logic, free of HTTP and Zenoh (both live in :mod:`.server`).

The browser edits the points as a table of text cells (what the operator typed, q4 / q5 in
degrees).  :func:`table_from_rows` writes those cells as a points CSV and parses it with the
points file's own parser, so the table and a file are validated by one implementation and a bad
cell comes back with its table row and column.  Planning results are turned into plain JSON by
:func:`plan_json` (decimated series for the plots, every violation with the TCP position of its
sample and a hint in plain words).  Recorded runs are read with :mod:`services.recorder`.
"""
from __future__ import annotations

import csv
import io
import json
import math
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared import keys, names
from shared import kinematics as kin
from shared.config import RobotConfig
from shared.envelope import Message
from shared.errors import DeltaplanError, InputError, LimitError, shorten
from shared.joint_trajectory import JointTrajectory
from shared.messages import REFUSAL_CODES, Deviation, Error, Status, Trace
from shared.plan_messages import Joint, PlanRequest, Segments, Task
from shared.points import COLUMNS, LIMITS_LINE, PointTable, check_robot_limits, parse_points, read_points
from shared.reach import reach_fix
from shared.registry import decode
from shared.report import Report
from shared.run_state import FAILED_STATES, STARTABLE_STATES, RunState
from shared.segments import SegmentPlan
from shared.settings import PlanSettings
from shared.trajectory import TcpTrajectory

#: the table's columns, in the points file's order
FIELDS = COLUMNS
BASE_FIELDS = FIELDS[:10]
LIMIT_FIELDS = ("v_max", "a_max", "j_max")
#: the first data row of a CSV made by :func:`rows_to_csv` is line 2 (the header is line 1)
FIRST_LINE = 2
#: at most this many samples go to the browser per series (the violations' samples always do)
MAX_SERIES = 3000
TABLE_SOURCE = "console table"

FIELD_WORDS = {
    "name": "name", "x": "x", "y": "y", "z": "z", "rho": "blend radius (rho)", "arc": "arc",
    "q4": "wrist angle q4", "q5": "wrist angle q5", "v": "speed v", "v_blend": "blend speed v_blend",
    "v_max": "speed limit v_max", "a_max": "acceleration limit a_max", "j_max": "jerk limit j_max",
    "cycle": "cycle",
}
FIELD_WORDS["limits"] = "limits line"

HINTS = {
    "tcp_velocity": "Lower the speeds of this segment (v, v_blend) or raise its v_max.",
    "tcp_acceleration": "On a blend or an arc the curve adds v\u00b2/radius: lower the speed there, make the "
                        "blend radius larger, or raise a_max of this segment.",
    "tcp_jerk": "The speed changes too abruptly for j_max: raise j_max of this segment or lower its speeds "
                "(v, v_blend).",
    "joint_velocity": "An axis is too fast here: lower v_max of this segment.",
    "joint_acceleration": "An axis accelerates too hard here: lower a_max (or v_max) of this segment.",
    "joint_jerk": "An axis jerks too hard here: lower j_max (or a_max) of this segment.",
    "joint_position": "An axis leaves its range: move the points of this segment.",
    "workzone": "The robot leaves its work zone: move the points of this segment.",
    "reach": "The robot cannot reach this pose: move the points of this segment.",
    "singular": "The robot is in a singular pose here: move the points of this segment.",
    "not_evaluated": "The axis speeds, accelerations and jerks are not evaluated where the robot cannot reach: "
                     "move the points first.",
    "strict": "Strict keeps the value you gave: turn Strict off to let the planner lower it, or give the "
              "lowered value yourself.",
}


SEGMENT_HINT = ("This segment cannot reach its speeds within its limits: raise its a_max or j_max, lower its "
                "speeds, or make it longer.")


class ApiError(Exception):
    """An answer other than 200: ``status`` and the JSON ``body`` ({"error": {...}})."""

    def __init__(self, status: int, message: str, *, extra: dict[str, Any] | None = None,
                 **fields: Any) -> None:
        super().__init__(message)
        self.status = status
        self.body = {"error": {"message": message, **fields}, **(extra or {})}

    @classmethod
    def of(cls, status: int, fields: dict[str, Any], extra: dict[str, Any] | None = None) -> ApiError:
        """From an error map such as :func:`input_error_json` gives (its ``message`` included)."""
        fields = dict(fields)
        return cls(status, str(fields.pop("message", "error")), extra=extra, **fields)


# =========================================================================== typed JSON

#: nesting of a request body beyond which it is refused (the API's own bodies nest 3 deep)
MAX_DEPTH = 16
#: the longest text accepted in one table cell or setting (a point name has its own limit)
MAX_CELL = 1000
SETTINGS = ("v_max", "a_max", "j_max", "cycle", "fastest", "strict", "path_limits")
#: the switches among them (bools; ``fastest`` accepted, no effect)
SWITCHES = ("fastest", "strict", "path_limits")


def _jtype(value: Any) -> str:
    """The JSON name of a parsed value's type, for messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    return {str: "text", int: "a number", float: "a number", list: "a list", dict: "a map"}.get(
        type(value), type(value).__name__)


def loads(raw: bytes, max_depth: int = MAX_DEPTH) -> Any:
    """Parse a request body: :class:`ApiError` 400 for text that is not JSON or nests deeper than
    ``max_depth`` (a 100 000 deep ``[[[...`` is refused, not a 500)."""
    try:
        data = json.loads(raw or b"{}")
    except RecursionError:
        raise ApiError(400, f"JSON nested deeper than {max_depth} levels", kind="input") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise ApiError(400, f"not valid JSON: {shorten(str(exc))}", kind="input") from None
    level, todo = 0, [data]
    while todo:          # breadth first, one level at a time: no recursion
        level += 1
        if level > max_depth:
            raise ApiError(400, f"JSON nested deeper than {max_depth} levels", kind="input")
        todo = [v for c in todo if isinstance(c, (list, dict))
                for v in (c.values() if isinstance(c, dict) else c) if isinstance(v, (list, dict))]
    return data


def _text_or_number(value: Any, field: str) -> None:
    """A cell or setting: null, text (at most MAX_CELL characters) or a number, never a bool."""
    if value is None or (isinstance(value, (int, float)) and not isinstance(value, bool)):
        return
    if isinstance(value, str):
        if len(value) > MAX_CELL:
            raise ApiError(400, f"{field}: text longer than {MAX_CELL} characters", field=field, kind="input")
        return
    raise ApiError(400, f"{field}: must be a number or text, not {_jtype(value)}", field=field, kind="input")


_CELL_TYPES = frozenset({str, int, float, type(None)})   # type(True) is bool: not in it
_COLUMNS = frozenset(FIELDS)


def _check_cell(k: str, v: Any, where: str) -> None:
    if k == "name" and not (v is None or isinstance(v, str)):
        raise ApiError(400, f"{where}: must be text, not {_jtype(v)}", field=where, kind="input")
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
            raise ApiError(400, f"points[{i}]: must be a map of column to value, not {_jtype(r)}",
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
        raise ApiError(400, f"settings: must be a map, not {_jtype(data)}", field="settings", kind="input")
    for k, v in data.items():
        where = f"settings.{shorten(k)}"
        if k not in SETTINGS:
            raise ApiError(400, f"{where}: unknown setting (settings: {', '.join(SETTINGS)})",
                           field=where, kind="input")
        if k in SWITCHES:
            if not (v is None or isinstance(v, bool)):
                raise ApiError(400, f"{where}: must be true or false, not {_jtype(v)}", field=where,
                               kind="input")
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
    """The points CSV of table rows (dicts keyed by column; missing = blank).  The limit columns
    are written only when some row uses them."""
    rows = check_rows(list(rows))
    with_limits = any(_cell(r.get(c)) for r in rows for c in LIMIT_FIELDS)
    header = list(FIELDS if with_limits else BASE_FIELDS)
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
    """Table rows (text cells, q4 / q5 in degrees, arc as bool) of a points table."""
    out = []
    for p in table.points:
        out.append({
            "name": p.name, "x": _num_text(p.x), "y": _num_text(p.y), "z": _num_text(p.z),
            "rho": _num_text(p.rho) if p.rho else "0", "arc": bool(p.arc),
            "q4": _num_text(None if p.q4 is None else math.degrees(p.q4)),
            "q5": _num_text(None if p.q5 is None else math.degrees(p.q5)),
            "v": _num_text(p.v), "v_blend": _num_text(p.v_blend), "v_max": _num_text(p.v_max),
            "a_max": _num_text(p.a_max), "j_max": _num_text(p.j_max)})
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


def parse_csv_file(text: Any, filename: str = "points.csv") -> dict[str, Any]:
    """``{"points": rows, "settings": limits_json}`` of an imported points file."""
    if not isinstance(text, str):
        raise ApiError(400, "csv: must be the text of the file")
    if text.startswith("\ufeff"):
        text = text[1:]
    table = parse_points(text, filename or "points.csv")
    return {"points": rows_from_table(table), "settings": limits_json(table)}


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
    "settings"}``; its limits line fills the limit fields (blank: the robot's)."""
    path = root / f"{name}.csv"
    if not names.is_valid_name(name) or not path.is_file():
        raise ApiError(404, f"no example {shorten(name)!r}: choose one of "
                            f"{', '.join(e['name'] for e in list_examples(root)) or 'none (no examples folder)'}")
    table = read_points(path)
    return {"name": name, "points": rows_from_table(table),
            "settings": limits_json(table) or dict.fromkeys(LIMIT_FIELDS, "")}


def limit_error_json(exc: LimitError, table: PointTable | None) -> dict[str, Any]:
    """A limit above the robot's in plain words: the field, the value, the robot's limit and
    file; ``setting`` when a setting asked for it, ``row`` (table index) when a point did."""
    out: dict[str, Any] = {"kind": "limit", "message": exc.message, "text": plain_units(exc.message),
                           "field": exc.field, "column": exc.field,
                           "field_words": FIELD_WORDS.get(exc.field, exc.field), "value": exc.value,
                           "limit": exc.limit, "robot_field": exc.robot_field, "robot_file": exc.robot_file}
    if exc.point is None:
        out["setting"] = exc.field
    else:
        out["point"] = exc.point
        prefix = f"point {exc.point}, field {exc.field}: "
        out["text"] = plain_units(_strip_prefix(exc.message, prefix))
        if table is not None and exc.index is not None and 0 <= exc.index < len(table.points):
            out["row"] = exc.index
    return out


def check_robot_limits_json(settings: PlanSettings, table: PointTable, robot: RobotConfig) -> None:
    """The console's use of the rule (shared.settings): a setting or a point's limit above the
    robot's is a 422 naming the field (and the row): a well-formed request with a value the
    robot cannot take."""
    try:
        settings.check_robot(robot, label=str)
        check_robot_limits(table, robot)
    except LimitError as exc:
        raise ApiError.of(422, limit_error_json(exc, table)) from None


def settings_from_json(data: Any) -> PlanSettings:
    """PlanSettings of ``{"v_max", "a_max", "j_max", "cycle", "strict", "path_limits"}``; blank /
    null = the robot's value; numbers may come as text (decimal comma allowed).  ``cycle`` in s.
    ``fastest`` is accepted and has no effect (blank speeds are always as fast as allowed)."""
    data = check_settings(data)
    values: dict[str, Any] = {}
    for name in ("v_max", "a_max", "j_max", "cycle"):
        raw = data.get(name)
        text = _cell(raw)
        if text == "":
            values[name] = None
            continue
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"{shorten(text)!r} is not a number", column=name, value=text) from None
        if not math.isfinite(value) or value <= 0:
            raise InputError(f"must be a positive number, got {text}", column=name, value=text)
        values[name] = value
    return PlanSettings(**values, fastest=bool(data.get("fastest", False)), strict=bool(data.get("strict", False)),
                        path_limits=bool(data.get("path_limits", False)))


# =========================================================================== errors

def _strip_prefix(message: str, prefix: str) -> str:
    return message[len(prefix):] if prefix and message.startswith(prefix) else message


def plain_units(text: str) -> str:
    """``m/s^2`` -> ``m/s²`` and the like, for people."""
    return text.replace("^2", "²").replace("^3", "³")


def input_error_json(exc: InputError, *, table_rows: bool) -> dict[str, Any]:
    """An InputError in plain words: ``row`` (table row index when ``table_rows``, else the file's
    line), ``column``, ``text`` (the message without its location prefix)."""
    where = [p for p in (exc.path, f"row {exc.row}" if exc.row is not None else "",
                         f"column {exc.column!r}" if exc.column is not None else "") if p]
    text = _strip_prefix(exc.message, ", ".join(where) + ": ") if where else exc.message
    out: dict[str, Any] = {"kind": "input", "message": exc.message, "text": text, "column": exc.column,
                           "field": exc.column, "field_words": FIELD_WORDS.get(exc.column or "", exc.column)}
    if exc.row is not None:
        if table_rows:
            out["row"] = exc.row - FIRST_LINE if exc.row >= FIRST_LINE else None
        else:
            out["line"] = exc.row
    if exc.column in ("v_max", "a_max", "j_max", "cycle") and exc.row is None:
        out["setting"] = exc.column
    return out


def remote_error_json(err: Error, table: PointTable | None,
                      segments: list[dict[str, Any]] | None) -> dict[str, Any]:
    """A stage's Error message in plain words, with the table row of its point (``row``) and the
    index of its segment (``segment_index``) when they can be told."""
    d = dict(err.details or {})
    out: dict[str, Any] = {"kind": err.code, "stage": err.stage, "message": err.message, "text": err.message,
                           "point": err.point, "segment": err.segment, "field": d.get("field"),
                           "column": d.get("field") or d.get("column")}
    out["field_words"] = FIELD_WORDS.get(out["column"] or "", out["column"])
    names = [p.name for p in table.points] if table is not None else []
    if err.point is not None:
        prefix = f"point {err.point}" + (f", field {d['field']}" if d.get("field") else "") + ": "
        out["text"] = _strip_prefix(err.message, prefix)
        index = d.get("index")
        if isinstance(index, int) and 0 <= index < len(names) and names[index] == err.point:
            out["row"] = index
        elif err.point in names:
            out["row"] = names.index(err.point)
    if err.segment is not None:
        out["text"] = _strip_prefix(err.message, f"segment {err.segment}: ")
        out["hint"] = SEGMENT_HINT
        for s in segments or []:
            if s["name"] == err.segment:
                out["segment_index"] = s["index"]
                if out.get("row") is None:
                    out["row"] = s["point"]
                break
    if err.code == "input" and isinstance(d.get("row"), int):
        out["row"] = d["row"] - FIRST_LINE
    out["text"] = plain_units(out["text"])
    return out


# =========================================================================== plan -> JSON

def _round(a: np.ndarray, decimals: int) -> list:
    return np.round(np.asarray(a, dtype=float), decimals).tolist()


def wrist_direction(q4: float, q5: float) -> list[float]:
    """Unit vector of the tool axis for wrist angles q4, q5 [rad]."""
    return [math.sin(q5) * math.cos(q4), math.sin(q5) * math.sin(q4), -math.cos(q5)]


def points_json(table: PointTable | None) -> list[dict[str, Any]]:
    if table is None:
        return []
    out = []
    for i, p in enumerate(table.points):
        out.append({"index": i, "name": p.name, "pos": [p.x, p.y, p.z],
                    "dir": None if p.orientation is None else wrist_direction(*p.orientation)})
    return out


def segments_json(plan: SegmentPlan | None, task: TcpTrajectory | None = None,
                  report: Report | None = None) -> list[dict[str, Any]]:
    """The segment table: name, kind, the point it arrives at, speeds and limits [SI], times [s],
    length [m], peak speed [m/s] and its violations."""
    out: list[dict[str, Any]] = []
    infos = {s.index: s for s in (task.segments if task is not None else ())}
    peak = {}
    if task is not None and task.samples:
        speed = np.linalg.norm(task.vel, axis=1)
        for k in np.unique(task.segment):
            peak[int(k)] = float(speed[task.segment == k].max())
    violations: dict[int, list] = {}
    for v in (report.violations if report is not None else ()):
        violations.setdefault(v.segment_index, []).append(v)
    names = plan.point_names if plan is not None else ()
    segs = plan.segments if plan is not None else ()
    if not segs and task is not None:  # a recording without the Segments message
        for si in task.segments:
            out.append({"index": si.index, "name": si.name, "kind": si.kind, "point": None, "point_name": None,
                        "v_start": None, "v_end": None, "v_mid": None, "v_max": si.v_max, "a_max": si.a_max,
                        "j_max": si.j_max, "t_start": si.t_start, "t_end": si.t_end, "length": si.length,
                        "peak_speed": peak.get(si.index),
                        "violations": [_violation_brief(v) for v in violations.get(si.index, [])]})
        return out
    for s in segs:
        info = infos.get(s.index)
        out.append({
            "index": s.index, "name": s.name, "kind": s.kind, "point": s.point,
            "point_name": names[s.point] if 0 <= s.point < len(names) else None,
            "v_start": s.v_start, "v_end": s.v_end, "v_mid": s.v_mid,
            # the speeds the trajectory was sampled with (the chosen ones where blank or lowered)
            "v_used": ({"start": info.v_start, "end": info.v_end, "mid": info.v_mid}
                       if info is not None and info.v_start is not None else None),
            "v_max": s.v_max, "a_max": s.a_max, "j_max": s.j_max,
            "t_start": info.t_start if info else None, "t_end": info.t_end if info else None,
            "length": s.length, "peak_speed": peak.get(s.index),
            "violations": [_violation_brief(v) for v in violations.get(s.index, [])]})
    return out


_UNITS = {"tcp_velocity": "m/s", "tcp_acceleration": "m/s\u00b2", "tcp_jerk": "m/s\u00b3",
          "joint_velocity": "deg/s", "joint_acceleration": "deg/s\u00b2", "joint_jerk": "deg/s\u00b3",
          "joint_position": "deg", "workzone": "m"}
_WHAT = {"tcp_velocity": "TCP speed", "tcp_acceleration": "TCP acceleration", "tcp_jerk": "TCP jerk",
         "joint_velocity": "velocity", "joint_acceleration": "acceleration", "joint_jerk": "jerk",
         "joint_position": "position", "workzone": "work zone", "reach": "out of reach",
         "singular": "singular pose", "not_evaluated": "not evaluated"}


def _words(x: float) -> str:
    """A number for people: 4 significant digits, no exponent for big ones (23,730 not 2.373e+04)."""
    return f"{x:,.0f}" if abs(x) >= 1e4 else f"{x:.4g}"


def _violation_brief(v) -> dict[str, Any]:
    unit = _UNITS.get(v.check, "")
    scale = 180.0 / math.pi if unit.startswith("deg") else 1.0
    what = _WHAT.get(v.check, v.check)
    if v.check.startswith("joint_"):
        what = f"{'A5 shaft' if v.axis == 'a5' and v.check != 'joint_position' else v.axis.upper()} {what}"
    if v.check in ("reach", "singular", "not_evaluated", "strict") or (v.check == "workzone" and v.axis != "E"):
        text = v.message
    else:
        text = (f"{what} {_words(abs(v.value) * scale)} {unit} is over the limit {_words(abs(v.limit) * scale)} {unit} "
                f"at t = {v.t:.3f} s")
    return {"check": v.check, "axis": v.axis, "t": v.t, "sample": v.sample, "what": what,
            "value": v.value * scale, "limit": v.limit * scale, "unit": unit, "text": text,
            "message": v.message, "hint": HINTS.get(v.check, "Change this segment.")}


def _plot_of(v) -> dict[str, Any]:
    """Which plot shows a violation: TCP or an axis, and which quantity."""
    q = {"velocity": "velocity", "acceleration": "acceleration", "jerk": "jerk", "position": "position"}
    if v.check.startswith("tcp_"):
        return {"group": "tcp", "quantity": q[v.check.split("_", 1)[1]], "axis": None}
    if v.check.startswith("joint_"):
        axis = int(v.axis[1]) - 1 if v.axis[:1] == "a" and v.axis[1:].isdigit() else None
        return {"group": "axes", "quantity": q[v.check.split("_", 1)[1]], "axis": axis}
    return {"group": "tcp", "quantity": "position", "axis": None}


def plan_json(run: str, task: TcpTrajectory, joint: JointTrajectory, report: Report, robot: RobotConfig, *,
              plan: SegmentPlan | None = None, table: PointTable | None = None,
              settings: PlanSettings | None = None, latency: float | None = None,
              max_series: int = MAX_SERIES) -> dict[str, Any]:
    """Everything the Segments and Trajectory pages show of a plan, as plain JSON.

    ``series`` are decimated to at most ``max_series`` samples (plus every violation's sample);
    axis quantities are in degrees (velocities and accelerations in axis space: column 5 is the
    coupled A5 shaft, which is what its limits are of)."""
    n = task.samples
    stride = max(1, math.ceil(n / max_series))
    idx = np.arange(0, n, stride)
    extra = [v.sample for v in report.violations if 0 <= v.sample < n]
    idx = np.unique(np.concatenate([idx, [n - 1], extra]).astype(int)) if n else idx
    deg = 180.0 / math.pi
    speed = np.linalg.norm(task.vel, axis=1)
    accel = np.linalg.norm(task.acc, axis=1)
    dqa = kin.axis_space(joint.dq[idx], robot) if n else np.zeros((0, 5))
    ddqa = kin.axis_space(joint.ddq[idx], robot) if n else np.zeros((0, 5))
    seg_limits = np.array([[s.v_max, s.a_max, s.j_max] for s in task.segments]) if task.segments else \
        np.zeros((0, 3))
    series = {
        "t": _round(task.t[idx], 6), "segment": task.segment[idx].astype(int).tolist(),
        "pos": [_round(task.pos[idx, i], 7) for i in range(3)],
        "vel": [_round(task.vel[idx, i], 7) for i in range(3)],
        "acc": [_round(task.acc[idx, i], 6) for i in range(3)],
        "speed": _round(speed[idx], 7), "acc_norm": _round(accel[idx], 6),
        "v_limit": _round(seg_limits[task.segment[idx], 0], 7) if len(seg_limits) else [],
        "a_limit": _round(seg_limits[task.segment[idx], 1], 7) if len(seg_limits) else [],
        "q": [_round(joint.q[idx, i] * deg, 5) for i in range(5)],
        "dq": [_round(dqa[:, i] * deg, 5) for i in range(5)],
        "ddq": [_round(ddqa[:, i] * deg, 4) for i in range(5)],
    }
    violations = []
    for v in report.violations:
        k = v.sample if 0 <= v.sample < n else None
        violations.append({**_violation_brief(v), "segment": v.segment, "segment_index": v.segment_index,
                           "pos": task.pos[k].tolist() if k is not None else None, "plot": _plot_of(v)})
    resolved = (settings or PlanSettings()).resolve(robot) if settings is not None else None
    if plan is not None:
        resolved = plan.settings
    # out of reach, the work zone or an axis range first: which point to move, and how far
    fix = reach_fix(table, task, report, robot) if table is not None and not report.ok else None
    return {
        "run": run, "robot": report.robot, "ok": report.ok, "duration": report.duration,
        "cycle": report.cycle, "samples": n, "stride": stride, "latency": latency,
        "violation_count": report.violation_count, "violations": violations,
        "hint": None if fix is None else plain_units(fix.hint()[0].upper() + fix.hint()[1:] + "."),
        "segments": segments_json(plan, task, report), "points": points_json(table),
        "rows": rows_from_table(table) if table is not None else None,
        "settings": None if resolved is None else resolved.to_dict(),
        "peaks": report.peaks, "series": series,
        "limits": report.limits,
        "adjustments": [{"segment": a.segment, "segment_index": a.segment_index, "quantity": a.quantity,
                         "given": a.given, "used": a.used, "message": a.message} for a in report.adjustments],
        "axis_limits": [{"position": [a * deg for a in ax.position], "velocity": ax.velocity * deg,
                         "acceleration": ax.acceleration * deg} for ax in robot.axes],
    }


def plan_files(task: TcpTrajectory, joint: JointTrajectory, report: Report) -> dict[str, bytes]:
    """trajectory.csv, machine.csv and report.json of a plan, made by ``shared.plan_files.write_plan``."""
    from shared.plan_files import write_plan
    with tempfile.TemporaryDirectory(prefix="deltaplan-console-") as tmp:
        paths = write_plan(tmp, task, joint, report)
        return {p.name: p.read_bytes() for p in paths}


# =========================================================================== recordings

@dataclass
class RecordedRun:
    """The decoded messages of one recorded run (every part file of it)."""

    robot: str
    run: str
    paths: list[Path]
    request: PlanRequest | None = None
    segments: Segments | None = None
    task: Task | None = None
    joint: Joint | None = None
    report: Report | None = None
    error: Error | None = None
    statuses: list[Status] = field(default_factory=list)
    trace: Trace | None = None
    deviation: Deviation | None = None
    problems: list[str] = field(default_factory=list)


def _recorder():
    try:
        from shared import mcap_io
    except ImportError as exc:  # pragma: no cover - the recorder is part of the project
        raise ApiError(503, f"the recorder's reader is not available ({exc})") from None
    return mcap_io


def _when(run: str, fallback_ns: int) -> int:
    ns = keys.run_time_ns(run)
    return ns if ns is not None else fallback_ns


def list_recordings(root: str | Path) -> list[dict[str, Any]]:
    """The recorded runs under ``root`` (``<root>/<robot>/<run>[.<part>].mcap``), newest first,
    parts of one run merged; session files (messages of no run) are left out."""
    mcap_io = _recorder()
    root = Path(root)
    if not root.exists():
        return []
    runs: dict[tuple[str, str], dict[str, Any]] = {}
    for path in mcap_io.find_recordings(root):
        try:
            info = mcap_io.run_info(path)
        except Exception as exc:  # noqa: BLE001 - one unreadable file must not hide the others
            runs[("?", path.name)] = {"robot": "?", "run": path.stem, "files": [str(path)], "messages": 0,
                                      "kinds": {}, "complete": False, "problem": str(exc),
                                      "start_ns": 0, "end_ns": 0}
            continue
        if info.run == "session" or info.replay or not keys.is_valid_name(info.robot or "x") \
                or not keys.is_valid_name(info.run):
            continue  # a replay's own file is no part of the run's outcome
        robot = info.robot or path.parent.name
        entry = runs.setdefault((robot, info.run), {
            "robot": robot, "run": info.run, "files": [], "messages": 0, "kinds": {}, "complete": True,
            "start_ns": info.start_ns, "end_ns": info.end_ns, "problem": None, "refused": 0})
        entry["files"].append(str(path.relative_to(root)) if path.is_relative_to(root) else str(path))
        entry["messages"] += info.messages
        for k, c in info.kinds.items():
            entry["kinds"][k] = entry["kinds"].get(k, 0) + c
        entry["refused"] += info.refused   # refused commands of a run gone to the PLC: not its outcome
        entry["complete"] = entry["complete"] and info.complete
        entry["start_ns"] = min(entry["start_ns"], info.start_ns) if entry["start_ns"] else info.start_ns
        entry["end_ns"] = max(entry["end_ns"], info.end_ns)
    out = []
    for entry in runs.values():
        kinds = entry["kinds"]
        if kinds.get("error", 0) > entry.get("refused", 0):
            outcome = "error"
        elif kinds.get("trace") or kinds.get("progress"):
            outcome = "executed"
        elif kinds.get("upload"):
            outcome = "uploaded"
        elif kinds.get("report"):
            outcome = "planned"
        else:
            outcome = "incomplete"
        entry["outcome"] = outcome
        entry["when_ns"] = _when(entry["run"], entry["start_ns"])
        out.append(entry)
    out.sort(key=lambda e: (e["when_ns"], e["run"]), reverse=True)
    return out


def _run_files(root: Path, robot: str, run: str) -> list[Path]:
    keys.validate_name(robot, "robot")
    keys.validate_name(run, "run")
    folder = names.contained(root, robot)  # and inside the recordings folder (shared.names)
    # the run's parts only: <run>.mcap, <run>.<n>.mcap; not a replay's <run>.replay-<id>.mcap
    parts = [(int(p.name[len(run) + 1:-5]), p) for p in folder.glob(f"{run}.*.mcap")
             if p.name.startswith(run + ".") and p.name[len(run) + 1:-5].isdigit()]
    files = [folder / f"{run}.mcap"] + [p for _n, p in sorted(parts)]
    return [p for p in files if p.is_file()]


def read_run(root: str | Path, robot: str, run: str) -> RecordedRun:
    """Decode the deltaplan messages of one recorded run (404 ApiError if there is none)."""
    mcap_io = _recorder()
    files = _run_files(Path(root), robot, run)
    if not files:
        raise ApiError(404, f"no recording of run {run} (robot {robot})")
    out = RecordedRun(robot, run, files)
    for path in files:
        rec = mcap_io.read_recording(path)
        if rec.problem and not rec.complete:
            out.problems.append(f"{path.name}: {rec.problem}")
        for m in rec.raw():
            try:
                msg = decode(m.data)
            except DeltaplanError as exc:
                out.problems.append(f"{m.topic}: {exc}")
                continue
            if msg.run and msg.run != run:
                continue
            _collect(out, msg)
    return out


def _collect(out: RecordedRun, msg: Message) -> None:
    if isinstance(msg, PlanRequest):
        out.request = msg
    elif isinstance(msg, Segments):
        out.segments = msg
    elif isinstance(msg, Task):
        out.task = msg
    elif isinstance(msg, Joint):
        out.joint = msg
    elif isinstance(msg, Report):
        out.report = msg
    elif isinstance(msg, Error) and out.error is None and msg.code not in REFUSAL_CODES:
        out.error = msg
    elif isinstance(msg, Status):
        out.statuses.append(msg)
    elif isinstance(msg, Trace):
        out.trace = msg
    elif isinstance(msg, Deviation):
        out.deviation = msg


@dataclass
class DecodedRun:
    """A recorded run as core objects (what the live plans hold too)."""

    run: str
    table: PointTable | None
    settings: PlanSettings | None
    plan: SegmentPlan | None
    task: TcpTrajectory | None
    joint: JointTrajectory | None
    report: Report | None


def decode_run(rec: RecordedRun) -> DecodedRun:
    table = settings = plan = task = joint = report = None
    if rec.request is not None:
        table, settings = rec.request.table(), rec.request.settings
    if rec.segments is not None:
        plan = rec.segments.segment_plan()
    task, joint, report = rec.task, rec.joint, rec.report   # the domain types, checked at decoding
    return DecodedRun(rec.run, table, settings, plan, task, joint, report)


#: what the console says of each run state (the PLC panel)
STATE_WORDS: dict[RunState, str] = {
    RunState.IDLE: "Idle",
    RunState.UPLOADING: "Uploading to the PLC…",
    RunState.UPLOADED: "Uploaded. Press Start motion to run it.",
    RunState.EXECUTING: "The robot is moving…",
    RunState.DONE: "Done: the trajectory ran to its end.",
    RunState.ABORTED: "Stopped.",
    RunState.FAILED: "Failed",
    RunState.ERROR: "Error",
}
#: how the progress bar shows a state: the upload's fraction, full, the motion's, a failure
_STATE_BAR = {RunState.UPLOADING: "upload", RunState.UPLOADED: "uploaded", RunState.EXECUTING: "motion",
              RunState.DONE: "motion", RunState.ABORTED: "motion", RunState.FAILED: "failed",
              RunState.ERROR: "failed"}


def run_states_json() -> dict[str, dict[str, Any]]:
    """Every :class:`~shared.run_state.RunState` as the app shows it (``/api/info`` ``states``):
    ``word``, ``terminal``, ``busy`` (Stop is enabled), ``startable`` (Start motion is),
    ``failed``, ``tone`` (``ok``, ``bad`` or ``busy``: the panel's colour) and ``bar``."""
    out: dict[str, dict[str, Any]] = {}
    for s in RunState:
        tone = ("ok" if s in (RunState.DONE, RunState.UPLOADED) else
                "bad" if s in FAILED_STATES or s == RunState.ABORTED else "busy")
        out[s.value] = {"word": STATE_WORDS[s], "terminal": s.terminal, "busy": s.busy,
                        "startable": s in STARTABLE_STATES, "failed": s in FAILED_STATES, "tone": tone,
                        "bar": _STATE_BAR.get(s)}
    return out


def execution_json(statuses: list[Status], trace: Trace | None, deviation: Deviation | None,
                   max_points: int = 1500) -> dict[str, Any]:
    """The execution side of a run: last status, the actual TCP path (decimated) and the deviation."""
    last = statuses[-1] if statuses else None
    out: dict[str, Any] = {"state": last.state if last else None, "detail": last.detail if last else "",
                           "progress": last.progress if last else None,
                           "history": [{"state": s.state, "detail": s.detail, "stamp_ns": s.stamp_ns}
                                       for s in statuses[-50:]]}
    if trace is not None and trace.t.shape[0]:
        stride = max(1, math.ceil(trace.t.shape[0] / max_points))
        tcp = np.asarray(trace.tcp)[::stride]
        out["trace"] = {"t": _round(np.asarray(trace.t)[::stride], 6),
                        "tcp": [_round(tcp[:, i], 7) for i in range(3)]}
    else:
        out["trace"] = None
    out["deviation"] = deviation_json(deviation)
    return out


def deviation_json(dev: Deviation | None) -> dict[str, Any] | None:
    if dev is None:
        return None
    return {"max": dev.max, "rms": dev.rms, "axis_max": np.asarray(dev.axis_max).tolist(),
            "axis_rms": np.asarray(dev.axis_rms).tolist()}


#: what a replay publishes: the observations of the run, never commands (upload, execute, abort
#: would move a robot) nor stage inputs (request, segments, task: live stages would plan again),
#: in the replay key space under the replay's own id (shared.replay)
REPLAY_KINDS = keys.OBSERVATION_KINDS


def replay_run(root: str | Path, robot: str, run: str, put, *, speed: float = 1.0,
               kinds: Iterable[str] = REPLAY_KINDS, replay_id: str | None = None) -> int:
    """Publish a recorded run's observations again through ``put(key, payload)`` with their
    original timing as replay ``replay_id`` (shared.replay), only the ``kinds``
    given.  Returns the number of messages."""
    try:
        from shared.replay import replay
    except ImportError as exc:  # pragma: no cover
        raise ApiError(503, f"the recorder's replay is not available ({exc})") from None
    files = _run_files(Path(root), robot, run)
    if not files:
        raise ApiError(404, f"no recording of run {run} (robot {robot})")
    replay_id = replay_id or keys.new_run_id()
    total = 0
    for path in files:
        total += replay(path, put, speed=speed, kinds=kinds, replay_id=replay_id).sent
    return total


def dumps(data: Any) -> bytes:
    """Compact JSON (NaN and infinity become null: JSON has neither)."""
    return json.dumps(_finite(data), separators=(",", ":"), allow_nan=False).encode()


def _finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, np.generic):
        return _finite(x.item())
    return x
