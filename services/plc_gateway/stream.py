"""Streaming a trajectory into the PLC's ring buffer while the robot moves
(docs/plc-interface.md, "Streaming mode"; docs/gateway.md, "Streaming").

The source is a sequence of joint-trajectory windows (:class:`Window`: its first sample's index
in the stream and a :class:`~shared.joint_trajectory.JointTrajectory` of its samples);
``None`` from the source means "no window ready yet, ask again".  Until the windowed planner
produces them, :func:`windows_of` cuts a whole planned trajectory into windows.

:func:`stream_to_plc` runs one stream: BeginStream; every window through the gate
(:func:`window_problem`: the batch gate on the window with the previous window's last three
samples in front, so the steps across the boundary are checked too) before its StreamWrite;
Start once the ring holds the low-water mark plus a lead (or the whole stream); then, every
``period``, a Heartbeat, one status read and as many windows as the ring has room for (and,
given a ``wake`` event, each window as it arrives between those steps), until EndStream and
Done.  A window the gate refuses is never written: before Start the PLC is
aborted (nothing moved); while moving the gateway calls Stop, which on a stream is the PLC's
feed hold along the buffered path, and raises :class:`StreamRefused` once the robot is at rest.
"""
from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np

from shared.config import RobotConfig
from shared.errors import DeltaplanError, TransportError
from shared.joint_trajectory import JointTrajectory
from shared.plc_interface import HEARTBEAT_PERIOD, MOVING, PlcState, StreamState
from shared.run_state import ErrorCode

from services.plc_gateway.client import PlcClient, PlcRefusedError, StreamLimits, StreamStatus
from services.plc_gateway.gate import START_TOLERANCE, GateError, start_problem, trajectory_problem

#: samples of the previous window the gate sees in front of a window (the jerk's stencil)
OVERLAP = 3
#: the sample arrays of a JointTrajectory (each sliced alike)
_ARRAYS = ("t", "segment", "q", "dq", "ddq", "dddq", "m", "dm", "e")
#: default window length [samples] (0.25 s at 1 ms)
WINDOW_SAMPLES = 250


@dataclass(frozen=True)
class Window:
    """Samples ``offset .. offset + len(joint.t) - 1`` of a stream."""

    offset: int
    joint: JointTrajectory

    @property
    def samples(self) -> int:
        return int(np.shape(self.joint.t)[0])


def slice_joint(joint: JointTrajectory, start: int, stop: int) -> JointTrajectory:
    """Samples ``start .. stop - 1`` of ``joint`` (every array column sliced alike)."""
    arrays: dict[str, Any] = {name: np.ascontiguousarray(getattr(joint, name)[start:stop])
                              for name in _ARRAYS}
    return replace(joint, **arrays)


def windows_of(joint: JointTrajectory, samples: int = WINDOW_SAMPLES) -> Iterator[Window]:
    """A whole planned trajectory as consecutive windows of ``samples`` (the last shorter)."""
    if samples < 1:
        raise ValueError(f"a window needs at least 1 sample, got {samples!r}")
    n = int(np.shape(joint.t)[0])
    for offset in range(0, n, samples):
        yield Window(offset, slice_joint(joint, offset, min(offset + samples, n)))


def _concat(a: JointTrajectory, b: JointTrajectory) -> JointTrajectory:
    arrays: dict[str, Any] = {name: np.concatenate([getattr(a, name), getattr(b, name)])
                              for name in _ARRAYS}
    return replace(a, **arrays)


def window_problem(window: Window, previous: JointTrajectory | None, robot: RobotConfig,
                   cycle: float) -> GateError | None:
    """The gate (services/plc_gateway/gate.py, checks 1-6) on ``window`` with the last
    :data:`OVERLAP` samples of ``previous`` in front of it; the first refusal or None.  Its
    ``first`` / ``last`` are the samples' indices in the stream, ``context["counted_from"]``
    the stream sample the gate's own text counts from."""
    head = 0
    joint = window.joint
    if previous is not None and np.shape(previous.t)[0]:
        tail = slice_joint(previous, max(np.shape(previous.t)[0] - OVERLAP, 0), np.shape(previous.t)[0])
        head = int(np.shape(tail.t)[0])
        joint = _concat(tail, joint)
    problem = trajectory_problem(joint, robot, cycle)
    if problem is not None:
        shift = window.offset - head
        problem.first += shift
        problem.last += shift
        problem.sample = problem.first
        problem.context.update(sample=problem.first, last=problem.last, counted_from=shift)
    return problem


