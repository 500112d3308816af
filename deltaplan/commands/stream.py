"""``deltaplan stream POINTS.csv --plc opc.tcp://HOST:PORT [--execute [--yes]] [--windows S]``:
plan a points file in windows (``services.timescaler.windows.WindowPlanner``) and stream each
window's machine samples (``JointTrajectory.m`` / ``dm``, the very columns a batch upload sends)
into the PLC's ring while the robot moves (``services.plc_gateway.stream.stream_to_plc``), so
the motion starts once the first windows are out, whatever the program's length.

Every window passes the planner's own check (every limit, as a whole plan) and the gateway's
gate (``stream.window_problem``, checks 1-6, the step from the window before included; the
first-sample rule at the first): a window that fails is refused by name; before the PLC's Start
(the first ``low-water + lead`` samples) nothing moved (Abort), after it the PLC's feed hold
stops the robot along the path already buffered.  Without ``--execute`` it is a dry run: every
window planned and gated, the PLC only read (its ring, the robot's position), nothing written.

``--follow FILE|-`` keeps the program open for more points (``services.timescaler.online``):
the lines of FILE (tailed: read as they are written) or of stdin, a header line of the points
file's columns first, each batch of complete lines appended to the program's end (a line with
its effect; a bad line is one line ``error: ...; the motion continues``); a line ``end`` (or
EOF on stdin) closes the program, which then ends after its last point.  While it waits for
points at rest the ring is kept filled with samples at rest (``OnlineProgram.hold``), only
about a window beyond what the PLC's Start and feed hold need, so appended points follow soon
after they come.

With ``--bus`` the same stream goes through the running services instead
(docs/streaming.md): the request to the timescaler, which plans the windows as the gateway's
ring needs them, each checked by the kinematics stage and gated by the gateway; ``--execute``
starts it on the gateway's PLC (the gateway's Execute, its rules); without it the windows are
planned and checked through the stages, nobody executes them.  With ``--bus --execute``, ``--follow``
appends to the running stream through the services likewise (each row a command; a line
``end`` or the end of FILE closes the program).

Exit codes (README, "Command line"): 0 Done (or a dry run without a refusal), 2 invalid input,
3 a window refused (a limit, the gate), 4 the PLC did not answer, faulted (its fault text), ran
dry (Underrun: the planner did not keep up) or stopped without deltaplan asking; Ctrl-C stops
the path with the PLC's Stop (the feed hold), waits for rest and exits 130.
"""
from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys
import time
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, TextIO

from shared.errors import DeltaplanError, InputError
from shared.run_state import ErrorCode

from deltaplan.commands.plan import add_plan_options, points_from_args, settings_from_args

if TYPE_CHECKING:
    from shared.config import RobotConfig
    from shared.points import PointTable
    from shared.stream_messages import Effect

    from services.plc_gateway.client import ClientConfig
    from services.plc_gateway.stream import Window
    from services.timescaler.online import OnlineProgram
    from services.timescaler.windows import Window as PlannedWindow
    from services.timescaler.windows import WindowPlanner

#: default window length [s]
WINDOW_SECONDS = 0.25
#: exit code of a run ended by Ctrl-C (the shell's 128 + SIGINT, as the command line's)
INTERRUPTED = 130


def _say(text: str, file: TextIO | None = None) -> None:
    """One line to ``file`` (default stdout) in one write, flushed: the follow thread and the
    stream print side by side, and ``print`` writes a line and its newline apart."""
    out = sys.stdout if file is None else file
    out.write(f"{text}\n")
    out.flush()


class StreamFailed(DeltaplanError):
    """The PLC ended a stream other than Done: a Fault (its text), an Underrun (the feed hold
    after the ring ran down to its low-water mark), or a Stop deltaplan did not ask for."""

    exit_code = 4
    code = ErrorCode.PLC_FAULT


