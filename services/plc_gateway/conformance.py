"""The PLC interface's conformance suite (``deltaplan plc-check``): one clause function per
rule of docs/plc-interface.md, run against any PLC (the simulated one or a real controller)
through :class:`services.plc_gateway.client.PlcClient`.

Each clause returns a :class:`ClauseResult` (pass / FAIL / skip, the section of
docs/plc-interface.md it checks and, on failure, what was expected and what the PLC did).
Clauses that never move the robot upload only *hold* trajectories (every sample at the
robot's actual position, zero velocity) and never call Start on anything that could move.
The motion clauses (:data:`MOTION_CLAUSES`) run only with ``allow_motion``; their trajectory
comes from ``plan_motion`` (the caller's: the real planner, a few mm from where the robot is),
so this module stays free of the planner.  After every clause, and on any error or
cancellation (Ctrl-C), the suite calls Abort and leaves the PLC Idle.

Raises :class:`shared.errors.TransportError` when the PLC stops answering (exit code 4);
every other problem is a failed clause.
"""
from __future__ import annotations

import asyncio
import enum
import math
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from asyncua import ua

from shared.errors import DeltaplanError, TransportError
from shared.joint_trajectory import JointTrajectory
from shared.plc_interface import (
    AXIS_COUNT,
    HEARTBEAT_PERIOD,
    INTERFACE_VERSION,
    METHODS,
    OPTIONAL_METHODS,
    OPTIONAL_VARIABLES,
    VARIABLES,
    PlcState,
    StreamState,
    crc32_of,
)

from services.plc_gateway.client import PlcClient, PlcError, PlcRefusedError, StreamLimits
from services.plc_gateway.gate import start_problem, trajectory_problem

if TYPE_CHECKING:
    from shared.config import RobotConfig

#: (actual machine positions (5,)) -> the joint trajectory of a tiny motion that starts there
#: (its ``m``, ``dm`` (N, 5) are uploaded: machine units, machine units/s, sample k at k * cycle)
MotionPlanner = Callable[[np.ndarray], JointTrajectory]

#: samples of the hold trajectories the non-motion clauses upload
HOLD_SAMPLES = 307


class Verdict(enum.Enum):
    """Outcome of one clause."""

    PASS = "pass"
    FAIL = "FAIL"
    SKIP = "skip"


@dataclass(frozen=True)
class ClauseResult:
    """One row of the table: ``clause`` (its name), ``section`` (of docs/plc-interface.md),
    ``verdict``, ``detail`` (one line: what passed, why skipped) and, on failure, ``expected``
    and ``actual`` (what the PLC did)."""

    clause: str
    section: str
    verdict: Verdict
    detail: str = ""
    expected: str = ""
    actual: str = ""

    def as_dict(self) -> dict[str, str]:
        return {"clause": self.clause, "section": self.section, "verdict": self.verdict.value,
                "detail": self.detail, "expected": self.expected, "actual": self.actual}


class ClauseFailed(Exception):
    """A clause's check did not hold: ``expected`` and ``actual`` say how."""

    def __init__(self, expected: str, actual: str) -> None:
        super().__init__(f"expected {expected}; {actual}")
        self.expected, self.actual = expected, actual


class _Skip(Exception):
    """A clause that cannot apply to this PLC (reason in the message)."""


@dataclass
class Context:
    """What the clauses share: the connected client, the PLC's cycle [s], whether motion is
    allowed, the motion planner and the robot its motions are checked for (the gateway's gate),
    and the run a motion clause leaves for the next (``last_run``: positions, velocities (N, 5)
    of a run that ended Done)."""

    plc: PlcClient
    cycle: float
    allow_motion: bool = False
    plan_motion: MotionPlanner | None = None
    robot: RobotConfig | None = None
    last_run: tuple[np.ndarray, np.ndarray] | None = None
    info: dict[str, Any] = field(default_factory=dict)


ClauseFn = Callable[[Context], Awaitable[str]]


@dataclass(frozen=True)
class Clause:
    """``name``, the ``section`` of docs/plc-interface.md, ``motion``: moves the robot."""

    name: str
    section: str
    run: ClauseFn
    motion: bool = False


# --------------------------------------------------------------------------- helpers

def _u32(x: int) -> ua.Variant:
    return ua.Variant(int(x), ua.VariantType.UInt32)


def _f64(x: float) -> ua.Variant:
    return ua.Variant(float(x), ua.VariantType.Double)


