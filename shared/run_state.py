"""The states of a run's execution side and the codes of errors, each declared once.

:class:`RunState` is the ``state`` of a :class:`~shared.messages.Status` (the message's field is
typed with it: a state not listed here does not decode); :class:`ErrorCode` is the ``code`` of
an :class:`~shared.messages.Error` and of every :class:`~shared.errors.DeltaplanError`.  Both are
``StrEnum``: the wire value is the member's string, and a member compares equal to it.

The groups of codes the command line maps to exit codes (:data:`USER_CODES`,
:data:`RETRY_CODES`, :data:`PLC_CODES`, :data:`LIMIT_CODES`, :data:`REFUSAL_CODES`) live here
too, beside the codes, so a new code is added in one place.
"""
from __future__ import annotations

from enum import StrEnum


class RunState(StrEnum):
    """``Status.state``: where a run's execution side is.

    ``idle`` (an Abort found nothing to stop), ``uploading`` (with a progress fraction),
    ``uploaded``, ``executing``, then one of the terminal states ``done``, ``aborted``,
    ``failed``; ``error`` is the terminal state of a run a stage answered with an Error (the
    console's and the recorder's view; the gateway publishes ``failed``)."""

    IDLE = "idle"
    UPLOADING = "uploading"
    UPLOADED = "uploaded"
    EXECUTING = "executing"
    DONE = "done"
    ABORTED = "aborted"
    FAILED = "failed"
    ERROR = "error"

    @property
    def terminal(self) -> bool:
        """Nothing more happens in the run after this state (:data:`TERMINAL_STATES`)."""
        return self in TERMINAL_STATES

    @property
    def busy(self) -> bool:
        """The gateway is working on the run (:data:`BUSY_STATES`)."""
        return self in BUSY_STATES


#: states after which nothing more happens in a run (the recorder closes its file on them)
TERMINAL_STATES: frozenset[RunState] = frozenset(
    {RunState.DONE, RunState.ABORTED, RunState.FAILED, RunState.ERROR})
#: states in which the gateway works on the run (an Abort stops it)
BUSY_STATES: frozenset[RunState] = frozenset({RunState.UPLOADING, RunState.EXECUTING})
#: states from which a run's uploaded trajectory may be started
STARTABLE_STATES: frozenset[RunState] = frozenset({RunState.UPLOADED, RunState.DONE, RunState.ABORTED})
#: states that end a command with a failure (the console shows them in red)
FAILED_STATES: frozenset[RunState] = frozenset({RunState.FAILED, RunState.ERROR})


class ErrorCode(StrEnum):
    """``Error.code`` / ``DeltaplanError.code``: the class of an error, one word."""

    # any stage
    ERROR = "error"                  # DeltaplanError without a more precise class
    INTERNAL = "internal"            # an unexpected exception (its traceback is logged)
    DECODE = "decode"                # a message that does not decode
    ENCODE = "encode"                # a message that cannot be encoded
    TOO_LARGE = "too_large"          # a request, plan or message above a limit
    KEY = "key"                      # a bus key that does not parse
    NAME = "name"                    # a robot, run or service name that is not allowed
    TRANSPORT = "transport"          # the bus or the PLC did not answer
    BUSY = "busy"                    # a service's queue is full (admission control)
    STORAGE = "storage"              # the recorder cannot write
    REPLAY_KIND = "replay_kind"      # a replay of a kind that is not replayed
    # planning input
    CONFIG = "config"
    INPUT = "input"
    POINT = "point"
    SEGMENT = "segment"
    GEOMETRY = "geometry"
    KINEMATICS = "kinematics"
    LIMIT = "limit"                  # a TCP limit asked for above the robot's
    # the gateway's refusals (services/plc_gateway/run_machine.py)
    NO_PLAN = "no_plan"              # no joint trajectory or report of the run seen
    LIMITS = "limits"                # the gate: a limit is broken
    INCONSISTENT = "inconsistent"    # the gate: a column does not belong to q
    START = "start"                  # the gate: the first sample is not where the robot is
    STALE = "stale"                  # a command stamped too long ago (a replay?)
    ALREADY_EXECUTED = "already_executed"  # a run goes to the PLC once
    NOT_LOADED = "not_loaded"        # Execute of a run that is not on the PLC
    NO_STREAM = "no_stream"          # a stream command for a run that is not streaming
    PLC_STATE = "plc_state"          # the PLC is in no state to start
    EXECUTED_STORE = "executed_store"  # the file of executed runs cannot be written
    FAILED = "failed"                # a command failed without an Error saying why
    # the PLC
    PLC = "plc"
    PLC_REFUSED = "plc_refused"
    PLC_ACCESS_DENIED = "plc_access_denied"
    PLC_FAULT = "plc_fault"
    PLC_CONNECTION_LOST = "plc_connection_lost"
    PLC_RESTARTED = "plc_restarted"


#: a planning stage's answer to bad input: ``deltaplan plan`` exits 2
USER_CODES: frozenset[ErrorCode] = frozenset({
    ErrorCode.POINT, ErrorCode.SEGMENT, ErrorCode.INPUT, ErrorCode.CONFIG, ErrorCode.GEOMETRY,
    ErrorCode.KINEMATICS, ErrorCode.DECODE, ErrorCode.TOO_LARGE, ErrorCode.LIMIT})
#: the service could not take the run now: exit 4
RETRY_CODES: frozenset[ErrorCode] = frozenset({ErrorCode.BUSY, ErrorCode.TRANSPORT})
#: the PLC (or the link to it) failed: exit 4
PLC_CODES: frozenset[ErrorCode] = frozenset({
    ErrorCode.PLC, ErrorCode.PLC_REFUSED, ErrorCode.PLC_FAULT, ErrorCode.PLC_ACCESS_DENIED,
    ErrorCode.PLC_CONNECTION_LOST, ErrorCode.PLC_RESTARTED, ErrorCode.TRANSPORT})
#: the gate's refusals: the trajectory breaks a limit, a column does not belong to q, or it does
#: not start where the robot is -- exit 3
LIMIT_CODES: frozenset[ErrorCode] = frozenset({ErrorCode.LIMITS, ErrorCode.INCONSISTENT, ErrorCode.START})
#: refusals of a command for a run that already went to the PLC: published on the run's error key
#: without a Status, and no part of the run's outcome (``deltaplan runs``, the console): exit 2
REFUSAL_CODES: frozenset[ErrorCode] = frozenset({ErrorCode.ALREADY_EXECUTED})
