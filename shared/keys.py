"""Key expressions of deltaplan on Zenoh, run ids and sharding.

::

    deltaplan/<robot>/run/<run>/<kind>     kind in RUN_KINDS (planning, execution, streaming)
    deltaplan/<robot>/progress             live progress while a trajectory runs
    deltaplan/<robot>/alive/<service>      liveliness token (and Alive queryable) of a service
    deltaplan/<robot>/replay/<replay>/<run>/<kind>
                                           what a replay of run <run> publishes (kind in
                                           OBSERVATION_KINDS): no service consumes these keys
    deltaplan/<robot>/health/<service>     a service's health: its Alive when the health changes,
                                           an Error when it degrades (recorder: disk, queue)

Robot, run and service names are one key chunk each and match the one name pattern of
:mod:`shared.names` (1 to 128 ASCII letters, digits, ``-`` and ``_``: no ``.`` or ``..``, no
``/``, no Zenoh wildcard or verbatim chunk, no whitespace, no look-alike).  Run ids made here
sort by time: ``20261214T012345123Z-1a2b3c`` (UTC, millisecond resolution, 24 random bits).
``shard_of(run, n)`` is the first 8 bytes of SHA-256 of the run id, big endian, modulo ``n``:
stable across processes, hosts and languages.
"""
from __future__ import annotations

import hashlib
import re
import secrets
import time
from datetime import UTC, datetime
from typing import NamedTuple

from shared import names
from shared.errors import DeltaplanError, shorten
from shared.run_state import ErrorCode

ROOT = "deltaplan"
PLANNING_KINDS = ("request", "segments", "task", "joint", "report", "error")
EXECUTION_KINDS = ("upload", "execute", "abort", "status", "trace")
#: a streamed run (shared/stream_messages.py): the request, the windows of each stage, the
#: online commands and their acknowledgements
STREAM_KINDS = ("stream", "task_window", "joint_window", "command", "ack")
RUN_KINDS = PLANNING_KINDS + EXECUTION_KINDS + STREAM_KINDS
ROBOT_KINDS = ("progress",)
# What a replay may publish (in its own key space): outputs and observations, never a command
# (upload, execute, abort, command) nor a stage's input (request, segments, task, stream,
# task_window).
COMMAND_KINDS = ("upload", "execute", "abort", "command")
INPUT_KINDS = ("request", "segments", "task", "stream", "task_window")
OBSERVATION_KINDS = ("joint", "report", "error", "status", "trace", "progress", "joint_window", "ack")
REPLAY = "replay"

RUN_ID_RE = re.compile(r"^(\d{8}T\d{9}Z)-([0-9a-f]{6})$")
MAX_NAME = names.MAX_NAME


class KeyExprError(DeltaplanError):
    """A robot / run / service name or a key expression is not valid."""

    code = ErrorCode.KEY


class KeyNameError(KeyExprError, names.InvalidName):
    """A name in a key (robot, run, service) does not match :data:`shared.names.NAME_PATTERN`:
    both a :class:`KeyExprError` and a :class:`shared.names.InvalidName` naming the field."""

    code = ErrorCode.NAME


def validate_name(name: object, what: str = "name") -> str:
    """Return ``name`` if it can be one key chunk, else raise :class:`KeyNameError`."""
    return names.validate_name(name, what, error=KeyNameError)


is_valid_name = names.is_valid_name


def _kind(kind: str) -> str:
    if kind not in RUN_KINDS:
        raise KeyExprError(f"kind: {shorten(kind)!r} is not one of {', '.join(RUN_KINDS)}", value=kind)
    return kind


# --------------------------------------------------------------------------- building keys

def run_key(robot: str, run: str, kind: str) -> str:
    """``deltaplan/<robot>/run/<run>/<kind>``"""
    return f"{ROOT}/{validate_name(robot, 'robot')}/run/{validate_name(run, 'run')}/{_kind(kind)}"


def run_prefix(robot: str, run: str) -> str:
    """``deltaplan/<robot>/run/<run>/**``: everything of one run."""
    return f"{ROOT}/{validate_name(robot, 'robot')}/run/{validate_name(run, 'run')}/**"


def stage_input(robot: str, kind: str) -> str:
    """``deltaplan/<robot>/run/*/<kind>``: what a stage subscribes to."""
    return f"{ROOT}/{validate_name(robot, 'robot')}/run/*/{_kind(kind)}"


def progress_key(robot: str) -> str:
    return f"{ROOT}/{validate_name(robot, 'robot')}/progress"


def alive_key(robot: str, service: str) -> str:
    return f"{ROOT}/{validate_name(robot, 'robot')}/alive/{validate_name(service, 'service')}"


def health_key(robot: str, service: str) -> str:
    """``deltaplan/<robot>/health/<service>``: what a service says about its own health."""
    return f"{ROOT}/{validate_name(robot, 'robot')}/health/{validate_name(service, 'service')}"


def health_pattern(robot: str | None = None) -> str:
    """Health keys of one robot's services, or of every robot (``robot=None``)."""
    return f"{ROOT}/{'*' if robot is None else validate_name(robot, 'robot')}/health/*"


def alive_pattern(robot: str | None = None) -> str:
    """Liveliness tokens of one robot's services, or of every robot (``robot=None``)."""
    return f"{ROOT}/{'*' if robot is None else validate_name(robot, 'robot')}/alive/*"


def all_keys(robot: str | None = None) -> str:
    return f"{ROOT}/**" if robot is None else f"{ROOT}/{validate_name(robot, 'robot')}/**"