def register(sub: argparse._SubParsersAction) -> None:
    from shared import bus

    from services.plc_gateway.security_options import add_security_options

    p = sub.add_parser("stream", description=__doc__.split("\n\n")[0])
    add_plan_options(p, files=False)
    p.add_argument("--plc", metavar="opc.tcp://HOST:PORT", help="OPC UA endpoint of the PLC (planned here, "
                   "streamed to it directly)")
    p.add_argument("--bus", action="store_true",
                   help="through the running services instead of --plc: the timescaler plans, the kinematics "
                        "checks, the gateway streams to its PLC (docs/streaming.md)")
    bus.add_endpoint_option(p)
    p.add_argument("--execute", action="store_true",
                   help="stream to the PLC and move the robot (asks to type MOVE first); without it a dry run: "
                        "every window planned and checked, nothing written to the PLC")
    p.add_argument("--yes", action="store_true", help="with --execute: do not ask for MOVE (tests, CI)")
    p.add_argument("--windows", type=float, default=WINDOW_SECONDS, metavar="SECONDS",
                   help="window length [s] (default %(default)s; docs/planning.md, \"Windows\")")
    p.add_argument("--follow", metavar="FILE|-", default=None,
                   help="keep the program open: append the points of FILE's new lines (tailed) or of stdin (-) as "
                        "they come, a header line of the points file's columns first; a line 'end' (or EOF on "
                        "stdin) ends it; with --bus --execute: appended to the running services' stream")
    p.add_argument("--node-map", metavar="FILE", default=None,
                   help="node-id mapping of a real controller (TOML, docs/plc-interface.md)")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="OPC UA request timeout [s] (default %(default)s)")
    add_security_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shared.cli_options import robot_from_args
    from shared.limits import STREAM_LIMITS
    from shared.plc_interface import load_node_map
    from shared.segmenting import lazy_segments
    from shared.trajectory_check import check

    from deltaplan.confirm import confirm_motion
    from services.plc_gateway.client import ClientConfig, RetryPolicy
    from services.plc_gateway.security_options import security_from_args
    from services.timescaler.windows import WindowPlanner

    if args.bus:
        if args.plc:
            raise InputError("--bus and --plc: the gateway of the bus streams to its own PLC; give one of them")
        return _bus(args)
    if not args.plc:
        raise InputError("stream: give --plc opc.tcp://HOST:PORT (plan here, stream to it) or --bus")
    if not args.plc.startswith("opc.tcp://"):
        raise InputError(f"--plc: the PLC endpoint must look like opc.tcp://HOST:PORT, got {args.plc!r}")
    if not args.timeout > 0:
        raise InputError(f"--timeout must be positive, got {args.timeout!r}")
    robot = robot_from_args(args)
    points = points_from_args(args)
    settings = settings_from_args(args, points, robot)
    config = ClientConfig(endpoint=args.plc, security=security_from_args(args),
                          node_map=load_node_map(args.node_map), timeout=args.timeout,
                          retry=RetryPolicy(attempts=2, initial_delay=0.2, startup_grace=0.0),
                          application_name="deltaplan stream")
    if args.follow is not None:
        from services.timescaler.online import OnlineProgram
        follower = Follower(args.follow)
        program = OnlineProgram(points, settings, robot, check, args.windows, segments=lazy_segments)
        planner: WindowPlanner | _Online = _Online(program, follower)
    else:
        planner = WindowPlanner(lazy_segments(points, settings, robot, STREAM_LIMITS), robot, check, args.windows)
    if args.execute:
        confirm_motion("--execute", f"stream will MOVE the robot at {args.plc} along {args.points}.", args.yes)
    import logging
    for noisy in ("asyncua", "plc_gateway.client"):   # the one-line error says it all
        logging.getLogger(noisy).setLevel(logging.ERROR)
    go = _execute if args.execute else _dry_run
    return asyncio.run(go(config, planner, robot))


#: the line both ``--follow`` ways print when the input ends
END_OF_INPUT = "follow: end of input: the program ends at its last point"


def appended(effect: Effect) -> str:
    """The line of an accepted append (both ``--follow`` ways)."""
    return f"{effect.detail} (at sample {effect.sample}, t = {effect.t:.3f} s)"


def not_appended(exc: Exception) -> str:
    """The line of a refused append: the motion continues (both ``--follow`` ways)."""
    return f"error: {exc}; the motion continues"


