"""A client of a streamed run (docs/streaming.md): start a stream through the running services,
change it while the robot moves, wait for its end.

::

    from shared import bus
    from shared.stream_client import StreamClient

    with bus.open_session(endpoint) as session, StreamClient(session, "rl5-1450") as client:
        h = client.start(points, settings, on_progress=lambda p: print(p.index))
        effect = h.append(more_points)     # an Effect: the stream sample and time it takes effect
        h.stop(); h.resume()
        outcome = h.wait()                 # the run's final Status (done / aborted / failed)

:meth:`StreamClient.start` puts the :class:`~shared.stream_messages.StreamRequest`; with
``execute`` (the default) also the Execute at once (the gateway takes it by the batch rules:
freshness, a run goes to the PLC once; it readies the PLC's ring while the first windows are
planned, waiting up to its ``plan_wait`` for the first), then waits for the run's first joint
window (or the stage's Error that refused the request).  A command is
answered by the timescaler's :class:`~shared.stream_messages.StreamAck`: accepted, its
:class:`Effect`; refused, :class:`CommandRefused` naming why (the motion goes on).  A stage's
Error of the run is a :class:`~shared.client.RemoteError`; no answer in time a
:class:`~shared.errors.TransportError` naming who did not answer.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from shared import bus, keys
from shared.client import RemoteError
from shared.envelope import Message
from shared.errors import DeltaplanError, TransportError
from shared.messages import TERMINAL_STATES, Error, Execute, Progress, Status
from shared.points import Point, PointTable
from shared.settings import PlanSettings
from shared.stream_messages import CommandKind, Effect, JointWindow, StreamAck, StreamCommand, StreamRequest

SOURCE = "deltaplan-stream"


class CommandRefused(DeltaplanError):
    """The timescaler refused a stream command; ``code`` says why (``point``, ``no_stream``,
    ``stale``...), the message names the command.  The motion goes on as before."""

    exit_code = 3

    def __init__(self, ack: StreamAck) -> None:
        super().__init__(ack.message or f"{ack.kind} {ack.seq} refused ({ack.code})", seq=ack.seq,
                         kind=str(ack.kind or ""))
        self.code = ack.code


@dataclass(frozen=True)
class StreamOutcome:
    """How a stream ended: ``status`` the run's final Status, ``windows`` and ``samples`` the
    joint windows seen, ``first_window_s`` / ``first_motion_s`` seconds from the request to the
    first joint window and to the first Progress (NaN: none)."""

    run: str
    status: Status
    windows: int
    samples: int
    first_window_s: float
    first_motion_s: float

    @property
    def ok(self) -> bool:
        return self.status.state == "done"


class StreamHandle:
    """One streamed run (made by :meth:`StreamClient.start`)."""

    def __init__(self, client: StreamClient, run: str, on_progress: Callable[[Progress], Any] | None,
                 on_window: Callable[[JointWindow], Any] | None) -> None:
        self.client, self.run = client, run
        self._on_progress, self._on_window = on_progress, on_window
        self._cond = threading.Condition()
        self._acks: dict[int, StreamAck] = {}
        self._seq = 0
        self.error: Error | None = None
        self.status: Status | None = None
        self.final: Status | None = None
        self.progress: Progress | None = None
        self.windows = 0
        self.samples = 0
        self.t0 = time.monotonic()
        self.first_window_s = float("nan")
        self.first_motion_s = float("nan")
        session, robot = client.session, client.robot
        self._subs = [bus.subscribe(session, keys.run_prefix(robot, run), self._on_message),
                      bus.subscribe(session, keys.progress_key(robot), self._on_message)]

    # ------------------------------------------------------------------ what arrives
    def _on_message(self, key: str, msg: Message) -> None:
        if msg.run != self.run:
            return
        with self._cond:
            if isinstance(msg, JointWindow):
                self.windows += 1
                self.samples = max(self.samples, msg.offset + len(msg.joint.t))
                if self.windows == 1:
                    self.first_window_s = time.monotonic() - self.t0
            elif isinstance(msg, Progress):
                if self.progress is None:
                    self.first_motion_s = time.monotonic() - self.t0
                self.progress = msg
            elif isinstance(msg, StreamAck):
                self._acks[msg.seq] = msg
            elif isinstance(msg, Error) and self.error is None:
                self.error = msg
            elif isinstance(msg, Status):
                self.status = msg
                if msg.state in TERMINAL_STATES:
                    self.final = msg
            self._cond.notify_all()
        if isinstance(msg, Progress) and self._on_progress is not None:
            self._on_progress(msg)
        elif isinstance(msg, JointWindow) and self._on_window is not None:
            self._on_window(msg)

    def _wait(self, what: str, ready: Callable[[], Any], timeout: float, who: str) -> Any:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                got = ready()
                if got:
                    return got
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TransportError(f"the {who} did not answer within {timeout:g} s: {what} of run "
                                         f"{self.run}", stage=who, run=self.run)
                self._cond.wait(left)

    def wait_first_window(self, timeout: float = 10.0) -> None:
        """Until the run's first joint window is out (or a stage's Error: RemoteError)."""
        self._wait("the first window", lambda: self.windows or self.error, timeout, "kinematics")
        if self.windows == 0 and self.error is not None:
            raise RemoteError(self.error)

    # ------------------------------------------------------------------ commands
    def command(self, kind: CommandKind, points: list[Point] | PointTable = (), *,  # type: ignore[assignment]
                timeout: float = 5.0) -> Effect:
        """Send one command and wait for its acknowledgement: its :class:`Effect`, or
        :class:`CommandRefused`."""
        pts = list(points.points) if isinstance(points, PointTable) else list(points)
        with self._cond:
            self._seq += 1
            seq = self._seq
        msg = StreamCommand(kind=kind, seq=seq, points=pts, run=self.run, robot=self.client.robot,
                            source=SOURCE)
        self.client.put(msg)
        # the answer of its seq; a command that did not decode is answered with seq -1
        ack: StreamAck = self._wait(f"{kind} {seq}", lambda: self._acks.pop(seq, None) or self._acks.pop(-1, None),
                                    timeout, "timescaler")
        if not ack.accepted:
            raise CommandRefused(ack)
        return Effect(kind, ack.sample, ack.t, ack.detail)

    def append(self, points: list[Point] | PointTable, **kw: Any) -> Effect:
        """More points at the program's end."""
        return self.command(CommandKind.APPEND, points, **kw)

    def retarget(self, points: list[Point] | PointTable, **kw: Any) -> Effect:
        """Replace what is not yet given out by a path through ``points``."""
        return self.command(CommandKind.RETARGET, points, **kw)

    def stop(self, **kw: Any) -> Effect:
        """A path stop within the limits."""
        return self.command(CommandKind.STOP, **kw)

    def resume(self, **kw: Any) -> Effect:
        """Go on after a stop."""
        return self.command(CommandKind.RESUME, **kw)

    def close(self, **kw: Any) -> Effect:
        """No more appends (a ``follow`` stream): the program's end ends the stream."""
        return self.command(CommandKind.CLOSE, **kw)

    # ------------------------------------------------------------------ the end
    def wait(self, timeout: float = 600.0) -> StreamOutcome:
        """Until the run's final Status (done, aborted, failed); a stage's Error before any window
        is a RemoteError."""
        self._wait("the end", lambda: self.final or (self.error if self.windows == 0 else None), timeout,
                   "plc_gateway")
        if self.final is None and self.error is not None:
            raise RemoteError(self.error)
        assert self.final is not None
        return StreamOutcome(self.run, self.final, self.windows, self.samples, self.first_window_s,
                             self.first_motion_s)

    def detach(self) -> None:
        """Stop listening (the run goes on)."""
        for s in self._subs:
            s.undeclare()
        self._subs = []


