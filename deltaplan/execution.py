"""The client side of upload and execution: commands to the plc_gateway over the bus, its
answers shown as progress bars on stderr.

    with bus.open_session(endpoint) as session:
        up = upload(session, robot, run)                      # Status uploaded, or raises
        ex = execute(session, robot, run, samples=n)          # Status done + Trace + Deviation

Each call subscribes to the run's ``status``, ``error`` and ``trace`` keys and to
``deltaplan/<robot>/progress`` before it sends its command, so nothing is missed.  A gateway
that says nothing for ``timeout`` seconds is a :class:`TransportError` (exit code 4); a refusal
or failure is an :class:`ExecutionError` carrying the gateway's code and line (exit code 3 for a
plan that breaks a limit, 4 for the PLC, else 1).  Ctrl-C while a command runs sends Abort for
the run and waits (up to 5 s) for the gateway to confirm before the interrupt goes on.

The bars are plain text redrawn with ``\\r`` when the stream is a terminal; otherwise one line
per quarter, so logs and CI output stay readable.
"""
from __future__ import annotations

import queue
import sys
import time
from dataclasses import dataclass
from typing import Any, TextIO

from shared import bus, keys
from shared.envelope import Message
from shared.errors import DeltaplanError, TransportError
from shared.messages import Abort, Deviation, Error, Execute, Progress, Status, Trace, Upload
from shared.run_state import LIMIT_CODES, PLC_CODES, REFUSAL_CODES, ErrorCode, RunState

#: PLC_CODES exit 4; LIMIT_CODES (the gate's refusals) exit 3; refusals of a command that can
#: never succeed as sent (the run went to the PLC already) exit 2: the gateway answers them with
#: an Error only (the run's own Status stays as it was).  The groups: shared.run_state.
REFUSED_CODES = REFUSAL_CODES


class ExecutionError(DeltaplanError):
    """The gateway refused or failed a command: ``code`` (the gateway's), ``state`` (the final
    Status state: failed, aborted)."""

    def __init__(self, message: str, *, code: str = ErrorCode.FAILED, state: str = RunState.FAILED) -> None:
        super().__init__(message, code=code, state=state)
        self.code = code
        self.state = state
        self.exit_code = (3 if code in LIMIT_CODES else 4 if code in PLC_CODES
                          else 2 if code in REFUSED_CODES else 1)


# =========================================================================== progress bar

class ProgressBar:
    """A one-line text bar: ``label [#####-----]  52%  note``.

    On a terminal it is redrawn in place with ``\\r`` (at most every ``interval`` s, and always
    at 100 %); elsewhere it prints one plain line each time a quarter is crossed."""

    def __init__(self, label: str, stream: TextIO | None = None, *, width: int = 28,
                 tty: bool | None = None, interval: float = 0.1, steps: int = 4) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        if tty is None:
            try:
                tty = bool(self.stream.isatty())
            except (AttributeError, ValueError):
                tty = False
        self.tty = tty
        self.interval = interval
        self.steps = steps
        self._next_step = 0
        self._last_draw = 0.0
        self._shown = 0
        self.fraction = 0.0
        self.note = ""
        self.closed = False

    def _line(self) -> str:
        f = min(max(self.fraction, 0.0), 1.0)
        fill = int(round(f * self.width))
        bar = "#" * fill + "-" * (self.width - fill)
        return f"{self.label:<8} [{bar}] {f * 100:5.1f}%" + (f"  {self.note}" if self.note else "")

    def _draw(self) -> None:
        text = self._line()
        pad = max(0, self._shown - len(text))
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._shown = len(text)

    def update(self, fraction: float, note: str = "") -> None:
        if self.closed:
            return
        self.fraction = float(fraction)
        self.note = note
        if self.tty:
            now = time.monotonic()
            if now - self._last_draw >= self.interval or self.fraction >= 1.0:
                self._last_draw = now
                self._draw()
        else:
            crossed = False
            while self._next_step < self.steps and self.fraction >= self._next_step / self.steps - 1e-12:
                self._next_step += 1        # 100 % is printed by close()
                crossed = True
            if crossed and self.fraction < 1.0:
                self.stream.write(self._line() + "\n")
                self.stream.flush()

    def message(self, text: str) -> None:
        """A line of its own above the bar (the bar is redrawn after it)."""
        if self.tty and self._shown:
            self.stream.write("\r" + " " * self._shown + "\r")
        self.stream.write(text + "\n")
        self.stream.flush()
        if self.tty and self._shown:
            self._draw()

    def close(self, note: str | None = None, fraction: float | None = None) -> None:
        if self.closed:
            return
        if fraction is not None:
            self.fraction = fraction
        if note is not None:
            self.note = note
        self.closed = True
        if self.tty:
            self._draw()
            self.stream.write("\n")
        else:
            self.stream.write(self._line() + "\n")
        self.stream.flush()


# =========================================================================== run feed