class StreamRefused(DeltaplanError):
    """A window failed the gate: it never reached the PLC.  ``code`` is the gate's
    (``limits``, ``inconsistent``, ``start``); the message names the window and the sample."""

    exit_code = 3

    def __init__(self, code: str, message: str, **context: object) -> None:
        super().__init__(message, **context)
        self.code = code


class SourceRefused(StreamRefused):
    """The source itself refused its next window (the windowed planner's WindowError, a
    PointError...): nothing of it reached the PLC, which was stopped as for a gate refusal.
    Keeps the source error's ``exit_code``; ``cause`` is that error."""

    def __init__(self, cause: DeltaplanError, where: str) -> None:
        super().__init__(str(cause.code), f"{cause}{where}",
                         **cause.context)
        self.cause = cause
        self.exit_code = cause.exit_code


def refusal(problem: GateError, window: Window, where: str = "") -> StreamRefused:
    """The :class:`StreamRefused` of ``window`` refused by the gate (``problem``, of
    :func:`window_problem` or the first-sample rule); ``where`` what became of the PLC."""
    return StreamRefused(problem.code, f"stream window at samples {window.offset}.."
                                       f"{window.offset + window.samples - 1} refused by the "
                                       f"gate at stream sample {problem.first}: {problem} (the "
                                       f"gate counts from stream sample "
                                       f"{problem.context.get('counted_from', 0)}){where}",
                         window=window.offset, sample=problem.first)


async def first_sample_problem(plc: PlcClient, window: Window, robot: RobotConfig,
                               options: StreamOptions | None = None) -> GateError | None:
    """The batch rule for the stream's first sample (skipped when the PLC moves to the start):
    read-only, nothing written to the PLC."""
    return await _first_sample_rule(plc, window, robot, options or StreamOptions())


@dataclass(frozen=True)
class StreamOptions:
    """period: the feeder's loop (a Heartbeat, a status read, the writes) [s].  lead: samples
    beyond the low-water mark written before Start (the ring's margin while the feeder keeps
    up).  stall_timeout: a moving PLC whose read index stays put this long fails the run [s].
    start_tolerance: the first-sample rule [machine units]."""

    period: float = HEARTBEAT_PERIOD
    lead: int = 2 * WINDOW_SAMPLES
    stall_timeout: float = 5.0
    start_tolerance: float = START_TOLERANCE
    #: keep every status read's fill in ``StreamReport.fill`` (False: only the least, for a
    #: run of any length in bounded memory)
    keep_fill: bool = True


@dataclass
class StreamReport:
    """How a stream went: samples and windows written, seconds from the call to the accepted
    Start (``first_motion_s``) and to the end (``seconds``), the ring's fill over the run
    (``fill``: (seconds since Start, samples ahead of the commanded one) per status read), and
    the final status; ``least_ahead`` the fewest samples ahead over those reads (None before
    one), kept also when ``StreamOptions.keep_fill`` is False."""

    samples: int = 0
    windows: int = 0
    first_motion_s: float = float("nan")
    seconds: float = float("nan")
    fill: list[tuple[float, int]] = field(default_factory=list)
    final: StreamStatus | None = None
    least_ahead: int | None = None

    @property
    def min_ahead(self) -> int:
        """The fewest samples the ring held ahead while running before the end was written."""
        return 0 if self.least_ahead is None else self.least_ahead

    def note(self, seconds: float, ahead: int, keep: bool = True) -> None:
        """One status read's fill: ``ahead`` samples, ``seconds`` after Start (kept in
        ``fill`` when ``keep``)."""
        if keep:
            self.fill.append((seconds, ahead))
        if self.least_ahead is None or ahead < self.least_ahead:
            self.least_ahead = ahead


StatusCallback = Callable[[StreamStatus], object]