class StreamClient:
    """Streamed runs of ``robot`` on an open bus ``session``; a context manager that closes the
    handles it made."""

    def __init__(self, session: Any, robot: str) -> None:
        self.session, self.robot = session, keys.validate_name(robot, "robot")
        self._handles: list[StreamHandle] = []
        # one long-lived publisher a kind, on a key no run has: whether a service listens to
        # the kind is known at once (a publisher declared per put learns it only a moment later)
        self._probes = {kind: session.declare_publisher(keys.run_key(self.robot, "probe", kind))
                        for kind in ("stream", "execute", "command")}

    def put(self, msg: Message) -> None:
        """Put ``msg`` on its run's key of its kind: at once when a subscriber of the kind is
        known, else once one is (up to 1 s; a service that has just started)."""
        key = keys.run_key(self.robot, msg.run, str(msg.KIND))
        if bus.is_matching(self._probes[str(msg.KIND)]):
            bus.put_raw(self.session, key, msg.to_msgpack())
        else:
            bus.put_matched(self.session, key, msg.to_msgpack(), 1.0)

    def __enter__(self) -> StreamClient:
        return self

    def __exit__(self, *exc: object) -> None:
        for h in self._handles:
            h.detach()
        for probe in self._probes.values():
            probe.undeclare()

    def start(self, points: PointTable, settings: PlanSettings, *, window_s: float = 0.25,
              execute: bool = True, follow: bool = False, run: str | None = None, timeout: float = 10.0,
              on_progress: Callable[[Progress], Any] | None = None,
              on_window: Callable[[JointWindow], Any] | None = None) -> StreamHandle:
        """Start a streamed run of ``points``; with ``execute``, start it on the PLC (the gateway's
        Execute, put at once) and wait for its first joint window, else only plan it (its windows as fast
        as they are planned, nobody executes them).  ``on_progress`` is called with every
        Progress of the run (the sample executed, where the robot is), ``on_window`` with every
        joint window (on the bus's callback thread: keep them short).  ``follow``: the program
        takes appends until :meth:`StreamHandle.close` (the robot waits at rest at its end)."""
        run = run or keys.new_run_id()
        h = StreamHandle(self, run, on_progress, on_window)
        self._handles.append(h)
        req = StreamRequest.of(points, settings, window_s=window_s, paced=execute, follow=follow, run=run,
                               robot=self.robot, source=SOURCE)
        self.put(req)
        if execute:
            # at once: the gateway readies the PLC's ring while the first windows are planned
            # (it waits up to its plan_wait for the first)
            self.put(Execute(run=run, robot=self.robot, source=SOURCE))
            h.wait_first_window(timeout)
        return h
