"""The timescaler's streamed runs on the bus: the adapter of
:class:`~services.timescaler.stream_host.StreamHost` (docs/streaming.md).

Attached to the timescaler's stage service (its session; ``StageService(attach=...)``), it
subscribes to ``run/*/stream`` (requests), ``run/*/command`` (online commands),
``deltaplan/<robot>/progress`` (the ring's read index) and ``run/*/status`` (a terminal state
ends the run here), and publishes ``run/<run>/task_window``, ``run/<run>/ack`` and the run's
``error``.  Zenoh callbacks only queue; one thread owns the host: it takes the queued events,
then gives out every window the ring needs, and waits for the next event (at most
:data:`TICK` s).
"""
from __future__ import annotations

import logging
import os
import threading
from collections import deque
from typing import Any

from shared import bus, keys
from shared.codec import DecodeError
from shared.config import RobotConfig
from shared.envelope import Message
from shared.errors import DeltaplanError, InputError
from shared.messages import TERMINAL_STATES, Progress, Status
from shared.registry import decode, decode_on_key
from shared.service import StageService, error_from_exception
from shared.stream_messages import StreamAck, StreamCommand, StreamRequest
from shared.trajectory_check import check

from services.timescaler.stream_host import LEAD_S, StreamHost

log = logging.getLogger("timescaler")

#: the longest the host's thread sleeps without an event [s]
TICK = 0.01
#: what the host subscribes to (run kinds) and the message type each must be
_TYPES: dict[str, type[Message]] = {"stream": StreamRequest, "command": StreamCommand, "status": Status}


#: the environment variable of the lead [s of program time] (default ``LEAD_S``): a PLC whose
#: clock runs faster than the wall clock (``--time-scale``) needs more program time ahead
ENV_LEAD = "DELTAPLAN_STREAM_LEAD"


def attach(session: Any, stage: StageService[Any]) -> Any:
    """The stage service's ``attach`` (services/timescaler/__main__.py): the streamed runs of the
    stage's robot on its session, with the lead of ``$DELTAPLAN_STREAM_LEAD`` [s] if set."""
    lead = os.environ.get(ENV_LEAD, "")
    try:
        lead_s = float(lead) if lead else LEAD_S
    except ValueError:
        raise InputError(f"${ENV_LEAD}: {lead!r} is not a number of seconds") from None
    return StreamService(stage.robot, name=stage.name, lead_s=lead_s).attach(session, stage)


