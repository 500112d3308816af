"""The PLC gateway as a service: the bus on one side, the PLC (OPC UA) on the other.

Subscriptions (robot ``<robot>``, any run):

* ``.../run/*/joint`` and ``.../run/*/report``: kept in a bounded per-run cache
  (:class:`~services.plc_gateway.cache.RunCache`);
* ``.../run/*/upload``: re-check the run (:func:`~services.plc_gateway.cache.plan_problem`: a
  report with violations, or no joint trajectory, is never uploaded), upload ``joint.m`` /
  ``joint.dm`` with ``Status uploading`` + progress fraction, commit, ``Status uploaded``;
* ``.../run/*/execute``: Start, live :class:`~shared.messages.Progress` on
  ``deltaplan/<robot>/progress`` at ``progress_rate`` (100 Hz default), ``Status executing``
  (10 Hz), then the PLC's trace as a :class:`~shared.messages.Trace` and the
  :class:`~shared.messages.Deviation` of actual from planned TCP, then ``Status done``;
* ``.../run/*/abort``: the PLC's Abort (immediate stop), trace and deviation of the part
  executed, ``Status aborted``.

Refusals and failures publish an :class:`~shared.messages.Error` and then ``Status failed`` on
the run (the detail is the same line); a refusal of a command for a run that went to the PLC
already (``already_executed``) is an Error only, naming the command, since the run has ended.
Trace and Deviation both go to ``.../run/<run>/trace`` (the key space has no ``deviation``
kind); a queryable on that key answers ``get`` with the
cached Trace and Deviation of a run (``deltaplan trace --endpoint``).

One asyncio event loop in a thread owns the :class:`PlcClient` (not safe for concurrent use),
so PLC calls never overlap: one job (upload, execute or abort) at a time; a second command
while one runs is refused (``busy``), except Abort, which cancels the job of its run first.
Zenoh callbacks only hand the raw sample to the loop.  Upload and Execute commands older than
``command_max_age`` (their envelope stamp) are refused.  A run goes to the PLC once: an Upload
or Execute of a run already executed or aborted is refused (``already_executed``), whoever sends
it and however fresh its stamp; the memory of those runs survives a restart
(:mod:`~services.plc_gateway.executed`: a bounded file, fsynced before the PLC is started).

The parts: which command is taken in which state and what is refused with which code is the
pure run state machine :mod:`~services.plc_gateway.run_machine` (a table, no bus, no PLC); the
PLC link is :class:`~services.plc_gateway.client.PlcClient`; the bus output is
:class:`~services.plc_gateway.publisher.RunPublisher`.  :class:`Gateway` joins them: it hands
each command to the machine and runs the job the machine starts.
"""
from __future__ import annotations

import asyncio
import logging
import os
import socket
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared import bus, keys
from shared.codec import DecodeError, NonFiniteError
from shared.config import RobotConfig
from shared.envelope import Message
from shared.errors import DeltaplanError, TransportError
from shared.joint_trajectory import JointTrajectory
from shared.machine import from_machine
from shared.messages import Abort, Alive, Deviation, Error, Execute, Progress, RingFill, Trace, Upload
from shared.plc_interface import HEARTBEAT_PERIOD, MOVING, STARTABLE, PlcState
from shared.registry import decode_on_key
from shared.report import Report
from shared.run_state import ErrorCode, RunState
from shared.service import package_version, serve_until_stopped, watch_parent
from shared.stream_messages import JointWindow

from services.plc_gateway.bus_stream import BusStreams
from services.plc_gateway.cache import RunCache, RunEntry, plan_problem
from services.plc_gateway.client import ClientConfig, PlcClient, StreamLimits, StreamStatus, UploadReport
from services.plc_gateway.deviation import TraceParts, actual_motion, deviation, tcp_of
from services.plc_gateway.executed import Done, ExecutedRuns, ExecutedStoreError
from services.plc_gateway.gate import START_TOLERANCE, GateScratch, start_problem
from services.plc_gateway.publisher import RunPublisher
from services.plc_gateway.run_machine import IDLE, JOB_OF, Command, Decision, Job, Verdict, decide, malformed
from services.plc_gateway.stream import (
    WINDOW_SAMPLES,
    StreamOptions,
    StreamRefused,
    StreamReport,
    stream_to_plc,
    windows_of,
)

log = logging.getLogger("plc_gateway")

NAME = "plc_gateway"
INPUT_KINDS = ("joint", "report", "upload", "execute", "abort", "joint_window", "error")
#: why a streamed run has no deviation (its program is not held: bounded memory)
NO_STREAM_DEVIATION = "a run streamed from the bus is not held whole"
#: a run streamed from the bus has its trace read in parts while it runs: a part every this
#: many seconds [s], of at most TRACE_PART records (the gateway holds one part at a time)
TRACE_PERIOD = 0.5
TRACE_PART = 20_000
#: the most an alive query waits for its read of the PLC's state [s] (``Gateway.plc_link``)
LINK_READ_S = 0.5
_TYPES: dict[str, type[Message]] = {"joint": JointTrajectory, "report": Report, "upload": Upload,
                                    "execute": Execute, "abort": Abort, "joint_window": JointWindow,
                                    "error": Error}


@dataclass(frozen=True)
class GatewayOptions:
    """progress_rate: Progress messages per second while executing [Hz].  status_period: seconds
    between ``Status executing`` updates.  plan_wait: how long an upload waits for the run's
    joint trajectory and report to arrive [s].  stall_timeout: a Running PLC whose CurrentIndex
    does not move for this long is reported failed [s].  command_max_age: Upload / Execute
    commands stamped longer ago than this are refused [s] (0 = no check).  stop_timeout: time
    for the controlled stop when the gateway shuts down during an execution [s].
    start_tolerance: the first-sample rule's largest |first sample - actual position| per
    axis [machine units].  heartbeat_period: how often a new Heartbeat goes to the PLC while
    a run executes [s] (the PLC's watchdog stops the motion when they stop).  stream: run
    in the PLC's streaming mode (services/plc_gateway/stream.py): Upload checks and stages the
    run, Execute streams it in windows of ``stream_window`` samples into the PLC's ring."""

    progress_rate: float = 100.0
    status_period: float = 0.1
    plan_wait: float = 2.0
    stall_timeout: float = 5.0
    command_max_age: float = 60.0
    stop_timeout: float = 3.0
    start_tolerance: float = START_TOLERANCE
    heartbeat_period: float = HEARTBEAT_PERIOD
    stream: bool = False
    stream_window: int = WINDOW_SAMPLES
    bus_stream_lead: int = 0

    def __post_init__(self) -> None:
        if not self.progress_rate > 0:
            raise ValueError(f"progress rate must be positive, got {self.progress_rate!r}")
        if not self.heartbeat_period > 0 or not self.start_tolerance >= 0:
            raise ValueError(f"heartbeat period must be positive and start tolerance not negative, "
                             f"got {self.heartbeat_period!r}, {self.start_tolerance!r}")
        if self.stream_window < 1:
            raise ValueError(f"a stream window needs at least 1 sample, got {self.stream_window!r}")