class RunFeed:
    """The gateway's answers about one run, queued from Zenoh's callback thread:
    ``(kind, message)`` with kind ``status``, ``error``, ``trace`` or ``progress``."""

    KINDS = ("status", "error", "trace")

    def __init__(self, session: Any, robot: str, run: str) -> None:
        self.robot, self.run = robot, run
        self.queue: queue.Queue = queue.Queue()
        self._subs = [bus.subscribe(session, keys.run_key(robot, run, k), self._on_run)
                      for k in self.KINDS]
        self._subs.append(bus.subscribe(session, keys.progress_key(robot), self._on_progress))

    def _on_run(self, key: str, msg: Message) -> None:
        parsed = keys.try_parse_key(key)
        if parsed is not None:
            self.queue.put((parsed.kind, msg))

    def _on_progress(self, _key: str, msg: Message) -> None:
        if isinstance(msg, Progress) and msg.run == self.run:
            self.queue.put(("progress", msg))

    def get(self, timeout: float) -> tuple[str, Message] | None:
        try:
            return self.queue.get(timeout=max(timeout, 0.0))
        except queue.Empty:
            return None

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # pragma: no cover  # noqa: BLE001 - undeclaring is best effort
                pass


def _no_answer(what: str, run: str, timeout: float) -> TransportError:
    return TransportError(f"the plc_gateway did not answer the {what} of run {run} within "
                          f"{timeout:g} s; is `deltaplan up` running? `deltaplan status` lists "
                          f"the services", run=run)


def _failure(status: Status, error: Error | None, what: str, feed: RunFeed | None = None,
             grace: float = 0.5) -> ExecutionError:
    """The error of a failed / aborted Status.  The gateway publishes the Error just before
    the Status, but on another key, so it may arrive just after: wait ``grace`` s for it."""
    if error is None and feed is not None and status.state == RunState.FAILED:
        deadline = time.monotonic() + grace
        while error is None:
            item = feed.get(deadline - time.monotonic())
            if item is None:
                break
            if item[0] == "error" and isinstance(item[1], Error):
                error = item[1]
    code = error.code if error is not None else ErrorCode.FAILED
    text = status.detail or (error.message if error is not None else status.state)
    return ExecutionError(f"{what} {status.state}: {text}", code=code, state=status.state)


def _refuses(err: Error, kind: str, command: Message) -> bool:
    """Whether ``err`` is the gateway's refusal of this very command (a refusal comes as an
    Error without a Status; one of another client's command on the same run is not ours)."""
    return (err.code in REFUSED_CODES and err.details.get("command") == kind
            and err.details.get("command_stamp_ns") == int(command.stamp_ns))


def _abort_and_wait(session: Any, feed: RunFeed, robot: str, run: str, reason: str,
                    stream: TextIO, wait: float = 5.0) -> None:
    bus.publish(session, Abort(reason=reason, run=run, robot=robot, source="deltaplan"))
    stream.write(f"\nsent Abort for run {run}; waiting for the gateway...\n")
    stream.flush()
    deadline = time.monotonic() + wait
    while True:
        try:
            item = feed.get(deadline - time.monotonic())
        except KeyboardInterrupt:
            return
        if item is None:
            stream.write("the gateway did not confirm the abort\n")
            return
        kind, msg = item
        if kind == "status" and isinstance(msg, Status) and msg.state in (RunState.ABORTED, RunState.IDLE,
                                                                           RunState.FAILED, RunState.DONE):
            stream.write(f"run {run}: {msg.state}: {msg.detail}\n")
            stream.flush()
            return


# =========================================================================== upload

@dataclass(frozen=True)
class UploadOutcome:
    status: Status      # the final Status uploaded
    seconds: float      # command to uploaded, as seen by this client
    restarts: int       # times the gateway restarted the upload after a lost connection


def upload(session: Any, robot: str, run: str, *, timeout: float = 10.0,
           stream: TextIO | None = None, tty: bool | None = None) -> UploadOutcome:
    """Ask the gateway to upload ``run``; show its progress; return when it is uploaded."""
    stream = stream if stream is not None else sys.stderr
    feed = RunFeed(session, robot, run)
    bar = ProgressBar("upload", stream, tty=tty)
    error: Error | None = None
    restarts = 0
    last = 0.0
    try:
        t0 = time.monotonic()
        command = Upload(run=run, robot=robot, source="deltaplan")
        bus.publish(session, command)
        deadline = t0 + timeout
        while True:
            item = feed.get(deadline - time.monotonic())
            if item is None:
                bar.close("no answer")
                raise _no_answer("upload", run, timeout)
            kind, msg = item
            if kind == "error" and isinstance(msg, Error):
                if _refuses(msg, "upload", command):
                    bar.close("refused", last)
                    raise ExecutionError(msg.message, code=msg.code,
                                         state="refused")
                error = msg
                continue
            if kind != "status" or not isinstance(msg, Status):
                continue
            deadline = time.monotonic() + timeout
            if msg.state == RunState.UPLOADING:
                frac = msg.progress or 0.0
                if "connection to the PLC lost" in msg.detail:
                    restarts += 1
                    bar.message(f"upload: {msg.detail}")
                last = frac
                bar.update(frac, msg.detail if "lost" not in msg.detail else "")
            elif msg.state == RunState.UPLOADED:
                bar.close(msg.detail, 1.0)
                return UploadOutcome(msg, time.monotonic() - t0, restarts)
            elif msg.state in (RunState.FAILED, RunState.ABORTED):
                bar.close(msg.state, last)
                raise _failure(msg, error, "upload", feed)
    except KeyboardInterrupt:
        bar.close("interrupted")
        _abort_and_wait(session, feed, robot, run, "interrupted (Ctrl-C) during the upload", stream)
        raise
    finally:
        feed.close()


