"""Replay: publish what a recording observed again, as a replay, never as the run itself.

A replay is an observation tool.  It sends only the *observation* kinds of a recording
(:data:`shared.keys.OBSERVATION_KINDS`: ``joint``, ``report``, ``error``, ``status``, ``trace``,
``progress``), never a command (``upload``, ``execute``, ``abort``) nor the input of a stage
(``request``, ``segments``, ``task``), and it sends them in its own key space::

    deltaplan/<robot>/replay/<replay>/<run>/<kind>

where ``<replay>`` is a fresh id of this replay (a run id, :func:`shared.keys.new_run_id`) and
``<run>`` the recorded run.  No service subscribes to that key space, so a replay cannot reach a
stage or the gateway whatever it sends; observers (``deltaplan echo``, the console, the recorder,
which writes it into a file of its own, ``<run>.replay-<replay>.mcap``) see it.  Each message
carries the replay's identity in its envelope: ``run`` = the replay id, ``source`` = ``replay``,
``stamp_ns`` = when the replay sent it; the body is the recorded one, field for field.

Messages go out in ``log_time`` order, spaced as they were received divided by ``speed``
(``speed=0``: as fast as possible).  JSON channels are not replayed.

A re-plan (:func:`replan_request`) is the one way a replay reaches the planner: the recorded
request, under a new run id, stamped now -- a new run, not the old one again.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from shared import keys
from shared.envelope import Message
from shared.errors import DeltaplanError, InputError
from shared.mcap_io import read_recording
from shared.registry import decode
from shared.run_state import ErrorCode

if TYPE_CHECKING:
    from shared.plan_messages import PlanRequest

SOURCE = "replay"


class ReplayKindError(InputError):
    """A replay was asked for a kind it never publishes (a command or a stage's input)."""

    code = ErrorCode.REPLAY_KIND


def check_kinds(kinds: Iterable[str] | None) -> tuple[str, ...]:
    """The observation kinds to replay (all of them for ``None`` / empty); raises
    :class:`ReplayKindError` naming a command, a stage input or an unknown kind."""
    wanted = tuple(dict.fromkeys(k for k in (kinds or ()) if k))
    for k in wanted:
        if k in keys.COMMAND_KINDS:
            raise ReplayKindError(f"--kinds: {k!r} is a command: a replay never publishes "
                                  f"commands (replayable: {', '.join(keys.OBSERVATION_KINDS)})",
                                  value=k)
        if k in keys.INPUT_KINDS:
            raise ReplayKindError(f"--kinds: {k!r} is the input of a stage: a replay never "
                                  f"publishes it (--replan plans the recorded request again "
                                  f"under a new run id)", value=k)
        if k not in keys.OBSERVATION_KINDS:
            raise ReplayKindError(f"--kinds: unknown kind {k!r} (replayable: "
                                  f"{', '.join(keys.OBSERVATION_KINDS)})", value=k)
    return wanted or keys.OBSERVATION_KINDS


@dataclass(frozen=True)
class Outgoing:
    """One message of a replay: when it was recorded [ns], the recorded run and kind, and the
    decoded message (recorded envelope)."""

    log_time: int
    run: str
    kind: str
    msg: Message


def _origin(topic: str) -> tuple[str | None, str] | None:
    """``(run, kind)`` of a recorded topic: a run key, a progress key (run ``None``: its
    envelope names it) or, in a recording of a replay, a replay key; ``None`` for others."""
    parsed = keys.try_parse_key(topic)
    if parsed is not None:
        if parsed.run is not None:
            return parsed.run, parsed.kind
        return (None, parsed.kind) if parsed.kind in keys.ROBOT_KINDS else None
    rk = keys.parse_replay_key(topic)
    return (rk.run, rk.kind) if rk is not None else None


def replay_messages(path: str | Path, kinds: Iterable[str] | None = None) -> list[Outgoing]:
    """What a replay of ``path`` sends, in order: the recorded observations of the kinds
    asked for (:func:`check_kinds`).  Commands and stage inputs are left out unread;
    undecodable payloads and progress of no run are left out."""
    wanted = set(check_kinds(kinds))
    rec = read_recording(path)
    if not rec.messages and rec.problem:
        raise DeltaplanError(f"{path}: no message could be read ({rec.problem})")
    out: list[Outgoing] = []
    for m in rec.raw():
        origin = _origin(m.topic)
        if origin is None or origin[1] not in wanted:
            continue
        try:
            msg = decode(m.data)
        except DeltaplanError:
            continue
        run = origin[0] or (msg.run if keys.is_valid_name(msg.run) else None)
        if run is not None:
            out.append(Outgoing(m.log_time, run, origin[1], msg))
    out.sort(key=lambda o: o.log_time)  # stable: equal times keep file order
    return out


@dataclass(frozen=True)
class ReplayResult:
    replay: str     # the replay's id (the envelope run of what it sent)
    sent: int       # messages published
    runs: tuple[str, ...]   # the recorded runs replayed (usually one)


def as_replay(msg: Message, replay: str, stamp_ns: int | None = None) -> Message:
    """``msg`` with the replay's identity: envelope run ``replay``, source ``replay``, stamped
    now; the body unchanged."""
    return msg.with_envelope(run=replay, source=SOURCE,
                             stamp_ns=time.time_ns() if stamp_ns is None else stamp_ns)


def replay(path: str | Path, put: Callable[[str, bytes], object], *, speed: float = 1.0,
           kinds: Iterable[str] | None = None, replay_id: str | None = None,
           sleep: Callable[[float], object] = time.sleep) -> ReplayResult:
    """Send the observations of a recording through ``put(key, payload)`` in the replay key
    space of a new replay id (or ``replay_id``)."""
    if speed < 0:
        raise DeltaplanError(f"speed must be >= 0, got {speed}")
    replay_id = keys.validate_name(replay_id or keys.new_run_id(), "replay")
    msgs = replay_messages(path, kinds)
    if not msgs:
        return ReplayResult(replay_id, 0, ())
    t0_rec = msgs[0].log_time
    t0 = time.monotonic()
    runs: dict[str, None] = {}
    for o in msgs:
        if speed > 0:
            due = t0 + (o.log_time - t0_rec) / 1e9 / speed
            delay = due - time.monotonic()
            if delay > 0:
                sleep(delay)
        put(keys.replay_key(o.msg.robot, replay_id, o.run, o.kind),
            as_replay(o.msg, replay_id).to_msgpack())
        runs[o.run] = None
    return ReplayResult(replay_id, len(msgs), tuple(runs))


def replan_request(path: str | Path, run: str | None = None) -> PlanRequest:
    """The recorded plan request of ``path`` as a new run: envelope run ``run`` (default a new
    run id), source ``replay``, stamped now.  Raises :class:`InputError` when the recording
    holds no request."""
    from shared.plan_messages import PlanRequest
    for msg in read_recording(path).decoded("request"):
        if isinstance(msg, PlanRequest):
            new = keys.validate_name(run or keys.new_run_id(), "run")
            return msg.with_envelope(run=new, source=SOURCE, stamp_ns=time.time_ns())
    raise InputError(f"{path}: the recording holds no plan request to plan again", path=str(path))