def _arr(a: np.ndarray) -> ua.Variant:
    return ua.Variant([float(x) for x in np.asarray(a, dtype=float).ravel()], ua.VariantType.Double,
                      is_array=True)


async def _state(ctx: Context) -> PlcState:
    return await ctx.plc.state()


async def _expect_state(ctx: Context, want: PlcState | Sequence[PlcState], after: str) -> PlcState:
    wanted = (want,) if isinstance(want, PlcState) else tuple(want)
    st = await _state(ctx)
    if st not in wanted:
        fault = await ctx.plc.fault_text() if st == PlcState.Fault else ""
        raise ClauseFailed(f"state {' or '.join(s.name for s in wanted)} after {after}",
                           f"the PLC is {st.name}" + (f" ({fault})" if fault else ""))
    return st


async def _expect_ok(ctx: Context, method: str, *args: ua.Variant) -> list[Any]:
    try:
        return await ctx.plc.call(method, *args)
    except PlcRefusedError as exc:
        raise ClauseFailed(f"{method} accepted", f"it answered {exc.status}: {exc.text}") from None


async def _expect_refused(ctx: Context, method: str, statuses: set[str], why: str,
                          *args: ua.Variant) -> str:
    """Call ``method`` and require a refusal with one of ``statuses``; returns the PLC's text."""
    want = f"{method} refused with {' or '.join(sorted(statuses))} ({why})"
    try:
        await ctx.plc.call(method, *args)
    except PlcRefusedError as exc:
        if exc.status not in statuses:
            raise ClauseFailed(want, f"it answered {exc.status}: {exc.text}") from None
        return exc.text
    st = await _state(ctx)
    raise ClauseFailed(want, f"it answered Good (state now {st.name})")


async def _reset(ctx: Context) -> None:
    """Abort and require Idle (the state every clause starts from and leaves)."""
    await ctx.plc.abort()
    await ctx.plc.wait_for_state(PlcState.Idle, timeout=2.0)