class StreamService:
    """The bus side of a :class:`StreamHost` for ``robot``; :meth:`attach` is the stage
    service's ``attach``."""

    def __init__(self, robot: RobotConfig, *, lead_s: float = LEAD_S, name: str = "timescaler") -> None:
        self.robot, self.name = robot, name
        self.host = StreamHost(robot, check, lead_s=lead_s)
        self._events: deque[tuple[str, str, Any]] = deque()
        self._cond = threading.Condition()
        self._stop = False
        self._first: set[str] = set()          # runs whose first window is out
        self.session: Any = None
        self.source = name
        self.stage: StageService[Any] | None = None

    # ------------------------------------------------------------------ Zenoh callbacks
    def _on_run(self, key: str, payload: bytes, _recv_ns: int) -> None:
        parsed = keys.try_parse_key(key)
        if parsed is None or parsed.run is None or parsed.robot != self.robot.name:
            return
        kind, run = parsed.kind, parsed.run
        if self.stage is not None and not self.stage.owns(run):
            return                              # another shard's run
        if kind == "status" and run not in self.host.runs:
            return                              # (read by the thread only: a stale miss is harmless)
        try:
            msg = decode_on_key(payload, key, parsed.robot, run, kind, _TYPES[kind])
        except DecodeError as exc:
            log.warning("%s: bad message (%d bytes): %s", key, len(payload), exc)
            if kind == "stream":
                self._push("error", run, exc)
            elif kind == "command":            # refused; the stream goes on
                self._push("ack", run, StreamAck(seq=-1, kind=None, accepted=False, code=str(exc.code),
                                                 message=f"a command that does not decode refused: {exc}"))
            return
        self._push(kind, run, msg)

    def _on_progress(self, key: str, payload: bytes, _recv_ns: int) -> None:
        try:
            msg = decode(payload)
        except DecodeError:
            return
        if isinstance(msg, Progress) and msg.run:
            self._push("progress", msg.run, (msg.index, None if msg.ring is None else msg.ring.capacity))

    def _push(self, kind: str, run: str, item: Any) -> None:
        with self._cond:
            self._events.append((kind, run, item))
            self._cond.notify()

    # ------------------------------------------------------------------ the host's thread
    def _publish(self, msg: Message, run: str, kind: str) -> None:
        msg = msg.with_envelope(run=run, robot=self.robot.name, source=self.source)
        key = keys.run_key(self.robot.name, run, kind)
        if kind == "task_window" and run not in self._first:
            self._first.add(run)
            bus.put_matched(self.session, key, msg.to_msgpack(), 1.0)   # the kinematics may be new
        else:
            bus.put_raw(self.session, key, msg.to_msgpack())

    def _error(self, run: str, exc: BaseException) -> None:
        self._first.discard(run)
        self._publish(error_from_exception(self.name, exc), run, "error")

    def _take(self, kind: str, run: str, item: Any) -> None:
        host = self.host
        if kind == "progress":
            host.progress(run, *item)
        elif kind == "error":
            self._error(run, item)
        elif kind == "stream":
            try:
                host.start(item)
                log.info("run %s: streaming %d points in windows of %d samples", run, len(item.points),
                         host.runs[run].size)
            except DeltaplanError as exc:
                log.info("run %s: stream refused: %s", run, exc)
                self._error(run, exc)
        elif kind == "ack":
            self._publish(item, run, "ack")
        elif kind == "command":
            ack = host.command(item)
            log.info("run %s: %s %d: %s", run, item.kind, item.seq,
                     "accepted" if ack.accepted else ack.message)
            self._publish(ack, run, "ack")
        elif kind == "status" and item.state in TERMINAL_STATES and run in host.runs:
            host.finish(run)
            self._first.discard(run)
            log.info("run %s: stream ended (%s)", run, item.state)

    def _pump(self) -> None:
        for run in list(self.host.runs):
            while True:
                try:
                    window = self.host.due(run)
                except DeltaplanError as exc:
                    log.info("run %s: stream stopped: %s", run, exc)
                    self._error(run, exc)
                    break
                if window is None:
                    break
                sr = self.host.runs.get(run)
                log.debug("run %s: window %d at %d out (read %s)", run, window.index, window.offset,
                          None if sr is None else sr.read)
                self._publish(window, run, "task_window")
                if window.last:
                    log.info("run %s: last window out (%d samples)", run, window.offset + window.task.samples)

    def _loop(self) -> None:
        while True:
            with self._cond:
                if not self._events and not self._stop:
                    self._cond.wait(TICK if self.host.runs else 0.5)
                if self._stop:
                    return
                events = list(self._events)
                self._events.clear()
            for event in events:
                try:
                    self._take(*event)
                except Exception:
                    log.exception("run %s: %s failed", event[1], event[0])
            try:
                self._pump()
            except Exception:
                log.exception("streaming failed")
            for run in self.host.drop_idle():
                self._first.discard(run)
                log.info("run %s: stream dropped: idle for %g s", run, self.host.idle_s)

    def attach(self, session: Any, stage: StageService[Any]) -> Any:
        """Subscribe on ``session`` and start the host's thread; returns the closer."""
        self.session, self.source, self.stage = session, stage.service_name, stage
        robot = self.robot.name
        subs = [bus.subscribe_raw(session, keys.stage_input(robot, kind), self._on_run) for kind in _TYPES]
        subs.append(bus.subscribe_raw(session, keys.progress_key(robot), self._on_progress))
        thread = threading.Thread(target=self._loop, name="timescaler-streams", daemon=True)
        thread.start()

        def close() -> None:
            for s in subs:
                s.undeclare()
            with self._cond:
                self._stop = True
                self._cond.notify()
            thread.join(5.0)
        return close