class GatewayRefusal(DeltaplanError):
    """The gateway refuses a command (``code`` says why: ``limits``, ``no_plan``, ``busy``...)."""

    exit_code = 3

    def __init__(self, code: str, message: str, **context: Any) -> None:
        super().__init__(message, **context)
        self.code = code


class PlcFault(DeltaplanError):
    """The PLC went to Fault while executing; the message is its FaultText."""

    exit_code = 4
    code = ErrorCode.PLC_FAULT


class PlcConnectionLost(DeltaplanError):
    """The connection to the PLC was lost during an execution and the run did not go on:
    ``plc_restarted`` (the PLC came back as a new server: new StartTime, or its index went
    back) or ``plc_connection_lost`` (the same server, stopped while unobserved).  Either way
    the run's outcome is unknown: it is reported failed, never done or aborted."""

    exit_code = 4

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class _Traced(Exception):
    """Internal: the trace went out in parts as the run went (a streamed run's); the note."""


class _NoTrace(Exception):
    """Internal: the trace is deliberately not read."""


@dataclass
class Loaded:
    """The trajectory on the PLC: run, what was uploaded and how (``upload`` None: staged for
    streaming, nothing on the PLC yet)."""

    run: str
    joint: JointTrajectory
    report: Report
    upload: UploadReport | None