async def _hold(ctx: Context, n: int = HOLD_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """A trajectory that does not move: every sample at the actual position (a ramp of 1e-9
    machine units per sample, so that misplaced chunks change the CRC), zero velocity."""
    here = await ctx.plc.actual_positions()
    p = here[None, :] + 1e-9 * np.arange(n, dtype=float)[:, None]
    return p, np.zeros_like(p)


def _chunk(ctx: Context) -> int:
    return max(1, min(100, ctx.plc.chunk_samples))


async def _write(ctx: Context, p: np.ndarray, v: np.ndarray, order: Sequence[int] | None = None) -> None:
    step = _chunk(ctx)
    offsets = list(range(0, len(p), step))
    for off in (offsets if order is None else [offsets[i] for i in order]):
        await _expect_ok(ctx, "WriteChunk", _u32(off), _arr(p[off:off + step]), _arr(v[off:off + step]))


async def _begin(ctx: Context, n: int) -> None:
    await _expect_ok(ctx, "BeginUpload", _u32(n), _f64(ctx.cycle))


# --------------------------------------------------------------------------- clauses

async def address_space(ctx: Context) -> str:
    values = await ctx.plc.read_raw(list(VARIABLES))
    missing = [n for n in VARIABLES if n not in OPTIONAL_VARIABLES
               and (n not in values or values[n][0] != "Good")]
    if missing:
        raise ClauseFailed("every mandatory variable readable",
                           ", ".join(f"{n}: {values.get(n, ('not mapped',))[0]}" for n in missing))
    absent = sorted(n for n in VARIABLES if n not in values or values[n][0] != "Good")
    methods = await ctx.plc.read_raw(list(METHODS), ua.AttributeIds.NodeClass)
    # an optional (streaming) method may be absent -- not mapped, or unknown to the server --
    # but one that is there must be a Method
    absent_methods = sorted(n for n in OPTIONAL_METHODS
                            if n not in methods or methods[n][0] == "BadNodeIdUnknown")
    bad = [n for n in METHODS if n not in absent_methods and (
           n not in methods or methods[n][0] != "Good"
           or getattr(methods[n][1], "Value", None) != ua.NodeClass.Method)]
    if bad:
        raise ClauseFailed("every method a Method node",
                           ", ".join(f"{n}: {methods.get(n, ('not mapped',))[0]}" for n in bad))
    ctx.info["values"] = values
    absent += absent_methods
    return (f"{len(VARIABLES) - len(absent) + len(absent_methods)} variables, "
            f"{len(METHODS) - len(absent_methods)} methods"
            + (f"; optional absent: {', '.join(absent)}" if absent else ""))


async def types(ctx: Context) -> str:
    values = ctx.info.get("values") or await ctx.plc.read_raw(list(VARIABLES))
    wrong = []
    for name, (typ, rank, _) in VARIABLES.items():
        status, var = values.get(name, ("absent", None))
        if status != "Good" or var is None:
            continue
        got = getattr(var.VariantType, "name", str(var.VariantType))
        array = isinstance(var.Value, (list, tuple))
        if got != typ or array != (rank == 1):
            wrong.append(f"{name} is {got}{'[]' if array else ''}, expected {typ}{'[]' if rank == 1 else ''}")
        elif array and name != "Heartbeat" and len(var.Value) != AXIS_COUNT:
            wrong.append(f"{name} has {len(var.Value)} values, expected {AXIS_COUNT}")
    if wrong:
        raise ClauseFailed("the types of the Address space table", "; ".join(wrong))
    return "every variable has its type and rank"


async def interface_version(ctx: Context) -> str:
    values = await ctx.plc.read_raw(["InterfaceVersion"])
    if "InterfaceVersion" not in values:
        raise _Skip("InterfaceVersion not mapped (optional)")
    status, var = values["InterfaceVersion"]
    text = str(getattr(var, "Value", ""))
    parts = text.split(".")
    if status != "Good" or len(parts) != 2 or not all(x.isdigit() for x in parts):
        raise ClauseFailed("InterfaceVersion 'major.minor'", f"it is {text!r} ({status})")
    if parts[0] != INTERFACE_VERSION.split(".")[0]:
        raise ClauseFailed(f"major version {INTERFACE_VERSION.split('.')[0]}", f"it is {text!r}")
    return f"{text} (this client {INTERFACE_VERSION})"


async def states(ctx: Context) -> str:
    await _reset(ctx)
    await _expect_refused(ctx, "WriteChunk", {"BadInvalidState"}, "no upload in progress",
                          _u32(0), _arr(np.zeros(AXIS_COUNT)), _arr(np.zeros(AXIS_COUNT)))
    await _expect_state(ctx, PlcState.Idle, "a WriteChunk in Idle")
    await _expect_refused(ctx, "Commit", {"BadInvalidState"}, "no upload in progress", _u32(0))
    await _expect_ok(ctx, "Stop")
    await _expect_state(ctx, PlcState.Idle, "Stop in Idle (a no-op)")
    await _expect_refused(ctx, "Start", {"BadInvalidState"}, "nothing loaded")
    await _expect_state(ctx, PlcState.Fault, "Start in Idle")
    if not await ctx.plc.fault_text():
        raise ClauseFailed("FaultText saying why", "FaultText is empty in Fault")
    await _expect_ok(ctx, "Abort")
    await _expect_state(ctx, PlcState.Idle, "Abort in Fault")
    await _begin(ctx, 1)
    await _expect_state(ctx, PlcState.Receiving, "BeginUpload")
    await _begin(ctx, 2)
    await _expect_state(ctx, PlcState.Receiving, "a second BeginUpload (restart)")
    await _expect_ok(ctx, "Abort")
    await _expect_state(ctx, PlcState.Idle, "Abort in Receiving")
    return "Idle, Receiving, Fault and their transitions as in the table"


async def upload_chunks_crc(ctx: Context) -> str:
    await _reset(ctx)
    p, v = await _hold(ctx)
    crc = crc32_of(p, v)
    n = len(p)
    await _begin(ctx, n)
    count = -(-n // _chunk(ctx))
    order = [*reversed(range(count)), 0]                  # any order, one repeated
    await _write(ctx, p, v, order)
    up = (await ctx.plc.read_raw(["UploadedCount"])).get("UploadedCount")
    if up is not None and int(up[1].Value) != n:
        raise ClauseFailed(f"UploadedCount {n} (distinct samples)", f"it is {up[1].Value}")
    await _expect_ok(ctx, "Commit", _u32(crc))
    await _expect_state(ctx, PlcState.Loaded, "Commit with the right CRC-32")
    await _begin(ctx, n)
    await _write(ctx, p, v)
    text = await _expect_refused(ctx, "Commit", {"BadDataLost"}, "a wrong CRC-32", _u32(crc ^ 0x1))
    await _expect_state(ctx, PlcState.Fault, "Commit with a wrong CRC-32")
    await _reset(ctx)
    return f"{n} samples in {count + 1} chunks (out of order, one repeated) loaded; a wrong CRC refused: {text}"


async def bad_chunk_refused(ctx: Context) -> str:
    await _reset(ctx)
    p, v = await _hold(ctx, 10)
    nan = p.copy()
    nan[3, 2] = math.nan
    cases = [
        ("a NaN position", {"BadInvalidArgument"}, (_u32(0), _arr(nan), _arr(v))),
        ("samples beyond SampleCount", {"BadOutOfRange"}, (_u32(5), _arr(p), _arr(v))),
        ("arrays of different lengths", {"BadInvalidArgument"}, (_u32(0), _arr(p), _arr(v[:-1]))),
    ]
    for why, statuses, args in cases:
        await _begin(ctx, len(p))
        await _expect_refused(ctx, "WriteChunk", statuses, why, *args)
        await _expect_state(ctx, PlcState.Fault, f"a WriteChunk with {why}")
    await _reset(ctx)
    return "NaN, out-of-range and mismatched chunks refused, each to Fault"


async def partial_upload_not_startable(ctx: Context) -> str:
    await _reset(ctx)
    p, v = await _hold(ctx)
    n = len(p)
    await _begin(ctx, n)
    half = _chunk(ctx)
    await _expect_ok(ctx, "WriteChunk", _u32(0), _arr(p[:half]), _arr(v[:half]))
    # the CRC of the buffer as the PLC holds it (unwritten samples zero), so that only the
    # completeness check can refuse it
    buf_p, buf_v = np.zeros_like(p), np.zeros_like(v)
    buf_p[:half], buf_v[:half] = p[:half], v[:half]
    await _expect_refused(ctx, "Commit", {"BadInvalidState"}, f"only {half} of {n} samples written",
                          _u32(crc32_of(buf_p, buf_v)))
    await _expect_state(ctx, PlcState.Fault, "Commit of a partial upload")
    await _reset(ctx)
    return f"Commit of {half} of {n} samples refused, the PLC in Fault (not startable)"


async def limit_refusal(ctx: Context) -> str:
    await _reset(ctx)
    limits = await ctx.plc.limits()
    if limits is None:
        raise _Skip("the PLC publishes no PositionMin / PositionMax / VelocityMax")
    p, v = await _hold(ctx, 3)
    over_p = p.copy()
    over_p[:, 0] = limits.position_max[0] + 1.0
    over_v = v.copy()
    over_v[1, 0] = limits.velocity_max[0] * 1.01
    for why, pp, vv in (("A1 position above PositionMax", over_p, v),
                        ("A1 velocity beyond VelocityMax", p, over_v)):
        await _begin(ctx, len(pp))
        await _write(ctx, pp, vv)
        await _expect_refused(ctx, "Commit", {"BadOutOfRange"}, why, _u32(crc32_of(pp, vv)))
        await _expect_state(ctx, PlcState.Fault, f"Commit with {why}")
    await _expect_refused(ctx, "BeginUpload", {"BadInvalidArgument"}, "a cycle that is not the PLC's",
                          _u32(3), _f64(ctx.cycle * 2))
    cap = (await ctx.plc.read_raw(["Capacity"])).get("Capacity")
    if cap is not None and cap[0] == "Good":
        await _expect_refused(ctx, "BeginUpload", {"BadOutOfRange"}, "SampleCount beyond Capacity",
                              _u32(int(cap[1].Value) + 1), _f64(ctx.cycle))
    await _reset(ctx)
    return "position, velocity, cycle and capacity violations refused"


# --------------------------------------------------------------------------- motion clauses

class _Heartbeat:
    """Writes a new Heartbeat every HEARTBEAT_PERIOD from a task of its own while active."""

    def __init__(self, plc: PlcClient) -> None:
        self.plc = plc
        self.counter = 0
        self.task: asyncio.Task[None] | None = None

    async def beat(self) -> None:
        self.counter += 1
        await self.plc.heartbeat(self.counter, retry=False)

    async def _loop(self) -> None:
        while True:
            await asyncio.sleep(HEARTBEAT_PERIOD)
            await self.beat()

    async def start(self) -> None:
        await self.beat()
        self.task = asyncio.create_task(self._loop())

    async def stop(self) -> float:
        """Stop beating; returns the monotonic time of the last beat's end [s]."""
        if self.task is not None:
            self.task.cancel()
            try:
                await self.task
            except (asyncio.CancelledError, DeltaplanError):
                pass
            self.task = None
        return time.monotonic()


async def _gated_motion(ctx: Context) -> JointTrajectory:
    """Plan the motion from the actual position and pass it through the gateway's gate (limits,
    first-sample rule: nothing else reaches the PLC)."""
    assert ctx.plan_motion is not None and ctx.robot is not None
    here = await ctx.plc.actual_positions()
    try:
        joint = ctx.plan_motion(here)
    except DeltaplanError as exc:
        raise ClauseFailed("a tiny motion planned from the actual position",
                           f"the planner refused: {exc}") from None
    problem = trajectory_problem(joint, ctx.robot, ctx.cycle) or start_problem(joint.m[0], here, ctx.robot)
    if problem is not None:
        raise ClauseFailed("a motion the gateway's gate passes", f"not uploaded: {problem}")
    return joint


async def _load_motion(ctx: Context) -> tuple[np.ndarray, np.ndarray]:
    """The gated motion (:func:`_gated_motion`) uploaded; the PLC is then Loaded."""
    joint = await _gated_motion(ctx)
    p, v = joint.m, joint.dm
    await _reset(ctx)
    try:
        await ctx.plc.upload(p, v, ctx.cycle)
    except PlcRefusedError as exc:
        raise ClauseFailed("the planned motion uploaded", f"{exc.method} refused: {exc.text}") from None
    await _expect_state(ctx, PlcState.Loaded, "the upload of the motion")
    return p, v


async def _start(ctx: Context, hb: _Heartbeat) -> float:
    await hb.start()
    try:
        await ctx.plc.start()
    except PlcRefusedError as exc:
        raise ClauseFailed("Start accepted", f"it answered {exc.status}: {exc.text}") from None
    return time.monotonic()


async def _wait(ctx: Context, states: set[PlcState], timeout: float) -> tuple[PlcState, int]:
    deadline = time.monotonic() + timeout
    while True:
        st = await ctx.plc.status()
        if st.state in states or time.monotonic() > deadline:
            return st.state, st.current_index
        await asyncio.sleep(0.005)


async def execute_abort(ctx: Context) -> str:
    p, _ = await _load_motion(ctx)
    hb = _Heartbeat(ctx.plc)
    try:
        await _start(ctx, hb)
        deadline = time.monotonic() + 2.0
        while True:
            status = await ctx.plc.status()
            if status.state != PlcState.Running or status.current_index > 0 \
                    or time.monotonic() > deadline:
                break
            await asyncio.sleep(0.002)
        if status.state != PlcState.Running or status.current_index == 0:
            raise ClauseFailed("Running with CurrentIndex advancing after Start",
                               f"the PLC is {status.state.name} at sample {status.current_index}")
        await ctx.plc.abort()
        st, idx = await _wait(ctx, {PlcState.Idle}, 2.0)
        if st != PlcState.Idle:
            raise ClauseFailed("Idle right after Abort", f"the PLC is {st.name}")
    finally:
        await hb.stop()
    if idx >= len(p) - 1:
        raise ClauseFailed("Abort to stop the run part way", f"it ran to sample {idx}")
    await _expect_refused(ctx, "Start", {"BadInvalidState"}, "Abort discarded the trajectory")
    await _reset(ctx)
    return f"aborted at sample {idx} of {len(p)}; the trajectory discarded"


async def progress_rate(ctx: Context) -> str:
    p, v = await _load_motion(ctx)
    n = len(p)
    nominal = n * ctx.cycle
    hb = _Heartbeat(ctx.plc)
    seen: list[int] = []
    try:
        t0 = await _start(ctx, hb)
        deadline = t0 + 1.5 * nominal + 1.0
        while True:
            st = await ctx.plc.status()
            seen.append(st.current_index)
            if st.state not in (PlcState.Running, PlcState.Done):
                raise ClauseFailed("Running until Done", f"the PLC is {st.state.name} at sample "
                                   f"{st.current_index}" + (f" ({st.fault_text})" if st.fault_text else ""))
            if st.state == PlcState.Done or time.monotonic() > deadline:
                break
            await asyncio.sleep(0.005)
        elapsed = time.monotonic() - t0
    finally:
        await hb.stop()
    if st.state != PlcState.Done:
        raise ClauseFailed(f"Done within {1.5 * nominal + 1.0:.2f} s ({n} samples at {ctx.cycle:g} s)",
                           f"at sample {seen[-1]} after {elapsed:.2f} s")
    if any(b < a for a, b in zip(seen, seen[1:])):
        raise ClauseFailed("CurrentIndex never decreasing", f"it went {seen}")
    if seen[-1] != n - 1:
        raise ClauseFailed(f"CurrentIndex {n - 1} at Done", f"it is {seen[-1]}")
    if len(set(seen[:-1])) < 2:
        raise ClauseFailed("CurrentIndex advancing while Running", f"it read {sorted(set(seen))}")
    ctx.last_run = (p, v)
    return (f"{n} samples in {elapsed:.3f} s: {n / max(elapsed, 1e-9):.0f} samples/s (nominal "
            f"{1 / ctx.cycle:.0f}; a simulator with a time scale runs faster); index monotone")


async def trace(ctx: Context) -> str:
    if ctx.last_run is None:
        raise ClauseFailed("a completed run to read the trace of (progress-rate)", "there is none")
    p, v = ctx.last_run
    tp, tv = await ctx.plc.read_trace()
    if tp.shape != p.shape:
        raise ClauseFailed(f"TraceCount {len(p)} records after the complete run", f"it has {len(tp)}")
    # a servo follows within a few cycles' travel: allow 50 ms worth of the fastest axis' speed
    tol = 0.05 * np.abs(v).max(axis=0) + 0.05
    err = np.abs(tp - p).max(axis=0)
    if (err > tol).any():
        j = int(np.argmax(err / tol))
        raise ClauseFailed(f"A{j + 1} of the trace within {tol[j]:.3g} of the uploaded positions",
                           f"it is {err[j]:.3g} away")
    if not np.isfinite(tv).all():
        raise ClauseFailed("finite trace velocities", "a trace velocity is not finite")
    return f"{len(tp)} records; largest following error {err.max():.3g} machine units"


async def heartbeat_watchdog(ctx: Context) -> str:
    wt = (await ctx.plc.read_raw(["WatchdogTimeout"])).get("WatchdogTimeout")
    timeout = float(wt[1].Value) if wt is not None and wt[0] == "Good" else 0.0
    if not timeout > 0:
        raise ClauseFailed("a watchdog (WatchdogTimeout > 0)", "the PLC has none")
    p, _ = await _load_motion(ctx)
    hb = _Heartbeat(ctx.plc)
    try:
        await _start(ctx, hb)
        await asyncio.sleep(3 * HEARTBEAT_PERIOD)
    finally:
        last = await hb.stop()
    bound = timeout + 0.5
    st, idx = await _wait(ctx, {PlcState.Fault, PlcState.Done, PlcState.Stopped, PlcState.Idle}, bound)
    took = time.monotonic() - last
    if st != PlcState.Fault:
        raise ClauseFailed(f"Fault within {bound:.2f} s of the last heartbeat (WatchdogTimeout "
                           f"{timeout:g} s)", f"the PLC is {st.name} at sample {idx} after {took:.2f} s")
    text = await ctx.plc.fault_text()
    await _reset(ctx)
    return f"Fault {took * 1000:.0f} ms after the last heartbeat at sample {idx} of {len(p)}: {text}"


# --------------------------------------------------------------------------- streaming mode

async def _stream_limits(ctx: Context) -> StreamLimits:
    """The PLC's ring; the clause is skipped on a PLC without the (optional) streaming mode."""
    if not ctx.plc.has_streaming():
        raise _Skip("no streaming mode: its nodes are not mapped")
    try:
        return await ctx.plc.stream_limits()
    except PlcError as exc:
        raise _Skip(f"no streaming mode ({exc})") from None


def _stream_args(index: int, p: np.ndarray, v: np.ndarray, crc: int | None = None) -> tuple[ua.Variant, ...]:
    return (_u32(index), _arr(p), _arr(v), _u32(crc32_of(p, v) if crc is None else crc))


async def _expect_stream(ctx: Context, state: PlcState, stream: StreamState, write_index: int,
                         after: str) -> None:
    st = await ctx.plc.stream_status()
    if (st.state, st.stream_state, st.write_index) != (state, stream, write_index):
        raise ClauseFailed(f"State {state.name}, StreamState {stream.name}, StreamWriteIndex "
                           f"{write_index} after {after}",
                           f"they are {st.state.name}, {st.stream_state.name}, {st.write_index}"
                           + (f" ({st.fault_text})" if st.fault_text else ""))


async def _stream_fill(ctx: Context, p: np.ndarray, v: np.ndarray, start: int, stop: int) -> None:
    step = max(1, min(1000, ctx.plc.chunk_samples))
    for off in range(start, stop, step):
        end = min(off + step, stop)
        await _expect_ok(ctx, "StreamWrite", *_stream_args(off, p[off:end], v[off:end]))


#: the largest ring the stream-ring clause fills to the brim (a bigger one is not filled)
STREAM_FILL_MAX = 100_000


async def stream_ring(ctx: Context) -> str:
    lim = await _stream_limits(ctx)
    await _reset(ctx)
    full = lim.capacity <= STREAM_FILL_MAX
    p, v = await _hold(ctx, lim.capacity + 1 if full else HOLD_SAMPLES)
    await _expect_ok(ctx, "BeginStream", _f64(ctx.cycle))
    await _expect_stream(ctx, PlcState.Receiving, StreamState.Filling, 0, "BeginStream")
    await _stream_fill(ctx, p, v, 0, 100)
    await _expect_stream(ctx, PlcState.Receiving, StreamState.Filling, 100, "a StreamWrite of 100 samples")
    await _expect_refused(ctx, "StreamWrite", {"BadOutOfRange"}, "an Index other than StreamWriteIndex",
                          *_stream_args(50, p[50:150], v[50:150]))
    await _expect_stream(ctx, PlcState.Receiving, StreamState.Filling, 100,
                         "a StreamWrite at the wrong index (refused without Fault)")
    if lim.low_water + 2 > 100:
        await _expect_refused(ctx, "Start", {"BadInvalidState"},
                              f"100 samples, fewer than StreamLowWater {lim.low_water} + 2")
        await _expect_stream(ctx, PlcState.Receiving, StreamState.Filling, 100,
                             "Start on too few samples (refused without Fault)")
    n = len(p) - 1 if full else len(p)
    await _stream_fill(ctx, p, v, 100, n)
    if full:
        await _expect_refused(ctx, "StreamWrite", {"BadOutOfRange"}, f"a full ring of {lim.capacity}",
                              *_stream_args(n, p[n:], v[n:]))
    await _expect_refused(ctx, "EndStream", {"BadOutOfRange"}, "a FinalCount other than the samples written",
                          _u32(n - 1))
    await _expect_ok(ctx, "EndStream", _u32(n))
    end = (await ctx.plc.stream_status()).end_index
    if end != n:
        raise ClauseFailed(f"StreamEndIndex {n} after EndStream", f"it is {end}")
    await _expect_refused(ctx, "StreamWrite", {"BadInvalidState"}, "the stream has ended",
                          *_stream_args(n, p[:1], v[:1]))
    await _expect_ok(ctx, "BeginStream", _f64(ctx.cycle))
    await _expect_refused(ctx, "StreamWrite", {"BadDataLost"}, "a wrong CRC-32",
                          *_stream_args(0, p[:10], v[:10], crc32_of(p[:10], v[:10]) ^ 1))
    await _expect_stream(ctx, PlcState.Fault, StreamState.Refused, 0, "a StreamWrite with a wrong CRC-32")
    await _reset(ctx)
    await _expect_stream(ctx, PlcState.Idle, StreamState.Off, 0, "Abort")
    return (f"ring of {lim.capacity} samples, low-water mark {lim.low_water}: {n} written in order"
            + (", full refused" if full else f" (not filled: more than {STREAM_FILL_MAX})")
            + "; wrong index, early Start, wrong count refused without Fault; a wrong CRC into Fault")


async def stream_underrun(ctx: Context) -> str:
    lim = await _stream_limits(ctx)
    joint = await _gated_motion(ctx)
    p, v = joint.m, joint.dm
    written = lim.low_water + 2 + 200
    if len(p) <= written + 1:
        raise _Skip(f"the motion ({len(p)} samples) is too short for a low-water mark of {lim.low_water}")
    await _reset(ctx)
    await _expect_ok(ctx, "BeginStream", _f64(ctx.cycle))
    await _stream_fill(ctx, p, v, 0, written)
    hb = _Heartbeat(ctx.plc)
    try:
        await _start(ctx, hb)
        bound = written * ctx.cycle * 1.5 + lim.stop_time * 1.5 + 1.0
        await _wait(ctx, {PlcState.Fault, PlcState.Done, PlcState.Stopped, PlcState.Idle}, bound)
    finally:
        await hb.stop()
    st = await ctx.plc.stream_status()
    if (st.state, st.stream_state) != (PlcState.Fault, StreamState.Underrun):
        raise ClauseFailed(f"Fault with StreamState Underrun within {bound:.1f} s of a stream of "
                           f"{written} samples with no end", f"the PLC is {st.state.name}, stream "
                           f"{st.stream_state.name} at sample {st.read_index}")
    if st.read_index >= written - 1 or not st.fault_text:
        raise ClauseFailed(f"stopped before the last sample written ({written - 1}), saying why",
                           f"stopped at sample {st.read_index}, FaultText {st.fault_text!r}")
    await _reset(ctx)
    return f"{written} samples of the {len(p)}-sample motion, no end: {st.fault_text}"


#: every clause, in the order they run
CLAUSES: tuple[Clause, ...] = (
    Clause("address-space", "Address space", address_space),
    Clause("types", "Address space: Variables, Methods", types),
    Clause("interface-version", "Interface version", interface_version),
    Clause("states", "States", states),
    Clause("upload-chunks-crc", "Data: Chunks, CRC-32", upload_chunks_crc),
    Clause("bad-chunk-refused", "Methods: refusals; States", bad_chunk_refused),
    Clause("partial-upload-not-startable", "States: Checks at Commit", partial_upload_not_startable),
    Clause("limit-refusal", "Checks at Commit", limit_refusal),
    Clause("execute-abort", "Execution, Stop, trace: Abort", execute_abort, motion=True),
    Clause("progress-rate", "Execution, Stop, trace: Running", progress_rate, motion=True),
    Clause("trace", "Execution, Stop, trace: Trace", trace, motion=True),
    Clause("heartbeat-watchdog", "Heartbeat and watchdog", heartbeat_watchdog, motion=True),
    Clause("stream-ring", "Streaming mode: Nodes, Rules", stream_ring),
    Clause("stream-underrun", "Streaming mode: Rules (underrun, feed hold)", stream_underrun, motion=True),
)
MOTION_CLAUSES = frozenset(c.name for c in CLAUSES if c.motion)


async def _abort_quietly(plc: PlcClient) -> None:
    try:
        await asyncio.wait_for(plc.abort(), timeout=5.0)
    except (TimeoutError, DeltaplanError):
        pass


async def run_clause(ctx: Context, clause: Clause) -> ClauseResult:
    """Run one clause; a failure or skip becomes its result, a lost PLC raises TransportError.
    Whatever happens (also cancellation), the PLC is aborted when the clause did not pass."""
    if clause.motion and not ctx.allow_motion:
        return ClauseResult(clause.name, clause.section, Verdict.SKIP, "needs --allow-motion")
    if clause.motion and (ctx.plan_motion is None or ctx.robot is None):
        return ClauseResult(clause.name, clause.section, Verdict.SKIP, "no motion planner given")
    ok = False
    try:
        detail = await clause.run(ctx)
        ok = True
        return ClauseResult(clause.name, clause.section, Verdict.PASS, detail)
    except ClauseFailed as exc:
        return ClauseResult(clause.name, clause.section, Verdict.FAIL, str(exc), exc.expected, exc.actual)
    except _Skip as exc:
        ok = True
        return ClauseResult(clause.name, clause.section, Verdict.SKIP, str(exc))
    except TransportError:
        raise
    except (PlcError, DeltaplanError) as exc:
        return ClauseResult(clause.name, clause.section, Verdict.FAIL, str(exc), "no error", str(exc))
    finally:
        if not ok:
            await _abort_quietly(ctx.plc)


async def run_suite(plc: PlcClient, *, cycle: float, allow_motion: bool = False,
                    plan_motion: MotionPlanner | None = None, robot: RobotConfig | None = None,
                    only: Sequence[str] | None = None) -> list[ClauseResult]:
    """Every clause (or those named in ``only``) against the connected ``plc``, in order.
    ``cycle`` [s]: the PLC's cycle when it publishes none.  The motion clauses need
    ``allow_motion``, ``plan_motion`` and the ``robot``.  Leaves the PLC Idle."""
    values = await plc.read_raw(["Cycle"])
    if "Cycle" in values and values["Cycle"][0] == "Good":
        cycle = float(values["Cycle"][1].Value)
    ctx = Context(plc, cycle, allow_motion, plan_motion, robot)
    out = []
    try:
        for clause in CLAUSES:
            if only is None or clause.name in only:
                out.append(await run_clause(ctx, clause))
    finally:
        await _abort_quietly(plc)
    return out
