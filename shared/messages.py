"""The generic message types of deltaplan: Error, Status, the run commands (Upload, Execute,
Abort), Progress, Trace, Deviation and Alive.

The schema of their fields is :mod:`shared.schema`, their envelope :mod:`shared.envelope`; the
plan's messages are in :mod:`shared.plan_messages`; :mod:`shared.registry` decodes all of them.
The opt-outs of the finiteness rule here: ``Trace.tcp`` and ``Progress.tcp`` (a NaN row: no
forward kinematics solution) and ``Error.details`` (the refused value itself).
"""
from __future__ import annotations

import enum
from dataclasses import field
from typing import Annotated, Literal

import numpy as np

from shared.envelope import Message, message
from shared.run_state import REFUSAL_CODES as REFUSAL_CODES
from shared.run_state import TERMINAL_STATES as TERMINAL_STATES
from shared.run_state import RunState
from shared.schema import Array, NonFinite, Payload, payload

# TERMINAL_STATES (states of Status after which nothing more happens in that run: the recorder)
# and REFUSAL_CODES (error codes refusing a command for a run that went to the PLC already) are
# declared with their enums in shared.run_state and imported above for the modules that use them.


# =========================================================================== generic messages

# The one documented use of NaN in a message body: the TCP of actual joint positions for which
# forward kinematics has no solution (services/plc_gateway/deviation.py: tcp_of).
TCP_NAN = "a NaN row: forward kinematics has no solution for the actual joint positions"

@message("Error", 1, kind="error")
class Error(Message):
    """A stage could not do its job for this run.  ``code`` is the error class, a
    :class:`~shared.run_state.ErrorCode` value (``point``, ``segment``, ``kinematics``,
    ``config``, ``input``, ``decode``, ``transport``, ``internal``...), ``message`` one line;
    ``point`` / ``segment`` name what it is about.  ``code`` stays a ``str`` on decoding: an
    Error of a code this version does not know (a newer stage's) still reaches the user, whose
    command exits 1 for it."""

    stage: str
    code: str
    message: str
    point: str | None = None
    segment: str | None = None
    details: Annotated[dict, NonFinite(
        "the error's own fields as they were: value / limit may be the NaN or inf that was "
        "refused")] = field(default_factory=dict)


@message("Status", 1, kind="status")
class Status(Message):
    """State of a run's execution side (upload / execution).  ``state`` is a
    :class:`~shared.run_state.RunState` (``idle``, ``uploading``, ``uploaded``, ``executing``,
    ``done``, ``aborted``, ``failed``; any other string does not decode); ``progress`` a
    fraction 0..1 of the current step when known."""

    state: RunState
    detail: str = ""
    progress: float | None = None
    stage: str = ""


@message("Upload", 1, kind="upload")
class Upload(Message):
    """Command: upload the run's joint trajectory to the PLC."""


@message("Execute", 1, kind="execute")
class Execute(Message):
    """Command: start the uploaded trajectory of the run."""


@message("Abort", 1, kind="abort")
class Abort(Message):
    """Command: stop the run's motion (or upload) now."""

    reason: str = ""


@payload
class RingFill(Payload):
    """The PLC's ring buffer in streaming mode (docs/plc-interface.md, "Streaming mode") at one
    status read [samples]: ``ahead`` written and not yet commanded (after the commanded one),
    the ring's ``capacity`` and its ``low_water`` mark (below it the PLC holds the feed)."""

    ahead: int
    capacity: int
    low_water: int

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("ahead", "capacity", "low_water"):
            if getattr(self, name) < 0:
                raise TypeError(f"RingFill.{name}: {getattr(self, name)} samples is negative")


@message("Progress", 1, kind="progress")
class Progress(Message):
    """Live progress while a trajectory runs (``deltaplan/<robot>/progress``): the sample index
    being executed, its trajectory time [s], the actual axis positions q1..q5 [rad] and the
    TCP position [m].  ``ring``: the PLC's ring buffer of a streamed run (:class:`RingFill`);
    None for a batch run (the whole trajectory uploaded, no ring) and in messages from before
    the field (added within major 1 with its default)."""

    index: int
    t: float
    positions: Annotated[np.ndarray, Array("<f8", (5,))]
    tcp: Annotated[np.ndarray, Array("<f8", (3,), nonfinite=TCP_NAN)]
    ring: RingFill | None = None

    @property
    def streamed(self) -> int | None:
        """Samples written to the ring so far (the commanded one, those before it and those
        ahead); None for a batch run."""
        return None if self.ring is None else self.index + 1 + self.ring.ahead


@message("Trace", 1, kind="trace")
class Trace(Message):
    """Recorded actual motion of a run: time [s], axis positions [rad], axis velocities
    [rad/s], TCP position [m]; ``N`` samples.  ``offset``: the cycle of its first record in
    the run's trace: a run streamed from the bus has its trace in parts read as it runs, each
    following the last (``offset`` = the records before it); 0 for a whole trace, the first
    part, and messages from before the field (added within major 1 with its default)."""

    t: Annotated[np.ndarray, Array("<f8", ("N",))]
    positions: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    velocities: Annotated[np.ndarray, Array("<f8", ("N", 5))]
    tcp: Annotated[np.ndarray, Array("<f8", ("N", 3), nonfinite=TCP_NAN)]
    offset: int = 0


@message("Deviation", 1)
class Deviation(Message):
    """Deviation of the actual from the planned motion: TCP position deviation max and RMS [m],
    per-axis max and RMS [rad]."""

    max: float
    rms: float
    axis_max: Annotated[np.ndarray, Array("<f8", (5,))]
    axis_rms: Annotated[np.ndarray, Array("<f8", (5,))]


class Health(str, enum.Enum):
    """``Alive.health``: ``ok``, or ``degraded`` (alive but not doing all of its job: a
    recorder that cannot write, or drops messages)."""

    OK = "ok"
    DEGRADED = "degraded"


@message("Alive", 1, kind="alive")
class Alive(Message):
    """What a running service answers on its ``deltaplan/<robot>/alive/<service>`` queryable:
    name, version, process id, host, shard ``k/n``, start time [ns since epoch], and the key
    kinds it consumes and produces.  ``health`` (a :class:`Health` value) says whether the
    service does its whole job now, ``detail`` one line on why not (or on its last incident),
    ``counters`` its running totals (the recorder's: messages recorded, lost, dropped...);
    ``link`` the state of its link outside the bus (the gateway's PLC link: ``endpoint``,
    ``connected`` / ``secure`` ``"yes"`` or ``"no"``, ``state`` the PLC's state name).  A
    service also publishes its Alive on ``deltaplan/<robot>/health/<service>`` when the health
    changes."""

    service: str
    version: str
    pid: int
    host: str
    started_ns: int
    shard: str = "0/1"
    input_kind: str = ""
    output_kind: str = ""
    health: Literal["ok", "degraded"] = "ok"
    detail: str = ""
    counters: dict[str, int] = field(default_factory=dict)
    link: dict[str, str] = field(default_factory=dict)
