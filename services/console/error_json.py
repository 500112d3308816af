"""Errors as the console shows them: an InputError, a LimitError or a stage's Error message in
plain words, with the table row, field and hint the app marks."""
from __future__ import annotations

from typing import Any

from shared.config import AXES, RobotConfig
from shared.errors import InputError, LimitError
from shared.messages import Error
from shared.points import PointTable, check_robot_limits
from shared.settings import AXIS_LIMITS, PlanSettings

from services.console.json_body import ApiError
from services.console.points_table import FIRST_LINE

FIELD_WORDS = {
    "name": "name", "x": "x", "y": "y", "z": "z", "rho": "blend radius (rho)", "arc": "arc",
    "q4": "wrist angle q4", "q5": "wrist angle q5", "v": "speed v", "v_blend": "blend speed v_blend",
    "v_max": "speed limit v_max", "a_max": "acceleration limit a_max", "j_max": "jerk limit j_max",
    "cycle": "cycle", "p": "relative slow-down p", "axis_v_max": "axis velocity limit",
    "axis_a_max": "axis acceleration limit", "axis_j_max": "axis jerk limit",
}
FIELD_WORDS["limits"] = "limits line"

SEGMENT_HINT = ("This segment cannot reach its speeds within its limits: raise its a_max or j_max, lower its "
                "speeds, or make it longer.")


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
    setting, _, axis = (exc.column or "").partition(".")
    if setting in AXIS_LIMITS and axis in AXES and exc.row is None:      # axis_v_max.a2: that axis
        out.update(setting=setting, axis=AXES.index(axis), field=setting,
                   field_words=f"{FIELD_WORDS[setting]} of {axis.upper()}")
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


def limit_error_json(exc: LimitError, table: PointTable | None) -> dict[str, Any]:
    """A limit above the robot's in plain words: the field, the value, the robot's limit and
    file; ``setting`` when a setting asked for it, ``row`` (table index) when a point did."""
    out: dict[str, Any] = {"kind": "limit", "message": exc.message, "text": plain_units(exc.message),
                           "field": exc.field, "column": exc.field,
                           "field_words": FIELD_WORDS.get(exc.field, exc.field), "value": exc.value,
                           "limit": exc.limit, "robot_field": exc.robot_field, "robot_file": exc.robot_file}
    if exc.point is None:
        out["setting"] = exc.field
        if exc.field in AXIS_LIMITS and exc.index is not None:           # the axis (0 = A1)
            out["axis"] = exc.index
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
