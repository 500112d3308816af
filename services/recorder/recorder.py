"""The recorder: every message under ``deltaplan/**`` into one MCAP file per run.

Files: ``<dir>/<robot>/<run>.mcap``.  Routing:

* ``deltaplan/<robot>/run/<run>/<kind>`` -> that run's file;
* ``deltaplan/<robot>/progress`` -> the file of the run named in the message's envelope (the run
  being executed); a progress message without a valid run -> the robot's session file;
* ``deltaplan/<robot>/replay/<replay>/<run>/<kind>`` (what ``deltaplan replay`` publishes) ->
  the replay's own file ``<dir>/<robot>/<run>.replay-<replay>.mcap`` (metadata ``replay``): a
  replay never lands in the recording of the run it replays;
* anything else under ``deltaplan/<robot>/`` -> the robot's session file
  ``<dir>/<robot>/session-<UTC time>.mcap`` (closed when idle, like a run).

A run's file is closed (summary written) ``linger`` seconds (default 2) after the run ends: a
``report`` or an ``error`` arrives, or a ``status`` with a terminal state (done, aborted,
failed).  Messages that keep coming in the meantime push the close back; an ``upload`` or
``execute`` command cancels it (the run goes on to execution).  A file that got nothing for
``idle`` seconds (default 120) is closed too, and all are on shutdown.  Messages of a run whose
file was already closed open a new part, ``<run>.2.mcap``, ``<run>.3.mcap``...; Foxglove opens
several files together.

The Zenoh callback only queues (key, payload, receive time) in a bounded queue
(:mod:`services.recorder.intake`: 100,000 messages and 256 MiB by default; what does not fit is
dropped and counted); one writer thread writes and, each time the queue runs empty, flushes
every file it touched (see :mod:`shared.mcap_io`).

Degrading loudly (docs/reliability.md, "Recorder"):

* At most ``max_open`` files (default 64) are open: opening one more closes the least recently
  written (summary written, reason ``evicted``); when its run speaks again it goes on in the
  next part, like a late message.
* A disk error (any ``OSError``: ENOSPC, EIO, EACCES...) never stops the writer thread.  The
  file is cut back to its last complete record and closed (readable, no summary), so are the
  other open files of that robot's folder, and the folder is *out*: its messages are counted
  as lost, not written, and an ``Error`` of code ``storage`` goes out on
  ``deltaplan/<robot>/health/recorder``.  Every ``backoff`` (0.5 s doubling to 30 s) the
  writer probes the folder (:mod:`services.recorder.outage`: writes, fsyncs and removes
  64 KiB); once that works the folder is back, each run that lost messages gets them counted
  in a ``deltaplan.gap`` metadata at the start of its next part, and the incident stays in
  the health detail.
* A writer that falls behind (more than 8 MiB waiting: plans coming faster than their views
  can be written) writes the raw payloads only, skipping the views, JSON and Foxglove (counted
  as ``views_skipped``, logged), so that it catches up and its memory stays small.
* A queue that drops is reported with an ``Error`` of code ``busy`` (at most every 5 s while it
  goes on).  A writer step that does not return for 10 s (a hung disk) degrades the health.
* :meth:`Recorder.health` is the recorder's health (``ok`` / ``degraded``, one line why, the
  counters); the process answers it on its Alive queryable (``deltaplan status``) and publishes
  it on its health key when it changes, every 5 s while degraded.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import os
import socket
import sys
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from shared import bus, keys, names
from shared.config import RobotConfig, load_robot
from shared.envelope import Message
from shared.errors import BusyError, DeltaplanError, StorageError, shorten
from shared.mcap_io import RunWriter, replay_stem
from shared.messages import TERMINAL_STATES, Alive, Error, Health
from shared.plural import plural
from shared.registry import decode
from shared.service import error_from_exception, package_version, setup_logging, watch_parent

from services.recorder.foxglove import Proto, RunScene, foxglove_views
from services.recorder.intake import MAX_BYTES, MAX_MESSAGES, Intake
from services.recorder.outage import MAX_GAPS, RETRY_MAX, RETRY_MIN, Outage, errno_name, one_line, probe, utc
from services.recorder.views import views_of

log = logging.getLogger("deltaplan.recorder")

ENV_RECORDINGS = "DELTAPLAN_RECORDINGS"
END_KINDS = ("report", "error")
CONTINUE_KINDS = ("upload", "execute")
MAX_OPEN = 64                 # files open at once
DROP_REPORT_EVERY = 5.0       # s between two Errors of a queue that keeps dropping
DROP_DEGRADES = 10.0          # s a drop keeps the health degraded
TICK_EVERY = 0.5              # s: closes, probes and reports even while the queue never empties
STALLED_AFTER = 10.0          # s the writer may spend in one step before its health says so
MAX_PARTS_CACHE = 10_000
MAX_REPORTED_OUTAGES = 16     # folders out at once that each get their Error (the rest: health)
VIEWS_BACKLOG = 8 << 20       # bytes waiting beyond which the views are skipped (raw kept)


class _Open:
    __slots__ = ("writer", "close_at", "reason", "last_mono", "scene")

    def __init__(self, writer: RunWriter, scene: RunScene | None = None) -> None:
        self.writer = writer
        self.scene = scene                  # a run's file: its Foxglove channels' state
        self.close_at: float | None = None
        self.reason = ""
        self.last_mono = time.monotonic()


@dataclass(frozen=True)
class HealthReport:
    """The recorder's health now: ``state`` (a :class:`Health` value), one line ``detail``,
    ``counters``; ``signature`` changes when something a listener must hear about changes."""

    state: Literal["ok", "degraded"]
    detail: str
    counters: dict[str, int]
    signature: tuple


class Recorder:
    """Routes samples to per-run MCAP files.  Thread-safe entry: :meth:`enqueue`; the rest runs
    on the writer thread (:meth:`serve`) or, in tests, directly via :meth:`handle`;
    :meth:`health` and :meth:`take_events` may be called from any thread."""

    def __init__(self, root: str | Path, *, linger: float = 2.0, idle: float = 120.0,
                 max_open: int = MAX_OPEN, max_queue: int = MAX_MESSAGES,
                 max_queue_bytes: int = MAX_BYTES, robot: str | None = None,
                 retry: tuple[float, float] = (RETRY_MIN, RETRY_MAX),
                 stalled_after: float = STALLED_AFTER, views_backlog: int = VIEWS_BACKLOG,
                 model: RobotConfig | None = None) -> None:
        if max_open < 1:
            raise ValueError(f"max_open must be at least 1, got {max_open}")
        self.root = Path(root)
        with contextlib.suppress(OSError):   # if it cannot be made, the first file's error says so
            self.root.mkdir(parents=True, exist_ok=True)
        self.linger = float(linger)
        self.idle = float(idle)
        self.max_open = int(max_open)
        self.robot = robot                  # the recorder's own robot: where queue drops go
        # the geometry of the Foxglove channels' robot model (its robot's runs only)
        self.model = model if model is not None else load_robot(None)
        self.retry_min, self.retry_max = float(retry[0]), float(retry[1])
        self.files: OrderedDict[tuple[str, str], _Open] = OrderedDict()   # least recent first
        self._parts: OrderedDict[tuple[str, str], int] = OrderedDict()
        self.queue = Intake(max_queue, max_queue_bytes)
        self.recorded = 0
        self.lost = 0                       # messages lost to disk errors
        self.evicted = 0
        self.storage_errors = 0
        self.internal_errors = 0
        self.views_skipped = 0              # messages written raw only: the writer was behind
        self.views_backlog = int(views_backlog)
        self.incidents = 0                  # outages that ended
        self.last_incident = ""
        self.closed_files: deque[Path] = deque(maxlen=1000)
        self.outages: dict[str, Outage] = {}                       # robot -> its outage
        self._gaps: OrderedDict[tuple[str, str], dict[str, str]] = OrderedDict()
        self._events: deque[Error] = deque(maxlen=1000)
        self._lock = threading.Lock()
        self._drops_reported = 0
        self._drop_report_at = 0.0
        self._drop_episodes = 0
        self._view_failures: set[str] = set()
        self._beat: float | None = None     # monotonic time the writer last finished a step
        self.stalled_after = float(stalled_after)

    # ------------------------------------------------------------------ routing

    def _target(self, key: str, msg: Message | None) -> tuple[str, str, str] | None:
        """``(robot, run or "", kind)``; ``run == ""`` means the robot's session file; a
        replay's "run" is its file's stem, ``<run>.replay-<replay>``."""
        replayed = keys.parse_replay_key(key)
        if replayed is not None:
            return replayed.robot, replay_stem(replayed.run, replayed.replay), replayed.kind
        parsed = keys.try_parse_key(key)
        if parsed is not None:
            if parsed.run is not None:
                return parsed.robot, parsed.run, parsed.kind
            if msg is not None and msg.run and msg.robot == parsed.robot \
                    and keys.is_valid_name(msg.run):
                return parsed.robot, msg.run, parsed.kind
            return parsed.robot, "", parsed.kind
        parts = key.split("/")
        # another key under deltaplan/<robot>/: every level must be a valid name (no '..')
        if len(parts) >= 2 and parts[0] == keys.ROOT and all(map(keys.is_valid_name, parts[1:])):
            return parts[1], "", parts[-1]
        return None

    def _path(self, robot: str, run: str, replay: keys.ReplayKey | None = None) -> tuple[Path, int]:
        # the key's names were checked when it was parsed; again here, and the path resolved and
        # kept inside the recordings folder (defence in depth: shared.names); a replay's stem
        # <run>.replay-<replay> is checked name by name
        names.validate_name(robot, "robot")
        if replay is not None:
            names.validate_name(replay.run, "run")
            names.validate_name(replay.replay, "replay")
        elif run:
            names.validate_name(run, "run")
        names.contained(self.root, robot)
        folder = self.root / robot
        if not run:
            stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%fZ")
            return folder / f"session-{stamp}.mcap", 1
        part = self._parts.get((robot, run), 0) + 1      # a cache: the disk has the last word
        while True:
            name = f"{run}.mcap" if part == 1 else f"{run}.{part}.mcap"
            if not os.path.lexists(folder / name):      # a dangling link is taken too
                self._parts[(robot, run)] = part
                names.contained(self.root, robot, name)
                self._parts.move_to_end((robot, run))
                while len(self._parts) > MAX_PARTS_CACHE:
                    self._parts.popitem(last=False)
                return folder / name, part
            part += 1

    def _open(self, robot: str, run: str, replay: keys.ReplayKey | None = None) -> _Open:
        """A new file (part) for ``(robot, run)``; its gap metadata if the run lost messages.  A
        replay's file names the replayed run and the replay (metadata ``replay``)."""
        path, part = self._path(robot, run, replay)
        gap = self._gaps.get((robot, run))
        try:
            if replay is not None:
                writer = RunWriter(path, robot=robot, run=replay.run, part=part, gap=gap,
                                   extra_metadata={"replay": replay.replay})
            else:
                writer = RunWriter(path, robot=robot, run=run or "session", part=part, gap=gap)
        except BaseException as exc:
            if run:                              # that part was not made: next time again
                self._parts[(robot, run)] = part - 1
            if isinstance(exc, OSError) and not exc.filename:
                exc.filename = str(path)         # name the file in the report
            raise
        if gap is not None:
            self._gaps.pop((robot, run), None)
            log.info("recording %s (after a gap of %s messages)", path, gap["lost"])
        else:
            log.info("recording %s", path)
        entry = self.files[(robot, run)] = _Open(writer, RunScene(self.model) if run else None)
        return entry

    def _make_room(self) -> None:
        """Close least recently written files until one more may open (``max_open``)."""
        while len(self.files) >= self.max_open:
            k = next(iter(self.files))
            self._close(k, "evicted", fsync=False)
            self.evicted += 1

    # ------------------------------------------------------------------ writing

    def enqueue(self, key: str, payload: bytes, recv_ns: int) -> bool:
        """The subscriber's callback: queue, or drop and count (``False``) when full."""
        return self.queue.put(key, payload, recv_ns)

    def handle(self, key: str, payload: bytes, recv_ns: int) -> None:
        """Write one sample (raw payload, then its JSON views and Foxglove channels) to its
        file.  A disk error is handled here (:meth:`_storage_failure`), never raised."""
        try:
            msg: Message | None = decode(payload)
        except DeltaplanError:
            msg = None
        target = self._target(key, msg)
        if target is None:
            log.warning("%s: not a deltaplan key: not recorded", shorten(key))
            return
        robot, run, kind = target
        if robot in self.outages:
            self._lose(robot, run, 1)
            return
        k = (robot, run)
        entry = self.files.get(k)
        if entry is None:
            self._make_room()
            if robot in self.outages:          # closing the evicted file failed
                self._lose(robot, run, 1)
                return
        before = entry.writer.count if entry is not None else 0
        try:
            if entry is None:
                entry = self._open(robot, run, keys.parse_replay_key(key))
            entry.writer.write_raw(key, payload, recv_ns, msg.SCHEMA if msg is not None else "")
            if msg is not None:
                if self.queue.bytes > self.views_backlog:
                    self._skip_views()
                else:
                    self._write_views(entry, msg, kind, recv_ns)
        except OSError as exc:
            counted = entry is not None and entry.writer.count > before
            self._storage_failure(robot, run, exc, entry, 0 if counted else 1)
            return
        self.files.move_to_end(k)
        entry.last_mono = time.monotonic()
        self.recorded += 1
        if not run:
            return
        now = time.monotonic()
        terminal = kind in END_KINDS or (
            kind == "status" and msg is not None and getattr(msg, "state", None) in TERMINAL_STATES)
        if terminal:
            entry.close_at = now + self.linger
            entry.reason = kind if kind != "status" else f"status {msg.state}"  # type: ignore[union-attr]
        elif kind in CONTINUE_KINDS:
            entry.close_at = None
            entry.reason = ""
        elif entry.close_at is not None:
            entry.close_at = max(entry.close_at, now + self.linger)

    def _skip_views(self) -> None:
        """The writer is behind (more than ``views_backlog`` bytes wait): this message goes in
        raw only.  The views (JSON and Foxglove channels) cost five times the raw write (a plan:
        0.11 s against 0.02 s), so a writer that skips them catches up, and the queue -- the recorder's memory -- stops
        growing long before its bound; the raw payload, the record, is always kept."""
        self.views_skipped += 1
        if self.views_skipped == 1 or self.views_skipped % 1000 == 0:
            log.warning("writer behind (%d bytes waiting): views skipped, raw payloads kept "
                        "(%d messages so far)", self.queue.bytes, self.views_skipped)

    def _write_views(self, entry: _Open, msg: Message, kind: str, recv_ns: int) -> None:
        try:
            for v in views_of(msg, kind):
                entry.writer.write_json(v.topic, v.schema_name, v.schema, v.data, recv_ns)
            if entry.scene is not None:
                for f in foxglove_views(msg, kind, recv_ns, entry.scene):
                    if isinstance(f, Proto):
                        entry.writer.write_protobuf(f.topic, f.message, f.log_ns)
                    else:
                        entry.writer.write_json(f.topic, f.schema_name, f.schema, f.data,
                                                recv_ns if f.log_ns is None else f.log_ns)
        except OSError:
            raise                                # the disk: handled by the caller
        except Exception as exc:  # noqa: BLE001 - a view must never stop the recording
            if msg.SCHEMA not in self._view_failures:
                self._view_failures.add(msg.SCHEMA)
                log.warning("no JSON view of %s: %s: %s", msg.SCHEMA, type(exc).__name__, exc)

    def flush(self) -> None:
        for k, entry in list(self.files.items()):
            try:
                entry.writer.flush()
            except OSError as exc:
                self._storage_failure(k[0], k[1], exc, entry, 0)

    def tick(self) -> None:
        """Close the files whose run ended (after the linger) or that went idle; probe the
        folders that are out; report a queue that drops."""
        self.close_due()
        self.maintain()

    def maintain(self) -> None:
        """Probe the folders that are out; report a queue that drops (also while the queue
        never runs empty)."""
        now = time.monotonic()
        self._probe_outages(now)
        self._report_drops(now)

    def close_due(self) -> None:
        """Close the files whose run ended (after the linger) or that went idle.  The writer
        does it when its queue runs empty: a close writes the summary and fsyncs, work that
        must not hold up a backlog."""
        now = time.monotonic()
        for k, entry in list(self.files.items()):
            if self.files.get(k) is not entry:
                continue                         # cut off by a failure of its folder
            if entry.close_at is not None and now >= entry.close_at:
                self._close(k, entry.reason)
            elif now - entry.last_mono >= self.idle:
                self._close(k, "idle")

    def _close(self, k: tuple[str, str], reason: str, *, fsync: bool = True) -> None:
        entry = self.files.pop(k)
        try:
            entry.writer.close(reason, fsync=fsync)
        except OSError as exc:
            self._storage_failure(k[0], k[1], exc, entry, 0)
            return
        self.closed_files.append(entry.writer.path)
        log.log(logging.DEBUG if reason == "evicted" else logging.INFO,  # a flood: no log flood
                "closed %s (%s, %d messages)", entry.writer.path, reason, entry.writer.count)

    def close_all(self, reason: str = "shutdown") -> None:
        for k in list(self.files):
            if k in self.files:
                self._close(k, reason)

    # ------------------------------------------------------------------ disk errors

    def _lose(self, robot: str, run: str, n: int, cut: str = "") -> None:
        with self._lock:
            self.lost += n
            outage = self.outages.get(robot)
            if outage is not None:
                outage.count(run, n, cut)

    def _storage_failure(self, robot: str, run: str, exc: OSError, entry: _Open | None,
                         extra_lost: int) -> None:
        """A write, flush, open or close for ``(robot, run)`` failed: cut that file back and
        close it, and every other open file of the robot's folder; the folder is out until a
        probe succeeds; the first failure of an outage is published as an Error."""
        self.storage_errors += 1
        folder = self.root / robot
        path = str(entry.writer.path) if entry is not None else str(exc.filename or folder)
        cut: list[tuple[str, int, str]] = []
        if entry is not None:
            if self.files.get((robot, run)) is entry:
                del self.files[(robot, run)]
            cut.append((run, entry.writer.abandon() + extra_lost, entry.writer.path.name))
        else:
            cut.append((run, extra_lost, ""))
        for k in [k for k in self.files if k[0] == robot]:
            other = self.files.pop(k)
            cut.append((k[1], other.writer.abandon(), other.writer.path.name))
        with self._lock:
            outage = self.outages.get(robot)
            new = outage is None
            if outage is None:
                outage = self.outages[robot] = Outage(
                    robot=robot, folder=folder, path=path, error=one_line(exc),
                    errno=errno_name(exc), since_ns=time.time_ns(), backoff=self.retry_min,
                    probe_at=time.monotonic() + self.retry_min)
            for r, n, name in cut:
                self.lost += n
                outage.count(r, n, name)
        files = ", ".join(name for _r, _n, name in cut if name) or "none"
        if not new:
            log.debug("%s: %s (folder already out)", path, one_line(exc))
            return
        if len(self.outages) > MAX_REPORTED_OUTAGES:    # many robots' folders on one full disk
            log.debug("%s: %s (%d folders out)", path, one_line(exc), len(self.outages))
            return
        log.error("cannot write %s: %s; recording into %s paused (files cut off: %s; %d "
                  "messages lost); retrying in %.1f s", path, one_line(exc), folder, files,
                  outage.lost, outage.backoff)
        err = StorageError(
            f"recorder: cannot write {path}: {one_line(exc)}; recording into {folder} paused, "
            f"{plural(outage.lost, 'message')} lost so far (files cut off, readable: {files}); retrying "
            f"with back-off from {outage.backoff:g} s", path=path, errno=outage.errno,
            lost=outage.lost, folder=str(folder), run=run, files=files)
        self._emit(robot, err)

    def _probe_outages(self, now: float) -> None:
        for _robot, outage in list(self.outages.items()):
            if now < outage.probe_at:
                continue
            try:
                probe(outage.folder)
            except OSError as exc:
                with self._lock:
                    outage.probes += 1
                    outage.error, outage.errno = one_line(exc), errno_name(exc)
                    outage.backoff = min(2 * outage.backoff, self.retry_max)
                    outage.probe_at = time.monotonic() + outage.backoff
                log.info("%s still cannot be written: %s; next try in %.1f s", outage.folder,
                         outage.error, outage.backoff)
                continue
            self._recovered(outage)

    def _recovered(self, outage: Outage) -> None:
        to_ns = time.time_ns()
        for run, (n, cut) in outage.runs.items():
            self._gaps[(outage.robot, run)] = {
                "lost": str(n), "error": outage.error, "from_ns": str(outage.since_ns),
                "to_ns": str(to_ns), "previous": cut}
            self._gaps.move_to_end((outage.robot, run))
        while len(self._gaps) > MAX_GAPS:
            self._gaps.popitem(last=False)
        text = (f"{outage.folder} could not be written from {utc(outage.since_ns)} to "
                f"{utc(to_ns)} ({(to_ns - outage.since_ns) / 1e9:.1f} s, {outage.error}): "
                f"{plural(outage.lost, 'message')} of {plural(len(outage.runs), 'run')} lost; recording again")
        with self._lock:
            del self.outages[outage.robot]
            self.incidents += 1
            self.last_incident = text
        log.warning("%s", text)

    # ------------------------------------------------------------------ queue drops

    def _report_drops(self, now: float) -> None:
        dropped = self.queue.dropped
        if dropped <= self._drops_reported or now < self._drop_report_at:
            return
        n = dropped - self._drops_reported
        if self._drops_reported == 0 or now - self._drop_report_at > DROP_REPORT_EVERY:
            self._drop_episodes += 1
        self._drops_reported = dropped
        self._drop_report_at = now + DROP_REPORT_EVERY
        q = self.queue
        text = (f"recorder: queue full ({q.max_messages} messages / {q.max_bytes / 2**20:g} MiB): "
                f"{plural(n, 'message')} dropped, not recorded ({dropped} in all, {q.dropped_bytes} bytes)")
        log.error("%s", text)
        if self.robot:
            self._emit(self.robot, BusyError(text, dropped=dropped, dropped_now=n,
                                             dropped_bytes=q.dropped_bytes,
                                             max_queue=q.max_messages,
                                             max_queue_bytes=q.max_bytes))

    # ------------------------------------------------------------------ health

    def _emit(self, robot: str, exc: DeltaplanError) -> None:
        err = error_from_exception("recorder", exc).with_envelope(robot=robot, source="recorder")
        self._events.append(err)

    def take_events(self) -> list[Error]:
        """The Errors to publish (on ``deltaplan/<robot>/health/recorder``), oldest first."""
        out = []
        while self._events:
            out.append(self._events.popleft())
        return out

    def health(self) -> HealthReport:
        """The health now (any thread)."""
        q = self.queue.counters()
        with self._lock:
            outages = sorted(self.outages.values(), key=lambda o: o.since_ns)
            lost_now = sum(o.lost for o in outages)
            counters = {"recorded": self.recorded, "lost": self.lost,
                        "storage_errors": self.storage_errors, "incidents": self.incidents,
                        "open_files": len(self.files), "max_open": self.max_open,
                        "evicted": self.evicted, "internal_errors": self.internal_errors,
                        "views_skipped": self.views_skipped, **q}
            last = self.last_incident
            signature = (tuple(o.folder for o in outages), tuple(o.backoff for o in outages),
                         self.incidents, self._drop_episodes)
        recent_drop = q["dropped"] and time.time_ns() - self.queue.last_drop_ns < DROP_DEGRADES * 1e9
        if outages:
            o = outages[0]
            more = f" (and {plural(len(outages) - 1, 'more folder')})" if len(outages) > 1 else ""
            detail = (f"cannot write {o.folder}{more}: {o.error} since {utc(o.since_ns)}; "
                      f"{plural(lost_now, 'message')} lost; retrying every {o.backoff:g} s")
        elif recent_drop:
            detail = (f"queue full ({q['queue_limit']} messages / "
                      f"{q['queue_limit_bytes'] / 2**20:g} MiB): {plural(q['dropped'], 'message')} "
                      f"dropped, the last at {utc(self.queue.last_drop_ns)}")
        else:
            detail = f"last incident: {last}" if last else ""
        beat = self._beat
        stalled = beat is not None and time.monotonic() - beat > self.stalled_after
        if stalled and beat is not None:         # a write that does not return (a hung disk): say so, first
            detail = (f"the writer has not finished a step for {time.monotonic() - beat:.0f} s "
                      f"(a hung disk?); {plural(q['queued'], 'message')} waiting; " + detail).rstrip("; ")
        state: Literal["ok", "degraded"] = "degraded" if outages or recent_drop or stalled else "ok"
        return HealthReport(state, detail, counters, (state, stalled, *signature))

    # ------------------------------------------------------------------ the writer thread

    def _safely(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run one step of the writer; a bug costs a log line (rate-limited), not the thread."""
        try:
            fn(*args)
        except Exception:
            self.internal_errors += 1
            if self.internal_errors <= 10 or self.internal_errors % 1000 == 0:
                log.exception("internal error #%d in %s", self.internal_errors, fn.__name__)

    def serve(self, stop: threading.Event | bus.StopFlag) -> None:
        """The writer loop: until ``stop``, then drain the queue and close every file."""
        next_tick = 0.0
        while True:
            self._beat = time.monotonic()
            item = self.queue.get(timeout=0.2)
            if item is not None:
                self._safely(self.handle, *item)
            idle = self.queue.empty()
            if idle:
                self._safely(self.flush)
                self._safely(self.close_due)
            now = time.monotonic()
            if idle or now >= next_tick:
                self._safely(self.maintain)
                next_tick = now + TICK_EVERY
            if idle and stop.is_set():
                break
        self._safely(self.close_all, "shutdown")
        self._beat = None


def alive_of(rec: Recorder, base: Alive) -> Alive:
    """``base`` (the recorder's Alive) with its health now."""
    h = rec.health()
    return dataclasses.replace(base, health=h.state, detail=h.detail, counters=h.counters,
                               stamp_ns=time.time_ns())


def _report(session, rec: Recorder, base: Alive, stop: threading.Event | bus.StopFlag) -> None:
    """Publish the recorder's Errors and its health changes (every 5 s while degraded) on its
    health keys, until ``stop``."""
    last = rec.health().signature       # healthy at the start: nothing to say yet
    periodic = 0.0
    while not stop.wait(TICK_EVERY):
        try:
            for err in rec.take_events():
                bus.put_raw(session, keys.health_key(err.robot, "recorder"), err.to_msgpack())
            h = rec.health()
            now = time.monotonic()
            if h.signature != last or (h.state != Health.OK.value and now >= periodic):
                alive = dataclasses.replace(base, health=h.state, detail=h.detail,
                                            counters=h.counters, stamp_ns=time.time_ns())
                bus.put_raw(session, keys.health_key(base.robot, "recorder"), alive.to_msgpack())
                last, periodic = h.signature, now + DROP_REPORT_EVERY
        except Exception:
            log.exception("health report")


def run(root: str | Path, *, endpoint: str | None, robot: str, keyexpr: str = "deltaplan/**",
        linger: float = 2.0, idle: float = 120.0, max_open: int = MAX_OPEN,
        max_queue: int = MAX_MESSAGES, max_queue_bytes: int = MAX_BYTES,
        retry: tuple[float, float] = (RETRY_MIN, RETRY_MAX),
        stop: threading.Event | bus.StopFlag | None = None, model: RobotConfig | None = None) -> int:
    """Run the recorder process until SIGINT / SIGTERM (or ``stop``).  ``model``: the robot
    config of the Foxglove channels' robot model (default: the shipped robot).  Returns 1 if
    the writer thread died (it must not; ``deltaplan up`` restarts the process then)."""
    if stop is None:
        stop = bus.StopFlag()
    watch_parent(stop)
    rec = Recorder(root, linger=linger, idle=idle, max_open=max_open, max_queue=max_queue,
                   max_queue_bytes=max_queue_bytes, robot=robot, retry=retry, model=model)
    ep = bus.resolve_endpoint(endpoint)
    code = 0
    with bus.open_session(ep) as session:
        sub = bus.subscribe_raw(session, keyexpr, rec.enqueue)
        base = Alive(service="recorder", version=package_version(), pid=os.getpid(),
                     host=socket.gethostname(), started_ns=time.time_ns(), input_kind=keyexpr,
                     output_kind="", robot=robot, source="recorder")
        queryable = bus.serve_alive(session, lambda: alive_of(rec, base))
        token = bus.declare_alive(session, robot, "recorder")
        log.info("ready: recording %s into %s, %s (at most %d files open, queue %d messages / "
                 "%g MiB)", keyexpr, rec.root, ep, rec.max_open, rec.queue.max_messages,
                 rec.queue.max_bytes / 2**20)
        writer = threading.Thread(target=rec.serve, args=(stop,), name="recorder-writer")
        writer.start()
        reporter = threading.Thread(target=_report, args=(session, rec, base, stop),
                                    name="recorder-health", daemon=True)
        reporter.start()
        try:
            while not stop.wait(0.5):
                if not writer.is_alive():
                    log.error("the writer thread is gone: exiting so that it is restarted")
                    code = 1
                    break
        finally:
            sub.undeclare()
            token.undeclare()
            queryable.undeclare()
            stop.set()
            writer.join()
            reporter.join(2.0)
    h = rec.health()
    log.info("stopped (%d messages recorded, %d lost to disk errors, %d dropped by the full "
             "queue)", rec.recorded, rec.lost, h.counters["dropped"])
    return code


def _positive(kind: type) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not value > 0 or value != value or value == float("inf"):
            raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
        return value
    parse.__name__ = kind.__name__
    return parse


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m services.recorder",
        description="record every deltaplan message into one MCAP file per run")
    parser.add_argument("--recordings", metavar="DIR",
                        default=os.environ.get(ENV_RECORDINGS, "recordings"),
                        help=f"folder of the recordings (default ${ENV_RECORDINGS} or ./recordings)")
    bus.add_endpoint_option(parser)
    parser.add_argument("--robot", metavar="FILE", default=None,
                        help="robot config; its name is the robot level of the recorder's "
                             "liveliness token (it records every robot)")
    parser.add_argument("--keys", default="deltaplan/**", metavar="KEYEXPR",
                        help="what to record (default deltaplan/**)")
    parser.add_argument("--linger", type=float, default=2.0, metavar="S",
                        help="close a run's file S seconds after its report / error (default 2)")
    parser.add_argument("--idle", type=float, default=120.0, metavar="S",
                        help="close a file that got nothing for S seconds (default 120)")
    parser.add_argument("--max-open", type=_positive(int), default=MAX_OPEN, metavar="N",
                        help=f"files open at once; one more closes the least recently written "
                             f"(default {MAX_OPEN})")
    parser.add_argument("--max-queue", type=_positive(int), default=MAX_MESSAGES,
                        metavar="MESSAGES", help=f"messages waiting to be written; beyond, they "
                                                 f"are dropped and counted (default {MAX_MESSAGES})")
    parser.add_argument("--max-queue-mb", type=_positive(float), default=MAX_BYTES / 2**20,
                        metavar="MIB", help=f"... or payload waiting (default {MAX_BYTES >> 20} MiB)")
    parser.add_argument("--retry-max", type=_positive(float), default=RETRY_MAX, metavar="S",
                        help=f"longest wait between two tries of a folder that could not be "
                             f"written (from {RETRY_MIN:g} s, doubling; default {RETRY_MAX:g})")
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    args = parser.parse_args(argv)
    setup_logging("recorder", args.log_level)
    try:
        model = load_robot(args.robot)
        return run(args.recordings, endpoint=args.endpoint, robot=model.name, keyexpr=args.keys, model=model,
                   linger=args.linger, idle=args.idle, max_open=args.max_open,
                   max_queue=args.max_queue, max_queue_bytes=max(1, int(args.max_queue_mb * 2**20)),
                   retry=(min(RETRY_MIN, args.retry_max), args.retry_max))
    except DeltaplanError as exc:
        print(f"recorder: error: {exc}", file=sys.stderr)
        return exc.exit_code
