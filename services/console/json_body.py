"""The console's request and answer bodies: JSON in (parsed with a depth limit, typed), JSON
out (compact, NaN as null) and the answer other than 200 (:class:`ApiError`)."""
from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from shared.errors import shorten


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


#: nesting of a request body beyond which it is refused (the API's own bodies nest 3 deep)
MAX_DEPTH = 16
def json_type(value: Any) -> str:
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

def round_list(a: np.ndarray, decimals: int) -> list:
    return np.round(np.asarray(a, dtype=float), decimals).tolist()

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
