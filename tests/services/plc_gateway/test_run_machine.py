"""The gateway's run state machine without a bus or a PLC: every (state, command, run) pair,
every refusal with its code and whether Status failed follows, and the state after each."""
from __future__ import annotations

import itertools

import pytest

from shared.run_state import ErrorCode

from services.plc_gateway.executed import Done
from services.plc_gateway.run_machine import (
    IDLE,
    TABLE,
    Command,
    Decision,
    GatewayState,
    Job,
    Verdict,
    decide,
    malformed,
    next_state,
)

U, E, A = Command.UPLOAD, Command.EXECUTE, Command.ABORT
IDLE_S, UPL, EXE, ABO = (GatewayState.IDLE, GatewayState.UPLOADING, GatewayState.EXECUTING,
                         GatewayState.ABORTING)

# Written out by hand from the gateway's documented behaviour (services/plc_gateway/service.py's
# docstring and docs/gateway.md): one job at a time; a second command while one runs is refused
# busy, except the same command of the same run (a duplicate, ignored) and Abort, which cancels
# the job of its own run first and finds nothing to abort on another run.
# (state, command, same run) -> (verdict, code, Status failed follows)
EXPECTED: dict[tuple[GatewayState, Command, bool], tuple[Verdict, ErrorCode | None, bool]] = {
    (IDLE_S, U, False): (Verdict.START, None, True),
    (IDLE_S, E, False): (Verdict.START, None, True),
    (IDLE_S, A, False): (Verdict.START, None, True),
    (UPL, U, True): (Verdict.IGNORE, None, True),
    (UPL, E, True): (Verdict.REFUSE, ErrorCode.BUSY, False),
    (UPL, A, True): (Verdict.PREEMPT, None, True),
    (UPL, U, False): (Verdict.REFUSE, ErrorCode.BUSY, True),
    (UPL, E, False): (Verdict.REFUSE, ErrorCode.BUSY, True),
    (UPL, A, False): (Verdict.NOTHING, None, True),
    (EXE, U, True): (Verdict.REFUSE, ErrorCode.BUSY, False),
    (EXE, E, True): (Verdict.IGNORE, None, True),
    (EXE, A, True): (Verdict.PREEMPT, None, True),
    (EXE, U, False): (Verdict.REFUSE, ErrorCode.BUSY, True),
    (EXE, E, False): (Verdict.REFUSE, ErrorCode.BUSY, True),
    (EXE, A, False): (Verdict.NOTHING, None, True),
    (ABO, U, True): (Verdict.REFUSE, ErrorCode.BUSY, False),
    (ABO, E, True): (Verdict.REFUSE, ErrorCode.BUSY, False),
    (ABO, A, True): (Verdict.IGNORE, None, True),
    (ABO, U, False): (Verdict.REFUSE, ErrorCode.BUSY, True),
    (ABO, E, False): (Verdict.REFUSE, ErrorCode.BUSY, True),
    (ABO, A, False): (Verdict.NOTHING, None, True),
}


def _job(state: GatewayState, run: str, same: bool) -> Job:
    if state is GatewayState.IDLE:
        return IDLE
    return Job(state, run if same else "other-run")


def test_the_table_covers_every_state_command_and_run() -> None:
    assert set(TABLE) == set(itertools.product(GatewayState, Command, (True, False)))


@pytest.mark.parametrize("key", sorted(EXPECTED), ids=lambda k: f"{k[0]}-{k[1]}-{'same' if k[2] else 'other'}")
def test_every_transition_and_refusal(key: tuple[GatewayState, Command, bool]) -> None:
    state, command, same = key
    verdict, code, status = EXPECTED[key]
    job = _job(state, "r1", same)
    d = decide(command, "r1", job, age=0.0, max_age=60.0, stamp_ns=1)
    assert (d.verdict, d.code, d.status) == (verdict, code, status)
    if verdict is Verdict.REFUSE:
        assert d.message == f"{command} refused: the gateway is busy with the {command_of(job)} of run {job.run}"
    if verdict is Verdict.NOTHING:
        assert d.message == (f"nothing to abort for run r1: the PLC is busy with the "
                             f"{command_of(job)} of run other-run")
    after = next_state(job, command, "r1", d)
    if verdict in (Verdict.START, Verdict.PREEMPT):
        assert after == Job({U: UPL, E: EXE, A: ABO}[command], "r1")
    else:
        assert after == job


