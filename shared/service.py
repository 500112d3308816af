"""The generic stage service: subscribe, decode, shard, handle, publish output or Error.

A stage is a pure function ``handler(message, robot) -> output`` plus this runner::

    # services/segmenter/__main__.py
    import sys
    from shared.service import main
    from services.segmenter.service import handle      # handle(msg: PlanRequest, robot) -> Segments

    sys.exit(main(sys.argv[1:], name="segmenter", input_kind="request",
                  output_kind="segments", handler=handle))

What the runner does for each sample on ``deltaplan/<robot>/run/*/<input_kind>``:

1. skips runs of other shards (``shard_of(run, n) != k``) before decoding anything;
2. decodes strictly; a malformed payload costs one log line and an ``Error`` (code ``decode``)
   on ``.../run/<run>/error``; a payload whose envelope names another run or robot than its key,
   or a type not in ``input_types``, likewise;
3. calls the handler on a worker thread (lanes decouple it from Zenoh's callback thread, so
   a slow plan blocks nothing; see Fair serving below);
4. publishes what it returns: a message, a list of messages, or ``None`` (nothing).  Each goes to
   ``.../run/<run>/<KIND>`` when its type declares a kind (``Error`` -> ``error``, a report type
   -> ``report``), else to ``.../run/<run>/<output_kind>``.  The envelope is filled in: run and
   robot of the input, source = the service name.  Each output waits up to 1 s for a matching
   subscriber to be known (Zenoh drops a put its session believes nobody wants, and a session
   learns of a just-restarted next stage a moment late);
5. turns an exception into an ``Error``: a :class:`DeltaplanError` keeps its ``code``,
   ``message`` and context (``point``, ``segment`` and the rest in ``details``); any other
   exception is ``code="internal"`` (its traceback is logged).

Admission control: at most ``max_queue`` runs (default 256) and ``max_queue_bytes`` of payload
(default 512 MiB) wait for the worker.  A run beyond either is refused at once with an ``Error``
of code ``busy`` that says how many runs and bytes were waiting and the limit (the client's
``RemoteError`` exits 4, like an unreachable bus: try again later); its payload is dropped in the
Zenoh callback, so a flood of requests costs the service a key string per refused run, not its
memory.

Fair serving: two lanes, each FIFO with its own worker threads: ``workers`` (default 1) serve
small runs, ``large_workers`` (default 1) large ones, so a large run waits only for large runs
and never delays a small one by more than the interleaving of threads (the GIL).  A run is
large when its payload is over ``large_bytes`` (default 1 MiB: decoding it is work too; None:
no such rule), or when the stage's ``is_large(message)`` says so once a small-lane worker has
decoded it (the segmenter: a request of over ``large_points`` points; shared.limits).  What no
run may exceed (points, segments, samples) the handlers refuse before their work
(:mod:`shared.limits`, code ``too_large``).

The service holds the liveliness token ``deltaplan/<robot>/alive/<service>`` (declared after its
subscriber, so "alive" means "listening") and answers ``get`` on the same key with an
:class:`~shared.messages.Alive` (version, pid, host, shard).  With ``--shard k/n`` and n > 1 the
service name is ``<name>-<k>of<n>``.  SIGINT / SIGTERM stop it cleanly, without a traceback.
"""
from __future__ import annotations

import argparse
import logging
import os
import socket
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Generic, TypeVar, cast

from shared import bus, keys
from shared.codec import DecodeError
from shared.config import RobotConfig, load_robot
from shared.envelope import Message
from shared.errors import BusyError, DeltaplanError, ShortenFilter
from shared.lifetime import ENV_PARENT, watch_parent  # noqa: F401 - re-exported for the services
from shared.messages import Alive, Error
from shared.registry import decode
from shared.version import package_version

#: the message type a stage consumes (its ``input_types``; Message when it takes any)
In = TypeVar("In", bound=Message)
Handler = Callable[[In, RobotConfig], "Message | Sequence[Message] | None"]
#: ``attach(session, service) -> close`` (StageService's ``attach``)
Attach = Callable[[Any, "StageService[Any]"], Callable[[], None]]
ENV_SHARD = "DELTAPLAN_SHARD"
MAX_QUEUE = 256              # runs waiting for the worker
MAX_QUEUE_BYTES = 512 << 20  # their payloads, bytes
WORKERS = 1                  # threads serving small runs
LARGE_WORKERS = 1            # threads serving large runs
LARGE_BYTES = 1 << 20        # a payload over this is a large run

