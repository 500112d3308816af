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

The Zenoh callback only queues (key, payload, receive time); one writer thread writes and, each
time the queue runs empty, flushes every file it touched (see :mod:`services.recorder.mcap_io`).
"""
from __future__ import annotations

import argparse
import logging
import os
import queue
import socket
import sys
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from shared import bus, keys, names
from shared.config import load_robot
from shared.errors import DeltaplanError, shorten
from shared.messages import TERMINAL_STATES, Alive, Message, decode
from shared.service import package_version, setup_logging, watch_parent

from services.recorder.mcap_io import RunWriter, replay_stem
from services.recorder.views import views_of

log = logging.getLogger("deltaplan.recorder")

ENV_RECORDINGS = "DELTAPLAN_RECORDINGS"
END_KINDS = ("report", "error")
CONTINUE_KINDS = ("upload", "execute")


class _Open:
    __slots__ = ("writer", "close_at", "reason", "last_mono")

    def __init__(self, writer: RunWriter) -> None:
        self.writer = writer
        self.close_at: float | None = None
        self.reason = ""
        self.last_mono = time.monotonic()


class Recorder:
    """Routes samples to per-run MCAP files.  Thread-safe entry: :meth:`enqueue`; the rest runs
    on the writer thread (:meth:`serve`) or, in tests, directly via :meth:`handle`."""

    def __init__(self, root: str | Path, *, linger: float = 2.0, idle: float = 120.0) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.linger = float(linger)
        self.idle = float(idle)
        self.files: dict[tuple[str, str], _Open] = {}
        self._parts: dict[tuple[str, str], int] = {}
        self.queue: queue.Queue = queue.Queue()
        self.recorded = 0
        self.closed_files: list[Path] = []
        self._view_failures: set[str] = set()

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
            stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%fZ")
            return folder / f"session-{stamp}.mcap", 1
        part = self._parts.get((robot, run), 0) + 1
        while True:
            name = f"{run}.mcap" if part == 1 else f"{run}.{part}.mcap"
            if not (folder / name).exists():
                self._parts[(robot, run)] = part
                names.contained(self.root, robot, name)
                return folder / name, part
            part += 1

    def _open(self, robot: str, run: str, replay: keys.ReplayKey | None = None) -> _Open:
        path, part = self._path(robot, run, replay)
        if replay is not None:   # the replayed run's name, and the replay's
            writer = RunWriter(path, robot=robot, run=replay.run, part=part,
                               extra_metadata={"replay": replay.replay})
        else:
            writer = RunWriter(path, robot=robot, run=run or "session", part=part)
        log.info("recording %s", path)
        entry = self.files[(robot, run)] = _Open(writer)
        return entry

    # ------------------------------------------------------------------ writing

    def enqueue(self, key: str, payload: bytes, recv_ns: int) -> None:
        self.queue.put((key, payload, recv_ns))

    def handle(self, key: str, payload: bytes, recv_ns: int) -> None:
        """Write one sample (raw payload, then its JSON views) to its file."""
        try:
            msg: Message | None = decode(payload)
        except DeltaplanError:
            msg = None
        target = self._target(key, msg)
        if target is None:
            log.warning("%s: not a deltaplan key: not recorded", shorten(key))
            return
        robot, run, kind = target
        entry = self.files.get((robot, run)) or self._open(robot, run, keys.parse_replay_key(key))
        entry.writer.write_raw(key, payload, recv_ns, msg.SCHEMA if msg is not None else "")
        entry.last_mono = time.monotonic()
        self.recorded += 1
        if msg is not None:
            try:
                for v in views_of(msg, kind):
                    entry.writer.write_json(v.topic, v.schema_name, v.schema, v.data, recv_ns)
            except Exception as exc:  # noqa: BLE001 - a view must never stop the recording
                if msg.SCHEMA not in self._view_failures:
                    self._view_failures.add(msg.SCHEMA)
                    log.warning("no JSON view of %s: %s: %s", msg.SCHEMA, type(exc).__name__, exc)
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

    def flush(self) -> None:
        for entry in self.files.values():
            entry.writer.flush()

    def tick(self) -> None:
        """Close the files whose run ended (after the linger) or that went idle."""
        now = time.monotonic()
        for k, entry in list(self.files.items()):
            if entry.close_at is not None and now >= entry.close_at:
                self._close(k, entry.reason)
            elif now - entry.last_mono >= self.idle:
                self._close(k, "idle")

    def _close(self, k: tuple[str, str], reason: str) -> None:
        entry = self.files.pop(k)
        entry.writer.close(reason)
        self.closed_files.append(entry.writer.path)
        log.info("closed %s (%s, %d messages)", entry.writer.path, reason, entry.writer.count)

    def close_all(self, reason: str = "shutdown") -> None:
        for k in list(self.files):
            self._close(k, reason)

    def serve(self, stop: threading.Event | bus.StopFlag) -> None:
        """The writer loop: until ``stop``, then drain the queue and close every file."""
        while True:
            try:
                item = self.queue.get(timeout=0.2)
            except queue.Empty:
                item = None
            if item is not None:
                try:
                    self.handle(*item)
                except Exception:  # noqa: BLE001 - e.g. a full disk: keep the other runs going
                    log.exception("%s: could not record", item[0])
            if self.queue.empty():
                self.flush()
                self.tick()
                if stop.is_set():
                    break
        self.close_all("shutdown")


def run(root: str | Path, *, endpoint: str | None, robot: str, keyexpr: str = "deltaplan/**",
        linger: float = 2.0, idle: float = 120.0,
        stop: threading.Event | bus.StopFlag | None = None) -> int:
    """Run the recorder process until SIGINT / SIGTERM (or ``stop``)."""
    if stop is None:
        stop = bus.StopFlag()
    watch_parent(stop)
    rec = Recorder(root, linger=linger, idle=idle)
    ep = bus.resolve_endpoint(endpoint)
    with bus.open_session(ep) as session:
        sub = bus.subscribe_raw(session, keyexpr, rec.enqueue)
        info = Alive(service="recorder", version=package_version(), pid=os.getpid(),
                     host=socket.gethostname(), started_ns=time.time_ns(), input_kind=keyexpr,
                     output_kind="", robot=robot, source="recorder")
        queryable = bus.serve_alive(session, info)
        token = bus.declare_alive(session, robot, "recorder")
        log.info("ready: recording %s into %s, %s", keyexpr, rec.root, ep)
        writer = threading.Thread(target=rec.serve, args=(stop,), name="recorder-writer")
        writer.start()
        try:
            while not stop.wait(0.5):
                pass
        finally:
            sub.undeclare()
            token.undeclare()
            queryable.undeclare()
            stop.set()
            writer.join()
    log.info("stopped (%d messages recorded)", rec.recorded)
    return 0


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
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    args = parser.parse_args(argv)
    setup_logging("recorder", args.log_level)
    try:
        robot = load_robot(args.robot).name
        return run(args.recordings, endpoint=args.endpoint, robot=robot, keyexpr=args.keys,
                   linger=args.linger, idle=args.idle)
    except DeltaplanError as exc:
        print(f"recorder: error: {exc}", file=sys.stderr)
        return exc.exit_code