def command_of(job: Job) -> str:
    return {UPL: "upload", EXE: "execute", ABO: "abort"}[job.state]


def test_idle_with_the_same_run_starts_too() -> None:
    # idle has no run: "same run" cannot be true; both keys start
    assert TABLE[(IDLE_S, U, True)] is Verdict.START


@pytest.mark.parametrize("command", [U, E])
@pytest.mark.parametrize("age", [61.0, -61.0, 1e9])
def test_a_stale_upload_or_execute_is_refused_in_any_state(command: Command, age: float) -> None:
    for state, same in itertools.product(GatewayState, (True, False)):
        d = decide(command, "r1", _job(state, "r1", same), age=age, max_age=60.0,
                   executed=(Done.EXECUTED, 0))
        assert (d.verdict, d.code, d.status) == (Verdict.REFUSE, ErrorCode.STALE, True)
        assert ("ago" if age > 0 else "in the future") in d.message
        assert "limit 60 s" in d.message


def test_age_at_the_limit_is_taken_and_no_limit_takes_any_age() -> None:
    assert decide(U, "r1", IDLE, age=60.0, max_age=60.0).verdict is Verdict.START
    assert decide(U, "r1", IDLE, age=-60.0, max_age=60.0).verdict is Verdict.START
    assert decide(U, "r1", IDLE, age=1e12, max_age=0.0).verdict is Verdict.START


def test_an_abort_is_never_stale() -> None:
    assert decide(A, "r1", IDLE, age=1e9, max_age=60.0).verdict is Verdict.START


@pytest.mark.parametrize("done", list(Done))
@pytest.mark.parametrize("command", [U, E])
def test_a_run_goes_to_the_plc_once(done: Done, command: Command) -> None:
    # whatever the state, unless the command duplicates the job in progress
    for state, same in itertools.product(GatewayState, (True, False)):
        job = _job(state, "r1", same)
        d = decide(command, "r1", job, executed=(done, 1_700_000_000_000_000_000), age=0.0,
                   max_age=60.0, stamp_ns=42)
        if EXPECTED[(state, command, same and state is not IDLE_S)][0] is Verdict.IGNORE:
            assert d.verdict is Verdict.IGNORE
            continue
        assert (d.verdict, d.code, d.status) == (Verdict.REFUSE, ErrorCode.ALREADY_EXECUTED, False)
        assert d.context == {"command": command.value, "command_stamp_ns": 42}
        assert f"run r1 was already {done.value} (2023-11-14 22:13:20 UTC)" in d.message
        assert next_state(job, command, "r1", d) == job


def test_an_abort_of_an_executed_run_is_taken() -> None:
    d = decide(A, "r1", IDLE, executed=(Done.EXECUTED, 0))
    assert d.verdict is Verdict.START


@pytest.mark.parametrize("state", list(GatewayState))
def test_a_malformed_command_is_refused_decode(state: GatewayState) -> None:
    for same in (True, False):
        job = _job(state, "r1", same)
        d = malformed("upload", "r1", job, "state: expected one of ...")
        assert (d.verdict, d.code) == (Verdict.REFUSE, ErrorCode.DECODE)
        # Status failed unless the run is the job in progress (its Status is the job's)
        assert d.status is not (job.busy and same)
        assert d.message == "malformed upload command: state: expected one of ..."


def test_decisions_are_frozen() -> None:
    d = Decision(Verdict.START)
    with pytest.raises(AttributeError):
        d.verdict = Verdict.REFUSE  # type: ignore[misc]  # the point: it is frozen
