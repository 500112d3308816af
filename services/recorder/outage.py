"""A robot's recordings folder that could not be written: the outage, its probe, its words.

The recorder (:mod:`services.recorder.recorder`) keeps one :class:`Outage` per robot folder
whose write failed, counts what it loses meanwhile (in total and per run, for the
``deltaplan.gap`` of each run's next part), and :func:`probe` s the folder with back-off
(:data:`RETRY_MIN` doubling to :data:`RETRY_MAX`) until a chunk's worth can be written again.
"""
from __future__ import annotations

import contextlib
import errno
import os
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from shared.mcap_io import CHUNK_SIZE

RETRY_MIN, RETRY_MAX = 0.5, 30.0   # s: back-off of the probe of a folder that failed
PROBE_BYTES = CHUNK_SIZE      # what a probe writes: one chunk must fit
MAX_GAPS = 10_000             # runs whose losses are kept (for their next part's gap)


def utc(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")[:-4] + "Z"


def errno_name(exc: OSError) -> str:
    return errno.errorcode.get(exc.errno or 0, "EIO" if exc.errno is None else str(exc.errno))


def one_line(exc: OSError) -> str:
    return f"{exc.strerror or exc} ({errno_name(exc)})"


@dataclass
class Outage:
    """A robot folder that could not be written: since when, why, what it cost."""

    robot: str
    folder: Path
    path: str                   # the file (or folder) whose write failed first
    error: str                  # one line: strerror (ENAME)
    errno: str
    since_ns: int
    backoff: float
    probe_at: float             # monotonic time of the next probe
    lost: int = 0
    runs: dict[str, list] = field(default_factory=dict)   # run ("" = session) -> [lost, part cut]
    probes: int = 0

    def count(self, run: str, n: int, cut: str = "") -> None:
        self.lost += n
        entry = self.runs.get(run)
        if entry is None:
            if len(self.runs) >= MAX_GAPS:
                return          # still in ``lost``; the gap of this run goes unnamed
            entry = self.runs[run] = [0, ""]
        entry[0] += n
        entry[1] = entry[1] or cut


def probe(folder: Path) -> None:
    """Write, fsync and remove :data:`PROBE_BYTES` in ``folder`` (``OSError`` if it cannot)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f".probe-{os.getpid()}"
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o600)
        try:
            view = memoryview(bytes(PROBE_BYTES))
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
    finally:
        with contextlib.suppress(OSError):
            path.unlink()