# =========================================================================== execute

@dataclass(frozen=True)
class ExecutionOutcome:
    status: Status                # the final Status (done)
    trace: Trace | None
    deviation: Deviation | None
    seconds: float                # command to done, as seen by this client
    progress_count: int           # Progress messages received
    progress_rate: float          # of them per second while the robot moved [Hz]


def execute(session: Any, robot: str, run: str, *, samples: int, cycle: float = 0.001,
            timeout: float = 10.0, stream: TextIO | None = None,
            tty: bool | None = None) -> ExecutionOutcome:
    """Ask the gateway to execute the uploaded ``run`` (of ``samples`` samples); show the live
    progress; return at ``Status done`` with the trace and the deviation."""
    stream = stream if stream is not None else sys.stderr
    feed = RunFeed(session, robot, run)
    bar = ProgressBar("execute", stream, tty=tty)
    error: Error | None = None
    trace: Trace | None = None
    dev: Deviation | None = None
    count, first, latest = 0, None, None
    total = (samples - 1) * cycle
    try:
        t0 = time.monotonic()
        command = Execute(run=run, robot=robot, source="deltaplan")
        bus.publish(session, command)
        deadline = t0 + timeout
        final: Status | None = None
        final_wait = 0.0
        while True:
            wait = deadline - time.monotonic()
            if final is not None:
                wait = min(wait, final_wait - time.monotonic())
            item = feed.get(wait)
            if item is None:
                if final is not None:
                    break                       # done, but no trace came: return without it
                bar.close("no answer")
                raise _no_answer("execution", run, timeout)
            kind, msg = item
            now = time.monotonic()
            if kind == "progress" and isinstance(msg, Progress):
                deadline = now + timeout
                count += 1
                first = first if first is not None else now
                latest = now
                frac = msg.index / max(samples - 1, 1)
                bar.update(frac, progress_note(msg, total, cycle))
            elif kind == "trace":
                if isinstance(msg, Trace):
                    trace = msg
                elif isinstance(msg, Deviation):
                    dev = msg
            elif kind == "error" and isinstance(msg, Error):
                if _refuses(msg, "execute", command):
                    bar.close("refused")
                    raise ExecutionError(msg.message, code=msg.code,
                                         state="refused")
                error = msg
            elif kind == "status" and isinstance(msg, Status):
                deadline = now + timeout
                if msg.state == RunState.DONE:
                    bar.close(f"t = {total:6.2f} of {total:.2f} s", 1.0)
                    final = msg
                    final_wait = now + 1.0      # a moment for a trace still on its way
                elif msg.state in (RunState.FAILED, RunState.ABORTED):
                    bar.close(msg.state)
                    raise _failure(msg, error, "execution", feed)
            if final is not None and trace is not None and dev is not None:
                break
        span = (latest - first) if (first is not None and latest is not None) else 0.0
        rate = (count - 1) / span if span > 0 and count > 1 else float("nan")
        return ExecutionOutcome(final, trace, dev, time.monotonic() - t0, count, rate)
    except KeyboardInterrupt:
        bar.close("interrupted")
        _abort_and_wait(session, feed, robot, run, "interrupted (Ctrl-C) during the execution",
                        stream)
        raise
    finally:
        feed.close()


def progress_note(msg: Progress, total: float, cycle: float) -> str:
    """The execution bar's note for one Progress: its time of the ``total`` [s]; of a streamed
    run also the PLC ring's fill (``Progress.ring``): the samples ahead of the commanded one,
    in seconds at ``cycle`` [s], of the ring's capacity, and its low-water mark."""
    note = f"t = {msg.t:6.2f} of {total:.2f} s"
    ring = msg.ring
    if ring is not None:
        note += (f"; ring {ring.ahead} ahead ({ring.ahead * cycle:.3f} s) of {ring.capacity}, "
                 f"low-water {ring.low_water}")
    return note


def deviation_lines(dev: Deviation) -> list[str]:
    """The deviation as the command line prints it."""
    axes = ", ".join(f"A{i + 1} {v * 1000:.3f}" for i, v in enumerate(dev.axis_max))
    return [f"deviation (actual vs planned TCP): max {dev.max * 1000:.3f} mm, "
            f"RMS {dev.rms * 1000:.3f} mm",
            f"  per axis max [mrad]: {axes}"]