class Follower:
    """The lines of FILE (tailed: at its end it waits for more) or of stdin (``-``), read in a
    thread as they come: :meth:`take` returns the complete lines so far (their line numbers)
    and whether the input ended (EOF on stdin, or a line ``end``).  It reads whatever is there
    at once (``os.read``), so lines written together are taken together: one batch."""

    POLL = 0.02          # [s] between reads at the end of a tailed file
    CHUNK = 1 << 16      # [bytes] a read at most

    def __init__(self, path: str) -> None:
        import queue
        import threading
        self.path = "<stdin>" if path == "-" else path
        if path == "-":
            self._fd, self._tail = sys.stdin.fileno(), False
        else:
            try:
                self._fd, self._tail = os.open(path, os.O_RDONLY), True
            except OSError as exc:
                raise InputError(f"--follow: cannot read {path}: {exc.strerror}", path=path) from None
        self._queue: queue.SimpleQueue[list[tuple[int, str]] | None] = queue.SimpleQueue()
        self._header: tuple[int, str] | None = None
        self.ended = False
        threading.Thread(target=self._read, name="follow", daemon=True).start()

    def _read(self) -> None:
        import codecs
        decode = codecs.getincrementaldecoder("utf-8")(errors="replace")
        buf, n = "", 0
        try:
            while True:
                chunk = os.read(self._fd, self.CHUNK)
                if not chunk:
                    if not self._tail:
                        break
                    time.sleep(self.POLL)
                    continue
                buf += decode.decode(chunk)
                *complete, buf = buf.split("\n")        # the last: a line being written
                batch: list[tuple[int, str]] = []
                for line in complete:
                    n += 1
                    if line.strip() == "end":
                        self._queue.put(batch)
                        return
                    batch.append((n, line.rstrip("\r")))
                if batch:
                    self._queue.put(batch)
        finally:
            self._queue.put(None)

    def take(self) -> list[tuple[int, str]]:
        """The complete lines read since the last call (sets :attr:`ended` at the input's end)."""
        out: list[tuple[int, str]] = []
        while not self._queue.empty():
            item = self._queue.get()
            if item is None:
                self.ended = True
            else:
                out.extend(item)
        return out

    def batch(self) -> PointTable | None:
        """The points of the complete lines read since the last call (None if there are none: the
        header line, comments and blank lines are no points), parsed as the rows of the file
        they are (an error names the row); sets :attr:`ended` at the input's end."""
        from shared.points import parse_points
        lines = self.take()
        rows = [(n, line) for n, line in lines if line.strip() and not line.lstrip().startswith("#")]
        if rows and self._header is None:
            self._header, rows = rows[0], rows[1:]
        if not rows:
            return None
        assert self._header is not None
        first = next(n for n, line in lines if n > self._header[0])
        body = [line for n, line in lines if n >= first]
        # the header, then comment lines up to the batch's first line: the parser's rows are the file's lines
        text = "\n".join([self._header[1], *["#"] * (first - 2), *body]) + "\n"
        return parse_points(text, self.path)


class _Online:
    """An :class:`~services.timescaler.online.OnlineProgram` fed by a :class:`Follower`: a thread
    appends each batch of complete lines (a line with its effect, or a one-line error: the motion
    continues) and closes the program at the input's end, changing it under :attr:`lock`, so
    planning an appended part never holds up the PLC's heartbeat: the executing source takes
    the lock without waiting, and an appended part is planned beside it
    (``OnlineProgram.plan_append``), only added under the lock.  Iterates its
    windows, waiting for input while it has none (the dry run)."""

    def __init__(self, program: OnlineProgram, follower: Follower) -> None:
        import threading
        self.program, self.follower = program, follower
        self.cycle = program.cycle
        self.lock = threading.Lock()
        self.closed = False
        threading.Thread(target=self._follow, name="append", daemon=True).start()

    def _follow(self) -> None:
        while not self.closed:
            time.sleep(Follower.POLL)
            try:
                points = self.follower.batch()
                if points is not None:
                    planned = self.program.plan_append(points)   # beside the stream
                    with self.lock:
                        effect = self.program.take_append(planned)
                    _say(appended(effect))
            except DeltaplanError as exc:
                _say(not_appended(exc), file=sys.stderr)
            with self.lock:
                if self.follower.ended:
                    self.closed = True
                    self.program.close()
                    _say(END_OF_INPUT)

    def __iter__(self) -> _Online:
        return self

    def __next__(self) -> PlannedWindow:
        while True:
            with self.lock:
                if self.program.finished():
                    raise StopIteration
                w = self.program.next_window()
            if w is not None:
                return w
            time.sleep(Follower.POLL)


