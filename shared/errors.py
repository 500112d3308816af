"""Typed errors of deltaplan.

Every error a user can cause carries what it is about (the point, segment, row, column or config
field), the offending value and the limit it broke, and an exit code for the command line.  The
message is one line; the command line prints ``error: <message>`` and exits with ``exit_code``.

Exit codes: 2 invalid input (points file, CSV, config, unreachable pose); 3 a plan that breaks a
limit (raised only where no report can be written); 4 the bus or the PLC did not answer.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import logging

from shared.run_state import ErrorCode

# Line breaks and other control characters, escaped in messages: a point name from a file or a
# message must not start a new line in a log or on the console.
_ESCAPES = {**{c: f"\\x{c:02x}" for c in (*range(32), 0x7F, 0x85)}, 0x0A: "\\n", 0x0D: "\\r", 0x09: "\\t",
            0x2028: "\\u2028", 0x2029: "\\u2029"}


#: the longest value shown whole in a message (:func:`shorten`), and the longest message
#: (paths and context values get more room: MAX_PATH, MAX_CONTEXT)
MAX_SHOWN = 80
MAX_CONTEXT = 256
MAX_PATH = 4096
MAX_MESSAGE = 2000


def shorten(value: Any, limit: int = MAX_SHOWN) -> Any:
    """``value`` cut for display: a string (or bytes) longer than ``limit`` characters keeps its
    head and tail around ``...(N chars)...``, so a 1 MB point name never reaches a message, a log
    line or a screen whole; other values are returned as they are.  The one rule for cutting."""
    if isinstance(value, (bytes, bytearray)) and len(value) > limit:
        return f"{bytes(value[:limit])!r}...({len(value)} bytes)"
    if not isinstance(value, str) or len(value) <= limit:
        return value
    keep = max(limit - 20, 8)
    head, tail = keep * 2 // 3, keep - keep * 2 // 3
    return f"{value[:head]}...({len(value)} chars)...{value[len(value) - tail:]}"


#: the longest argument or message of a log line shown whole [characters] (errors.shorten)
MAX_LOG_VALUE = 300


class ShortenFilter:
    """Cuts long strings in a log record (its message and its arguments) with
    :func:`shorten`: a 1 MB point name or key never fills a log whole.  A filter object for
    ``Handler.addFilter`` (logging takes any object with ``filter(record)``); not a subclass of
    ``logging.Filter``, so that importing this module (every command does) does not import
    logging (21 ms of a 0.4 s ``deltaplan plan``)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = shorten(record.msg, MAX_LOG_VALUE * 4)
        if isinstance(record.args, tuple):
            record.args = tuple(_log_arg(a) for a in record.args)
        elif isinstance(record.args, dict):
            record.args = {k: _log_arg(v) for k, v in record.args.items()}
        return True


def _log_arg(value: Any) -> Any:
    if isinstance(value, (str, bytes, bytearray)):
        return shorten(value, MAX_LOG_VALUE)
    if isinstance(value, (int, float)) or value is None:
        return value
    try:
        text = str(value)
    except Exception:  # noqa: BLE001 - logging must not fail on an odd argument
        return value
    return shorten(text, MAX_LOG_VALUE) if len(text) > MAX_LOG_VALUE else value


class DeltaplanError(Exception):
    """Base class.  ``str(err)`` is a one-line message naming what is wrong (control characters
    in it, a newline in a point name say, are escaped; a message beyond MAX_MESSAGE characters is
    cut by :func:`shorten`, and so is every string in ``context``)."""

    exit_code = 2
    code: str = ErrorCode.ERROR

    def __init__(self, message: str, **context: Any) -> None:
        message = shorten(str(message).translate(_ESCAPES), MAX_MESSAGE)
        super().__init__(message)
        self.message = message
        self.context = {k: shorten(v, MAX_PATH if k == "path" else MAX_CONTEXT)
                        for k, v in context.items()}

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

    code = ErrorCode.CONFIG

    def __init__(self, field: str, message: str, value: Any = None) -> None:
        field, value = shorten(field), shorten(value)
        super().__init__(f"robot config: {field}: {message}", field=field, value=value)
        self.field = field
        self.value = value


class InputError(DeltaplanError):
    """A CSV input file is bad: ``row`` is the 1-based line number in the file, ``column`` its name."""

    code = ErrorCode.INPUT

    def __init__(self, message: str, *, path: str = "", row: int | None = None,
                 column: str | None = None, value: Any = None) -> None:
        path, column, value = shorten(path, MAX_PATH), shorten(column), shorten(value)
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

    code = ErrorCode.POINT

    def __init__(self, point: str, message: str, *, field: str | None = None,
                 value: Any = None, index: int | None = None) -> None:
        # a point's name whole up to MAX_CONTEXT: clients find the point by it (the points
        # parser allows 100 characters); a longer one is cut
        point, field, value = shorten(point, MAX_CONTEXT), shorten(field), shorten(value)
        label = f"point {point}" + (f", field {field}" if field else "")
        super().__init__(f"{label}: {message}", point=point, field=field, value=value, index=index)
        self.point, self.field, self.value, self.index = point, field, value, index