class Gateway:
    """The service.  :meth:`run` serves until ``stop``; everything else runs on its loop."""

    def __init__(self, robot: RobotConfig, plc: ClientConfig, *, endpoint: str | None = None,
                 options: GatewayOptions | None = None, cache: RunCache | None = None,
                 version: str | None = None, executed: ExecutedRuns | None = None) -> None:
        self.robot = robot
        self.plc_config = plc
        self._started_ns = time.time_ns()
        #: the PLC's state name as last read for ``Alive.link`` and when [monotonic s]
        self._link_state: tuple[str, float | None] = ("unknown", None)
        self.endpoint = bus.resolve_endpoint(endpoint)
        self.options = options or GatewayOptions()
        self.cache = cache or RunCache()
        # runs that went to the PLC for good (None: in memory only; __main__ gives the file)
        self.executed = executed if executed is not None else ExecutedRuns(None)
        self.version = version or package_version()
        self.plc: PlcClient | None = None
        self.session: Any = None
        self.out = RunPublisher(robot.name, NAME)   # the bus output (its session: run)
        self.loop: asyncio.AbstractEventLoop | None = None
        self._job: asyncio.Task | None = None
        self._job_run = ""
        self._job_kind = ""
        self._connect_task: asyncio.Task | None = None
        self.loaded: Loaded | None = None
        self.bad_messages = 0
        self.jobs_done = 0
        # the last Heartbeat value written (new values only, mod 2^32); a restarted gateway starts
        # elsewhere, so its first value is new to the PLC, which counts only changes
        self._beat = (time.time_ns() // 1000) & 0xFFFFFFFF
        self._beat_at = 0.0  # time.monotonic() of the last Heartbeat written
        self._gate_work: GateScratch | None = None   # the gate's scratch, kept from run to run
        #: the streamed runs' joint windows as they come (docs/streaming.md)
        self.streams = BusStreams()

    # ================================================================== bus input

    def _on_raw(self, key: str, payload: bytes, _recv_ns: int) -> None:
        """Zenoh callback thread: hand over to the loop."""
        loop = self.loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self.dispatch, key, payload)

    def dispatch(self, key: str, payload: bytes) -> None:
        """One sample (on the loop).  Never raises: a bad message costs a log line (and, for a
        command, an Error and Status failed on its run)."""
        try:
            self._dispatch(key, payload)
        except Exception:  # noqa: BLE001 - nothing on the bus may take the gateway down
            self.bad_messages += 1
            log.error("%s: unexpected failure:\n%s", key, traceback.format_exc().rstrip())

    def _dispatch(self, key: str, payload: bytes) -> None:
        parsed = keys.try_parse_key(key)
        if parsed is None or parsed.run is None or parsed.kind not in _TYPES:
            log.warning("%s: ignored: not a run key the gateway takes", key)
            return
        if parsed.robot != self.robot.name:
            return
        run, kind = parsed.run, parsed.kind
        if kind == "error" and not self.streams.has(run):
            return                               # the planning errors of runs not streaming here
        try:
            msg = decode_on_key(payload, key, parsed.robot, run, kind, _TYPES[kind])
        except DecodeError as exc:
            self.bad_messages += 1
            log.warning("%s: bad message (%d bytes): %s", key, len(payload), exc)
            if kind == "joint":
                self.cache.update(run, joint_problem=str(exc))
            elif kind in ("joint_window", "error"):
                self.streams.problem(run, f"a bad {kind} message: {exc}")
            elif kind == "report":
                self.cache.update(run, report_problem=str(exc))
            else:
                self._refuse(run, malformed(kind, run, self._current(), str(exc)))
            return
        if kind == "joint":
            try:
                self.cache.put_joint(run, msg)  # type: ignore[arg-type]  # a JointTrajectory: _TYPES["joint"]
            except Exception as exc:  # noqa: BLE001
                self.cache.update(run, joint_problem=f"{type(exc).__name__}: {exc}")
        elif kind == "report":
            try:
                self.cache.put_report(run, msg)  # type: ignore[arg-type]  # a Report: _TYPES["report"]
            except Exception as exc:  # noqa: BLE001 - whatever the cache refuses
                self.cache.update(run, report_problem=f"{type(exc).__name__}: {exc}")
        elif kind == "joint_window":
            self.streams.put(run, msg)  # type: ignore[arg-type]  # a JointWindow: _TYPES
        elif kind == "error":
            if getattr(msg, "source", "") != NAME:
                self.streams.error(run, msg)  # type: ignore[arg-type]  # an Error: _TYPES
        elif kind == "abort":
            self._start_abort(run, getattr(msg, "reason", "") or "abort command")
        else:
            self._start_job(run, kind, msg)

    # ================================================================== jobs

    def _busy(self) -> bool:
        return self._job is not None and not self._job.done()

    def _current(self) -> Job:
        """The job in progress, as the run machine sees it."""
        if not self._busy():
            return IDLE
        return Job(JOB_OF[Command(self._job_kind)], self._job_run)

    def _refuse(self, run: str, decision: Decision) -> None:
        assert decision.code is not None  # a refusal has a code
        self.out.fail(run, GatewayRefusal(decision.code, decision.message, **decision.context),
                      status=decision.status)

    def _start_job(self, run: str, kind: str, msg: Message) -> None:
        command = Command(kind)
        decision = decide(command, run, self._current(), executed=self.executed.get(run),
                          age=(time.time_ns() - int(msg.stamp_ns)) / 1e9,
                          max_age=self.options.command_max_age, stamp_ns=int(msg.stamp_ns))
        if decision.verdict is Verdict.IGNORE:
            log.info("%s", decision.message)
        elif decision.verdict is Verdict.REFUSE:
            self._refuse(run, decision)
        else:
            coro = self._upload(run) if command is Command.UPLOAD else self._execute(run)
            self._set_job(run, kind, coro)

    def _set_job(self, run: str, kind: str, coro) -> None:
        assert self.loop is not None
        self._job = self.loop.create_task(self._guard(run, kind, coro), name=f"{kind} {run}")
        self._job_run, self._job_kind = run, kind

    async def _guard(self, run: str, kind: str, coro) -> None:
        try:
            await coro
            self.jobs_done += 1
        except asyncio.CancelledError:
            raise  # aborted: the abort job reports
        except DeltaplanError as exc:
            self.out.fail(run, exc)
        except Exception as exc:  # noqa: BLE001
            log.error("run %s: %s failed:\n%s", run, kind, traceback.format_exc().rstrip())
            self.out.fail(run, exc)

    async def _client(self) -> PlcClient:
        if self._connect_task is not None and not self._connect_task.done():
            await asyncio.wait({self._connect_task})
        assert self.plc is not None
        return self.plc

    async def _connect_early(self) -> None:
        assert self.plc is not None  # made just before this task
        try:
            await self.plc.connect()
            log.info("connected to the PLC at %s (%s)", self.plc_config.endpoint,
                     "insecure" if self.plc_config.security is None else "Basic256Sha256 SignAndEncrypt")
        except DeltaplanError as exc:
            log.warning("PLC not reachable yet (%s); connecting again on the first command", exc)

    # ------------------------------------------------------------------ upload

    async def _wait_for_plan(self, run: str) -> RunEntry | None:
        deadline = time.monotonic() + self.options.plan_wait
        while True:
            entry = self.cache.get(run)
            have_joint = entry is not None and (entry.joint is not None or entry.joint_problem)
            have_report = entry is not None and (entry.report is not None or entry.report_problem)
            if (have_joint and have_report) or time.monotonic() >= deadline:
                return entry
            await asyncio.sleep(0.02)

    async def _upload(self, run: str) -> None:
        entry = await self._wait_for_plan(run)
        n = 0 if entry is None or entry.joint is None else len(np.asarray(entry.joint.t))
        self._gate_work = GateScratch.at_least(self._gate_work, n)
        problem = plan_problem(entry, self.robot, self._gate_work)
        if problem is not None:
            code, text = problem
            raise GatewayRefusal(code, f"run {run} not uploaded: {text}")
        assert entry is not None and entry.joint is not None and entry.report is not None
        joint, report = entry.joint, entry.report
        plc = await self._client()
        await self._check_start(plc, run, joint.m[0], "uploaded")
        if self.loaded is not None:
            self.cache.unpin(self.loaded.run)
            self.loaded = None          # the PLC buffer is about to be overwritten
        n = int(joint.t.shape[0])
        if self.options.stream:
            ring = await plc.stream_limits()    # a PLC without streaming: PlcError, failed
            self.loaded = Loaded(run, joint, report, None)
            self.cache.pin(run)
            self.out.status(run, RunState.UPLOADED,
                            f"{n} samples staged for streaming in windows of "
                            f"{self.options.stream_window} (the PLC's ring: {ring.capacity} samples, "
                            f"low-water mark {ring.low_water}); nothing written to the PLC yet", 1.0)
            return
        self.out.status(run, RunState.UPLOADING, f"{n} samples ({n * 80 / 1e6:.2f} MB) to "
                                       f"{self.plc_config.endpoint}", 0.0)
        track = {"begun": False, "attempt": 1, "done": 0, "last": 0.0}

        def progress(done: int, total: int) -> None:
            if done == 0 and track["begun"]:
                track["attempt"] += 1
                lost_at = track["done"]
                log.warning("run %s: connection to the PLC lost at %d of %d samples; uploading "
                            "again from the start (attempt %d)", run, lost_at, total, track["attempt"])
                self.out.status(run, RunState.UPLOADING,
                             f"connection to the PLC lost at {lost_at} of {total} samples; "
                             f"reconnected, uploading again from the start (attempt "
                             f"{track['attempt']})", 0.0)
            track["begun"] = True
            track["done"] = done
            now = time.monotonic()
            if done == total or done == 0 or now - track["last"] >= 0.05:
                track["last"] = now
                self.out.status(run, RunState.UPLOADING, f"{done} of {total} samples", done / total)

        up = await plc.upload(joint.m, joint.dm, report.cycle, progress=progress)
        self.loaded = Loaded(run, joint, report, up)
        self.cache.pin(run)
        again = (f"; connection lost and recovered: {up.attempts} attempts"
                 if up.attempts > 1 else "")
        self.out.status(run, RunState.UPLOADED,
                     f"{up.samples} samples, {up.payload_bytes / 1e6:.2f} MB in "
                     f"{up.seconds * 1000:.0f} ms ({up.mb_per_s:.1f} MB/s), {up.chunks} chunks, "
                     f"CRC-32 0x{up.crc32:08X}{again}", 1.0)

    async def _check_start(self, plc: PlcClient, run: str, first: np.ndarray, verb: str,
                           actual: np.ndarray | None = None) -> None:
        """The first-sample rule: refuse (``start``) a trajectory whose first sample is not
        where the robot is, unless the PLC moves to the start itself (``MovesToStart``)."""
        if await plc.moves_to_start():
            return
        if actual is None:
            actual = await plc.actual_positions()
        problem = start_problem(first, actual, self.robot, self.options.start_tolerance)
        if problem is not None:
            raise GatewayRefusal(problem.code, f"run {run} not {verb}: {problem}")

    async def _heartbeat(self, plc: PlcClient, *, retry: bool = True) -> None:
        self._beat = (self._beat + 1) & 0xFFFFFFFF
        self._beat_at = time.monotonic()
        await plc.heartbeat(self._beat, retry=retry)

    async def _keep_beating(self, plc: PlcClient) -> None:
        """While a run executes: a new Heartbeat whenever the supervision loop has not written
        one for a heartbeat period -- a status read that takes long on a loaded PLC or network
        does not starve the PLC's watchdog.  A failed write is left to the loop, which reads
        the PLC's status next and handles a lost link."""
        period = self.options.heartbeat_period
        while True:
            await asyncio.sleep(period / 2)
            if time.monotonic() - self._beat_at >= period and plc.connected:
                try:
                    await self._heartbeat(plc, retry=False)
                except asyncio.CancelledError:
                    raise
                except Exception as exc:  # noqa: BLE001 - the loop sees the link's state itself
                    log.debug("heartbeat write failed: %s", exc)

    # ------------------------------------------------------------------ execute

    async def _execute(self, run: str) -> None:
        lp = self.loaded
        if (lp is None or lp.run != run) and await self._wait_for_stream(run):
            await self._execute_bus_stream(run)
            return
        if lp is None or lp.run != run:
            held = f" (the PLC holds run {lp.run})" if lp is not None else ""
            raise GatewayRefusal(ErrorCode.NOT_LOADED, f"run {run} is not loaded on the PLC{held}; "
                                               f"upload it first")
        if lp.upload is None:
            await self._execute_stream(run, lp)
            return
        plc = await self._client()
        st = await plc.status()
        if st.state not in STARTABLE:
            why = f": {st.fault_text}" if st.state == PlcState.Fault and st.fault_text else ""
            self.cache.unpin(run)
            self.loaded = None
            raise GatewayRefusal(ErrorCode.PLC_STATE, f"run {run} not started: the PLC is "
                                              f"{st.state.name}{why}; upload it again")
        joint, cycle = lp.joint, lp.report.cycle
        await self._check_start(plc, run, joint.m[0], "started", st.actual_positions)
        n = int(joint.t.shape[0])
        planned_tcp = self._planned_tcp(run, joint)
        # remembered for good before the PLC is told to start: a restart must not forget it
        self.executed.mark(run, Done.EXECUTED)
        self.out.status(run, RunState.EXECUTING, f"{n} samples, {(n - 1) * cycle:.3f} s", 0.0)
        await self._heartbeat(plc)      # arms the PLC's watchdog for this run
        await plc.start()
        conn, boot = plc.connections, plc.server_started
        t0 = time.monotonic()
        # one step every heartbeat period (or faster for the progress rate): a new Heartbeat,
        # one status read; progress published at progress_rate
        progress_period = 1.0 / self.options.progress_rate
        period = min(progress_period, self.options.heartbeat_period)
        next_at = t0
        next_progress = t0
        last_status = -1e9
        last_index, last_move = -1, t0
        count = 0
        beating = asyncio.create_task(self._keep_beating(plc))
        try:
            while True:
                await self._heartbeat(plc)
                s = await plc.status()
                now = time.monotonic()
                idx = int(s.current_index)
                if plc.connections != conn:  # the link was lost and the client reconnected
                    restarted = ((boot is not None and plc.server_started is not None
                                  and plc.server_started != boot) or idx < last_index)
                    if not restarted and s.state in (*MOVING, PlcState.Done, PlcState.Fault):
                        log.warning("run %s: connection to the PLC lost and recovered at sample %d; "
                                    "the PLC kept running (%s)", run, idx, s.state.name)
                        conn = plc.connections
                        self.out.status(run, RunState.EXECUTING, f"connection to the PLC lost and recovered "
                                                       f"at sample {idx} of {n}; the PLC kept running",
                                     idx / max(n - 1, 1))
                    else:
                        await self._lost(run, lp, planned_tcp, s, last_index, n, restarted)
                        return
                if now >= next_progress or s.state not in MOVING:
                    next_progress = max(next_progress + progress_period, now)
                    self._progress(run, idx, cycle, s.actual_positions)
                    count += 1
                if idx != last_index:
                    last_index, last_move = idx, now
                if s.state == PlcState.Done:
                    break
                if s.state == PlcState.Fault:
                    await self._finish(run, lp, planned_tcp, RunState.FAILED,
                                       PlcFault(f"PLC fault during run {run} at sample {idx}: "
                                                f"{s.fault_text or 'Fault (no fault text)'}"))
                    return
                if s.state not in MOVING:
                    await self._finish(run, lp, planned_tcp, RunState.ABORTED,
                                       f"the PLC stopped at sample {idx} of {n} ({s.state.name}), "
                                       f"not on a deltaplan command")
                    return
                if now - last_move > self.options.stall_timeout:
                    await self._finish(run, lp, planned_tcp, RunState.FAILED, TransportError(
                        f"PLC {self.plc_config.endpoint} stalled: sample {idx} of {n} for "
                        f"{self.options.stall_timeout:g} s while {s.state.name}"))
                    return
                if now - last_status >= self.options.status_period:
                    last_status = now
                    self.out.status(run, RunState.EXECUTING, f"sample {idx} of {n}", idx / max(n - 1, 1))
                next_at += period
                delay = next_at - time.monotonic()
                if delay < 0:
                    next_at = time.monotonic()
                    delay = 0.0
                await asyncio.sleep(delay)
        finally:
            beating.cancel()
        wall = time.monotonic() - t0
        rate = count / wall if wall > 0 else float("nan")
        log.info("run %s: %d progress messages in %.2f s (%.0f Hz)", run, count, wall, rate)
        await self._finish(run, lp, planned_tcp, RunState.DONE,
                           f"{n} samples in {wall:.2f} s; progress at {rate:.0f} Hz")

    def _planned_tcp(self, run: str, joint: JointTrajectory) -> np.ndarray:
        """The planned TCP (N, 3) of ``joint`` by FK, computed once per run (cached)."""
        n = int(joint.t.shape[0])
        entry = self.cache.get(run)
        planned_tcp = entry.planned_tcp if entry is not None else None
        if planned_tcp is None or len(planned_tcp) != n:
            planned_tcp = tcp_of(joint.q, self.robot)
            if entry is not None:
                self.cache.update(run, planned_tcp=planned_tcp)
        return planned_tcp

    async def _execute_stream(self, run: str, lp: Loaded) -> None:
        """Execute a staged run in the PLC's streaming mode: the windows of its trajectory, each
        through the gate, into the ring while the robot moves (:func:`stream_to_plc`); progress
        and Status executing (with the ring's fill) as in a batch run; then trace, deviation and
        the final Status.  The ring is spent either way: the run is no longer loaded once the
        stream ended (an Abort meanwhile finds it loaded, for its trace, and unloads it)."""
        plc = await self._client()
        joint, cycle = lp.joint, lp.report.cycle
        n = int(joint.t.shape[0])
        planned_tcp = self._planned_tcp(run, joint)
        self.executed.mark(run, Done.EXECUTED)
        self.out.status(run, RunState.EXECUTING, f"{n} samples, {(n - 1) * cycle:.3f} s, streamed in "
                                                 f"windows of {self.options.stream_window}", 0.0)
        progress_period = 1.0 / self.options.progress_rate
        clock = {"progress": 0.0, "status": 0.0, "count": 0}
        options = StreamOptions(period=min(progress_period, self.options.heartbeat_period),
                                stall_timeout=self.options.stall_timeout,
                                start_tolerance=self.options.start_tolerance)
        beating = asyncio.create_task(self._keep_beating(plc))
        try:
            limits = await plc.stream_limits()  # the ring of every Progress (Progress.ring)
            rep = await stream_to_plc(plc, windows_of(joint, self.options.stream_window), self.robot,
                                      cycle, options=options, beat=lambda: self._heartbeat(plc),
                                      on_status=self._stream_progress(run, cycle, limits, clock, n))
        except asyncio.CancelledError:
            raise                        # an Abort: it reads the loaded run, then unloads it
        except StreamRefused as exc:
            self._unload(run)
            await self._finish(run, lp, planned_tcp, RunState.FAILED, exc)
            return
        except BaseException:
            self._unload(run)
            raise
        finally:
            beating.cancel()
        self._unload(run)
        await self._finish_stream(run, rep, lp=lp, planned_tcp=planned_tcp, samples=n,
                                  progress_count=int(clock["count"]))

    async def _wait_for_stream(self, run: str) -> bool:
        """Whether ``run`` is a streamed run (its joint windows come over the bus), waiting up
        to ``plan_wait`` for its first window."""
        deadline = time.monotonic() + self.options.plan_wait
        while not self.streams.has(run):
            if time.monotonic() >= deadline:
                return False
            await asyncio.sleep(0.005)
        return True

    async def _execute_bus_stream(self, run: str) -> None:
        """Execute a streamed run: its joint windows, as the kinematics stage publishes them,
        each through the gate into the PLC's ring while the robot moves (:func:`stream_to_plc`,
        its source the run's queue); Progress (``index`` the sample executed: the timescaler
        paces the windows by it; ``ring`` the ring's fill) and Status executing with the ring's fill as in a batch run;
        then the final Status.  The gateway holds no more of the program than the queue: no
        trace or deviation is read (a program of any length).  A PLC without streaming fails
        the run by name (``PlcError``)."""
        plc = await self._client()
        ring = await plc.stream_limits()         # a PLC without streaming: PlcError, failed
        entry = self.streams.get(run)
        if entry is not None and entry.failure is not None and not entry.windows:
            self.streams.drop(run)               # the request refused before any window
            raise entry.failure
        if entry is None or not entry.windows:
            self.streams.drop(run)
            raise GatewayRefusal(ErrorCode.NO_PLAN, f"run {run} not started: no window of its stream "
                                                    f"arrived within {self.options.plan_wait:g} s")
        cycle = float(entry.windows[0].report.cycle)
        self.executed.mark(run, Done.EXECUTED)
        self.out.status(run, RunState.EXECUTING, f"streamed from the bus into the PLC's ring of "
                                                 f"{ring.capacity} samples", 0.0)
        progress_period = 1.0 / self.options.progress_rate
        progress = self._stream_progress(run, cycle, ring, {"progress": 0.0, "status": 0.0, "count": 0})
        tracing = TraceParts(run, cycle)
        reader: list[asyncio.Task] = []

        def on_status(st: StreamStatus) -> None:
            if not reader:                       # moving: the PLC's trace is this run's now
                reader.append(asyncio.create_task(self._trace_parts(plc, tracing, forever=True)))
            progress(st)

        options = StreamOptions(period=min(progress_period, self.options.heartbeat_period),
                                lead=self.options.bus_stream_lead, stall_timeout=self.options.stall_timeout,
                                start_tolerance=self.options.start_tolerance, keep_fill=False)
        beating = asyncio.create_task(self._keep_beating(plc))
        try:
            rep = await stream_to_plc(plc, self.streams.source(run), self.robot, cycle, options=options,
                                      beat=lambda: self._heartbeat(plc), on_status=on_status,
                                      wake=self.streams.wake(run))
        except StreamRefused as exc:
            await self._finish(run, None, None, RunState.FAILED, exc, traced=await self._trace_rest(
                plc, tracing, reader))
            return
        finally:
            beating.cancel()
            for task in reader:
                task.cancel()
            self.streams.drop(run)
        await self._finish_stream(run, rep, traced=await self._trace_rest(plc, tracing, reader))

    async def _trace_parts(self, plc: PlcClient, tracing: TraceParts, forever: bool = False) -> None:
        """Publish the trace records of a streamed run recorded since the last part, as Trace
        parts of at most :data:`TRACE_PART` records (``offset`` the records before); with
        ``forever``, again every :data:`TRACE_PERIOD` s until cancelled."""
        while True:
            while True:
                p, v = await plc.read_trace_from(tracing.records, TRACE_PART)
                if not len(p):
                    break
                self.out.put(tracing.part(p, v, self.robot), tracing.run, "trace")
                if len(p) < TRACE_PART:
                    break
            if not forever:
                return
            await asyncio.sleep(TRACE_PERIOD)

    async def _trace_rest(self, plc: PlcClient, tracing: TraceParts, reader: list[asyncio.Task]) -> str:
        """The rest of a streamed run's trace once it ended (the periodic reader stopped first);
        the final Status's note."""
        for task in reader:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        if not reader:
            return "no trace: the robot never moved"
        try:
            await self._trace_parts(plc, tracing)
        except Exception as exc:  # noqa: BLE001 - the outcome matters more than the trace
            log.warning("run %s: trace not read to its end: %s", tracing.run, exc)
            return f"trace not read to its end ({tracing.records} records in {tracing.parts} parts): {exc}"
        return (f"trace: {tracing.records} records in {tracing.parts} parts, read as the run went "
                f"(no deviation: {NO_STREAM_DEVIATION})")

    def _stream_progress(self, run: str, cycle: float, ring: StreamLimits, clock: dict[str, float],
                         samples: int | None = None) -> Callable[[StreamStatus], None]:
        """The feeder's status callback of a streamed run: a Progress with the ring's fill at the
        progress rate (counted in ``clock["count"]``), a Status executing every status period;
        ``samples`` the program's length when the gateway holds it (a staged run: the Status
        says "of N" and carries the fraction done), None for a run streamed from the bus."""
        progress_period = 1.0 / self.options.progress_rate
        of = "" if samples is None else f" of {samples}"

        def on_status(st: StreamStatus) -> None:
            now = time.monotonic()
            if now >= clock["progress"] or st.state not in MOVING:
                clock["progress"] = max(clock["progress"] + progress_period, now)
                clock["count"] += 1
                self._progress(run, st.read_index, cycle, st.actual_positions,
                               RingFill(ahead=max(st.ahead, 0), capacity=ring.capacity, low_water=ring.low_water))
            if now - clock["status"] >= self.options.status_period and st.state in MOVING:
                clock["status"] = now
                self.out.status(run, RunState.EXECUTING, f"sample {st.read_index}{of}; ring "
                                                         f"{max(st.ahead, 0)} samples ahead",
                                None if samples is None else st.read_index / max(samples - 1, 1))
        return on_status

    async def _finish_stream(self, run: str, rep: StreamReport, *, lp: Loaded | None = None,
                             planned_tcp: np.ndarray | None = None, samples: int | None = None,
                             progress_count: int = 0, traced: str = "") -> None:
        """The final Status of a streamed run from how its stream ended: a staged run's (``lp``,
        its ``samples``: trace and deviation read by :meth:`_finish`) or a run streamed from the
        bus (``traced`` the note on its trace, read in parts)."""
        fin = rep.final
        assert fin is not None      # set when the PLC stopped moving
        staged = samples is not None
        how = (f"{'' if staged else f'{rep.samples} samples in '}{rep.windows} windows, first motion after "
               f"{rep.first_motion_s * 1000:.0f} ms, the ring at least {rep.min_ahead} samples ahead")
        if fin.state == PlcState.Done:
            if staged:
                rate = progress_count / rep.seconds if rep.seconds > 0 else float("nan")
                done = f"{samples} samples streamed in {rep.seconds:.2f} s ({how}); progress at {rate:.0f} Hz"
            else:
                done = f"streamed in {rep.seconds:.2f} s ({how})"
            await self._finish(run, lp, planned_tcp, RunState.DONE, done, traced=traced)
        elif fin.state == PlcState.Fault:
            await self._finish(run, lp, planned_tcp, RunState.FAILED,
                               PlcFault(f"PLC fault during run {run} at sample {fin.read_index}: "
                                        f"{fin.fault_text or 'Fault (no fault text)'} ({how})"),
                               traced=traced)
        else:
            of = f" of {samples}" if staged else ""
            await self._finish(run, lp, planned_tcp, RunState.ABORTED,
                               f"the PLC stopped at sample {fin.read_index}{of} ({fin.state.name}, stream "
                               f"{fin.stream_state.name}), not on a deltaplan command", traced=traced)

    def _unload(self, run: str) -> None:
        if self.loaded is not None and self.loaded.run == run:
            self.loaded = None
        self.cache.unpin(run)

    async def _lost(self, run: str, lp: Loaded, planned_tcp: np.ndarray | None, s: Any,
                    last_index: int, n: int, restarted: bool) -> None:
        """The connection broke during the run and the PLC did not carry on with it.  Nobody
        aborted it as far as the gateway knows, and it did not finish under observation: the
        run failed with its outcome unknown.  Safe state: the loaded trajectory is forgotten
        (the run must be uploaded again), and a PLC moving something after the gap -- a motion
        the gateway does not supervise -- is stopped with Abort."""
        plc = await self._client()
        self.cache.unpin(run)
        self.loaded = None
        moving = s.state in MOVING
        if moving:
            await plc.abort()
        came = (f"it came back {s.state.name} at sample {s.current_index}"
                + (" moving a trajectory the gateway did not start: aborted" if moving else ""))
        if restarted:
            exc = PlcConnectionLost(ErrorCode.PLC_RESTARTED, (
                f"the PLC {self.plc_config.endpoint} restarted during run {run}: connection "
                f"lost at sample {max(last_index, 0)} of {n}, {came}; the run did not finish "
                f"and its outcome is unknown (plan it again: a run goes to the PLC once)"))
        else:
            exc = PlcConnectionLost(ErrorCode.PLC_CONNECTION_LOST, (
                f"connection to the PLC {self.plc_config.endpoint} lost during run {run} at "
                f"sample {max(last_index, 0)} of {n}; {came}: the run stopped while unobserved, "
                f"its outcome is unknown (plan it again: a run goes to the PLC once)"))
        log.warning("run %s: %s", run, exc)
        await self._finish(run, lp, planned_tcp, RunState.FAILED, exc, read_trace=not restarted)

    def _progress(self, run: str, index: int, cycle: float, actual_m: np.ndarray,
                  ring: RingFill | None = None) -> None:
        """Publish one Progress of sample ``index``; ``ring`` the PLC's ring of a streamed
        run (None: a batch run)."""
        q, _ = from_machine(np.asarray(actual_m, dtype=float).reshape(1, 5), self.robot)
        tcp = tcp_of(q, self.robot)[0]  # NaN when FK has no solution (Progress.tcp allows it)
        try:
            msg = Progress(index=index, t=index * cycle, positions=q[0], tcp=tcp, ring=ring)
        except NonFiniteError as exc:  # the PLC sent NaN / inf positions: skip, keep supervising
            log.warning("run %s: progress at sample %d not published: %s", run, index, exc)
            return
        self.out.put(msg, run, "progress")

    async def _finish(self, run: str, lp: Loaded | None, planned_tcp: np.ndarray | None, state: RunState,
                      outcome: str | BaseException, *, read_trace: bool = True, traced: str = "") -> None:
        """Read the trace, publish Trace and Deviation, then the final Status (and the Error of
        a failure).  ``read_trace`` False: a restarted PLC's trace is not this run's;
        ``traced``: how it was read already (a streamed run's, in parts: :meth:`_trace_parts`)."""
        note = ""
        try:
            if traced:
                raise _Traced(traced)
            if not read_trace:
                raise _NoTrace("the restarted PLC holds no record of the run")
            if lp is None:
                raise _NoTrace("no trajectory of the run is loaded to compare it with")
            plc = await self._client()
            tp, tv = await plc.read_trace()
            motion = actual_motion(tp, tv, self.robot, lp.report.cycle)
            if planned_tcp is None:
                planned_tcp = tcp_of(lp.joint.q, self.robot)
            dev = deviation(lp.joint.q, planned_tcp, motion.q, motion.tcp, lp.report.cycle)
            trace = Trace(t=motion.t, positions=motion.q, velocities=motion.dq, tcp=motion.tcp)
            self.out.put(trace, run, "trace")
            # No Deviation when no sample had a TCP on both sides (its figures would be NaN,
            # which a Deviation does not carry): the status says so instead.
            devmsg = (Deviation(max=dev.max, rms=dev.rms, axis_max=dev.axis_max,
                                axis_rms=dev.axis_rms) if dev.samples else None)
            if devmsg is not None:
                self.out.put(devmsg, run, "trace")
            self.cache.update(run, trace=self.out.envelope(trace, run),
                              deviation=None if devmsg is None else self.out.envelope(devmsg, run))
            note = (f"; {dev.summary()}" if dev.samples else
                    f"; no TCP deviation: no sample of the {len(motion.t)} traced has a TCP"
                    if len(motion.t) else "")
        except asyncio.CancelledError:
            raise
        except _Traced as exc:
            note = f"; {exc}"
        except _NoTrace as exc:
            note = f"; no trace: {exc}"
        except Exception as exc:  # noqa: BLE001 - the outcome matters more than the trace
            log.warning("run %s: no trace: %s", run, exc)
            note = f"; trace not read: {exc}"
        if isinstance(outcome, BaseException):
            if isinstance(outcome, DeltaplanError):
                outcome.message += note
            self.out.fail(run, outcome)
        else:
            self.out.status(run, state, outcome + note, 1.0 if state == RunState.DONE else None)

    # ------------------------------------------------------------------ abort

    def _start_abort(self, run: str, reason: str) -> None:
        decision = decide(Command.ABORT, run, self._current())
        if decision.verdict is Verdict.NOTHING:
            self.out.status(run, RunState.IDLE, decision.message)
            return
        if decision.verdict is Verdict.IGNORE:
            return  # already aborting this run
        prev = self._job if decision.verdict is Verdict.PREEMPT else None
        prev_kind = self._job_kind if prev is not None else ""
        if prev is not None:
            prev.cancel()
        self._set_job(run, "abort", self._abort(run, reason, prev, prev_kind))

    def _mark_aborted(self, run: str) -> None:
        try:
            self.executed.mark(run, Done.ABORTED)
        except ExecutedStoreError as exc:  # an abort never fails on the disk; memory holds it
            log.error("run %s: %s", run, exc)

    async def _abort(self, run: str, reason: str, prev: asyncio.Task | None, prev_kind: str) -> None:
        if prev is not None:
            await asyncio.wait({prev}, timeout=5.0)
        plc = await self._client()
        lp = self.loaded
        if prev_kind in ("execute", "upload") or (lp is not None and lp.run == run):
            self._mark_aborted(run)
        if prev_kind == "execute" and (lp is None or lp.run != run):     # a run streamed from the bus
            await plc.abort()
            st = await plc.status()
            await self._finish(run, None, None, RunState.ABORTED, f"{reason}: stopped at stream sample "
                                                                  f"{st.current_index}",
                               traced="trace: the parts read while it ran (not its records after the last part)")
            return
        if prev_kind == "execute":
            await plc.abort()
            st = await plc.status()
            self.cache.unpin(run)
            self.loaded = None
            entry = self.cache.get(run)
            await self._finish(run, lp, entry.planned_tcp if entry else None, RunState.ABORTED,
                               f"{reason}: stopped at sample {st.current_index} of "
                               f"{int(lp.joint.t.shape[0]) if lp else '?'}")
            return
        if prev_kind == "upload":
            await plc.abort()
            self.out.status(run, RunState.ABORTED, f"{reason}: upload cancelled, the PLC holds no trajectory")
            return
        if lp is not None and lp.run == run:
            await plc.abort()
            self.cache.unpin(run)
            self.loaded = None
            what = ("the run staged for streaming discarded (nothing was on the PLC)"
                    if lp.upload is None else "trajectory discarded from the PLC")
            self.out.status(run, RunState.ABORTED, f"{reason}: {what}")
            return
        state = await plc.state()
        if state in MOVING:
            await plc.abort()
            self.out.status(run, RunState.ABORTED, f"{reason}: the PLC was moving ({state.name}) a trajectory "
                                         f"the gateway did not start; stopped")
            return
        self.out.status(run, RunState.IDLE, f"nothing to abort for run {run} (the PLC is {state.name})")

    # ================================================================== queries

    def _on_query(self, query) -> None:
        """``get deltaplan/<robot>/run/<run>/trace``: the cached Trace and Deviation."""
        try:
            parsed = keys.try_parse_key(str(query.key_expr))
            if parsed is None or parsed.run is None or parsed.kind != "trace":
                return
            entry = self.cache.get(parsed.run)
            if entry is None:
                return
            key = keys.run_key(self.robot.name, parsed.run, "trace")
            for msg in (entry.trace, entry.deviation):
                if msg is not None:
                    query.reply(key, msg.to_msgpack())
        except Exception:
            log.exception("answering %s failed", getattr(query, "key_expr", "?"))

    # ================================================================== lifecycle

    def plc_link(self) -> dict[str, str]:
        """The PLC link as ``deltaplan status`` shows it (``Alive.link``): ``endpoint``,
        ``connected`` / ``secure`` (``yes`` / ``no``), ``state`` (the PLC's state name, read
        now by one read without retry on the open connection, at most :data:`LINK_READ_S`;
        else the last one read, or ``unknown``) and ``state_age_s`` (its age [s], whole).
        ``connected`` is ``no`` without a session, and when that read failed (a link that is
        cut but not yet noticed by a command)."""
        plc, loop = self.plc, self.loop
        connected = plc is not None and plc.connected
        if connected and loop is not None and plc is not None:
            try:
                self._link_state = (self._peek_state(plc, loop), time.monotonic())
            except Exception as exc:  # noqa: BLE001 - an observer's read: keep the last state
                log.debug("status read of the PLC's state failed: %s", exc)
                connected = False
        name, at = self._link_state
        endpoint = self.plc_config.endpoint
        if "@" in endpoint:  # never show credentials a URL may carry: opc.tcp://user:pw@host
            scheme, _, rest = endpoint.partition("://")
            endpoint = f"{scheme}://{rest.rpartition('@')[2]}"
        return {"endpoint": endpoint, "connected": "yes" if connected else "no",
                "secure": "no" if self.plc_config.security is None else "yes",
                "state": name, "state_age_s": "" if at is None else str(int(time.monotonic() - at))}

    @staticmethod
    def _peek_state(plc: PlcClient, loop: asyncio.AbstractEventLoop) -> str:
        """The PLC's state name by :meth:`PlcClient.peek_state` on the gateway's loop.  (In a
        function of its own: the failed future, its exception and this frame form a cycle
        that would keep the alive query, and so the asker's ``get``, open until the next
        garbage collection; :func:`shared.bus.serve_alive` also drops each query itself.)"""
        fut = asyncio.run_coroutine_threadsafe(asyncio.wait_for(plc.peek_state(), LINK_READ_S), loop)
        try:
            return fut.result(LINK_READ_S + 0.5).name
        finally:
            del fut

    def alive_info(self) -> Alive:
        return Alive(service=NAME, version=self.version, pid=os.getpid(), host=socket.gethostname(),
                     started_ns=self._started_ns, input_kind=",".join(INPUT_KINDS),
                     output_kind="status,progress,trace,error", robot=self.robot.name, source=NAME,
                     link=self.plc_link())

    async def _shutdown(self) -> None:
        job, kind, run = self._job, self._job_kind, self._job_run
        if job is not None and not job.done():
            assert self.plc is not None  # a job runs on the PLC client
            if kind == "abort":
                await asyncio.wait({job}, timeout=5.0)
            else:
                job.cancel()
                await asyncio.wait({job}, timeout=5.0)
                try:
                    if kind == "execute":
                        await asyncio.wait_for(self.plc.stop(), self.options.stop_timeout)
                        self.out.status(run, RunState.ABORTED, "the gateway is shutting down: controlled "
                                                     "stop of the robot")
                    else:
                        await asyncio.wait_for(self.plc.abort(), self.options.stop_timeout)
                        self.out.status(run, RunState.ABORTED, "the gateway is shutting down: upload "
                                                     "cancelled")
                except (TimeoutError, DeltaplanError) as exc:
                    self.out.status(run, RunState.FAILED, f"the gateway is shutting down and could not "
                                                f"stop the PLC: {exc}")
        if self._connect_task is not None and not self._connect_task.done():
            self._connect_task.cancel()
        if self.plc is not None:
            await self.plc.disconnect()

    def run(self, stop: bus.StopFlag | threading.Event | None = None,
            ready: Callable[[], Any] | None = None) -> int:
        """Serve until ``stop`` is set (default: SIGINT / SIGTERM).  Raises TransportError when
        the router cannot be reached."""
        if stop is None:
            stop = bus.StopFlag()
        watch_parent(stop)
        loop = asyncio.new_event_loop()
        thread = threading.Thread(target=loop.run_forever, name="plc-gateway-loop", daemon=True)
        try:
            with bus.open_session(self.endpoint) as session:
                self.session = session
                self.out.session = session
                self.loop = loop
                thread.start()

                async def init() -> None:
                    self.plc = PlcClient(self.plc_config)
                    self._connect_task = asyncio.get_running_loop().create_task(self._connect_early())
                asyncio.run_coroutine_threadsafe(init(), loop).result(10)
                subs = [bus.subscribe_raw(session, keys.stage_input(self.robot.name, k), self._on_raw)
                        for k in INPUT_KINDS]
                queryable = session.declare_queryable(
                    keys.stage_input(self.robot.name, "trace"), self._on_query)
                alive = bus.serve_alive(session, self.alive_info)
                token = bus.declare_alive(session, self.robot.name, NAME)
                log.info("ready: robot %s, PLC %s (%s), %s, version %s", self.robot.name,
                         self.plc_config.endpoint,
                         "insecure" if self.plc_config.security is None else "secure",
                         self.endpoint, self.version)
                try:
                    serve_until_stopped(stop, ready)
                finally:
                    token.undeclare()
                    for s in subs:
                        s.undeclare()
                    try:
                        asyncio.run_coroutine_threadsafe(self._shutdown(), loop).result(
                            self.options.stop_timeout + 10)
                    except Exception as exc:  # noqa: BLE001
                        log.warning("shutdown: %s", exc)
                    queryable.undeclare()
                    alive.undeclare()
        finally:
            if thread.is_alive():
                loop.call_soon_threadsafe(loop.stop)
                thread.join(5.0)
            if not loop.is_running():
                loop.close()
            self.loop = None
        log.info("stopped (%d jobs, %d bad messages)", self.jobs_done, self.bad_messages)
        return 0