def _timed(planner: WindowPlanner | _Online) -> Iterator[tuple[float, PlannedWindow]]:
    """The planner's windows with the seconds each took to plan (its errors raised as they come)."""
    while True:
        t0 = time.perf_counter()
        try:
            w = next(planner)
        except StopIteration:
            return
        yield time.perf_counter() - t0, w


def _line(w: PlannedWindow, seconds: float, ring: str) -> str:
    return (f"window {w.index}: t = {w.task.t[0]:.3f}-{w.task.t[-1]:.3f} s, {w.samples} samples, planned in "
            f"{seconds * 1e3:.1f} ms, {ring}")


async def _dry_run(config: ClientConfig, planner: WindowPlanner | _Online, robot: RobotConfig) -> int:
    """Every window planned and through the gate; the PLC read (its ring, the first-sample rule),
    never written."""
    from services.plc_gateway.client import PlcClient
    from services.plc_gateway.stream import Window, first_sample_problem, refusal, window_problem

    async with PlcClient(config) as plc:
        limits = await plc.stream_limits()
        previous = None
        count = samples = 0
        for seconds, w in _timed(planner):
            win = Window(w.offset, w.joint)
            problem = (await first_sample_problem(plc, win, robot) if w.index == 0
                       else None) or window_problem(win, previous, robot, planner.cycle)
            if problem is not None:
                raise refusal(problem, win, "; dry run: nothing was written to the PLC")
            _say(_line(w, seconds, "gate passed (dry run: not written)"))
            previous, count, samples = win.joint, count + 1, samples + win.samples
    _say(f"dry run: {count} windows, {samples} samples, {(samples - 1) * planner.cycle:.3f} s planned and "
          f"checked against the gate; nothing written to the PLC {config.endpoint} (its ring: "
          f"{limits.capacity} samples, low-water mark {limits.low_water}); --execute streams it")
    return 0


async def _execute(config: ClientConfig, planner: WindowPlanner | _Online, robot: RobotConfig) -> int:
    """Stream the windows as they are planned; Ctrl-C (SIGINT) a path Stop and exit 130."""
    from shared.plc_interface import PlcState, StreamState

    from services.plc_gateway.client import PlcClient, StreamStatus
    from services.plc_gateway.stream import StreamOptions, Window, controlled_stop, stream_to_plc

    seen = {"read": 0}

    def on_status(st: StreamStatus) -> None:
        seen["read"] = max(st.read_index, 0)

    def source(capacity: int) -> Iterator[Window]:
        for seconds, w in _timed(planner):
            ahead = max(w.offset - seen["read"], 0)      # written and not yet commanded
            _say(_line(w, seconds, f"ring {ahead} of {capacity} samples before it"))
            yield Window(w.offset, w.joint)

    def online(online: _Online, capacity: int, target: int) -> Iterator[Window | None]:
        """The program's windows as the ring has room (the feeder asks), and while it waits for
        points samples at rest up to ``target`` ahead only (an appended point starts after them)."""
        program, holding = online.program, False
        while True:
            if not online.lock.acquire(blocking=False):
                yield None                      # points being appended: the ring's lead meanwhile
                continue
            try:
                if program.finished():
                    return
                ahead = program.given() - seen["read"]
                t0 = time.perf_counter()
                w = program.next_window()
                hold = program.hold() if w is None and ahead < target else None
            finally:
                online.lock.release()
            if w is None:
                if hold is not None and not holding:
                    _say(f"holding at rest from sample {hold.offset} (t = {hold.offset * program.cycle:.3f} s): "
                         f"waiting for points")
                holding = holding or hold is not None
                yield None if hold is None else Window(hold.offset, hold.joint)
                continue
            holding = False
            _say(_line(w, time.perf_counter() - t0, f"ring {max(ahead, 0)} of {capacity} samples before it"))
            yield Window(w.offset, w.joint)

    async with PlcClient(config) as plc:
        limits = await plc.stream_limits()
        options = StreamOptions(keep_fill=False)
        if isinstance(planner, _Online):
            target = limits.low_water + 2 + options.lead + planner.program.size
            feed: Iterable[Window | None] = online(planner, limits.capacity, target)
        else:
            feed = source(limits.capacity)
        task = asyncio.ensure_future(stream_to_plc(plc, feed, robot, planner.cycle, options=options,
                                                   on_status=on_status))
        loop = asyncio.get_running_loop()
        interrupted = asyncio.Event()

        def on_sigint() -> None:
            interrupted.set()
            task.cancel()
        loop.add_signal_handler(signal.SIGINT, on_sigint)
        try:
            report = await task
        except asyncio.CancelledError:
            if not interrupted.is_set():
                raise
            what, st = await controlled_stop(plc, options=options)
            done = {"stopped": f"path Stop (feed hold): the robot at rest at sample {st.read_index}",
                    "aborted": "the stream aborted before Start: nothing moved",
                    "idle": f"the PLC {st.state.name}"}[what]
            _say(f"interrupted: {done}", file=sys.stderr)
            return INTERRUPTED
        finally:
            loop.remove_signal_handler(signal.SIGINT)
    fin = report.final
    assert fin is not None
    how = (f"{report.samples} samples in {report.windows} windows, first motion after "
           f"{report.first_motion_s * 1e3:.0f} ms, {report.seconds:.2f} s in all, the ring at least "
           f"{report.min_ahead} samples ahead")
    if fin.state == PlcState.Done:
        _say(f"Done: {how}")
        return 0
    if fin.stream_state == StreamState.Underrun:
        raise StreamFailed(f"Underrun: {fin.fault_text or 'the ring ran down to its low-water mark'} ({how})")
    if fin.state == PlcState.Fault:
        raise StreamFailed(f"Fault at sample {fin.read_index}: {fin.fault_text or 'no fault text'} ({how})")
    raise StreamFailed(f"the PLC stopped at sample {fin.read_index} ({fin.state.name}, stream "
                       f"{fin.stream_state.name}) without deltaplan asking ({how})")


