"""Names that become key levels and file names: one pattern, one check, at every boundary.

A robot name, a run id, a service name and every level of a deltaplan key match
:data:`NAME_PATTERN`: 1 to :data:`MAX_NAME` ASCII letters, digits, ``-`` and ``_``.  That leaves
out ``.`` and ``..`` (a path out of the recordings folder), ``/`` (another key level or folder),
Zenoh's wildcards and verbatim chunks (``* $ # ? @``), whitespace and control characters, and
every non-ASCII look-alike (a fullwidth ``．``, a Cyrillic ``а``, a zero-width space), so a name
is the same text to a person, to Zenoh and to the file system.

Run ids made by :func:`shared.keys.new_run_id` (``20261214T012345123Z-1a2b3c``), the shipped
robot ``rl5-1450`` and the services' names (``plc_gateway``, ``segmenter-0of2``) all match.

Where a name enters: the bus keys (:mod:`shared.keys`, building and parsing), the message
envelope (:mod:`shared.envelope`), the recorder's file paths (:mod:`services.recorder.recorder`,
which also resolves the path and keeps it inside its folder), the console's routes, the robot
TOML's ``robot.name`` (:mod:`shared.config`) and the command line's run ids (``deltaplan trace``).
"""
from __future__ import annotations

import re
from pathlib import Path

from shared.errors import MAX_PATH, DeltaplanError, shorten
from shared.run_state import ErrorCode

MAX_NAME = 128
NAME_PATTERN = rf"[A-Za-z0-9_-]{{1,{MAX_NAME}}}"
_NAME_RE = re.compile(NAME_PATTERN, re.ASCII)


class InvalidName(DeltaplanError):
    """A robot name, run id, service name or key level does not match :data:`NAME_PATTERN`.
    ``field`` says which name (``robot``, ``run``, ``service``, ``robot.name``...), ``value`` is
    the offending text cut for display."""

    code = ErrorCode.NAME

    def __init__(self, field: str, value: object, why: str, *, limit: int = 60) -> None:
        shown = shorten(value if isinstance(value, str) else repr(value), limit)
        super().__init__(f"{field}: {why}, got {shown!r}" if isinstance(value, str)
                         else f"{field}: {why}, got {shown}", field=field, value=shown)
        self.field = field
        self.value = shown


def name_problem(name: object) -> str | None:
    """Why ``name`` is not a valid name, or ``None`` when it is."""
    if not isinstance(name, str):
        return f"must be a string, not {type(name).__name__}"
    if not name:
        return "must not be empty"
    if len(name) > MAX_NAME:
        return f"must be at most {MAX_NAME} characters (it has {len(name)})"
    if _NAME_RE.fullmatch(name) is None:
        return "must be letters, digits, '-' and '_' only (ASCII)"
    return None


def validate_name(name: object, field: str = "name", error: type[InvalidName] | None = None) -> str:
    """Return ``name`` when it matches :data:`NAME_PATTERN`, else raise ``error`` (default
    :class:`InvalidName`) naming ``field`` and the value (cut to 60 characters)."""
    why = name_problem(name)
    if why is not None:
        raise (error or InvalidName)(field, name, why)
    return name  # type: ignore[return-value]


def is_valid_name(name: object) -> bool:
    return name_problem(name) is None


def contained(root: str | Path, *parts: str) -> Path:
    """``root / parts...`` resolved, checked to lie inside ``root`` resolved (defence in depth
    behind :func:`validate_name`: a symlink or a name that slipped through cannot lead out).
    :class:`InvalidName` with ``field`` ``path`` otherwise."""
    base = Path(root).resolve()
    path = base.joinpath(*parts).resolve()
    if path != base and base not in path.parents:
        raise InvalidName("path", str(Path(root).joinpath(*parts)), f"leads out of {str(base)!r}",
                          limit=MAX_PATH)
    return path