class SegmentError(DeltaplanError):
    """A segment cannot be planned (too short for the demanded speed change, bad speeds, ...)."""

    code = ErrorCode.SEGMENT

    def __init__(self, segment: str, message: str, *, value: Any = None, limit: Any = None,
                 index: int | None = None) -> None:
        segment, value = shorten(segment, MAX_CONTEXT), shorten(value)
        super().__init__(f"segment {segment}: {message}", segment=segment, value=value,
                         limit=limit, index=index)
        self.segment, self.value, self.limit, self.index = segment, value, limit, index


class KinematicsError(DeltaplanError):
    """Samples that are unreachable or singular.  ``indices`` are the offending sample indices."""

    code = ErrorCode.KINEMATICS

    def __init__(self, message: str, *, indices: Any = (), reason: str = "") -> None:
        idx = [int(i) for i in list(indices)]
        super().__init__(message, first_index=idx[0] if idx else None, count=len(idx), reason=reason)
        self.indices = idx
        self.reason = reason


class LimitError(DeltaplanError):
    """A TCP limit asked for (an option, a setting, the points file's limits line or a point's
    column) above the robot's own: ``field`` (``v_max``, ``a_max``, ``j_max``), ``value`` and
    ``limit`` in SI units, ``robot_field`` the robot file's key (``tcp.acceleration``) and
    ``robot_file`` the file; ``point`` / ``index`` when a point's column asked for it."""

    code = ErrorCode.LIMIT

    def __init__(self, message: str, *, field: str, value: float, limit: float, robot_field: str,
                 robot_file: str, point: str | None = None, index: int | None = None) -> None:
        super().__init__(message, field=field, value=value, limit=limit, robot_field=robot_field,
                         robot_file=robot_file, point=point, index=index)
        self.field, self.value, self.limit, self.point, self.index = field, value, limit, point, index
        self.robot_field, self.robot_file = robot_field, robot_file


class TransportError(DeltaplanError):
    """The bus or the PLC did not answer (timeout, connection refused, ...)."""

    exit_code = 4
    code = ErrorCode.TRANSPORT


class BusyError(TransportError):
    """A service refused a run because its queue is full (admission control): try again later."""

    code = ErrorCode.BUSY


class RunTooLargeError(DeltaplanError):
    """A request or plan is larger than a run may be (:mod:`shared.limits`), refused before the
    work (code ``too_large``, as a message too long for the bus): ``limit_name`` names the limit
    (``max_points``, ``max_samples``...), ``value`` what was asked, ``limit`` the limit;
    ``point`` or ``segment`` where the path passes it."""

    code = ErrorCode.TOO_LARGE

    def __init__(self, limit_name: str, message: str, *, value: Any = None, limit: Any = None,
                 **where: Any) -> None:
        super().__init__(message, limit_name=limit_name, value=value, limit=limit, **where)
        self.limit_name, self.value, self.limit = limit_name, value, limit


class WindowError(DeltaplanError):
    """A window of the windowed planner (``services.timescaler.windows``) breaks a limit, checked
    like a whole plan (code ``limits``, exit 3: the planner stops before the window is given
    out): ``window`` its number, ``t_start`` / ``t_end`` its time [s] on the program's clock,
    ``check`` the first violation's check, ``segment`` / ``index`` its segment, ``value`` and
    ``limit`` its numbers."""

    exit_code = 3
    code = ErrorCode.LIMITS

    def __init__(self, message: str, *, window: int, t_start: float, t_end: float, check: str,
                 segment: str, index: int, value: float, limit: float) -> None:
        segment = shorten(segment, MAX_CONTEXT)
        super().__init__(message, window=window, t_start=t_start, t_end=t_end, check=check, segment=segment,
                         index=index, value=value, limit=limit)
        self.window, self.t_start, self.t_end, self.check = window, t_start, t_end, check
        self.segment, self.index, self.value, self.limit = segment, index, value, limit

    @classmethod
    def of(cls, label: str, t_start: float, t_end: float, violation: Any, *, window: int,
           index_offset: int = 0) -> WindowError:
        """The refusal of the window ``label`` names ("window 3", "hold window 7", ...) whose
        check found ``violation`` (a :class:`shared.report.Violation`, its first) between
        ``t_start`` and ``t_end`` [s]; its segment index shifted by ``index_offset`` (the window's
        segment table to the stream's)."""
        v = violation
        return cls(f"{label} (t = {t_start:.3f}-{t_end:.3f} s): {v.message}", window=window, t_start=t_start,
                   t_end=t_end, check=str(v.check), segment=v.segment, index=v.segment_index + index_offset,
                   value=v.value, limit=v.limit)


class GeometryError(DeltaplanError):
    """A path primitive cannot be built (coincident points, collinear arc points, a full reversal).
    The segmenter re-raises it as a :class:`PointError` naming the point."""

    code = ErrorCode.GEOMETRY

    def __init__(self, message: str, *, value: Any = None) -> None:
        value = shorten(value)
        super().__init__(message, value=value)
        self.value = value


class StorageError(DeltaplanError):
    """A recording could not be written (disk full, I/O error, no permission).  ``path`` is the
    file or folder, ``errno`` the symbolic error (``ENOSPC``...), ``lost`` how many messages
    were lost so far.  The recorder publishes it as an ``Error`` of code ``storage``."""

    exit_code = 1
    code = ErrorCode.STORAGE

    def __init__(self, message: str, *, path: str, errno: str, lost: int = 0, **context: Any) -> None:
        super().__init__(message, path=path, errno=errno, lost=lost, **context)
        self.path, self.errno, self.lost = path, errno, lost