def _bus(args: argparse.Namespace) -> int:
    """``--bus``: the stream through the running services (shared/stream_client.py)."""
    import threading

    from shared import bus
    from shared.cli_options import robot_from_args
    from shared.stream_client import StreamClient

    from deltaplan.confirm import confirm_motion
    from deltaplan.execution import ExecutionError

    if args.follow and not args.execute:
        raise InputError("--follow needs --execute: appends go to a running stream")
    robot = robot_from_args(args)
    points = points_from_args(args)
    settings = settings_from_args(args, points, robot)
    if args.execute:
        confirm_motion("--execute", f"stream will MOVE the robot of the gateway on {args.endpoint or 'the bus'} "
                       f"along {args.points}.", args.yes)
    last = threading.Event()
    with bus.open_session(args.endpoint) as session, StreamClient(session, robot.name) as client:
        h = client.start(points, settings, window_s=args.windows, execute=args.execute, follow=bool(args.follow),
                         on_window=lambda w: last.set() if w.last else None)
        _say(f"run {h.run}: first window through the stages after {h.first_window_s * 1e3:.0f} ms")
        if not args.execute:
            if not last.wait(600.0):
                raise InputError(f"run {h.run}: the last window did not come within 600 s")
            _say(f"planned: {h.windows} windows, {h.samples} samples through the timescaler and the kinematics; "
                 f"nobody executes them (--execute streams them to the gateway's PLC)")
            return 0
        if args.follow:
            threading.Thread(target=_follow, args=(h, args.follow), daemon=True).start()
        out = h.wait(timeout=365 * 86400.0)
    if out.ok:
        _say(f"Done: {out.status.detail}")
        return 0
    code = h.error.code if h.error is not None else "failed"
    raise ExecutionError(f"run {out.run} {out.status.state}: {out.status.detail}", code=code,
                         state=out.status.state)


def _follow(h, source: str) -> None:
    """Append the points of each batch of lines of ``source`` (a tailed file or ``-``) to the
    stream ``h`` as they come, then close it at the input's end (``end`` or EOF on stdin)."""
    try:
        follower = Follower(source)
        while not follower.ended:
            time.sleep(Follower.POLL)
            try:
                points = follower.batch()
                if points is not None:
                    _say(appended(h.append(points)))
            except DeltaplanError as exc:
                _say(not_appended(exc), file=sys.stderr)
        h.close()
        _say(END_OF_INPUT)
    except DeltaplanError as exc:
        _say(f"follow: {exc}", file=sys.stderr)
