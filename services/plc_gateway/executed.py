"""The gateway's memory of the runs it has executed or aborted: a run goes to the PLC once.

An Upload or Execute of a run in this memory is refused (``already_executed``), whoever sends it
and however fresh its stamp: a replayed or forged command can never run a motion twice.  The
memory is kept in memory *and* in a small append-only file, so a restarted gateway (or one
SIGKILLed mid-motion) still refuses the runs executed before.

File (``--executed-file``; default ``$XDG_STATE_HOME/deltaplan/plc_gateway-<robot>.executed``,
i.e. ``~/.local/state/deltaplan/...``: per user and robot, outliving any stack or recordings
folder): UTF-8 text, one line per run, ``<run>\\t<what>\\t<unix ns>\\n`` with ``what`` one of
``executed`` / ``aborted``.  A line is appended and fsynced *before* the PLC is told to start
(``mark`` raises if it cannot be written, and the gateway then refuses the command: a run whose
execution could not be remembered is not executed).

Bound: the last ``max_runs`` runs (default 10,000) are remembered; the file is rewritten with
only those (atomically: temporary file, fsync, rename) when it holds twice as many lines, so it
stays under ``2 * max_runs`` lines, 2 * 10,000 * 56 B = 1.12 MB for run ids of
``deltaplan submit`` (run names of 128 characters: 3.1 MB).  A run older than the last 10,000 is
forgotten; a replay of its recorded commands is still refused as stale (their stamp is older
than ``--command-max-age``), and its plan has long left the gateway's cache (``no_plan``).

The file is mode 0600; appends and the rewrite hold an flock (two gateways of one robot on one
host, e.g. two test stacks, may share the default file; a rewrite racing another gateway's
append may drop that line from the file, not from that gateway's memory).  Lines that do not
parse (a torn last line after a power cut) are skipped with a warning.
"""
from __future__ import annotations

import fcntl
import logging
import os
import tempfile
import time
from collections import OrderedDict
from enum import Enum
from pathlib import Path

from shared.errors import DeltaplanError
from shared.plural import plural
from shared.run_state import ErrorCode

log = logging.getLogger("plc_gateway")

DEFAULT_MAX_RUNS = 10_000
ENV_EXECUTED_FILE = "DELTAPLAN_GATEWAY_EXECUTED_FILE"


class Done(str, Enum):
    """How a run left the PLC for good."""

    EXECUTED = "executed"   # the PLC was told to start it
    ABORTED = "aborted"     # it was aborted (uploaded or running)


class ExecutedStoreError(DeltaplanError):
    """The memory of executed runs cannot be read or written (``path`` names the file)."""

    code = ErrorCode.EXECUTED_STORE
    exit_code = 2


def default_path(robot: str) -> Path:
    """``$DELTAPLAN_GATEWAY_EXECUTED_FILE``, else ``$XDG_STATE_HOME/deltaplan/
    plc_gateway-<robot>.executed`` (``~/.local/state`` when unset)."""
    env = os.environ.get(ENV_EXECUTED_FILE, "").strip()
    if env:
        return Path(env)
    state = os.environ.get("XDG_STATE_HOME", "").strip() or os.path.join(
        os.path.expanduser("~"), ".local", "state")
    return Path(state) / "deltaplan" / f"plc_gateway-{robot}.executed"


class ExecutedRuns:
    """Bounded memory of the runs executed or aborted, persisted in ``path`` (``None``: in
    memory only, for tests of other parts).  Not thread-safe: the gateway's loop owns it."""

    def __init__(self, path: str | Path | None, *, max_runs: int = DEFAULT_MAX_RUNS) -> None:
        if isinstance(max_runs, bool) or not isinstance(max_runs, int) or max_runs < 1:
            raise ValueError(f"max_runs must be a positive int, got {max_runs!r}")
        self.path = None if path is None else Path(path)
        self.max_runs = max_runs
        self._runs: OrderedDict[str, tuple[Done, int]] = OrderedDict()
        self._lines = 0
        if self.path is not None:
            self._load()

    # ------------------------------------------------------------------ reading

    def _load(self) -> None:
        assert self.path is not None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
            with os.fdopen(fd, "r", encoding="utf-8", errors="replace") as f:
                fcntl.flock(f, fcntl.LOCK_SH)
                text = f.read()
        except OSError as exc:
            raise ExecutedStoreError(f"{self.path}: cannot read the memory of executed runs: "
                                     f"{exc.strerror or exc}", path=str(self.path)) from None
        bad = 0
        for line in text.splitlines():
            parsed = _parse(line)
            if parsed is None:
                bad += 1
                continue
            self._remember(*parsed)
            self._lines += 1
        if bad:
            log.warning("%s: %s of the memory of executed runs could not be read: "
                        "skipped", self.path, plural(bad, "line"))
        log.info("memory of executed runs: %s from %s", plural(len(self._runs), "run"), self.path)

    def _remember(self, run: str, what: Done, ns: int) -> None:
        self._runs[run] = (what, ns)
        self._runs.move_to_end(run)
        while len(self._runs) > self.max_runs:
            self._runs.popitem(last=False)

    def get(self, run: str) -> tuple[Done, int] | None:
        """``(executed | aborted, when [ns since epoch])`` of ``run``, or None."""
        return self._runs.get(run)

    def __contains__(self, run: object) -> bool:
        return run in self._runs

    def __len__(self) -> int:
        return len(self._runs)

    # ------------------------------------------------------------------ writing

    def mark(self, run: str, what: Done) -> None:
        """Remember ``run`` for good: appended to the file and fsynced before this returns.
        Raises :class:`ExecutedStoreError` when the file cannot be written (the run is then
        remembered in memory all the same)."""
        ns = time.time_ns()
        first = run not in self._runs
        self._remember(run, what, ns)
        if self.path is None or not first and what == Done.ABORTED:
            return
        line = f"{run}\t{what.value}\t{ns}\n".encode()
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
                os.write(fd, line)
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:
            raise ExecutedStoreError(f"{self.path}: cannot record that run {run} was "
                                     f"{what.value}: {exc.strerror or exc}",
                                     path=str(self.path)) from None
        self._lines += 1
        if self._lines >= 2 * self.max_runs:
            self._compact()

    def _compact(self) -> None:
        """Rewrite the file with the remembered runs only (atomic rename)."""
        assert self.path is not None
        try:
            with open(self.path, "a+", encoding="utf-8") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                lock.seek(0)
                for line in lock.read().splitlines():   # other gateways' lines too
                    parsed = _parse(line)
                    if parsed is not None and parsed[0] not in self._runs:
                        self._remember(*parsed)
                fd, tmp = tempfile.mkstemp(prefix=self.path.name, dir=self.path.parent)  # 0600
                with os.fdopen(fd, "w", encoding="utf-8") as f:
                    for run, (what, ns) in sorted(self._runs.items(), key=lambda kv: kv[1][1]):
                        f.write(f"{run}\t{what.value}\t{ns}\n")
                    f.flush()
                    os.fsync(f.fileno())
                os.replace(tmp, self.path)
            self._lines = len(self._runs)
        except OSError as exc:  # the appended file is still complete: only larger
            log.warning("%s: could not compact the memory of executed runs: %s", self.path, exc)


def _parse(line: str) -> tuple[str, Done, int] | None:
    parts = line.split("\t")
    if len(parts) != 3 or not parts[0]:
        return None
    try:
        return parts[0], Done(parts[1]), int(parts[2])
    except ValueError:
        return None
