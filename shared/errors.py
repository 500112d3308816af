"""Typed errors of deltaplan.

Every error a user can cause carries what it is about (the point, segment, row, column or config
field), the offending value and the limit it broke, and an exit code for the command line.  The
message is one line; the command line prints ``error: <message>`` and exits with ``exit_code``.

Exit codes: 2 invalid input (points file, CSV, config, unreachable pose); 3 a plan that breaks a
limit (raised only where no report can be written); 4 the bus or the PLC did not answer.
"""
from __future__ import annotations

from typing import Any


# Line breaks and other control characters, escaped in messages: a point name from a file or a
# message must not start a new line in a log or on the console.
_ESCAPES = {**{c: f"\\x{c:02x}" for c in (*range(32), 0x7F, 0x85)}, 0x0A: "\\n", 0x0D: "\\r", 0x09: "\\t",
            0x2028: "\\u2028", 0x2029: "\\u2029"}


class DeltaplanError(Exception):
    """Base class.  ``str(err)`` is a one-line message naming what is wrong (control characters
    in it, a newline in a point name say, are escaped)."""

    exit_code = 2
    code = "error"

    def __init__(self, message: str, **context: Any) -> None:
        message = str(message).translate(_ESCAPES)
        super().__init__(message)
        self.message = message
        self.context = context

    def __str__(self) -> str:
        return self.message

    def to_dict(self) -> dict[str, Any]:
        """Plain form for messages and reports: code, message and the context fields."""
        out: dict[str, Any] = {"code": self.code, "message": self.message}
        for key, value in self.context.items():
            if isinstance(value, (str, int, float, bool)) or value is None:
                out[key] = value
            else:
                out[key] = repr(value)
        return out


class ConfigError(DeltaplanError):
    """A robot configuration is missing a field or holds a bad value.  ``field`` is dotted."""

    code = "config"

    def __init__(self, field: str, message: str, value: Any = None) -> None:
        super().__init__(f"robot config: {field}: {message}", field=field, value=value)
        self.field = field
        self.value = value


class InputError(DeltaplanError):
    """A CSV input file is bad: ``row`` is the 1-based line number in the file, ``column`` its name."""

    code = "input"

    def __init__(self, message: str, *, path: str = "", row: int | None = None,
                 column: str | None = None, value: Any = None) -> None:
        where = []
        if path:
            where.append(str(path))
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column!r}")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message,
                         path=path, row=row, column=column, value=value)
        self.path, self.row, self.column, self.value = path, row, column, value


class PointError(DeltaplanError):
    """A point of a points file breaks a planning rule.  ``point`` is its name, ``field`` the column."""

    code = "point"

    def __init__(self, point: str, message: str, *, field: str | None = None,
                 value: Any = None, index: int | None = None) -> None:
        label = f"point {point}" + (f", field {field}" if field else "")
        super().__init__(f"{label}: {message}", point=point, field=field, value=value, index=index)
        self.point, self.field, self.value, self.index = point, field, value, index


class SegmentError(DeltaplanError):
    """A segment cannot be planned (too short for the demanded speed change, bad speeds, ...)."""

    code = "segment"

    def __init__(self, segment: str, message: str, *, value: Any = None, limit: Any = None,
                 index: int | None = None) -> None:
        super().__init__(f"segment {segment}: {message}", segment=segment, value=value,
                         limit=limit, index=index)
        self.segment, self.value, self.limit, self.index = segment, value, limit, index


class KinematicsError(DeltaplanError):
    """Samples that are unreachable or singular.  ``indices`` are the offending sample indices."""

    code = "kinematics"

    def __init__(self, message: str, *, indices: Any = (), reason: str = "") -> None:
        idx = [int(i) for i in list(indices)]
        super().__init__(message, first_index=idx[0] if idx else None, count=len(idx), reason=reason)
        self.indices = idx
        self.reason = reason


class TransportError(DeltaplanError):
    """The bus or the PLC did not answer (timeout, connection refused, ...)."""

    exit_code = 4
    code = "transport"


class BusyError(TransportError):
    """A service refused a run because its queue is full (admission control): try again later."""

    code = "busy"


class LimitError(DeltaplanError):
    """A request or plan is larger than a run may be (:mod:`shared.limits`), refused before the
    work: ``limit`` names the limit (``max_points``, ``max_samples``...), ``value`` what was
    asked, ``maximum`` the limit; ``point`` or ``segment`` where the path passes it."""

    code = "limit"

    def __init__(self, limit: str, message: str, *, value: Any = None, maximum: Any = None,
                 **where: Any) -> None:
        super().__init__(message, limit=limit, value=value, maximum=maximum, **where)
        self.limit, self.value, self.maximum = limit, value, maximum


class GeometryError(DeltaplanError):
    """A path primitive cannot be built (coincident points, collinear arc points, a full reversal).
    The segmenter re-raises it as a :class:`PointError` naming the point."""

    code = "geometry"

    def __init__(self, message: str, *, value: Any = None) -> None:
        super().__init__(message, value=value)
        self.value = value
