"""The gateway's run state machine: which command is taken in which state, and what is refused
with which code.  Pure: no bus, no PLC, no clock (the command's age is an argument).

The gateway runs one job at a time (an upload, an execution or an abort), so its state is the
job it runs: :class:`GatewayState`.  A command (:class:`Command`) in a state gets a
:class:`Decision` from :func:`decide`:

* a command stamped longer ago than ``max_age`` (Upload, Execute) is refused ``stale``;
* then the table :data:`TABLE` of ``(state, command, same run)``: ``start`` it, ``ignore`` it
  (the same command of the same run in progress), ``refuse`` it ``busy``, ``preempt`` (Abort of
  the run in progress: its job is cancelled, then the abort runs) or ``nothing`` (Abort of a run
  the gateway is not working on while it works on another: ``Status idle`` says so);
* an Upload or Execute not ignored, of a run that went to the PLC already (its record in
  :class:`~services.plc_gateway.executed.ExecutedRuns`), is refused ``already_executed``
  whatever the state: a run goes to the PLC once.

A refusal publishes an Error and, when :attr:`Decision.status` is true, ``Status failed`` on the
command's run; it is false when the run's own Status must stay as it is (the refused command's
run is the one in progress, or it ended already).  A malformed command is :func:`malformed`.

:func:`next_state` is the state after a decision; a job's end returns to ``idle``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from shared.run_state import ErrorCode

from services.plc_gateway.executed import Done


class Command(StrEnum):
    """A command on ``.../run/<run>/<kind>``: the key kind."""

    UPLOAD = "upload"
    EXECUTE = "execute"
    ABORT = "abort"


class GatewayState(StrEnum):
    """The job the gateway runs (one at a time)."""

    IDLE = "idle"
    UPLOADING = "uploading"
    EXECUTING = "executing"
    ABORTING = "aborting"


class Verdict(StrEnum):
    """What :func:`decide` does with a command."""

    START = "start"        # run its job
    IGNORE = "ignore"      # a duplicate of the job in progress: a log line
    REFUSE = "refuse"      # an Error (and Status failed when Decision.status)
    PREEMPT = "preempt"    # Abort of the run in progress: cancel its job, then abort
    NOTHING = "nothing"    # Abort of a run not in progress while another is: Status idle


#: the job each command starts
JOB_OF: dict[Command, GatewayState] = {Command.UPLOAD: GatewayState.UPLOADING,
                                       Command.EXECUTE: GatewayState.EXECUTING,
                                       Command.ABORT: GatewayState.ABORTING}
#: the command whose job a state is
COMMAND_OF: dict[GatewayState, Command] = {v: k for k, v in JOB_OF.items()}

_S, _I, _R, _P, _N = Verdict.START, Verdict.IGNORE, Verdict.REFUSE, Verdict.PREEMPT, Verdict.NOTHING
#: (state, command, the command's run is the job's run) -> verdict; refusals here are ``busy``
TABLE: dict[tuple[GatewayState, Command, bool], Verdict] = {
    **{(GatewayState.IDLE, c, same): _S for c in Command for same in (True, False)},
    (GatewayState.UPLOADING, Command.UPLOAD, True): _I,
    (GatewayState.UPLOADING, Command.EXECUTE, True): _R,
    (GatewayState.UPLOADING, Command.ABORT, True): _P,
    (GatewayState.UPLOADING, Command.UPLOAD, False): _R,
    (GatewayState.UPLOADING, Command.EXECUTE, False): _R,
    (GatewayState.UPLOADING, Command.ABORT, False): _N,
    (GatewayState.EXECUTING, Command.UPLOAD, True): _R,
    (GatewayState.EXECUTING, Command.EXECUTE, True): _I,
    (GatewayState.EXECUTING, Command.ABORT, True): _P,
    (GatewayState.EXECUTING, Command.UPLOAD, False): _R,
    (GatewayState.EXECUTING, Command.EXECUTE, False): _R,
    (GatewayState.EXECUTING, Command.ABORT, False): _N,
    (GatewayState.ABORTING, Command.UPLOAD, True): _R,
    (GatewayState.ABORTING, Command.EXECUTE, True): _R,
    (GatewayState.ABORTING, Command.ABORT, True): _I,
    (GatewayState.ABORTING, Command.UPLOAD, False): _R,
    (GatewayState.ABORTING, Command.EXECUTE, False): _R,
    (GatewayState.ABORTING, Command.ABORT, False): _N,
}


@dataclass(frozen=True)
class Job:
    """The job in progress: its state and run (``GatewayState.IDLE`` and ``""``: none)."""

    state: GatewayState = GatewayState.IDLE
    run: str = ""

    @property
    def busy(self) -> bool:
        return self.state is not GatewayState.IDLE


IDLE = Job()


@dataclass(frozen=True)
class Decision:
    """What to do with a command: ``verdict``; for a refusal its ``code``, one-line ``message``,
    ``status`` (whether ``Status failed`` follows the Error) and ``context`` (the Error's
    details); for ``nothing`` the ``message`` of the ``Status idle``."""

    verdict: Verdict
    code: ErrorCode | None = None
    message: str = ""
    status: bool = True
    context: dict[str, Any] = field(default_factory=dict)


def decide(command: Command, run: str, job: Job, *, executed: tuple[Done, int] | None = None,
           age: float | None = None, max_age: float = 0.0, stamp_ns: int | None = None) -> Decision:
    """The decision on ``command`` for ``run`` while ``job`` runs.

    ``executed``: the run's record of having gone to the PLC (what, when [ns since epoch]) or
    None; ``age``: how long ago the command was stamped [s] (negative: in the future);
    ``max_age``: the largest ``|age|`` taken [s] (0: no check); ``stamp_ns``: the command's
    stamp, named in an ``already_executed`` refusal."""
    if command is not Command.ABORT and max_age > 0 and age is not None and abs(age) > max_age:
        return Decision(Verdict.REFUSE, ErrorCode.STALE,
                        f"{command} command refused: stamped {abs(age):.0f} s "
                        f"{'ago' if age > 0 else 'in the future'} (a replay? limit {max_age:g} s)")
    same = job.busy and job.run == run
    verdict = TABLE[(job.state, command, same)]
    if verdict is Verdict.IGNORE:
        return Decision(verdict, message=f"run {run}: {command} already in progress: duplicate ignored")
    if command is not Command.ABORT and executed is not None:
        done, when_ns = executed
        when = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(when_ns / 1e9))
        context: dict[str, Any] = {"command": command.value}
        if stamp_ns is not None:
            context["command_stamp_ns"] = int(stamp_ns)
        # an Error only, naming the command it answers: the run's own Status stays as it was
        return Decision(Verdict.REFUSE, ErrorCode.ALREADY_EXECUTED,
                        f"{command} refused: run {run} was already {done.value} ({when}); a run "
                        f"goes to the PLC once: plan it again for a new run id",
                        status=False, context=context)
    doing = f"the {COMMAND_OF[job.state]} of run {job.run}" if job.busy else ""
    if verdict is Verdict.REFUSE:
        return Decision(verdict, ErrorCode.BUSY, f"{command} refused: the gateway is busy with {doing}",
                        status=not same)
    if verdict is Verdict.NOTHING:
        return Decision(verdict, message=f"nothing to abort for run {run}: the PLC is busy with {doing}")
    return Decision(verdict)


def malformed(command: str, run: str, job: Job, problem: str) -> Decision:
    """A command on ``.../run/<run>/<command>`` that did not decode: refused ``decode``, with
    ``Status failed`` unless ``run`` is the job in progress (its Status is the job's)."""
    return Decision(Verdict.REFUSE, ErrorCode.DECODE, f"malformed {command} command: {problem}",
                    status=not (job.busy and job.run == run))


def next_state(job: Job, command: Command, run: str, decision: Decision) -> Job:
    """The job after ``decision`` on ``command`` for ``run``: a start or a preemption runs the
    command's job; a refusal, a duplicate or nothing-to-abort leave ``job`` as it is."""
    if decision.verdict in (Verdict.START, Verdict.PREEMPT):
        return Job(JOB_OF[command], run)
    return job