log = logging.getLogger("deltaplan.service")


def _plain_value(value: Any) -> Any:
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if isinstance(value, (list, tuple)) and all(isinstance(v, (str, int, float, bool)) or v is None
                                                for v in value):
        return list(value)
    return repr(value)


def error_from_exception(stage: str, exc: BaseException) -> Error:
    """The ``Error`` message of an exception raised by a handler."""
    if isinstance(exc, DeltaplanError):
        ctx = dict(exc.context)
        point = ctx.pop("point", None)
        segment = ctx.pop("segment", None)
        details = {k: _plain_value(v) for k, v in ctx.items()}
        details["exception"] = type(exc).__name__
        return Error(stage=stage, code=exc.code, message=exc.message,
                     point=None if point is None else str(point),
                     segment=None if segment is None else str(segment), details=details)
    return Error(stage=stage, code="internal",
                 message=f"internal error: {type(exc).__name__}: {exc}",
                 details={"exception": type(exc).__name__})


class Lanes:
    """Two FIFO lanes of work items, small and large, for the worker threads of each lane.
    ``get`` blocks until an item of its lane is there, or returns None once closed and empty."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.items: dict[bool, deque] = {False: deque(), True: deque()}
        self.closed = False

    def put(self, item: tuple, large: bool = False) -> None:
        with self.cond:
            self.items[large].append(item)
            self.cond.notify_all()

    def get(self, large: bool = False, block: bool = True) -> tuple | None:
        with self.cond:
            while True:
                if self.items[large]:
                    return self.items[large].popleft()
                if self.closed or not block:
                    return None
                self.cond.wait()

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()

    def __len__(self) -> int:
        with self.cond:
            return len(self.items[False]) + len(self.items[True])


class StageService(Generic[In]):
    """Runs ``handler`` for every ``input_kind`` message of ``robot``'s runs in shard ``k/n``.

    :param name: service name (liveliness token, ``source`` of outputs, ``stage`` of errors)
    :param input_kind: the run kind consumed, e.g. ``"request"``
    :param output_kind: the run kind of outputs whose type declares no kind, e.g. ``"segments"``
    :param handler: ``handler(message, robot) -> Message | list[Message] | None``
    :param robot: the robot config handed to the handler; its name is the key's ``<robot>``
    :param shard: ``(k, n)``: take the runs with ``shard_of(run, n) == k``
    :param input_types: accepted message classes (others -> Error); ``None`` = any
    :param workers: threads serving small runs; ``large_workers``: large runs
    :param large_bytes: a payload over this many bytes is a large run (None: no byte rule)
    :param is_large: ``is_large(message) -> bool``, after decoding: a large run
    :param also: more run kinds consumed by the same handler, through the same lanes (the
        kinematics stage's ``task_window``: the handler tells the types apart)
    :param attach: ``attach(session, service) -> close``: more of the stage on its session
        (the timescaler's stream host, services/timescaler/stream_service.py), called once the
        subscriptions are declared; ``close()`` on the way out
    """

    def __init__(self, name: str, input_kind: str, output_kind: str | None, handler: Handler[In], *,
                 robot: RobotConfig, shard: tuple[int, int] = (0, 1), version: str | None = None,
                 endpoint: str | None = None,
                 input_types: Iterable[type[In]] | None = None,
                 max_queue: int = MAX_QUEUE, max_queue_bytes: int = MAX_QUEUE_BYTES,
                 workers: int = WORKERS, large_workers: int = LARGE_WORKERS,
                 large_bytes: int | None = LARGE_BYTES,
                 is_large: Callable[[In], bool] | None = None,
                 also: Iterable[str] = (),
                 attach: Attach | None = None) -> None:
        keys.validate_name(name, "service name")
        keys.stage_input(robot.name, input_kind)  # validates robot name and kind
        self.also = tuple(also)
        for kind in self.also:
            keys.stage_input(robot.name, kind)
        if output_kind is not None:
            keys.stage_input(robot.name, output_kind)
        k, n = shard
        if n < 1 or not 0 <= k < n:
            raise ValueError(f"shard {k}/{n}: need 0 <= k < n")
        if max_queue < 1 or max_queue_bytes < 1:
            raise ValueError(f"max_queue {max_queue}, max_queue_bytes {max_queue_bytes}: "
                             f"need at least 1")
        if workers < 1 or large_workers < 1:
            raise ValueError(f"workers {workers}, large_workers {large_workers}: need at least 1")
        self.name = name
        self.service_name = name if n == 1 else f"{name}-{k}of{n}"
        self.input_kind = input_kind
        self.output_kind = output_kind
        self.handler = handler
        self.robot = robot
        self.shard = (k, n)
        self.version = version or package_version()
        self.endpoint = bus.resolve_endpoint(endpoint)
        self.input_types = tuple(input_types) if input_types is not None else None
        self.attach = attach
        self.lanes = Lanes()
        self.workers, self.large_workers = workers, large_workers
        self.large_bytes, self.is_large = large_bytes, is_large
        self.max_queue = max_queue
        self.max_queue_bytes = max_queue_bytes
        self._waiting = 0        # runs admitted and not done (refusals not counted)
        self._waiting_bytes = 0  # their payload bytes
        self._admit = threading.Lock()
        self.refused = 0
        self.match_wait = 1.0  # s to wait for a subscriber of an output before putting anyway
        self._probes: dict[str, Any] = {}
        self._probes_lock = threading.Lock()
        self.moved = 0           # runs found large after decoding, moved to the large lane
        self.handled = 0
        self.errors = 0
        self.started_ns = time.time_ns()
        #: time spent on each step of the runs so far [ns] (the Alive counters: bench.submit
        #: reads them before and after its plans to time each hop inside the stage)
        self.spent = {"decode_ns": 0, "work_ns": 0, "encode_ns": 0, "publish_ns": 0}

    # ------------------------------------------------------------------ pure logic (no Zenoh)

    def owns(self, run: str) -> bool:
        k, n = self.shard
        return n == 1 or keys.shard_of(run, n) == k

    def _error(self, robot: str, run: str, exc: BaseException, **details: Any) -> tuple[str, Message]:
        err = error_from_exception(self.name, exc)
        if details:
            err = Error(stage=err.stage, code=err.code, message=err.message, point=err.point,
                        segment=err.segment, details={**err.details, **details})
        err = err.with_envelope(run=run, robot=robot, source=self.service_name)
        return keys.run_key(robot, run, "error"), err

    def process(self, key: str, payload: bytes) -> list[tuple[str, Message]]:
        """What to publish in answer to one sample: ``[(key, message), ...]``."""
        decoded = self._decode(key, payload)
        wired = decoded if isinstance(decoded, list) else self._handle(*decoded)
        return [(k, m) for k, m, _wire in wired]

    @staticmethod
    def _wired(outputs: list[tuple[str, Message]]) -> list[tuple[str, Message, bytes]]:
        return [(k, m, m.to_msgpack()) for k, m in outputs]

    def _decode(self, key: str, payload: bytes) -> tuple[str, str, Message] | list[tuple[str, Message, bytes]]:
        """``(robot, run, message)`` of a sample, or what to publish instead (an Error, nothing),
        as ``(key, message, wire bytes)``."""
        parsed = keys.try_parse_key(key)
        if parsed is None or parsed.run is None:
            log.warning("%s: ignored: not a run key", key)
            return []
        robot, run = parsed.robot, parsed.run
        if not self.owns(run):
            return []
        try:
            t0 = time.perf_counter_ns()
            msg = decode(payload)
            self._spend("decode_ns", t0)
            if msg.robot != robot or msg.run != run:
                raise DecodeError("run" if msg.run != run else "robot",
                                  f"envelope says robot {msg.robot!r} run {msg.run!r}, "
                                  f"the key {key!r}")
            if self.input_types is not None and not isinstance(msg, self.input_types):
                want = ", ".join(t.SCHEMA for t in self.input_types)
                raise DecodeError("schema", f"{msg.SCHEMA} is not accepted here (want {want})")
        except DecodeError as exc:
            with self._admit:
                self.errors += 1
            log.warning("%s: bad message (%d bytes): %s", key, len(payload), exc)
            return self._wired([self._error(robot, run, exc, key=key)])
        return robot, run, msg

    def _handle(self, robot: str, run: str, msg: Message) -> list[tuple[str, Message, bytes]]:
        """The handler's outputs ``(key, message, wire bytes)``, each encoded once (a Joint of
        the pick-and-place is 2.9 MB), or its Error."""
        t0 = time.perf_counter()
        try:
            t_ns = time.perf_counter_ns()
            result = self.handler(cast(In, msg), self.robot)  # of input_types: checked at decoding
            self._spend("work_ns", t_ns)
            outputs = self._outputs(result, robot, run)
        except Exception as exc:  # noqa: BLE001 - every failure becomes an Error message
            with self._admit:
                self.errors += 1
            if isinstance(exc, DeltaplanError):
                log.info("run %s: %s error: %s", run, exc.code, exc.message)
            else:
                log.error("run %s: internal error:\n%s", run, traceback.format_exc().rstrip())
            return self._wired([self._error(robot, run, exc)])
        with self._admit:
            self.handled += 1
        log.debug("run %s: handled in %.1f ms", run, 1000 * (time.perf_counter() - t0))
        return outputs

    def _spend(self, step: str, t0_ns: int) -> None:
        """Add the time since ``t0_ns`` (``time.perf_counter_ns``) to ``spent[step]``."""
        dt = time.perf_counter_ns() - t0_ns
        with self._admit:
            self.spent[step] += dt

    def _large(self, msg: Message) -> bool:
        """The stage's ``is_large`` (False if it fails: the handler then names what is wrong)."""
        if self.is_large is None:
            return False
        try:
            return bool(self.is_large(cast(In, msg)))
        except Exception:  # noqa: BLE001
            return False

    def _outputs(self, result: Any, robot: str, run: str) -> list[tuple[str, Message, bytes]]:
        if result is None:
            items: list = []
        elif isinstance(result, Message):
            items = [result]
        elif isinstance(result, (list, tuple)):
            items = list(result)
        else:
            raise TypeError(f"handler returned {type(result).__name__}, not a Message, a list of "
                            f"Messages or None")
        out = []
        for item in items:
            if not isinstance(item, Message):
                raise TypeError(f"handler returned a {type(item).__name__} in its list")
            kind = item.KIND or self.output_kind
            if kind is None:
                raise TypeError(f"{item.SCHEMA} declares no kind and the stage has no output kind")
            item = item.with_envelope(run=run, robot=robot, source=self.service_name)
            t0 = time.perf_counter_ns()
            wire = item.to_msgpack()  # fails here (-> Error) rather than while publishing
            self._spend("encode_ns", t0)
            out.append((keys.kind_key(robot, run, kind), item, wire))
        return out

    # ------------------------------------------------------------------ Zenoh side

    def admit(self, key: str, payload: bytes, recv_ns: int = 0) -> bool:
        """Queue one sample for a worker (the large lane if its payload is over ``large_bytes``),
        or (queue full) a refusal: ``True`` if admitted.  Samples of runs of other shards are
        dropped here (``False``, nothing queued).  The subscriber's callback (``recv_ns``, the
        receive time, is not needed)."""
        parsed = keys.try_parse_key(key)
        if parsed is not None and parsed.run is not None and not self.owns(parsed.run):
            return False
        size = len(payload)
        with self._admit:
            full = (self._waiting >= self.max_queue
                    or self._waiting_bytes + size > self.max_queue_bytes)
            if not full:
                self._waiting += 1
                self._waiting_bytes += size
            waiting, waiting_bytes = self._waiting, self._waiting_bytes
        if full:
            self.refused += 1
            self.lanes.put(("refuse", key, (size, waiting, waiting_bytes)))
            return False
        self.lanes.put(("run", key, payload),
                       large=self.large_bytes is not None and size > self.large_bytes)
        return True

    def refusal(self, key: str, size: int, waiting: int, waiting_bytes: int) -> list[tuple[str, Message]]:
        """The ``busy`` Error answering a run refused by :meth:`admit`."""
        parsed = keys.try_parse_key(key)
        if parsed is None or parsed.run is None:
            return []
        exc = BusyError(
            f"{self.service_name} is busy: {waiting} runs ({waiting_bytes / 2**20:.1f} MiB) are "
            f"waiting, the limit is {self.max_queue} runs and {self.max_queue_bytes / 2**20:.0f} "
            f"MiB; this run ({size} bytes) was refused: submit it again later")
        log.warning("run %s: refused: %d runs, %d bytes waiting", parsed.run, waiting, waiting_bytes)
        return [self._error(parsed.robot, parsed.run, exc, waiting=waiting,
                            waiting_bytes=waiting_bytes, max_queue=self.max_queue,
                            max_queue_bytes=self.max_queue_bytes)]

    def _take(self, item: tuple, large: bool = False) -> list[tuple[str, Message, bytes]]:
        """Serve one item of a lane: a refusal; a raw sample (``"run"``: decoded here, and moved
        to the large lane if ``is_large`` says so and this is the small lane); a decoded one
        (``"msg"``, moved here)."""
        what, key, data = item
        if what == "refuse":
            return self._wired(self.refusal(key, *data))
        size, moved = (len(data) if what == "run" else data[3]), False
        try:
            if what == "run":
                decoded = self._decode(key, data)
                if isinstance(decoded, list):
                    return decoded
            else:
                decoded = data[:3]
            if not large and self._large(decoded[2]):
                self.lanes.put(("msg", key, (*decoded, size)), large=True)
                moved = True
                with self._admit:
                    self.moved += 1
                return []
            return self._handle(*decoded)
        finally:
            if not moved:
                with self._admit:
                    self._waiting -= 1
                    self._waiting_bytes -= size

    def _worker(self, session, large: bool = False) -> None:
        while True:
            item = self.lanes.get(large)
            if item is None:
                return
            try:
                for out_key, _msg, wire in self._take(item, large):
                    t0 = time.perf_counter_ns()
                    self._publish(session, out_key, wire)
                    self._spend("publish_ns", t0)
            except Exception:  # pragma: no cover - publishing on a closing session
                log.exception("%s: publishing failed", item[1])

    def _publish(self, session, key: str, payload: bytes) -> None:
        """Put an output.  Fast path: a long-lived probe publisher of this kind already matches
        a subscriber (the next stage, the recorder).  Otherwise wait (up to ``match_wait``) until
        a subscriber of this very key is known: a next stage that has just been restarted would
        else miss the run, since Zenoh drops a put its session believes nobody wants."""
        kind = key.rsplit("/", 1)[-1]
        with self._probes_lock:
            probe = self._probes.get(kind)
            if probe is None:
                probe = self._probes[kind] = session.declare_publisher(
                    keys.run_key(self.robot.name, "probe", kind),
                    congestion_control=bus.congestion_for(key))
        if bus.is_matching(probe):
            bus.put_raw(session, key, payload)
        else:
            bus.put_matched(session, key, payload, self.match_wait)

    def alive_info(self) -> Alive:
        """The stage's Alive now; its counters: runs handled, errors, refused, and the time spent
        on each step so far (``decode_ns``, ``work_ns``: the handler, ``encode_ns``,
        ``publish_ns``)."""
        k, n = self.shard
        with self._admit:
            counters = {"handled": self.handled, "errors": self.errors, "refused": self.refused,
                        **self.spent}
        return Alive(service=self.service_name, version=self.version, pid=os.getpid(),
                     host=socket.gethostname(), started_ns=self.started_ns, shard=f"{k}/{n}",
                     input_kind=",".join((self.input_kind, *self.also)),
                     output_kind=self.output_kind or "",
                     robot=self.robot.name, source=self.service_name, counters=counters)

    def run(self, stop: bus.StopFlag | threading.Event | None = None,
            ready: Callable[[], Any] | None = None) -> int:
        """Serve until ``stop`` is set (default: until SIGINT / SIGTERM).  Raises
        :class:`TransportError` if the router cannot be reached."""
        if stop is None:
            stop = bus.StopFlag()
        watch_parent(stop)
        with bus.open_session(self.endpoint) as session:
            threads = [threading.Thread(target=self._worker, args=(session, large),
                                        name=f"{self.name}-{'large' if large else 'worker'}-{i}",
                                        daemon=True)
                       for large, count in ((False, self.workers), (True, self.large_workers))
                       for i in range(count)]
            for t in threads:
                t.start()
            subs = [bus.subscribe_raw(session, keys.stage_input(self.robot.name, kind), self.admit)
                    for kind in (self.input_kind, *self.also)]
            close = self.attach(session, self) if self.attach is not None else None
            self.started_ns = time.time_ns()
            queryable = bus.serve_alive(session, self.alive_info)
            token = bus.declare_alive(session, self.robot.name, self.service_name)
            k, n = self.shard
            log.info("ready: robot %s, %s -> %s, shard %d/%d, %s, version %s", self.robot.name,
                     self.input_kind, self.output_kind, k, n, self.endpoint, self.version)
            try:
                serve_until_stopped(stop, ready)
            finally:
                token.undeclare()
                for sub in subs:
                    sub.undeclare()
                if close is not None:
                    close()
                queryable.undeclare()
                self.lanes.close()
                deadline = time.monotonic() + 5.0
                for t in threads:
                    t.join(timeout=max(0.0, deadline - time.monotonic()))
                for probe in self._probes.values():
                    probe.undeclare()
                log.info("stopped (%d handled, %d errors, %d refused)", self.handled,
                         self.errors, self.refused)
        return 0


def serve_until_stopped(stop: bus.StopFlag | threading.Event, ready: Callable[..., Any] | None = None,
                        *said: Any) -> None:
    """The serving part of a service's run: tell ``ready(*said)`` (when given) that it serves,
    then wait until ``stop`` is set (looked at every 0.5 s).  The caller undeclares what it
    declared in a ``finally`` around this."""
    if ready is not None:
        ready(*said)
    while not stop.wait(0.5):
        pass


def setup_logging(name: str, level: str = "INFO", *, default: int = logging.INFO) -> None:
    """Log lines ``<name>: message`` on stderr at ``level``, long strings cut (ShortenFilter)."""
    logging.basicConfig(level=getattr(logging, str(level).upper(), default),
                        format=f"{name}: %(message)s", stream=sys.stderr, force=True)
    for handler in logging.getLogger().handlers:
        handler.addFilter(ShortenFilter())


def add_service_options(parser: argparse.ArgumentParser, *, shard: bool = True,
                        admission: bool | None = None) -> None:
    """``--endpoint``, ``--robot FILE``, ``--shard k/n``, ``--log-level`` and (``admission``,
    default: as ``shard``) ``--max-queue``, ``--max-queue-mb``, ``--workers``,
    ``--large-workers``."""
    bus.add_endpoint_option(parser)
    parser.add_argument("--robot", metavar="FILE", default=None,
                        help="robot config (TOML); default: the shipped CIIRC RL5-1450")
    if shard:
        parser.add_argument("--shard", metavar="K/N", default=os.environ.get(ENV_SHARD, "0/1"),
                            help=f"take the runs of shard K of N (0-based; default ${ENV_SHARD} "
                                 f"or 0/1)")
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    if not (shard if admission is None else admission):
        return
    parser.add_argument("--max-queue", metavar="RUNS", type=int, default=MAX_QUEUE,
                        help=f"refuse runs (error code busy) beyond this many waiting "
                             f"(default {MAX_QUEUE})")
    parser.add_argument("--max-queue-mb", metavar="MIB", type=float,
                        default=MAX_QUEUE_BYTES / 2**20,
                        help=f"... or beyond this much payload waiting (default "
                             f"{MAX_QUEUE_BYTES >> 20} MiB)")
    parser.add_argument("--workers", metavar="N", type=int, default=WORKERS,
                        help=f"threads serving small runs (default {WORKERS})")
    parser.add_argument("--large-workers", metavar="N", type=int, default=LARGE_WORKERS,
                        help=f"threads serving large runs, so that they never hold up small "
                             f"ones (default {LARGE_WORKERS})")


def main(argv: Sequence[str] | None, *, name: str, input_kind: str, output_kind: str | None,
         handler: Handler[In], version: str | None = None, description: str | None = None,
         input_types: Iterable[type[In]] | None = None,
         is_large: Callable[[In], bool] | None = None,
         large_bytes: int | None = LARGE_BYTES, also: Iterable[str] = (),
         attach: Attach | None = None) -> int:
    """Command line of a stage service: ``python -m services.<stage> [--endpoint E]
    [--robot FILE] [--shard k/n]``.  Returns the exit code (2 bad config, 4 no router)."""
    parser = argparse.ArgumentParser(
        prog=f"python -m services.{name}",
        description=description or f"deltaplan {name} stage: {input_kind} -> {output_kind}")
    add_service_options(parser)
    args = parser.parse_args(list(argv) if argv is not None else None)
    setup_logging(name, args.log_level)
    try:
        shard = keys.parse_shard(args.shard)
        robot = load_robot(args.robot)
        service = StageService(name, input_kind, output_kind, handler, robot=robot, shard=shard,
                               version=version, endpoint=args.endpoint, input_types=input_types,
                               max_queue=args.max_queue,
                               max_queue_bytes=int(args.max_queue_mb * 2**20),
                               workers=args.workers, large_workers=args.large_workers,
                               large_bytes=large_bytes, is_large=is_large, also=also,
                               attach=attach)
        if shard[1] > 1:
            setup_logging(service.service_name, args.log_level)
        return service.run()
    except DeltaplanError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return exc.exit_code