async def stream_to_plc(plc: PlcClient, source: Iterable[Window | None], robot: RobotConfig,
                        cycle: float, *, options: StreamOptions | None = None,
                        beat: Callable[[], Awaitable[object]] | None = None,
                        on_status: StatusCallback | None = None,
                        wake: asyncio.Event | None = None) -> StreamReport:
    """Stream the windows of ``source`` to ``plc`` and supervise the motion to its end.

    ``beat``: writes a new Heartbeat (default: a counter of this call's own).  ``on_status``:
    called with every status read while the robot moves (progress).  ``wake``: set when the
    source has a new window (e.g. by the bus adapter on the loop); the feeder then writes it at
    once, between its period's steps, with the room of the last status read (the read index only
    grows, so that room is never too much), instead of at its next step.  Returns the
    :class:`StreamReport` when the PLC is no longer moving (Done, or Stopped / Fault with the
    reason in ``report.final``); raises :class:`StreamRefused` for a window the gate refuses
    or one that does not follow the last (after the controlled stop), ``PlcError`` for a PLC
    without streaming, ``TransportError`` for a stall or a lost PLC.  Whatever ends the feeding
    while the robot moves, the PLC's own feed hold stops it at the low-water mark."""
    t_begin = time.monotonic()
    opt = options or StreamOptions()
    counter = [int(time.time_ns() // 1000) & 0xFFFFFFFF]

    async def own_beat() -> None:
        counter[0] = (counter[0] + 1) & 0xFFFFFFFF
        await plc.heartbeat(counter[0])

    beats = {"at": 0.0}

    async def heartbeat() -> None:
        beats["at"] = time.monotonic()
        await (beat or own_beat)()

    limits: StreamLimits = await plc.stream_limits()
    report = StreamReport()
    windows = iter(source)
    exhausted = False
    pending: Window | None = None
    previous: JointTrajectory | None = None
    written = 0
    moving = False
    closed = False          # the PLC takes no more samples

    async def halt() -> str:
        return await _halt(plc, moving, heartbeat, opt)

    async def refuse(problem: GateError, window: Window) -> None:
        raise refusal(problem, window, await halt())

    async def feed(room: int, until: int | None = None) -> None:
        """Gate and write windows while they fit into ``room`` samples (and, given ``until``,
        until that many are written)."""
        nonlocal exhausted, pending, previous, written, closed
        while not exhausted and not closed and (until is None or written < until):
            if pending is None:
                try:
                    pending = next(windows)
                except StopIteration:
                    exhausted = True
                    await plc.end_stream(written)
                    return
                except DeltaplanError as exc:     # the source refused its next window (a limit)
                    where = await halt()
                    raise SourceRefused(exc, where) from exc
                if pending is None:
                    return                       # nothing ready yet
                if pending.offset != written:
                    where = await halt()
                    raise StreamRefused(ErrorCode.INCONSISTENT, f"stream window at {pending.offset} "
                                        f"does not follow sample {written - 1}{where}")
            if pending.samples > room:
                return
            if time.monotonic() - beats["at"] >= opt.period:
                await heartbeat()                # many windows in a row: keep the watchdog fed
            problem = (await _first_sample_rule(plc, pending, robot, opt) if written == 0
                       else None) or window_problem(pending, previous, robot, cycle)
            if problem is not None:
                await refuse(problem, pending)
            try:
                written = await plc.stream_write(written, pending.joint.m, pending.joint.dm)
            except PlcRefusedError:
                st = await plc.stream_status()
                if st.stream_state in (StreamState.Filling, StreamState.Streaming):
                    if moving:                   # a refusal the feeder did not expect: the
                        await plc.stop()         # robot does not go on unfed (the feed hold)
                    raise
                closed = True                    # the PLC stopped taking samples (a hold began
                return                           # after the last status read): supervise it
            room -= pending.samples
            previous, pending = pending.joint, None
            report.windows += 1
            report.samples = written

    async def feed_behind(read: int) -> None:
        """Feed the room left with the PLC at stream sample ``read``."""
        await feed(limits.capacity - (written - read))

    await plc.begin_stream(cycle)
    start_at = limits.low_water + 2 + opt.lead        # samples in the ring before Start
    while not exhausted and written < start_at:
        before = written
        await feed(limits.capacity - written, start_at)
        if written == before and not exhausted:
            if pending is not None:
                break                            # the ring is full (a lead beyond its capacity)
            await _pause(opt.period, wake)       # the source has nothing ready yet
    if not exhausted and written <= limits.low_water + 1:
        await plc.abort()
        raise StreamRefused(ErrorCode.PLC_STATE, f"the PLC's ring of {limits.capacity} samples cannot "
                            f"hold its low-water mark {limits.low_water} and the next window")
    await heartbeat()                             # arms the PLC's watchdog for this run
    await plc.start()
    moving = True
    t0 = time.monotonic()
    report.first_motion_s = t0 - t_begin
    last_index, last_move = -1, t0
    try:
        while True:
            await heartbeat()
            st = await plc.stream_status()
            now = time.monotonic()
            if on_status is not None:
                on_status(st)
            if st.state not in MOVING:
                report.final = st
                break
            if st.end_index == 0:
                report.note(now - t0, st.ahead, opt.keep_fill)
            if st.read_index != last_index:
                last_index, last_move = st.read_index, now
            elif now - last_move > opt.stall_timeout:
                raise TransportError(f"PLC {plc.endpoint} stalled: stream sample {st.read_index} for "
                                     f"{opt.stall_timeout:g} s while {st.state.name}")
            await _step(now + opt.period, wake, partial(feed_behind, st.read_index),
                        st.state == PlcState.Running and st.stream_state == StreamState.Streaming)
    finally:
        report.seconds = time.monotonic() - t_begin
    return report


async def _pause(seconds: float, wake: asyncio.Event | None) -> bool:
    """Sleep ``seconds`` or until ``wake`` is set (then cleared, before the caller looks at the
    source: a window arriving meanwhile sets it again); whether it was woken."""
    if wake is None or seconds <= 0:
        await asyncio.sleep(max(seconds, 0.0))
        return False
    if not wake.is_set():
        try:
            await asyncio.wait_for(wake.wait(), seconds)
        except TimeoutError:
            return False
    wake.clear()
    return True


async def _step(until: float, wake: asyncio.Event | None, feed: Callable[[], Awaitable[None]],
                feeding: bool) -> None:
    """The rest of the feeder's step after its status read, until ``until`` [monotonic s]:
    when ``feeding`` (the PLC runs a stream), ``feed`` now and each time ``wake`` is set (the
    windows as they come, with the room of that status read); else only the wait."""
    if feeding:
        await feed()
    while await _pause(until - time.monotonic(), wake):
        if feeding:
            await feed()


async def _halt(plc: PlcClient, moving: bool, heartbeat: Callable[[], Awaitable[None]],
                opt: StreamOptions) -> str:
    """Stop what was streamed: the feed hold when moving (waited for), else Abort; what became
    of the robot, for the refusal's text."""
    if moving:
        await plc.stop()
        st = await _wait_still(plc, heartbeat, opt)
        return f"; the robot stopped along the path at sample {st.read_index}"
    await plc.abort()
    return "; nothing was started"


async def _first_sample_rule(plc: PlcClient, window: Window, robot: RobotConfig,
                             opt: StreamOptions) -> GateError | None:
    """The batch rule for the stream's first sample (skipped when the PLC moves to the start)."""
    if await plc.moves_to_start():
        return None
    return start_problem(window.joint.m[0], await plc.actual_positions(), robot, opt.start_tolerance)


async def controlled_stop(plc: PlcClient, beat: Callable[[], Awaitable[object]] | None = None,
                          options: StreamOptions | None = None) -> tuple[str, StreamStatus]:
    """Stop a stream from outside :func:`stream_to_plc` (its task cancelled, e.g. Ctrl-C): a
    moving PLC gets Stop (on a stream the feed hold along the buffered path), waited for with a
    Heartbeat every period; a stream still filling, Abort (nothing moved).  Returns what was
    done ("stopped" / "aborted" / "idle") and the final status."""
    opt = options or StreamOptions()
    counter = [int(time.time_ns() // 1000 + 7) & 0xFFFFFFFF]

    async def heartbeat() -> None:
        if beat is not None:
            await beat()
            return
        counter[0] = (counter[0] + 1) & 0xFFFFFFFF
        await plc.heartbeat(counter[0])

    st = await plc.stream_status()
    if st.state in MOVING:
        await plc.stop()
        return "stopped", await _wait_still(plc, heartbeat, opt)
    if st.stream_state == StreamState.Filling:
        await plc.abort()
        return "aborted", await plc.stream_status()
    return "idle", st


async def _wait_still(plc: PlcClient, heartbeat: Callable[[], Awaitable[None]], opt: StreamOptions,
                      timeout: float = 10.0) -> StreamStatus:
    """A Heartbeat and a status read every period until the PLC no longer moves."""
    deadline = time.monotonic() + timeout
    while True:
        await heartbeat()
        st = await plc.stream_status()
        if st.state not in MOVING:
            return st
        if time.monotonic() > deadline:
            raise TransportError(f"PLC {plc.endpoint} still {st.state.name} {timeout:g} s after Stop")
        await asyncio.sleep(opt.period)