def kind_key(robot: str, run: str | None, kind: str) -> str:
    """The key of a message kind: a run key for RUN_KINDS, ``deltaplan/<robot>/progress``."""
    if kind in ROBOT_KINDS:
        return f"{ROOT}/{validate_name(robot, 'robot')}/{kind}"
    if run is None or run == "":
        raise KeyExprError(f"kind {kind!r} needs a run id")
    return run_key(robot, run, kind)


def replay_key(robot: str, replay: str, run: str, kind: str) -> str:
    """``deltaplan/<robot>/replay/<replay>/<run>/<kind>``: a message of replay ``replay`` of run
    ``run``; ``kind`` must be one of :data:`OBSERVATION_KINDS`."""
    if kind not in OBSERVATION_KINDS:
        raise KeyExprError(f"kind: a replay publishes only {', '.join(OBSERVATION_KINDS)}, "
                           f"not {kind!r}", value=kind)
    return (f"{ROOT}/{validate_name(robot, 'robot')}/{REPLAY}/{validate_name(replay, 'replay')}/"
            f"{validate_name(run, 'run')}/{kind}")


def replay_pattern(robot: str, replay: str | None = None) -> str:
    """Every key of one replay (or of every replay, ``replay=None``) of ``robot``."""
    r = "*" if replay is None else validate_name(replay, "replay")
    return f"{ROOT}/{validate_name(robot, 'robot')}/{REPLAY}/{r}/*/*"


class ReplayKey(NamedTuple):
    robot: str
    replay: str
    run: str
    kind: str


def parse_replay_key(key: str) -> ReplayKey | None:
    """The parts of a replay key, or ``None`` if ``key`` is not one.  Kept apart from
    :func:`parse_key` on purpose: code that handles run keys never takes a replay for a run."""
    parts = str(key).split("/")
    if len(parts) != 6 or parts[0] != ROOT or parts[2] != REPLAY \
            or parts[5] not in OBSERVATION_KINDS:
        return None
    if not all(is_valid_name(p) for p in (parts[1], parts[3], parts[4])):
        return None
    return ReplayKey(parts[1], parts[3], parts[4], parts[5])


# --------------------------------------------------------------------------- parsing keys

class ParsedKey(NamedTuple):
    """``robot``; ``run`` (``None`` for non-run keys); ``kind``: a run kind, ``progress``,
    ``alive`` or ``health``; ``service`` for alive and health keys."""

    robot: str
    run: str | None
    kind: str
    service: str | None = None


def parse_key(key: str) -> ParsedKey:
    """Split a concrete key into its parts (:class:`KeyExprError` if it is not a deltaplan key)."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise KeyExprError(f"key {shorten(str(key))!r} is not under {ROOT}/")
    robot = validate_name(parts[1], "robot")
    if parts[2] == "run" and len(parts) == 5:
        return ParsedKey(robot, validate_name(parts[3], "run"), _kind(parts[4]))
    if parts[2] in ("alive", "health") and len(parts) == 4:
        return ParsedKey(robot, None, parts[2], validate_name(parts[3], "service"))
    if len(parts) == 3 and parts[2] in ROBOT_KINDS:
        return ParsedKey(robot, None, parts[2])
    raise KeyExprError(f"key {shorten(str(key))!r} is not a deltaplan key")


def try_parse_key(key: str) -> ParsedKey | None:
    try:
        return parse_key(key)
    except KeyExprError:
        return None


# --------------------------------------------------------------------------- run ids

def new_run_id(now_ns: int | None = None) -> str:
    """A time-sortable run id: ``YYYYMMDDTHHMMSSmmmZ-xxxxxx`` (UTC, 24 random bits)."""
    ns = time.time_ns() if now_ns is None else int(now_ns)
    dt = datetime.fromtimestamp(ns // 1_000_000_000, tz=UTC)
    ms = (ns // 1_000_000) % 1000
    return f"{dt:%Y%m%dT%H%M%S}{ms:03d}Z-{secrets.token_hex(3)}"


def run_time_ns(run: str) -> int | None:
    """The creation time [ns since epoch] encoded in a run id made by :func:`new_run_id`, or
    ``None`` for other run names."""
    m = RUN_ID_RE.match(run)
    if not m:
        return None
    stamp = m.group(1)
    try:
        dt = datetime.strptime(stamp[:15], "%Y%m%dT%H%M%S").replace(tzinfo=UTC)
    except ValueError:
        return None
    return int(dt.timestamp()) * 1_000_000_000 + int(stamp[15:18]) * 1_000_000


# --------------------------------------------------------------------------- sharding

def shard_of(run: str, n: int) -> int:
    """The shard ``k`` in ``[0, n)`` that owns ``run``: stable hash (SHA-256), not ``hash()``."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"shard count must be a positive int, got {n!r}")
    digest = hashlib.sha256(run.encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "big") % n


def parse_shard(text: str) -> tuple[int, int]:
    """``"k/n"`` -> ``(k, n)`` with ``0 <= k < n`` (:class:`KeyExprError` otherwise)."""
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", str(text))
    if not m:
        raise KeyExprError(f"shard: {text!r} is not of the form k/n (e.g. 0/2)")
    k, n = int(m.group(1)), int(m.group(2))
    if n < 1 or not 0 <= k < n:
        raise KeyExprError(f"shard: {text!r} needs 0 <= k < n")
    return k, n
